"""What an episode is (esdrl.experiments.jobs, esdrl.experiments.episode): the job's config
hash and key change with what changes the episode and nothing else, the episode keeps the
env's ``unstable`` flag, and pool workers leave Ctrl-C to their driver."""

from __future__ import annotations

import signal
from typing import Any

import gymnasium as gym
import pytest

from esdrl.control import ESParams
from esdrl.experiments.episode import EnvSpec, make_env, run_episode
from esdrl.experiments.jobs import EpisodeJob, PolicyRef
from esdrl.experiments.settings import ES_SETTINGS_VERSION
from esdrl.experiments.specs import experiment_variants


def test_config_hash_changes_with_what_changes_an_episode() -> None:
    v = experiment_variants(("E0",))[0]
    pol = PolicyRef("push", "/nowhere", "a" * 64)

    def job(**kw: object) -> EpisodeJob:
        args: dict[str, object] = dict(
            experiment="E0", variant=v.variant, task="push", env=v.env, controller="es-drl",
            seed=0, params=ESParams(), reacquire_after=None, policy=pol,
            settings_version=ES_SETTINGS_VERSION)
        args.update(kw)
        return EpisodeJob(**args)  # type: ignore[arg-type]

    base = job().config_hash()
    assert job(seed=5).config_hash() == base  # the seed is its own part of the key
    assert job(params=ESParams(alpha=0.02)).config_hash() != base
    assert job(policy=PolicyRef("push", "/nowhere", "b" * 64)).config_hash() != base
    rl = job(controller="rl").config_hash()
    assert job(controller="rl", params=ESParams(alpha=0.02)).config_hash() == rl


def test_an_episode_key_hashes_its_setting_not_the_settings_version(
    monkeypatch: pytest.MonkeyPatch
) -> None:
    """A new settings version recomputes the episodes whose setting changed, and no others;
    a controller's revision recomputes its own."""
    import dataclasses

    from esdrl import control
    from esdrl.control.es_action import ESParams
    from esdrl.experiments.jobs import EpisodeJob, PolicyRef

    pol = PolicyRef(task="push", path="", sha256="0" * 64)
    p = ESParams(alpha=0.1, k=3.0, dt=0.3, reading="direct")

    def job(params: ESParams = p, version: str = "6") -> EpisodeJob:
        return EpisodeJob(experiment="E0", variant="push", task="push",
                          env=EnvSpec("push", horizon=5), controller="es-drl", seed=0,
                          params=params, reacquire_after=None, policy=pol,
                          settings_version=version)

    assert job().key() == job(version="7").key()
    assert job().key() != job(params=dataclasses.replace(p, alpha=0.2)).key()
    spec = control.controller_spec("es-drl")
    before = job().key()
    monkeypatch.setitem(control._REGISTRY, "es-drl",
                        dataclasses.replace(spec, revision=(spec.revision or 1) + 1))
    assert job().key() != before


def test_unstable_is_read_from_info_and_kept_in_the_trace() -> None:
    class FlagStep3(gym.Wrapper[Any, Any, Any, Any]):
        """Says the simulation went unstable at the third step, and only then."""

        def reset(self, **kw: Any) -> Any:
            self.n = 0
            return self.env.reset(**kw)

        def step(self, action: Any) -> Any:
            obs, r, term, trunc, info = self.env.step(action)
            self.n += 1
            info["unstable"] = self.n == 3
            return obs, r, term, trunc, info

    from esdrl.control import make_controller
    from esdrl.control.es_action import ESParams

    env = make_env(EnvSpec("push-friction-patches", horizon=5))
    ctrl = make_controller("es", task="push", policy=None, params=ESParams())
    kw = {"seed": 0, "horizon": 5, "signal_key": "contact", "has_switch": False}
    assert not run_episode(env, ctrl, **kw).unstable
    assert run_episode(FlagStep3(env), ctrl, **kw).unstable


@pytest.mark.usefixtures("default_sigint")
def test_reproduce_workers_ignore_ctrl_c_so_the_driver_alone_stops() -> None:
    """SIGINT reaches the whole process group; pool workers must not print tracebacks."""
    import multiprocessing as mp

    from esdrl.experiments.jobs import init_worker

    with mp.get_context("spawn").Pool(1, initializer=init_worker) as pool:
        assert pool.apply(signal.getsignal, (signal.SIGINT,)) == signal.SIG_IGN
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # driver unchanged


def test_a_shipped_policy_snapshots_alike_by_every_name_and_a_loaders_by_its_record(
    tmp_path: Any, monkeypatch: pytest.MonkeyPatch,
) -> None:
    """By task, rung name or folder, a shipped policy is the same snapshot as the default
    (so the episode keys of shipped policies do not depend on the name); a loader's policy
    is a record the worker loads with that loader, refused once edited."""
    import json

    import numpy as np

    from esdrl.experiments import jobs
    from esdrl.experiments.policies import resolve_policies, snapshot_policy_arg
    from esdrl.rl import loaders

    default = resolve_policies(["push"], tmp_path)["push"]
    for name in ("push", "push-top", "fetch-push"):
        assert snapshot_policy_arg("push", name, tmp_path / "policies").sha256 == default.sha256
    monkeypatch.setitem(loaders._LOADERS, "half", loaders.PolicyLoader(
        "half", lambda s: s == "half", lambda s, task: lambda obs: np.full(4, 0.5)))
    ref = snapshot_policy_arg("push", "half", tmp_path / "policies")
    record = tmp_path / "policies" / f"push-{ref.sha256[:12]}" / jobs.LOADER_FILE
    assert json.loads(record.read_text())["loader"] == "half"
    assert list(jobs._policy(ref)({})) == [0.5] * 4
    jobs._POLICIES.pop(ref.path)
    record.write_text(record.read_text().replace('"half"', '"other"'))
    with pytest.raises(ValueError, match="do not match sha256"):
        jobs._policy(ref)


_SCALE_PLUGIN = '''
import gymnasium as gym
import numpy as np
from esdrl.envs import register_wrapper

SCALE = {scale}


class Scale(gym.ActionWrapper):
    def action(self, action):
        return np.clip(SCALE * np.asarray(action), -1.0, 1.0)


register_wrapper("TestScale", Scale)
'''

_RUN_ONCE = '''
import json, sys
from pathlib import Path
from esdrl.control import ESParams
from esdrl.experiments.episode import EnvSpec
from esdrl.experiments.jobs import EpisodeJob
from esdrl.experiments.runner import RunOptions, execute
from esdrl.plugins import load_plugin

load_plugin(sys.argv[1])
env = EnvSpec("esdrl/FetchPush-v0", wrappers=(("TestScale", {}),), horizon=4)
job = EpisodeJob("t", "scaled", "push", env, "es", 0, ESParams(), None, None, "v")
recs, new = execute([job], Path(sys.argv[2]), RunOptions(progress=False))
print(json.dumps({"new": new, "code": recs[0]["config"].get("code")}))
'''


def test_editing_a_plugins_wrapper_recomputes_its_episodes(tmp_path: Any) -> None:
    """The stale-plugin case: a plugin's wrapper changed (its scale from 1.0 to -1.0) and
    the same command rerun into the same folder computes the episode again, instead of
    keeping the old one ("0 episodes computed now"); unchanged, it is reused."""
    import json
    import os
    import subprocess
    import sys

    plugin, out = tmp_path / "scaleplug.py", tmp_path / "out"

    def run(scale: float) -> dict[str, Any]:
        plugin.write_text(_SCALE_PLUGIN.format(scale=scale))
        env = {**os.environ, "ESDRL_DISABLE_PLUGIN_AUTOLOAD": "1", "ESDRL_PLUGINS": ""}
        done = subprocess.run([sys.executable, "-c", _RUN_ONCE, str(plugin), str(out)],
                              capture_output=True, text=True, env=env, timeout=300)
        assert done.returncode == 0, done.stderr
        out_: dict[str, Any] = json.loads(done.stdout.splitlines()[-1])
        return out_

    first = run(1.0)
    assert first["new"] == 1
    assert run(1.0)["new"] == 0  # the same code: the episode is reused
    flipped = run(-1.0)
    assert flipped["new"] == 1  # today's code: 0, the old d2 kept
    assert set(flipped["code"]) == {"wrapper TestScale"} != flipped["code"] != first["code"]


def test_the_package_s_own_components_add_nothing_to_the_key_a_plugin_s_do() -> None:
    """Built-in wrappers and controllers keep the keys of the package's episodes as they
    were; a registered revision replaces the digest of a plugin's source."""
    from esdrl.plugins import code_revision

    assert code_revision("esdrl.envs.wrappers:MassScale") is None
    assert code_revision(ESParams) is None
    assert code_revision(_SCALE_PLUGIN.format, 3) == "rev:3"
    digest = code_revision(test_config_hash_changes_with_what_changes_an_episode)
    assert digest is not None and digest.startswith("src:")
    env = EnvSpec("esdrl/FetchPush-v0", wrappers=(("MassScale", {"scale": 2.0}),))
    job = EpisodeJob("t", "v", "push", env, "es", 0, ESParams(), None, None, "v")
    assert "code" not in job.config()
