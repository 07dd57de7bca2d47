"""The shift families (esdrl.experiments.families): four or more severities each, nominal
first, on a committed setting; the off-goal family's geometry against the training goal box;
and the wrapper shifts moved onto a Gymnasium id of the user's."""

from __future__ import annotations

from pathlib import Path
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


# -- issue 36's held-out families -----------------------------------------------------------
#: The families the atlas had before issue 36 (registration order): the quick atlas's.
OLD_FAMILIES = (
    "push-far-friction push-offgoal-friction push-mass push-gain push-reverse-x push-reverse-y "
    "push-reverse-xy push-rotation push-goal-bias push-block-bias push-gain-drift "
    "push-circle-speed push-circle-radius pnp-mass pnp-gain pnp-reverse-x pnp-reverse-y "
    "pnp-reverse-xy pnp-rotation pnp-goal-bias pnp-block-bias pnp-gain-drift "
    "pnp-track-speed").split()
#: Issue 36 item 6's families, and the wrapper each shifts with.
NEW_FAMILIES = {
    **{f"{tag}-{name}": w for tag in ("push", "pnp") for name, w in (
        ("latency", "ActionLatency"), ("deadzone", "ActionDeadzone"),
        ("rotation-late", "ActionRotation"), ("gain-x", "ActuationGain"),
        ("gain-y", "ActuationGain"), ("action-bias", "ActionBias"),
        ("gripper-noise", "GripperNoise"))},
    "pnp-friction-low": "BlockFriction", "pnp-friction-high": "BlockFriction",
}


def _digest(fams: list[Any]) -> str:
    import hashlib
    import json

    by = {f.name: f for f in fams}
    blob = json.dumps({n: [[s.label, s.value, s.env.to_dict()] for s in by[n].severities]
                       for n in OLD_FAMILIES}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def test_the_new_families_are_held_out_in_the_split_and_out_of_the_quick_atlas() -> None:
    from esdrl.experiments.families import SPLIT, family, family_names

    for name, wrapper in NEW_FAMILIES.items():
        fam = family(name)
        assert SPLIT[name] == "held-out" and fam.split == "held-out" and not fam.quick
        assert fam.task == ("push" if name.startswith("push-") else "pick-and-place")
        assert fam.settings_key == fam.task and fam.metric == "final_d2"
        assert not fam.severities[0].env.wrappers  # the nominal task, mildest first
        for sev in fam.severities[1:]:
            assert [w for w, _ in sev.env.wrappers] == [wrapper], (name, sev.label)
    ours = set(OLD_FAMILIES) | set(NEW_FAMILIES)  # (a plugin's family may be there too)
    assert ours <= set(family_names())
    quick = [f.name for f in atlas_families(quick=True)]
    assert [n for n in quick if n in ours] == OLD_FAMILIES  # the quick atlas: unchanged
    assert [f.name for f in atlas_families()] == list(family_names())  # full: all of them
    assert {f.name for f in atlas_families(quick=True, every=True)} == set(family_names())
    sweepable = [f for f, side in SPLIT.items() if side == "tuning"]
    assert not set(sweepable) & set(NEW_FAMILIES)


def test_the_new_families_severities_grow_from_the_nominal_one() -> None:
    from esdrl.experiments.families import family

    def kw(name: str) -> list[dict[str, Any]]:
        return [dict(s.env.wrappers[0][1]) for s in family(name).severities[1:]]

    for tag in ("push", "pnp"):
        assert kw(f"{tag}-latency") == [{"steps": k} for k in (1, 2, 3)]
        assert kw(f"{tag}-deadzone") == [{"width": w} for w in (0.1, 0.2, 0.4)]
        assert kw(f"{tag}-rotation-late") == [{"degrees": 90.0, "switch_step": k}
                                              for k in (40, 20, 10)]
        assert kw(f"{tag}-gain-x") == [{"gains": [g, 1.0, 1.0]} for g in (0.5, 0.3, 0.1)]
        assert kw(f"{tag}-gain-y") == [{"gains": [1.0, g, 1.0]} for g in (0.5, 0.3, 0.1)]
        assert kw(f"{tag}-action-bias") == [{"bias": [b, b, 0.0]} for b in (0.1, 0.2, 0.4)]
        assert kw(f"{tag}-gripper-noise") == [{"sigma": s} for s in (0.005, 0.01, 0.02)]
    assert kw("pnp-friction-low") == [{"mu": m} for m in (0.5, 0.2, 0.1)]
    assert kw("pnp-friction-high") == [{"mu": m} for m in (2.0, 5.0, 10.0)]
    assert [s.value for s in family("pnp-friction-low").severities] == [1.0, 0.5, 0.2, 0.1]


def test_the_families_that_were_there_keep_their_envs_and_so_their_episode_keys() -> None:
    """The digest of every old family's severities (labels, values, env specs), full and
    quick-sized, as they were before issue 36's families were added (computed on afb4bf1):
    an episode's key hashes its env spec, so the same digest is the same keys."""
    assert _digest(atlas_families()) == "c73a483cb943d7c7"
    assert _digest(atlas_families(quick=True)) == "0021641799ad3bea"


def test_an_old_familys_episode_key_is_the_hand_written_specs(tmp_path: Path) -> None:
    """A job of push-rotation 90 (the wrapper that gained ``switch_step``) has the key of
    the spec written out by hand as it was, and a late rotation's differs."""
    from esdrl.experiments.atlas import AtlasConfig, plan_atlas
    from esdrl.experiments.episode import EnvSpec
    from esdrl.experiments.families import family

    env = next(s.env for s in family("push-rotation").severities if s.label == "90")
    assert env == EnvSpec("esdrl/FetchPush-v0",
                          wrappers=(("ActionRotation", {"degrees": 90.0}),), horizon=50)
    cfg = AtlasConfig(families=("push-rotation", "push-rotation-late"), seeds=1,
                      controllers=("rl", "es"), quick=True)
    plan = plan_atlas(cfg, tmp_path / "out")
    keys = {(r["family"], r["severity"], r["controller"], r["policy"]): r["key"]
            for r in plan.rows}
    job = next(j for j in plan.jobs if j.key() == keys[("push-rotation", "90", "es", "none")])
    assert job.env.wrappers == (("ActionRotation", {"degrees": 90.0}),)
    late = keys[("push-rotation-late", "k=10", "es", "none")]
    assert late != keys[("push-rotation", "90", "es", "none")]
    # the nominal severity is the nominal task's episode, shared with the other families
    assert (keys[("push-rotation-late", "never", "es", "none")]
            == keys[("push-rotation", "0", "es", "none")])
