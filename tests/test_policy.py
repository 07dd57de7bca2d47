"""A policy as esdrl runs it (esdrl.rl.policy, esdrl.rl.numpy_actor, esdrl.rl.pretrained):
loading is strict and pickle-free and checks sizes before allocating, and its actions are
the float64 actor's rounded to float32, the same bits single or batched, with or without
torch, under every emulated CPU."""

from __future__ import annotations

import copy
import itertools
import json
import os
import pathlib
import re
import subprocess
import sys
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from _helpers import _edit_meta, _esdrl, cli, one_line, tiny

import esdrl
from esdrl.rl import CheckpointError, load_policy, train
from esdrl.rl.networks import Actor

SRC = pathlib.Path(__file__).resolve().parents[1] / "src" / "esdrl"


# -- loading is strict and pickle-free ------------------------------------------------------

@pytest.fixture(scope="module")
def policy_dir(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    d = tmp_path_factory.mktemp("policy")
    train(tiny(n_epochs=1), d, progress=False)
    return d


def test_loaded_policy_acts_like_the_trained_actor(policy_dir: pathlib.Path) -> None:
    pi = load_policy(policy_dir)
    env = gym.make("esdrl/FetchPush-v0")
    obs, _ = env.reset(seed=0)
    a = pi(obs)
    assert a.shape == (4,) and np.all(np.abs(a) <= 1)
    batch = {k: np.stack([v, v]) for k, v in obs.items()}
    np.testing.assert_allclose(pi(batch)[0], a, atol=1e-6)
    assert pi.meta["epochs"] == 1 and pi.meta["config"]["preset"] == "fast"


def _copy(src: pathlib.Path, dst: pathlib.Path) -> pathlib.Path:
    dst.mkdir()
    for name in ("policy.json", "policy.safetensors"):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


def test_truncated_weights_fail_with_a_clear_error(policy_dir: pathlib.Path,
                                                    tmp_path: pathlib.Path) -> None:
    d = _copy(policy_dir, tmp_path / "p")
    data = (d / "policy.safetensors").read_bytes()
    (d / "policy.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"policy\.safetensors"):
        load_policy(d)


def test_bfloat16_weights_are_refused_naming_the_file(policy_dir: pathlib.Path,
                                                       tmp_path: pathlib.Path) -> None:
    """A policy is read as numpy arrays, and numpy has no bfloat16: a clear error, not a
    traceback, even with a matching checksum."""
    import hashlib

    from safetensors.torch import load_file, save_file

    d = _copy(policy_dir, tmp_path / "p")
    w = d / "policy.safetensors"
    save_file({k: v.to(torch.bfloat16) for k, v in load_file(str(w)).items()}, str(w))
    meta = json.loads((d / "policy.json").read_text())
    meta["weights_sha256"] = hashlib.sha256(w.read_bytes()).hexdigest()
    (d / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match=r"policy\.safetensors: not a readable.*bfloat16"):
        load_policy(d)


def test_corrupt_json_fails_with_a_clear_error(policy_dir: pathlib.Path,
                                               tmp_path: pathlib.Path) -> None:
    d = _copy(policy_dir, tmp_path / "p")
    (d / "policy.json").write_text('{"format": "esdrl-policy/1", "env_')
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_policy(d)


def test_size_mismatch_names_the_sizes(policy_dir: pathlib.Path, tmp_path: pathlib.Path) -> None:
    d = _copy(policy_dir, tmp_path / "p")
    meta = json.loads((d / "policy.json").read_text())
    meta["obs_dim"] = 24
    (d / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="obs 24"):
        load_policy(d)


def test_task_mismatch_names_both_tasks(policy_dir: pathlib.Path) -> None:
    with pytest.raises(CheckpointError, match=r"FetchPush-v0.*FetchPickAndPlace-v0"):
        load_policy(policy_dir, env_id="esdrl/FetchPickAndPlace-v0")


def test_observation_of_the_wrong_size_is_rejected(policy_dir: pathlib.Path) -> None:
    pi = load_policy(policy_dir)
    with pytest.raises(ValueError, match="observation size 25"):
        pi({"observation": np.zeros(10), "desired_goal": np.zeros(3)})


@pytest.mark.parametrize(("changes", "expected"), [
    ({"hidden": [-5]}, r"hidden must be an integer in \[1, 65536\], got -5"),
    ({"obs_dim": 2_000_000_000}, r"obs_dim must be an integer in \[1, 65536\], got 2000000000"),
    ({"hidden": "256"}, "hidden must be a list"),
    ({"act_dim": 4.5}, "act_dim must be an integer"),
])
def test_policy_sizes_are_checked_before_anything_is_allocated(
    policy_copy: pathlib.Path, changes: dict[str, Any], expected: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _edit_meta(policy_copy, **changes)
    with pytest.raises(CheckpointError, match=expected):
        load_policy(policy_copy)
    code, err = cli("eval", str(policy_copy), "--episodes", "1", capsys=capsys)
    assert code == 2 and "policy.json" in one_line(err)


@pytest.mark.parametrize(("changes", "expected"), [
    ({"task": "juggle"}, r"policy\.json: task must be one of \['pick-and-place', 'push'\], "
                         r"got 'juggle'"),
    ({"clip_obs": -1}, r"policy\.json: clip_obs must be a finite number > 0, got -1"),
    ({"clip_obs": "5"}, r"policy\.json: clip_obs must be a finite number > 0, got '5'"),
    ({"normalize": "yes"}, r"policy\.json: normalize must be true or false, got 'yes'"),
])
def test_policy_fields_that_would_act_wrongly_are_refused_naming_file_and_field(
    policy_copy: pathlib.Path, changes: dict[str, Any], expected: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """A task esdrl has no env for, or a clip that is not a positive number, was accepted
    and ran at success 0.0."""
    _edit_meta(policy_copy, **changes)
    with pytest.raises(CheckpointError, match=expected):
        load_policy(policy_copy)
    code, err = cli("eval", str(policy_copy), "--episodes", "1", capsys=capsys)
    assert code == 2 and re.search(expected, one_line(err))


@pytest.mark.parametrize(("name", "folder", "task"), [
    ("push-30", "ladder/push-30", "push"), ("pick-and-place-70", "ladder/pick-and-place-70",
                                            "pick-and-place"),
    ("push-dr", "dr/push", "push"), ("dr/push", "dr/push", "push"),
    ("dr/pick-and-place", "dr/pick-and-place", "pick-and-place"),
    ("fetch-push", "fetch-push", "push"), ("push-top", "fetch-push", "push"),
    ("pick-and-place", "fetch-pick-and-place", "pick-and-place"),
])
def test_every_shipped_policy_loads_by_its_rung_name_and_its_folder(
    name: str, folder: str, task: str, tmp_path: pathlib.Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The names ``esdrl ladder`` prints and the atlas records, and the folders, through the
    loader registry and ``pretrained_policy`` alike (before: tasks and top folders only)."""
    from esdrl.envs import TASKS
    from esdrl.rl import load_policy_arg, pretrained_policy
    from esdrl.rl.pretrained import POLICIES_DIR, pretrained_dir

    monkeypatch.chdir(tmp_path)  # from any folder
    assert pretrained_dir(name) == POLICIES_DIR / folder
    for pi in (load_policy_arg(name), load_policy_arg(name, task=task), pretrained_policy(name)):
        assert isinstance(pi, esdrl.rl.Policy) and pi.env_id == TASKS[task]
        assert pi.meta["weights_sha256"] == json.loads(
            (POLICIES_DIR / folder / "policy.json").read_text())["weights_sha256"]
    other = next(t for t in TASKS if t != task)
    with pytest.raises(ValueError, match=f"is the shipped '{task}' policy, not one for"):
        load_policy_arg(name, task=other)


def test_esdrl_eval_runs_a_ladder_rung_and_a_dr_policy_by_name(
    capsys: pytest.CaptureFixture[str],
) -> None:
    for name in ("push-30", "dr/push"):
        code, out, err = _esdrl(capsys, "eval", name, "--episodes", "1", "--json")
        assert code == 0, err
        res = json.loads(out)
        assert res["env_id"] == "esdrl/FetchPush-v0" and res["episodes"] == 1


def test_no_pickle_in_any_load_path() -> None:
    """No unrestricted unpickling anywhere: the one torch.load (SB3 weights) is
    ``weights_only=True``, PyTorch's allow-list loader."""
    offenders = []
    for path in SRC.rglob("*.py"):
        text = path.read_text()
        if re.search(r"pickle\.loads?\(|pickle\.Unpickler|np\.load\(|allow_pickle=True", text):
            offenders.append(path.name)
        for call in re.findall(r"torch\.load\(.*", text):
            if "weights_only=True" not in call:
                offenders.append(f"{path.name}: {call}")
    assert not offenders


# -- the actions ----------------------------------------------------------------------------
def test_policy_acts_like_the_float32_torch_actor(policy_dir: pathlib.Path) -> None:
    pi = load_policy(policy_dir)
    env = gym.make("esdrl/FetchPush-v0")
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=5)
    for _ in range(30):
        with torch.inference_mode():
            ref = pi.actor(torch.from_numpy(pi.state(obs))).numpy()
        np.testing.assert_allclose(pi(obs), ref, atol=1e-5)
        obs, *_ = env.step(rng.uniform(-1, 1, 4))


def _rollout_obs(pi: Any, n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """n observations of push episodes driven by ``pi`` and, every third step, at random."""
    env = gym.make("esdrl/FetchPush-v0")
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    seen: list[dict[str, np.ndarray]] = []
    for t in range(n):
        seen.append(obs)
        obs, *_ = env.step(pi(obs) if t % 3 else rng.uniform(-1, 1, 4))
        if t % 40 == 39:
            obs, _ = env.reset(seed=seed + t)
    return {k: np.stack([o[k] for o in seen]) for k in ("observation", "desired_goal",
                                                        "achieved_goal")}


@pytest.mark.parametrize("which", ["trained here", "shipped push"])
def test_policy_actions_are_the_float64_actor_rounded_to_float32(
    policy_dir: pathlib.Path, which: str,
) -> None:
    from esdrl.rl import pretrained_policy

    pi = load_policy(policy_dir) if which == "trained here" else pretrained_policy("push")
    obs = _rollout_obs(pi, 120)
    s = pi.state(obs)
    actor64 = copy.deepcopy(pi.actor).double()  # the oracle: torch, in float64
    with torch.inference_mode():
        ref = actor64(torch.from_numpy(s.astype(np.float64))).numpy()
    a = np.stack([pi({k: v[i] for k, v in obs.items()}) for i in range(len(s))])
    assert a.dtype == np.float32
    # At most one float32 ulp from the float64 network, and almost always its rounding.
    assert np.all(np.abs(a - ref) <= np.spacing(np.abs(ref).astype(np.float32)))
    assert np.mean(a == ref.astype(np.float32)) >= 0.99


def test_batched_calls_return_the_bits_of_single_calls(policy_dir: pathlib.Path) -> None:
    pi = load_policy(policy_dir)
    obs = _rollout_obs(pi, 37)  # more than two chunks of FixedOrderMLP.CHUNK, not a multiple
    single = np.stack([pi({k: v[i] for k, v in obs.items()}) for i in range(37)])
    assert pi(obs).tobytes() == single.tobytes()
    grid = {k: v[:36].reshape(6, 6, -1) for k, v in obs.items()}
    assert pi(grid).shape == (6, 6, 4)
    assert pi(grid).reshape(36, 4).tobytes() == single[:36].tobytes()


@pytest.mark.parametrize("hidden", [(256, 256), (7,), (5, 9, 3)])
def test_actor_shapes_are_the_torch_actors_state_dict(hidden: tuple[int, ...]) -> None:
    from esdrl.rl.policy import actor_shapes

    sd = Actor(28, 4, hidden).state_dict()
    assert actor_shapes(28, 4, hidden) == {k: tuple(v.shape) for k, v in sd.items()}


@pytest.mark.parametrize("which", ["trained here", "shipped pick-and-place"])
def test_loading_without_torch_gives_the_bits_of_the_torch_loaded_actor(
    policy_dir: pathlib.Path, which: str,
) -> None:
    """load_policy reads numpy arrays; the oracle reads the same file into a torch Actor
    (safetensors.torch) and builds the fixed-order network from its parameters."""
    from esdrl.rl.checkpoint import load_tensors
    from esdrl.rl.policy import FixedOrderMLP
    from esdrl.rl.pretrained import pretrained_dir

    d = policy_dir if which == "trained here" else pretrained_dir("pick-and-place")
    pi = load_policy(d)
    actor = Actor(pi.obs_dim + pi.goal_dim, pi.act_dim, tuple(pi.meta["hidden"]))
    actor.load_state_dict(load_tensors(d / "policy.safetensors"), strict=True)
    oracle = FixedOrderMLP.from_actor(actor)
    s = pi.state(_rollout_obs(pi, 40))
    assert pi.mlp(s).tobytes() == oracle(s).tobytes()
    for k, v in actor.state_dict().items():  # the lazily built module has the same weights
        assert torch.equal(pi.actor.state_dict()[k], v)


def test_loading_a_policy_and_running_an_episode_job_leaves_torch_out() -> None:
    """What an atlas or reproduce worker does (load a shipped policy, run an ES-DRL episode)
    does not import torch, so each worker's start does not pay for it."""
    from test_collector import torch_modules_after  # tests/ is on sys.path

    code = (
        "from esdrl.control import ESParams\n"
        "from esdrl.experiments.episode import EnvSpec\n"
        "from esdrl.experiments.jobs import EpisodeJob, PolicyRef, run_job\n"
        "from esdrl.rl.pretrained import pretrained_dir\n"
        "ref = PolicyRef(task='push', path=str(pretrained_dir('push')), sha256='x')\n"
        "job = EpisodeJob(experiment='T', variant='push', task='push',\n"
        "    env=EnvSpec('esdrl/FetchPush-v0', horizon=20), controller='es-drl', seed=0,\n"
        "    params=ESParams(), reacquire_after=None, policy=ref, settings_version='t')\n"
        "assert run_job(job)['final_d2'] >= 0\n"
    )
    assert torch_modules_after(code) == []


def _random_mlp(hidden: tuple[int, ...], n_in: int, n_out: int, seed: int,
                layernorm: bool = True) -> list[Any]:
    rng = np.random.default_rng(seed)
    layers: list[Any] = []
    for width in hidden:
        layers.append(("linear", rng.normal(0, n_in**-0.5, (n_in, width)),
                       rng.normal(0, 0.1, width)))
        if layernorm:
            layers.append(("layernorm", rng.normal(1, 0.2, width), rng.normal(0, 0.1, width)))
        layers.append(("relu", np.zeros(0), np.zeros(0)))
        n_in = width
    layers.append(("linear", rng.normal(0, n_in**-0.5, (n_in, n_out)), rng.normal(0, 0.1, n_out)))
    return layers


@pytest.mark.parametrize(("hidden", "n_in", "layernorm"), [
    ((256, 256), 28, True), ((7,), 1, True), ((5, 9, 3), 13, True), ((33, 64), 31, False),
    ((1,), 2, False), ((300,), 65, True),
])
def test_compiled_forward_is_the_numpy_forward_bit_for_bit(
    hidden: tuple[int, ...], n_in: int, layernorm: bool,
) -> None:
    """esdrl.rl.fixed_kernel against FixedOrderMLP's numpy path, the oracle: odd and even
    widths (every shape of the summation tree), widths that are no multiple of its column
    block, inputs from tiny to overflowing, zeros of both signs, and NaN."""
    pytest.importorskip("numba")
    from esdrl.rl.policy import FixedOrderMLP

    layers = _random_mlp(hidden, n_in, 4, seed=sum(hidden) + n_in)
    fast, oracle = FixedOrderMLP(layers), FixedOrderMLP(layers, compiled=False)
    rng = np.random.default_rng(1)
    s = np.concatenate([rng.normal(0, 3, (400, n_in)), rng.normal(0, 1e-30, (20, n_in)),
                        rng.normal(0, 1e30, (20, n_in)), np.zeros((1, n_in)),
                        -np.zeros((1, n_in)), np.full((1, n_in), np.nan),
                        np.full((1, n_in), 1e300)])
    s[-5:, 0] = [1.0, -0.0, np.inf, np.nan, -1e308]
    with np.errstate(all="ignore"):  # the overflowing rows
        got, want = fast(s), oracle(s)
    assert got.tobytes() == want.tobytes()
    assert np.stack([fast(x) for x in s[:50]]).tobytes() == want[:50].tobytes()
    assert fast(s[:, None, :]).shape == (len(s), 1, 4)


def test_shipped_policies_act_the_same_compiled_or_not() -> None:
    pytest.importorskip("numba")
    from esdrl.rl import pretrained_policy
    from esdrl.rl.policy import FixedOrderMLP

    for task in ("push", "pick-and-place"):
        pi = pretrained_policy(task)
        s = pi.state(_rollout_obs(pi, 60, seed=5))
        oracle = FixedOrderMLP(pi.mlp.layers, ln_eps=pi.mlp.ln_eps, compiled=False)
        assert pi.mlp(s).tobytes() == oracle(s).tobytes()


def test_without_numba_the_numpy_forward_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    from esdrl.rl import policy

    layers = _random_mlp((9,), 5, 2, seed=0)
    s = np.random.default_rng(0).normal(0, 1, (6, 5))
    want = policy.FixedOrderMLP(layers)(s)
    monkeypatch.setattr(policy, "_KERNEL", [None])  # what a failed `import numba` leaves
    assert policy.FixedOrderMLP(layers)(s).tobytes() == want.tobytes()


def test_fixed_tanh_is_within_4_ulps_of_libm_and_exact_at_the_ends() -> None:
    import math

    from esdrl.rl.policy import fixed_tanh

    x = np.concatenate([np.linspace(-25, 25, 20001), np.geomspace(1e-300, 3, 2000),
                        -np.geomspace(1e-12, 3, 500)]).tolist()
    ours = np.array([fixed_tanh(v) for v in x])
    libm = np.array([math.tanh(v) for v in x])
    assert np.all(np.abs(ours - libm) <= 4 * np.spacing(np.abs(libm)))
    assert np.all(np.diff(ours[:20001]) >= 0)  # monotone on the grid
    assert fixed_tanh(30.0) == 1.0 and fixed_tanh(-30.0) == -1.0
    assert math.copysign(1.0, fixed_tanh(-0.0)) == -1.0 and fixed_tanh(1e-300) == 1e-300
    assert math.isnan(fixed_tanh(math.nan))


#: Emulated CPUs: the kernels each library would pick on an AVX2 machine and on an SSE4.2
#: one, forced by the libraries' own dispatch overrides (each a ceiling or a kernel this
#: CPU can run: the AVX2 one only where the CPU has AVX2 and FMA).
EMULATED_CPUS = {
    "avx2": {"OPENBLAS_CORETYPE": "Haswell", "NPY_DISABLE_CPU_FEATURES": "X86_V4",
             "NUMBA_CPU_NAME": "haswell", "NUMBA_CPU_FEATURES": "+avx,+avx2,+fma,-avx512f",
             "ATEN_CPU_CAPABILITY": "avx2", "MKL_ENABLE_INSTRUCTIONS": "AVX2",
             "DNNL_MAX_CPU_ISA": "AVX2"},
    "sse": {"OPENBLAS_CORETYPE": "Nehalem", "NPY_DISABLE_CPU_FEATURES": "X86_V3,X86_V4",
            "NUMBA_CPU_NAME": "nehalem", "NUMBA_CPU_FEATURES": "+sse4.2,-avx,-avx2,-fma,-avx512f",
            "ATEN_CPU_CAPABILITY": "default", "MKL_ENABLE_INSTRUCTIONS": "SSE4_2",
            "DNNL_MAX_CPU_ISA": "SSE41", "MKL_CBWR": "COMPATIBLE",
            "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F"},
}


_DIGESTS = """
import hashlib, json, sys
import numpy as np
from esdrl.rl.pretrained import pretrained_policy
from esdrl.rl.sb3 import SB3Policy

def _add(a, b):
    for i in range(len(a)):
        a[i] = a[i] + b[i]

def digests(path):
    d = np.load(path)
    obs = {k: d[k] for k in ("observation", "desired_goal", "achieved_goal")}
    each = [{k: v[i] for k, v in obs.items()} for i in range(len(d["observation"]))]
    pi = pretrained_policy("push")
    one = lambda f: np.stack([f(o) for o in each])
    sb3 = SB3Policy({k: d[k] for k in d.files if k.startswith("actor.")})
    w1 = pi.actor.net[0].weight.detach().numpy().T.copy()
    blas32 = np.stack([pi.state(o) @ w1 for o in each])  # the old float32 forward's sgemv
    h = lambda a: hashlib.sha256(a.tobytes()).hexdigest()
    out = {"policy": h(one(pi)), "batched": h(pi(obs)), "sb3": h(one(sb3)),
           "sb3_batched": h(sb3(obs)), "float32_blas": h(blas32), "numba_regs": None}
    try:  # the control for the compiled forward: the vector registers Numba's code uses
        import numba  # (a loop compiled here: the forward's code may come from its cache)
        add = numba.njit(_add)
        add(np.zeros(64), np.ones(64))
        asm = "".join(add.inspect_asm().values())
        out["numba_regs"] = ",".join(r for r in ("xmm", "ymm", "zmm") if "%" + r in asm)
    except ImportError:
        pass
    return out

if __name__ == "__main__":
    print(json.dumps(digests(sys.argv[1])))
"""


def test_actions_are_the_same_bits_under_every_emulated_cpu(tmp_path: pathlib.Path) -> None:
    """Policy and SB3Policy actions, single and batched, compared byte for byte between
    this process and subprocesses whose numpy, OpenBLAS, torch, MKL and oneDNN are forced
    to other kernels; the first layer's float32 BLAS product is the control that shows
    the forcing takes effect."""
    import platform

    from esdrl.experiments.machine import DISPATCH_ENV, cpu_info, numpy_blas
    from esdrl.rl import pretrained_policy

    if platform.machine().lower() not in ("x86_64", "amd64"):
        pytest.skip("the emulated kernels are x86's")
    flags = cpu_info()["flags"]
    emulated = {k: v for k, v in EMULATED_CPUS.items()
                if k != "avx2" or (flags["avx2"] and flags["fma"])}
    rng = np.random.default_rng(3)
    obs = _rollout_obs(pretrained_policy("push"), 24, seed=11)
    sizes = [31, 64, 64, 4]  # an SB3 TD3 actor: Linear/ReLU/Linear/ReLU/Linear, tanh
    sb3 = {}
    for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
        sb3[f"actor.mu.{2 * i}.weight"] = rng.normal(0, n_in**-0.5, (n_out, n_in))
        sb3[f"actor.mu.{2 * i}.bias"] = rng.normal(0, 0.1, n_out)
    data = tmp_path / "obs.npz"
    np.savez(data, **obs, **{k: v.astype(np.float32) for k, v in sb3.items()})
    script = tmp_path / "digests.py"
    script.write_text(_DIGESTS)
    clean = {k: v for k, v in os.environ.items() if k not in DISPATCH_ENV}
    procs = {name: subprocess.Popen([sys.executable, str(script), str(data)],
                                    env={**clean, **over}, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)
             for name, over in emulated.items()}
    ns: dict[str, Any] = {}
    exec(compile(_DIGESTS, "digests", "exec"), ns)  # the same code, in this process
    got = {"native": ns["digests"](data)}
    for name, p in procs.items():
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-2000:]
        got[name] = json.loads(out.strip().splitlines()[-1])
    for key in ("policy", "batched", "sb3", "sb3_batched"):
        assert {g[key] for g in got.values()} == {got["native"][key]}, (key, got)
    assert got["native"]["policy"] == got["native"]["batched"]
    if numpy_blas()["openblas_core"] is not None:  # the control: OpenBLAS kernels moved
        assert len({g["float32_blas"] for g in got.values()}) > 1, got
    if got["native"]["numba_regs"] is not None and flags["avx2"]:  # and Numba's code moved
        assert len({g["numba_regs"] for g in got.values()}) > 1, got
