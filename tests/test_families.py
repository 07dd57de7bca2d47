"""The shift families (esdrl.experiments.families): four or more severities each, nominal
first, on a committed setting; the off-goal family's geometry against the training goal box;
and the wrapper shifts moved onto a Gymnasium id of the user's."""

from __future__ import annotations

from typing import Any

import pytest

from esdrl.envs.scenarios import scenario_config
from esdrl.experiments.atlas import FAMILIES, atlas_families
from esdrl.experiments.families import OFFGOAL_GOAL

#: FetchPush's training goals (measured, /work/shared/FACTS.md): x and y ranges.
TRAIN_GOAL_X, TRAIN_GOAL_Y = (1.213, 1.513), (0.599, 0.899)


def test_every_family_has_four_severities_nominal_first_and_a_known_setting() -> None:
    from esdrl.experiments.settings import ES_SETTINGS

    fams = atlas_families()
    assert len(fams) == len(FAMILIES) >= 10
    for f in fams:
        assert len(f.severities) >= 4 and f.settings_key in ES_SETTINGS
        assert f.metric in ("final_d2", "mean_d2")
    nominal = {f.name: f.severities[0] for f in fams}
    for name in ("push-mass", "push-gain", "push-reverse-x", "pnp-reverse-xy"):
        assert not nominal[name].env.wrappers  # the nominal task, unshifted
    far = next(f for f in fams if f.name == "push-far-friction")
    assert [s.env.kwargs["mu"][-1] for s in far.severities] == [1.5, 3.0, 5.0, 10.0]
    assert max(s.value or 0 for s in far.severities) >= 10.0
    speed = next(f for f in fams if f.name == "push-circle-speed")
    assert [s.value for s in speed.severities] == [200.0, 100.0, 50.0, 25.0]


def test_offgoal_family_puts_two_thirds_of_the_path_on_the_far_band_and_the_goal_outside(
) -> None:
    fam = next(f for f in atlas_families() if f.name == "push-offgoal-friction")
    gx, gy = OFFGOAL_GOAL
    inside_x = TRAIN_GOAL_X[0] <= gx <= TRAIN_GOAL_X[1]
    assert not (inside_x and TRAIN_GOAL_Y[0] <= gy <= TRAIN_GOAL_Y[1])
    for sev in fam.severities:
        cfg: Any = scenario_config(sev.env.name, **sev.env.kwargs)
        far_lo, far_mu = cfg.edges[-2], cfg.mu[-1]
        assert far_mu == sev.value and cfg.goal_xy == OFFGOAL_GOAL
        for dx in (-cfg.start_noise, 0.0, cfg.start_noise):  # worst and best start offsets
            x0 = cfg.start_xy[0] + dx
            assert (gx - far_lo) / (gx - x0) >= 2 / 3
            assert cfg.patch_at(gx) == far_mu


# -- the wrapper shifts on a Gymnasium id of the user's -------------------------------------
def test_families_on_env_move_the_wrapper_shifts_onto_the_id_and_leave_the_rest_out() -> None:
    from esdrl.experiments.families import atlas_families, families_on_env

    kw = {"mu": [1.0, 1.0, 2.0]}
    fams = families_on_env(atlas_families(), "esdrl/FetchPushFrictionPatches-v0", kw)
    names = [f.name for f in fams]
    assert "push-mass" in names and "push-reverse-xy" in names
    assert not any(n.startswith("pnp-") or "friction" in n or "circle" in n for n in names)
    mass = next(f for f in fams if f.name == "push-mass")
    stock = next(f for f in atlas_families() if f.name == "push-mass")
    for new, old in zip(mass.severities, stock.severities, strict=True):
        assert new.env.name == "esdrl/FetchPushFrictionPatches-v0"
        assert dict(new.env.kwargs) == kw and new.env.wrappers == old.env.wrappers
        assert new.env.horizon == old.env.horizon and new.label == old.label
    assert "on esdrl/FetchPushFrictionPatches-v0" in mass.description


def test_families_on_env_refuse_an_unknown_id_a_wrong_task_and_an_unknown_task() -> None:
    from esdrl.experiments.families import atlas_families, families_on_env

    fams = atlas_families()
    with pytest.raises(ValueError, match=r"'my/Nope-v0': not a registered Gymnasium id; "
                                         r"esdrl's: .*esdrl/FetchPush-v0"):
        families_on_env(fams, "my/Nope-v0")
    with pytest.raises(ValueError, match="task 'push': env 'esdrl/FetchPickAndPlace-v0' is a "
                                         "'pick-and-place' env"):
        families_on_env(fams, "esdrl/FetchPickAndPlace-v0", task="push")
    with pytest.raises(ValueError, match="does not know its task"):
        families_on_env(fams, "CartPole-v1")
    with pytest.raises(ValueError, match="none of the families"):
        families_on_env([f for f in fams if "friction" in f.name],
                        "esdrl/FetchPush-v0")
