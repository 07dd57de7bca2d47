"""Actuation adaptation (esdrl.control.adapt): the identification law on synthetic plants
(recovery, step change, guard and hysteresis), the command's bounds, the parameters and
M0 files, the registry entries, and short real episodes with the shipped policies (nominal:
bit-identical to RL-only; rotated, reflected and switched frames: rescued)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import esdrl  # noqa: F401  (registers the envs)
from esdrl.control import (
    REGISTRY,
    ActuationID,
    AdaptedController,
    AdaptedParams,
    IDParams,
    RescueParams,
    compose,
    controller_spec,
    default_controllers,
    make_controller,
    switch_signal,
)
from esdrl.control.adapt import DT, M0_WRITER, command, load_m0, m0_record, read_m0

M0 = np.diag([0.63, 0.63, 0.63])
#: Longer memory than the default (lambda 0.85), so the prior's pull (p0 against about
#: 1 / (1 - lambda) samples) is small next to the tolerances below.
SLOW = IDParams(lam=0.98)
CENTRE = np.array([1.25, 0.75, 0.6])


def _rot(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class Plant:
    """A synthetic plant d = M u (eq. plant) driven by random commands of norm 1 (the
    policies' commands are mostly saturated) that keep the gripper near the centre of the
    reach box."""

    def __init__(self, law: ActuationID, seed: int = 0) -> None:
        self.law, self.rng, self.p = law, np.random.default_rng(seed), CENTRE.copy()
        law.reset({"observation": self.p.copy()}, {})

    def run(self, m: np.ndarray, steps: int) -> list[bool]:
        engaged = []
        for _ in range(steps):
            u = self.rng.normal(size=3)
            u /= np.linalg.norm(u)
            if (m @ u) @ (self.p - CENTRE) > 0:  # move back towards the centre
                u = -u
            self.p = self.p + m @ u * DT
            self.law.observe(u, {"observation": self.p.copy()}, {})
            engaged.append(self.law.correction() is not None)
        return engaged


def test_similarity_model_recovers_a_rotation_and_the_correction_undoes_it() -> None:
    law = ActuationID(SLOW, M0)
    m = 0.63 * _rot(90.0)
    engaged = Plant(law).run(m, 60)
    assert engaged[-1] and sum(engaged) >= 55
    c = law.correction()
    assert c is not None
    assert np.allclose(m @ c, M0, atol=0.12)  # the corrected plant is the nominal one
    assert not law._uses_full() or np.allclose(law.m_hat, m, atol=0.12)


def test_full_model_recovers_a_reflection_the_similarity_model_cannot() -> None:
    law = ActuationID(SLOW, M0)
    m = np.diag([-0.63, 0.63, 0.63])  # x reversed alone
    Plant(law, seed=1).run(m, 60)
    assert law._uses_full()
    assert np.allclose(law.m_hat, m, atol=0.12)
    c = law.correction()
    assert c is not None and np.allclose(m @ c, M0, atol=0.12)
    only_sim = ActuationID(IDParams(lam=0.98, model="similarity"), M0)
    Plant(only_sim, seed=1).run(m, 60)
    assert not np.allclose(only_sim.m_hat, m, atol=0.2)  # no similarity is a reflection


def test_a_step_change_of_the_plant_resets_the_estimate_and_it_follows() -> None:
    law = ActuationID(SLOW, M0)
    plant = Plant(law, seed=2)
    plant.run(0.63 * _rot(90.0), 40)
    assert law.resets == 0
    plant.run(0.63 * _rot(-90.0), 30)
    assert law.resets >= 1
    assert np.allclose(law.m_hat, 0.63 * _rot(-90.0), atol=0.12)
    plant.run(M0, 30)  # and back to nominal: released
    assert law.resets >= 2 and law.correction() is None


def test_guard_silent_near_m0_engaged_far_and_released_with_hysteresis() -> None:
    near = ActuationID(IDParams(), M0)
    assert not any(Plant(near, seed=3).run(0.63 * 0.85 * np.eye(3), 40))  # ||Q - I|| 0.15
    assert not any(Plant(near, seed=3).run(0.63 * _rot(12.0), 40))       # |w - 1| 0.21
    law = ActuationID(IDParams(), M0)
    plant = Plant(law, seed=4)
    assert plant.run(0.63 * _rot(40.0), 30)[-1]        # |w - 1| = 0.68 > engage: engaged
    assert all(plant.run(0.63 * _rot(16.0), 30)[-10:])  # 0.28: between release and engage
    assert law.resets == 0
    assert not any(plant.run(M0, 30)[-10:])             # below release: released
    fresh = ActuationID(IDParams(), M0)
    assert not any(Plant(fresh, seed=4).run(0.63 * _rot(16.0), 30))  # never engages at 0.28


def test_samples_without_excitation_or_outside_the_free_workspace_do_not_count() -> None:
    law = ActuationID(IDParams(), M0)
    p = CENTRE
    assert law.accepts(np.array([0.6, 0, 0]), p, p) == (True, False)
    assert not law.accepts(np.array([0.1, 0, 0]), p, p)[0]  # |u| < u_min
    from esdrl.envs.scenario_base import REACH, TABLE_TOP_Z

    edge = np.array([REACH.hi[0] - 0.01, 0.75, 0.6])  # within reach_margin of the limit
    assert not law.accepts(np.array([0.6, 0, 0]), edge, edge)[0]
    low = np.array([1.25, 0.75, TABLE_TOP_Z + 0.02])
    assert law.accepts(np.array([0.6, 0, -0.5]), low, low) == (True, True)  # presses: xy only
    assert law.accepts(np.array([0.6, 0, 0.5]), low, low) == (True, False)
    # the reversed frame seen only at the reach limit never engages the law
    stuck = ActuationID(IDParams(), M0)
    stuck.reset({"observation": edge}, {})
    for _ in range(20):
        stuck.observe(np.array([0.6, 0.0, 0.0]), {"observation": edge}, {})
    assert stuck.correction() is None and stuck._e == 0.0


def test_command_is_bounded_keeps_its_direction_and_passes_the_gripper() -> None:
    rng = np.random.default_rng(5)
    for _ in range(200):
        a = np.append(rng.uniform(-1, 1, 3), rng.uniform(-1, 1))
        c = rng.normal(scale=2.0, size=(3, 3))
        out = command(a, c)
        v = c @ a[:3]
        assert np.max(np.abs(out[:3])) <= 1.0 + 1e-12
        assert out[3] == a[3]
        cos = out[:3] @ v / (np.linalg.norm(out[:3]) * np.linalg.norm(v))
        assert cos == pytest.approx(1.0, abs=1e-12)  # scaled as a whole, never turned
        if np.max(np.abs(v)) <= 1.0:
            assert np.array_equal(out[:3], v)
    a = np.array([0.3, -0.2, 0.1, 0.5])
    assert command(a, None) is a


def test_params_validate_naming_the_parameter_and_round_trip() -> None:
    with pytest.raises(ValueError, match=r"IDParams.lam must be > 0, got 0"):
        IDParams(lam=0)
    with pytest.raises(ValueError, match=r"IDParams.release must be < engage \(0.4\), got 0.5"):
        IDParams(release=0.5)
    with pytest.raises(ValueError, match=r"IDParams.model must be one of .* 'both'"):
        IDParams(model="both")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"IDParams.reset_after must be an integer >= 1, "
                                         r"got 0"):
        IDParams(reset_after=0)
    with pytest.raises(ValueError, match=r"IDParams.u_min must be a finite number, got nan"):
        IDParams(u_min=float("nan"))
    with pytest.raises(ValueError, match="unknown keys"):
        IDParams.from_dict({"lambda": 0.9})
    p = IDParams(lam=0.9, engage=0.5)
    assert IDParams.from_dict(json.loads(json.dumps(p.to_dict()))) == p
    ap = AdaptedParams(inner=RescueParams(), law_params=p)
    assert AdaptedParams.from_dict(json.loads(json.dumps(ap.to_dict()))) == ap
    assert AdaptedParams().law_params == IDParams()
    with pytest.raises(ValueError, match="law_params must be IDParams"):
        AdaptedParams(law_params=RescueParams())
    with pytest.raises(ValueError, match="adaptation law must be one of"):
        AdaptedParams(law="es-frame-nope")


def test_m0_files_are_validated_and_foreign_files_never_overwritten(tmp_path: Path) -> None:
    from esdrl.experiments.calibrate import write_m0

    for task in ("push", "pick-and-place"):
        m0 = load_m0(task)
        assert np.allclose(np.diag(m0), 0.63, atol=0.12)  # FACTS: M0 ~ diag(0.63, ...)
        d = json.loads((Path(read_m0.__code__.co_filename).parent / "m0" / f"{task}.json")
                       .read_text())
        assert d["writer"] == M0_WRITER and d["provenance"]["seeds"][0] >= 7_000_000
        assert len(d["provenance"]["policy_sha256"]) == 64
    rec = m0_record("push", M0, {"test": True})
    path = write_m0(rec, tmp_path / "push.json")
    assert np.array_equal(read_m0(path, "push"), M0)
    with pytest.raises(ValueError, match="task 'push', wanted 'pick-and-place'"):
        read_m0(path, "pick-and-place")
    write_m0(rec, path)  # esdrl's own file: replaced
    foreign = tmp_path / "foreign.json"
    foreign.write_text('{"m0": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}')
    with pytest.raises(ValueError, match="not written by"):
        write_m0(rec, foreign)
    assert "writer" not in foreign.read_text()
    with pytest.raises(ValueError, match="not written by"):
        read_m0(foreign)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**rec, "m0": [[1, 0, 0], [0, 0, 0], [0, 0, 1]]}))
    with pytest.raises(ValueError, match="singular"):
        read_m0(bad)
    bad.write_text(json.dumps({**rec, "m0": "__import__('os')"}))
    with pytest.raises(ValueError, match="3x3"):
        read_m0(bad)


def test_registry_composes_controllers_into_the_atlas_and_not_into_reproduce(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    for name, inner in (("rl+id", "rl"), ("es-rescue+id", "es-rescue")):
        spec, ispec = controller_spec(name), controller_spec(inner)
        assert spec.inner == inner and spec.law == "id" and spec.in_atlas
        assert not spec.in_reproduce
        for f in ("needs_policy", "has_switch", "hands_over_on", "reacquires", "needs",
                  "uses_es"):
            assert getattr(spec, f) == getattr(ispec, f), (name, f)
        assert not spec.baseline and not spec.method
        assert name in default_controllers() and name not in default_controllers("reproduce")
    assert set(default_controllers("reproduce")) == {n for n, s in REGISTRY.items()
                                                     if s.inner is None}
    assert set(default_controllers()) == set(REGISTRY)
    with pytest.raises(ValueError, match="recipe must be"):
        default_controllers("sweep")
    from esdrl import control

    before = dict(control._REGISTRY)
    monkeypatch.setattr(control, "CONTROLLERS", control.CONTROLLERS)  # restored after
    try:  # a composition made elsewhere is run when named, until it asks for more
        plugin = compose("es-drl", "id")
        assert not plugin.in_atlas and plugin.name not in default_controllers()
    finally:
        control._REGISTRY.clear()
        control._REGISTRY.update(before)
    with pytest.raises(ValueError, match="composed already"):
        compose("rl+id", "id")
    with pytest.raises(ValueError, match="adaptation law must be one of"):
        compose("rl", "nope")
    with pytest.raises(TypeError, match="AdaptedParams"):
        make_controller("rl+id", task="push", policy=lambda o: np.zeros(4), params=RescueParams())
    c = make_controller("es-rescue+id", task="push", policy=lambda o: np.zeros(4))
    assert isinstance(c, AdaptedController) and c.name == "es-rescue+id"


def _job(controller: str, params: Any) -> Any:
    from esdrl.experiments.episode import EnvSpec
    from esdrl.experiments.jobs import EpisodeJob, PolicyRef

    return EpisodeJob(experiment="x", variant="v", task="push",
                      env=EnvSpec("esdrl/FetchPush-v0", horizon=5), controller=controller,
                      seed=0, params=params, reacquire_after=None,
                      policy=PolicyRef(task="push", path="", sha256="0" * 64),
                      settings_version="t")


def test_the_law_and_its_calibration_enter_the_episode_key_and_no_one_elses() -> None:
    from esdrl.experiments.settings import ADAPT_SETTINGS, es_params

    p = es_params("push", "rl+id")
    assert isinstance(p, AdaptedParams) and p.inner is None
    assert p.law_params == IDParams.from_dict(dict(ADAPT_SETTINGS["push"]["id"]))
    q = es_params("pick-and-place", "es-rescue+id")
    assert isinstance(q, AdaptedParams) and q.inner == es_params("pick-and-place", "es-rescue")
    a, b = _job("rl+id", p), _job("rl+id", AdaptedParams(law_params=IDParams(engage=0.5)))
    assert a.key() != b.key()
    assert a.config()["es"]["law_params"]["engage"] == ADAPT_SETTINGS["push"]["id"]["engage"]
    assert a.config()["controller_data"] == {"id": {"m0": load_m0("push").tolist()}}
    rl = _job("rl", None).config()
    assert "controller_data" not in rl and rl["es"] is None


# -- real episodes with the shipped policies --------------------------------------------------
ENV = {"push": "esdrl/FetchPush-v0", "pick-and-place": "esdrl/FetchPickAndPlace-v0"}


def _episodes(task: str, wrappers: tuple[Any, ...], controller: str, seeds: range
              ) -> list[tuple[np.ndarray, AdaptedController | None]]:
    from esdrl.experiments.episode import EnvSpec, make_env, run_episode
    from esdrl.rl import pretrained_policy

    pol = pretrained_policy(task)
    env = make_env(EnvSpec(ENV[task], wrappers=wrappers, horizon=50))
    out = []
    for s in seeds:
        ctrl = make_controller(controller, task=task, policy=pol)
        tr = run_episode(env, ctrl, seed=s, horizon=50, signal_key=switch_signal(task),
                         has_switch=False)
        out.append((tr.trajectory.d2, ctrl if isinstance(ctrl, AdaptedController) else None))
    env.close()
    return out


@pytest.mark.parametrize("task", ["push", "pick-and-place"])
def test_nominal_plant_episodes_are_bit_identical_to_rl_only(task: str) -> None:
    seeds = range(7_100_000, 7_100_004)  # apart from evaluation and calibration seeds
    rl = _episodes(task, (), "rl", seeds)
    ad = _episodes(task, (), "rl+id", seeds)
    same = sum(np.array_equal(a, b) for (a, _), (b, _) in zip(rl, ad, strict=True))
    assert same >= 3, f"{same}/4 bit-identical"


@pytest.mark.parametrize(("task", "wrapper"), [
    ("push", ("ActionRotation", {"degrees": 90.0})),
    ("pick-and-place", ("ActuationGain", {"gains": [-1.0, 1.0, 1.0]})),  # x reversed
    ("pick-and-place", ("ActuationGain", {"gains": [-1.0, -1.0, 1.0], "switch_step": 10})),
])
def test_rl_id_rescues_rotation_reflection_and_a_step_change(
    task: str, wrapper: tuple[str, dict[str, Any]]
) -> None:
    seeds = range(7_100_000, 7_100_003)
    rl = _episodes(task, (wrapper,), "rl", seeds)
    ad = _episodes(task, (wrapper,), "rl+id", seeds)
    n_rl, n_ad = (sum(int(d2[-1] < 0.05) for d2, _ in x) for x in (rl, ad))
    assert n_rl <= 1 and n_ad >= 2 and n_ad > n_rl, (n_rl, n_ad)  # the fault defeats RL
    ctrls = [c for _, c in ad if c is not None]
    assert all(c.engaged_steps > 0 for c in ctrls)
    if "switch_step" in wrapper[1]:  # nominal for 10 steps, then reversed: a step change
        assert all(c.engaged_steps < 45 for c in ctrls)
        assert all(isinstance(c.law, ActuationID) and c.law.resets >= 1 for c in ctrls)


def test_calibration_fits_the_committed_m0_from_a_few_episodes(tmp_path: Path) -> None:
    from esdrl.experiments.calibrate import calibrate_m0, write_m0

    rec = calibrate_m0("push", episodes=2)
    prov = rec["provenance"]
    assert prov["seeds"] == [7_000_000, 7_000_001] and prov["episodes"] == 2
    assert prov["samples"] > 20 and prov["samples_z"] <= prov["samples"]
    assert np.allclose(rec["m0"], load_m0("push"), atol=0.05)
    with pytest.raises(ValueError, match="episodes must be an integer >= 1"):
        calibrate_m0("push", episodes=0)
    path = write_m0(rec, tmp_path / "m0" / "push.json")
    assert np.allclose(read_m0(path, "push"), rec["m0"])
