"""Stable-Baselines3 policies as esdrl's RL half: same actions as SB3's own ``predict``,
loaded without unpickling, usable by every controller and by ``reproduce``, the env's
error for SB3's default HerReplayBuffer names the fix, and a malformed zip is refused on
load naming what is wrong."""

from __future__ import annotations

import copy
import io
import json
import pathlib
import pickle
import zipfile
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import esdrl  # noqa: F401
from esdrl.control import CONTROLLERS, make_controller
from esdrl.experiments.episode import EnvSpec, make_env, run_episode
from esdrl.experiments.settings import es_params
from esdrl.rl import SB3Policy, policy_from_sb3
from esdrl.rl.pretrained import load_policy_source, pretrained_dir, resolve_policy_source

sb3 = pytest.importorskip("stable_baselines3")

ENV_ID = "esdrl/FetchPush-v0"


@pytest.fixture(scope="module", autouse=True)
def sb3_logs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """SB3's logger into this module's temporary folder: without ``SB3_LOGDIR`` each
    ``learn`` makes a ``SB3-<date>`` folder in the system's temporary folder."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SB3_LOGDIR", str(tmp_path_factory.mktemp("sb3-logs")))
        yield


def _her_kwargs(copy_info_dict: bool = True) -> dict[str, Any]:
    return dict(replay_buffer_class=sb3.HerReplayBuffer,
                replay_buffer_kwargs=dict(copy_info_dict=copy_info_dict, n_sampled_goal=4,
                                          goal_selection_strategy="future"))


@pytest.fixture(scope="module")
def ddpg_zip(tmp_path_factory: pytest.TempPathFactory) -> tuple[pathlib.Path, Any]:
    """SB3 DDPG + HER trained for 300 steps on our push env (gradient steps from 100 on)."""
    env = gym.make(ENV_ID)
    model = sb3.DDPG("MultiInputPolicy", env, learning_starts=100, batch_size=64,
                     buffer_size=5_000, policy_kwargs=dict(net_arch=[64, 64]), seed=0,
                     device="cpu", **_her_kwargs())
    model.learn(300)
    path = tmp_path_factory.mktemp("sb3") / "ddpg_push.zip"
    model.save(path)
    return path, model


def test_zip_policy_gives_sb3_predict_actions_along_an_episode(
    ddpg_zip: tuple[pathlib.Path, Any],
) -> None:
    path, model = ddpg_zip
    pi = policy_from_sb3(path, task="push")
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=5)
    for _ in range(30):
        a = pi(obs)
        np.testing.assert_allclose(a, model.predict(obs, deterministic=True)[0], atol=1e-5)
        obs, *_ = env.step(a)
    assert pi.env_id == ENV_ID and pi.kind == "td3"


def test_zip_policy_actions_are_sb3s_float64_actor_rounded_to_float32(
    ddpg_zip: tuple[pathlib.Path, Any],
) -> None:
    """The oracle is SB3's own actor network (``actor.mu``), run by torch in float64 on
    the Dict observation flattened in SB3's key order."""
    path, model = ddpg_zip
    pi = policy_from_sb3(path, task="push")
    mu64 = copy.deepcopy(model.actor.mu).double()
    env = gym.make(ENV_ID)
    rng = np.random.default_rng(2)
    obs, _ = env.reset(seed=7)
    got, ref = [], []
    for _ in range(100):
        x = np.concatenate([obs[k].astype(np.float32) for k in sorted(obs)])
        with torch.inference_mode():
            ref.append(mu64(torch.from_numpy(x.astype(np.float64))).numpy())
        got.append(pi(obs))
        obs, *_ = env.step(rng.uniform(-1, 1, 4))
    a, r = np.array(got), np.array(ref)
    assert a.dtype == np.float32
    assert np.all(np.abs(a - r) <= np.spacing(np.abs(r).astype(np.float32)))
    assert np.mean(a == r.astype(np.float32)) >= 0.99


def test_live_sac_and_td3_models_give_their_predict_actions() -> None:
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=1)
    for cls in (sb3.SAC, sb3.TD3):
        model = cls("MultiInputPolicy", env, learning_starts=10, buffer_size=500,
                    policy_kwargs=dict(net_arch=[32, 32]), seed=0, device="cpu")
        model.learn(40)
        pi = policy_from_sb3(model)
        np.testing.assert_allclose(pi(obs), model.predict(obs, deterministic=True)[0],
                                   atol=1e-5)


def test_sb3_policy_runs_every_controller_for_an_episode(
    ddpg_zip: tuple[pathlib.Path, Any],
) -> None:
    pi = policy_from_sb3(ddpg_zip[0], task="push")
    env = make_env(EnvSpec(ENV_ID, horizon=50))
    for name in CONTROLLERS:
        ctrl = make_controller(name, task="push", policy=pi, params=es_params("push", name))
        tr = run_episode(env, ctrl, seed=3, horizon=50, signal_key="contact",
                         has_switch=name.startswith("es-drl")).trajectory
        assert len(tr.d2) == 51 and np.all(np.isfinite(tr.d2))
        if name == "rl":
            assert np.all(tr.beta == 1)


def test_loading_a_zip_reads_what_torch_reads_and_never_calls_an_unrestricted_loader(
    ddpg_zip: tuple[pathlib.Path, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    import cloudpickle

    with zipfile.ZipFile(ddpg_zip[0]) as z:
        raw = z.read("policy.pth")
    oracle = torch.load(io.BytesIO(raw), weights_only=True)  # torch's own reader
    real_load = torch.load
    calls: list[Any] = []

    def only_weights(*a: Any, **k: Any) -> Any:
        calls.append(k.get("weights_only"))
        if k.get("weights_only") is not True:
            raise AssertionError("unrestricted torch.load")
        return real_load(*a, **k)

    def refuse(*a: Any, **k: Any) -> Any:
        raise AssertionError("unpickled")

    monkeypatch.setattr(torch, "load", only_weights)
    for mod, attr in ((pickle, "loads"), (pickle, "load"), (cloudpickle, "loads")):
        monkeypatch.setattr(mod, attr, refuse)
    pi = policy_from_sb3(ddpg_zip[0])  # the whole load path
    assert calls == [True]
    obs = {"observation": np.zeros(25, np.float32), "achieved_goal": np.zeros(3, np.float32),
           "desired_goal": np.zeros(3, np.float32)}
    assert pi(obs).shape == (4,)
    assert all(np.isfinite(v.numpy()).all() for v in oracle.values())


class _Payload:
    def __reduce__(self) -> tuple[Any, ...]:
        return (pathlib.Path.touch, (pathlib.Path(_SENTINEL[0]),))


_SENTINEL: list[str] = [""]


def test_a_zip_whose_weights_would_run_code_is_refused_and_the_code_never_runs(
    ddpg_zip: tuple[pathlib.Path, Any], tmp_path: pathlib.Path
) -> None:
    sentinel = tmp_path / "ran"
    _SENTINEL[0] = str(sentinel)
    evil = tmp_path / "evil.zip"
    buf = io.BytesIO()
    torch.save({"actor.mu.0.weight": _Payload()}, buf)  # a pickle whose load calls touch()
    with zipfile.ZipFile(ddpg_zip[0]) as src, zipfile.ZipFile(evil, "w") as dst:
        dst.writestr("data", src.read("data"))
        dst.writestr("policy.pth", buf.getvalue())
    with pytest.raises(ValueError, match=r"policy.pth: refusing to load it"):
        policy_from_sb3(evil)
    assert not sentinel.exists()
    torch.load(io.BytesIO(buf.getvalue()), weights_only=False)  # the payload is real:
    assert sentinel.exists()  # an unrestricted load runs it


def test_a_pickled_policy_kwargs_or_a_foreign_actor_is_refused(
    ddpg_zip: tuple[pathlib.Path, Any], tmp_path: pathlib.Path
) -> None:
    with zipfile.ZipFile(ddpg_zip[0]) as src:
        data = json.loads(src.read("data"))
        pth = src.read("policy.pth")
    data["policy_kwargs"] = {":type:": "<class 'dict'>", ":serialized:": "gAWV"}
    bad = tmp_path / "kw.zip"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("data", json.dumps(data))
        z.writestr("policy.pth", pth)
    with pytest.raises(ValueError, match="policy_kwargs is pickled"):
        policy_from_sb3(bad)
    sd = {"actor.mu.0.weight": torch.zeros(8, 10), "actor.mu.0.bias": torch.zeros(8),
          "actor.mu.2.weight": torch.zeros(4, 8), "actor.mu.2.bias": torch.zeros(4)}
    with pytest.raises(ValueError, match=r"maps 10 inputs to 4 actions; a Fetch"):
        SB3Policy(sd)
    with pytest.raises(ValueError, match="no DDPG/TD3"):
        SB3Policy({"actor.pi.0.weight": torch.zeros(4, 31)})


def test_policy_arguments_resolve_folders_zips_and_shipped_names(
    ddpg_zip: tuple[pathlib.Path, Any], tmp_path: pathlib.Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)  # any folder: shipped names do not depend on it
    assert resolve_policy_source("push") == (pretrained_dir("push"), "push")
    assert resolve_policy_source("fetch-pick-and-place") == (
        pretrained_dir("pick-and-place"), "pick-and-place")
    assert resolve_policy_source(ddpg_zip[0]) == (ddpg_zip[0], None)
    assert resolve_policy_source(pretrained_dir("push") / "policy.json")[0] == \
        pretrained_dir("push")
    with pytest.raises(ValueError, match=r"not found, and 'pusj' is neither .* \(shipped: "
                       r"pick-and-place, pick-and-place-30, .* push-dr, push-top, or a folder"):
        resolve_policy_source("pusj")
    with pytest.raises(ValueError, match="not one for 'pick-and-place'"):
        load_policy_source("push", task="pick-and-place")


def test_her_without_copy_info_dict_fails_with_an_error_naming_it() -> None:
    env = gym.make(ENV_ID)
    model = sb3.DDPG("MultiInputPolicy", env, learning_starts=60, batch_size=16,
                     buffer_size=500, policy_kwargs=dict(net_arch=[16]), device="cpu",
                     **_her_kwargs(copy_info_dict=False))
    with pytest.raises(ValueError, match=r"copy_info_dict=True"):
        model.learn(80)


def test_reproduce_runs_an_sb3_zip_as_the_push_policy(
    ddpg_zip: tuple[pathlib.Path, Any], tmp_path: pathlib.Path
) -> None:
    from esdrl.experiments.reproduce import ReproduceConfig, reproduce
    from esdrl.experiments.runner import RunOptions

    cfg = ReproduceConfig(experiments=("E1",), controllers=("rl", "es-drl"),
                          policy_push=str(ddpg_zip[0]), figures=False, compare_readings=False,
                          seeds=1, max_horizon=6, run=RunOptions(progress=False))
    res = reproduce(tmp_path, cfg)
    assert len(res.records) == 2 and res.new_episodes == 2
    snap = pathlib.Path(res.policies["push"].path)
    assert (snap / "sb3.zip").read_bytes() == ddpg_zip[0].read_bytes()
    # The RL-only episode is the one the zip's policy gives when run directly.
    env = make_env(res.variants[0].env)
    ctrl = make_controller("rl", task="push", policy=policy_from_sb3(ddpg_zip[0]),
                           params=es_params("push", "es-drl"))
    tr = run_episode(env, ctrl, seed=0, horizon=6, signal_key="contact",
                     has_switch=False).trajectory
    rl = next(r for r in res.records if r["controller"] == "rl")
    assert rl["final_d2"] == pytest.approx(float(tr.d2[-1]), abs=1e-9)


# -- malformed zips, refused on load --------------------------------------------------------
def _td3(**override: Any) -> dict[str, Any]:
    g = torch.Generator().manual_seed(0)
    sd: dict[str, Any] = {
        "actor.mu.0.weight": torch.randn(16, 31, generator=g), "actor.mu.0.bias": torch.zeros(16),
        "actor.mu.2.weight": torch.randn(4, 16, generator=g), "actor.mu.2.bias": torch.zeros(4)}
    for k, v in override.items():
        key = "actor." + k.replace("__", ".")
        if v is None:
            del sd[key]
        else:
            sd[key] = v
    return sd


def _zip(path: pathlib.Path, sd: dict[str, Any], data: Any = None) -> pathlib.Path:
    import io

    buf = io.BytesIO()
    torch.save(sd, buf)
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("data", json.dumps({"policy_kwargs": {}} if data is None else data))
        z.writestr("policy.pth", buf.getvalue())
    return path


@pytest.mark.parametrize(("sd", "data", "expected"), [
    (_td3(), [1, 2], "'data' holds a JSON list"),
    (_td3(mu__2__bias=None), None, r"actor\.mu\.2\.bias is missing"),
    ({"actor.latent_pi.0.weight": torch.zeros(16, 31), "actor.latent_pi.0.bias": torch.zeros(16)},
     None, r"actor\.mu\.weight is missing"),
    (_td3(mu__0__weight=torch.zeros(16)), None, r"mu\.0\.weight has shape \(16,\)"),
    (_td3(mu__0__weight=torch.zeros(16, 31, dtype=torch.complex64)), None, "real floats"),
    (_td3(mu__0__weight=torch.zeros(16, 31, dtype=torch.int32)), None, "real floats"),
    (_td3(mu__2__weight=torch.full((4, 16), float("nan"))), None, "not finite"),
    (_td3(mu__2__weight=torch.zeros(4, 15)), None, "layer 1 takes 15 inputs"),
])
def test_a_malformed_sb3_zip_is_refused_on_load_naming_it(
    tmp_path: pathlib.Path, sd: dict[str, Any], data: Any, expected: str,
) -> None:
    assert policy_from_sb3(_zip(tmp_path / "ok.zip", _td3())).act_dim == 4
    with pytest.raises(ValueError, match=rf"bad\.zip.*{expected}"):
        policy_from_sb3(_zip(tmp_path / "bad.zip", sd, data))
