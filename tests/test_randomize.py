"""Domain randomisation (esdrl.envs.randomize) and its wiring into training.

Oracles: the single-shift wrappers the atlas uses (MassScale, ActuationGain), the plain env
(bit for bit), Coulomb's slide distance v0^2 / (2 mu g), and the friction patches' rest
height.
"""

from __future__ import annotations

import json
import math
import pathlib
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import esdrl  # noqa: F401  (registers the envs)
from esdrl.cli import main as cli_main
from esdrl.envs import ActuationGain, MassScale, make_scenario
from esdrl.envs.randomize import DomainRandomization, parse_randomize
from esdrl.envs.wrappers import BlockFriction
from esdrl.rl import TrainConfig, preset, train
from esdrl.rl.seeding import STREAM_EVAL_IN_TRAINING
from esdrl.rl.train import Trainer

PUSH = "esdrl/FetchPush-v0"
SPEC = "friction=0.5:5,mass=1:10,gain=0.25:1"
G = 9.81


def _run(env: gym.Env[Any, Any], seed: int, steps: int) -> list[np.ndarray]:
    """Observations and rewards of a seeded episode under a fixed random action sequence."""
    actions = np.random.default_rng(123).uniform(-1.0, 1.0, (steps, 4))
    obs, _ = env.reset(seed=seed)
    out = [np.concatenate([obs["observation"], obs["desired_goal"]])]
    for a in actions:
        obs, r, _, _, info = env.step(a)
        out.append(np.concatenate([obs["observation"], [r, info["d1"], info["d2"]]]))
    return out


def _assert_same(a: list[np.ndarray], b: list[np.ndarray]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


# -- sampling -------------------------------------------------------------------------------
def test_a_seed_reproduces_the_sampled_dynamics_and_another_seed_changes_them() -> None:
    e1, e2 = (DomainRandomization(gym.make(PUSH), SPEC) for _ in range(2))
    _, i1 = e1.reset(seed=7)
    _, i2 = e2.reset(seed=7)
    assert i1["randomization"] == i2["randomization"]
    _assert_same(_run(e1, 7, 30), _run(e2, 7, 30))
    _, i3 = e2.reset(seed=8)
    assert all(i3["randomization"][k] != i1["randomization"][k] for k in i1["randomization"])


def test_the_episode_start_is_the_plain_envs_for_the_same_seed() -> None:
    dr, plain = DomainRandomization(gym.make(PUSH), SPEC), gym.make(PUSH)
    for seed in (0, 5):
        o1, _ = dr.reset(seed=seed)
        o2, _ = plain.reset(seed=seed)
        for k in o2:
            np.testing.assert_array_equal(o1[k], o2[k])


def test_sampled_values_lie_in_their_ranges_and_reach_the_model() -> None:
    env = DomainRandomization(gym.make(PUSH), SPEC)
    m = env.unwrapped.model
    table = int(np.flatnonzero(m.geom_bodyid == m.body("table0").id)[0])
    seen: dict[str, list[float]] = {"friction": [], "mass": [], "gain": []}
    for seed in range(40):
        _, info = env.reset(seed=seed)
        v = info["randomization"]
        for name, (lo, hi) in parse_randomize(SPEC).active().items():
            assert lo <= v[name] <= hi, (name, v[name])
            seen[name].append(v[name])
        assert m.geom_friction[table, 0] == v["friction"]
        assert m.body("object0").mass[0] == pytest.approx(2.0 * v["mass"], rel=1e-12)
        _, _, _, _, info = env.step(np.zeros(4))
        assert info["randomization"] == v
    # log-uniform: about half the draws on either side of the geometric midpoint
    for name, (lo, hi) in parse_randomize(SPEC).active().items():
        below = sum(x < math.sqrt(lo * hi) for x in seen[name])
        assert 8 <= below <= 32, (name, below)


def test_gain_is_applied_to_the_cartesian_commands_only() -> None:
    env = DomainRandomization(gym.make(PUSH), "gain=0.25:1")
    _, info = env.reset(seed=2)
    g = info["randomization"]["gain"]
    a = np.array([0.8, -0.4, 0.2, 0.6])
    np.testing.assert_array_equal(env.env.action(a), [0.8 * g, -0.4 * g, 0.2 * g, 0.6])


# -- equivalences ---------------------------------------------------------------------------
def test_degenerate_nominal_ranges_equal_the_plain_env_bit_for_bit() -> None:
    dr = DomainRandomization(gym.make(PUSH), "friction=1:1,mass=1:1,gain=1:1")
    _assert_same(_run(dr, 3, 40), _run(gym.make(PUSH), 3, 40))


def test_mass_and_gain_wrappers_at_their_nominal_values_equal_the_plain_env_bit_for_bit() -> None:
    """The path a randomised parameter takes (MassScale.set_scale, a gain callable) is
    exact at x1: mj_setConst reproduces the compiled constants."""
    wrapped = MassScale(gym.make(PUSH), 3.0)
    wrapped.set_scale(1.0)
    env = ActuationGain(wrapped, lambda _t: (1.0, 1.0, 1.0))
    _assert_same(_run(env, 4, 40), _run(gym.make(PUSH), 4, 40))


def test_degenerate_ranges_equal_the_atlas_single_shift_wrappers_bit_for_bit() -> None:
    dr = DomainRandomization(gym.make(PUSH), "mass=3:3,gain=0.5:0.5")
    ref = ActuationGain(MassScale(gym.make(PUSH), 3.0), (0.5, 0.5, 0.5))
    _assert_same(_run(dr, 1, 40), _run(ref, 1, 40))


# -- block-table friction physics -----------------------------------------------------------
def _block_env(mu: float) -> Any:
    env = BlockFriction(gym.make(PUSH), mu)
    env.reset(seed=0)
    return env.unwrapped


def _place_block(env: Any, x: float, y: float, z: float, vx: float = 0.0) -> None:
    j = env.model.joint("object0:joint").id
    a, v = int(env.model.jnt_qposadr[j]), int(env.model.jnt_dofadr[j])
    env.data.qpos[a : a + 7] = [x, y, z, 1, 0, 0, 0]
    env.data.qvel[v : v + 6] = [vx, 0, 0, 0, 0, 0]
    mujoco.mj_forward(env.model, env.data)


def _block_x_z(env: Any) -> tuple[float, float]:
    a = int(env.model.jnt_qposadr[env.model.joint("object0:joint").id])
    return float(env.data.qpos[a]), float(env.data.qpos[a + 2])


@pytest.mark.parametrize(("mu", "v0"), [(0.2, 0.4), (0.5, 0.6), (0.8, 0.6)])
def test_block_slides_as_coulomb_says_on_the_randomised_table(mu: float, v0: float) -> None:
    """v0^2 / (2 mu g) within 5 % (stock friction 1 would give 20-80 % shorter slides); the
    contact's friction is mu, not max(mu, 1) with the block's."""
    env = _block_env(mu)
    _place_block(env, 1.12, 0.55, 0.425, vx=v0)  # y = 0.55: clear of the gripper
    for _ in range(40):
        env.step(np.zeros(4))
    d = env.data
    frictions = {float(c.friction[0]) for c in d.contact[: d.ncon]
                 if env._obj_geom in (int(c.geom[0]), int(c.geom[1]))}
    assert frictions == {mu}
    assert _block_x_z(env)[0] - 1.12 == pytest.approx(v0**2 / (2 * mu * G), rel=0.05)


def test_block_rests_within_a_millimetre_of_its_mu_1_height_up_to_mu_10() -> None:
    """The stiffened contact (patch_solimp) applies: stock contact sinks 15.9 mm at mu 5."""

    def rest(mu: float) -> float:
        env = _block_env(mu)
        _place_block(env, 1.2, 0.55, 0.425)
        for _ in range(60):
            env.step(np.zeros(4))
        return _block_x_z(env)[1]

    ref = rest(1.0)
    for mu in (0.1, 5.0, 10.0):
        assert rest(mu) == pytest.approx(ref, abs=1e-3), mu


def test_block_friction_leaves_the_robots_table_contacts_stock_and_the_model_untouched() -> None:
    """The gripper pressed onto the table and dragged along it (no block nearby) moves
    exactly as in the plain env at any mu: only the block feels the randomised table."""

    def drag(env: gym.Env[Any, Any]) -> np.ndarray:
        obs, _ = env.reset(seed=0)
        dy = -1.0 if obs["observation"][4] > 0.75 else 1.0  # away from the block
        for a in [(0, dy, 0)] * 10 + [(0, 0, -1)] * 15 + [(0.6, 0, -1)] * 15:
            obs, *_ = env.step(np.array([*a, 0.0]))
        return np.asarray(obs["observation"][:3])

    plain = gym.make(PUSH)
    m = plain.unwrapped.model
    before = (m.geom_friction.copy(), m.geom_solimp.copy(), m.body_mass.copy())
    ref = drag(plain)
    for mu in (0.1, 5.0, 10.0):
        np.testing.assert_allclose(drag(BlockFriction(gym.make(PUSH), mu)), ref, atol=1e-9)
    dr = DomainRandomization(plain, SPEC)
    dr.reset(seed=0)
    for now, then in zip((m.geom_friction, m.geom_solimp, m.body_mass), before, strict=True):
        np.testing.assert_array_equal(now, then)  # the wrapped env's own model
    with pytest.raises(ValueError, match="already has friction patches"):
        BlockFriction(make_scenario("push-friction-patches"), 1.0)


# -- validation -----------------------------------------------------------------------------
@pytest.mark.parametrize(("spec", "names"), [
    ("", "NAME=LO:HI"),
    ("mass", "'mass'"),
    ("mass=2", "mass=2"),
    ("mass=a:b", "mass=a:b"),
    ("mass=3:1", "mass=3:1"),
    ("mass=0:1", "mass=0:1"),
    ("gain=-1:1", "gain=-1:1"),
    ("mass=nan:1", "nan"),
    ("friction=0.05:1", "friction=0.05:1"),
    ("friction=1:20", "friction=1:20"),
    ("speed=1:2", "speed=1:2"),
    ("mass=1:2,mass=2:3", "given twice"),
])
def test_bad_specs_are_one_line_errors_naming_the_value(spec: str, names: str) -> None:
    with pytest.raises(ValueError) as err:
        parse_randomize(spec)
    msg = str(err.value)
    assert names in msg and "\n" not in msg


def test_cli_rejects_a_bad_spec_with_one_line(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = cli_main(["train", "push", "--randomize", "friction=0.5:50", "--out",
                     str(tmp_path / "run"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "friction=0.5:50" in err
    assert not (tmp_path / "run").exists()


# -- training -------------------------------------------------------------------------------
def _tiny(**kw: Any) -> TrainConfig:
    base = dict(n_epochs=1, episodes_per_epoch=2, updates_per_cycle=2, batch_size=16,
                buffer_episodes=10, eval_episodes=2, hidden=(16, 16))
    base.update(kw)
    return preset("fast", "push", **base)


def test_train_config_stores_the_canonical_spec() -> None:
    cfg = _tiny(randomize=" mass=1:10 , friction=0.5:5")
    assert cfg.randomize == "friction=0.5:5,mass=1:10"
    assert cfg.replace() == cfg  # rebuilt from its own fields: the same spec
    with pytest.raises(ValueError, match=r"TrainConfig.randomize='mass=2:1'"):
        _tiny(randomize="mass=2:1")


def test_in_training_evaluation_runs_on_the_nominal_task(tmp_path: pathlib.Path) -> None:
    """Same seed, same initial weights: the DR run's evaluation equals the plain run's,
    while its training episodes are randomised."""
    dr = Trainer(_tiny(randomize=SPEC), tmp_path / "dr")
    plain = Trainer(_tiny(), tmp_path / "plain")
    assert isinstance(dr.envs[0], DomainRandomization)
    assert not any(isinstance(e, DomainRandomization) for e in dr.eval_envs)
    assert dr.evaluate(2, STREAM_EVAL_IN_TRAINING, 0) == plain.evaluate(
        2, STREAM_EVAL_IN_TRAINING, 0)
    dr.cycle()
    assert dr.envs[0].values.keys() == {"friction", "mass", "gain"}


def test_a_checkpoint_written_before_the_field_existed_still_resumes(
    tmp_path: pathlib.Path,
) -> None:
    train(_tiny(), tmp_path, progress=False)
    from esdrl.rl.checkpoint import latest_checkpoint_dir

    ckpt = latest_checkpoint_dir(tmp_path)
    assert ckpt is not None
    state_path = ckpt / "state.json"
    state = json.loads(state_path.read_text())
    del state["config"]["randomize"]  # as written before TrainConfig.randomize
    del state["config"]["randomize_ramp"]  # and before its curriculum
    state_path.write_text(json.dumps(state))
    result = train(_tiny(n_epochs=2), tmp_path, resume=True, progress=False)
    assert result.finished and result.epochs == 2
    # a DR run does not resume a plain one (the field is checked)
    with pytest.raises(Exception, match="randomize"):
        train(_tiny(n_epochs=3, randomize=SPEC), tmp_path, resume=True, progress=False)


def test_eval_under_randomisation_reports_its_spec_and_nominal_ranges_change_nothing() -> None:
    from esdrl.rl import load_policy
    from esdrl.rl.evaluate import evaluate_policy
    from esdrl.rl.pretrained import pretrained_dir

    pol = load_policy(pretrained_dir("push"))
    plain = evaluate_policy(pol, episodes=3, seed=5)
    nominal = evaluate_policy(pol, episodes=3, seed=5, randomize="mass=1:1,gain=1:1")
    assert nominal.randomize == "mass=1:1,gain=1:1" and plain.randomize is None
    assert {**nominal.to_dict(), "randomize": None} == plain.to_dict()
    slow = evaluate_policy(pol, episodes=3, seed=5, randomize="gain=0.1:0.1")
    assert slow.mean_final_d2 != plain.mean_final_d2


# -- the curriculum (randomize_ramp) -------------------------------------------------------------
def test_a_width_scales_the_log_draw_and_leaves_the_episode_start_and_generator_alone() -> None:
    """Width 1 is the draw without a curriculum bit for bit, width 0 the nominal values, and
    width w the full-width value to the power w; the generator is consumed alike, so the
    episode's start is the same at every width."""
    def sample(width: float | None, seed: int) -> tuple[dict[str, float], np.ndarray]:
        env = DomainRandomization(gym.make(PUSH), SPEC)
        if width is not None:
            env.set_width(width)
        obs, info = env.reset(seed=seed)
        env.close()
        return info["randomization"], obs["observation"]

    for seed in (1, 2, 3):
        full, o_full = sample(None, seed)
        assert sample(1.0, seed) == (full, pytest.approx(o_full, abs=0))
        nominal, o_nom = sample(0.0, seed)
        assert nominal == {"friction": 1.0, "mass": 1.0, "gain": 1.0}
        np.testing.assert_array_equal(o_nom, o_full)
        half, _ = sample(0.5, seed)
        for k, v in full.items():
            assert half[k] == pytest.approx(math.sqrt(v), rel=1e-12)
    env = DomainRandomization(gym.make(PUSH), SPEC)
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="randomize width"):
            env.set_width(bad)
    env.close()


def test_the_ramp_widens_linearly_and_needs_ranges() -> None:
    cfg = _tiny(randomize="gain=0.1:1", randomize_ramp=4)
    assert [cfg.randomize_width(e) for e in range(6)] == [0.0, 0.25, 0.5, 0.75, 1.0, 1.0]
    assert _tiny(randomize="gain=0.1:1").randomize_width(0) == 1.0
    with pytest.raises(ValueError, match=r"TrainConfig.randomize_ramp=3: needs randomize"):
        _tiny(randomize_ramp=3)
    with pytest.raises(ValueError, match=r"TrainConfig.randomize_ramp=-1"):
        _tiny(randomize="gain=0.1:1", randomize_ramp=-1)


@pytest.mark.parametrize("collectors", [0, 1], ids=["in-process", "collector"])
def test_each_training_episode_ran_at_its_ramp_width(
    tmp_path: pathlib.Path, collectors: int,
) -> None:
    """Oracle: replaying a stored episode's actions in a fresh env at the ramp width of the
    episode's index reproduces its stored observations bit for bit; at another width it
    does not (gain scales every gripper move, so a wrong width shows from the first step)."""
    from esdrl.rl.seeding import STREAM_TRAIN, episode_seed

    cfg = _tiny(randomize="gain=0.1:1", randomize_ramp=3, n_envs=2, n_epochs=3,
                collectors=collectors)
    with Trainer(cfg, tmp_path / "run") as t:
        t.run(progress=False)
        o, a = t.replay.o[:6].copy(), t.replay.a[:6].copy()

    def replay(e: int, width: float) -> np.ndarray:
        env = DomainRandomization(gym.make(PUSH), cfg.randomize)  # type: ignore[arg-type]
        env.set_width(width)
        obs, _ = env.reset(seed=episode_seed(cfg.seed, STREAM_TRAIN, e))
        out = [obs["observation"]]
        for act in a[e]:
            obs = env.step(act)[0]
            out.append(obs["observation"])
        env.close()
        return np.asarray(out, np.float32)

    for e in range(6):
        np.testing.assert_array_equal(replay(e, cfg.randomize_width(e)), o[e])
    assert not np.array_equal(replay(1, 1.0), o[1])  # episode 1 ran at width 1/3
