"""Extension from outside the package (esdrl.plugins): plugins, the registries' public doors,
Gymnasium ids and callables as policies.

Plugins run in subprocesses (``esdrl --plugin tests/plugins/myplugin.py ...``), as a user
runs them, so that their registrations never leak into the other tests.
"""

from __future__ import annotations

import builtins
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from _helpers import cli, one_line

from esdrl import plugins
from esdrl.cli.app import main
from esdrl.control import ControllerSpec, RLController, controller_spec, register
from esdrl.envs.registry import (
    SCENARIOS,
    Scenario,
    register_scenario,
    resolve_scenario,
    wrapper_class,
)
from esdrl.experiments.episode import EnvSpec
from esdrl.experiments.families import Family, Severity, family, register_family
from esdrl.plugins import WITHOUT_PLUGINS, PluginError, load_plugin

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = ROOT / "tests" / "plugins" / "myplugin.py"


def _esdrl(*args: str, extra_path: Path | None = None) -> subprocess.CompletedProcess[str]:
    path = [str(ROOT / "src"), *([str(extra_path)] if extra_path else [])]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path)}
    env.pop("ESDRL_PLUGINS", None)
    return subprocess.run([sys.executable, "-m", "esdrl.cli", *args], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=600)


# -- plugins --------------------------------------------------------------------------------
def test_a_plugin_module_adds_a_controller_and_a_family_to_the_atlas_plan() -> None:
    """By module name (its folder on PYTHONPATH), after the command: both show up."""
    r = _esdrl("atlas", "--plugin", "myplugin", "--plan", "--seeds", "2",
               "--families", "push-mass,push-action-noise",
               extra_path=PLUGIN.parent)
    assert r.returncode == 0, r.stderr
    assert "families: push-mass, push-action-noise" in r.stdout
    assert "es-drl-half" in r.stdout.split("controllers:")[1].splitlines()[0]


def test_a_plugins_controller_and_family_run_in_a_tiny_atlas_with_two_workers(
        tmp_path: Path) -> None:
    """By path, before the command; two spawned workers load it too (ESDRL_PLUGINS)."""
    out = tmp_path / "atlas"
    r = _esdrl("--plugin", str(PLUGIN), "atlas", "--controllers", "rl,es-drl-half",
               "--families", "push-action-noise", "--rungs", "push-top", "--seeds", "1",
               "--max-horizon", "4", "--jobs", "2", "--no-progress", "--no-figures",
               "--out", str(out))
    assert r.returncode == 0, r.stderr
    rows = json.loads((out / "atlas.json").read_text())
    assert {(x["family"], x["controller"]) for x in rows} == {
        ("push-action-noise", "rl"), ("push-action-noise", "es-drl-half")}
    assert len(rows) == 8 and all(x["steps"] <= 4 for x in rows)
    cells = json.loads((out / "comparisons.json").read_text())
    assert {c["controller"] for c in cells} == {"es-drl-half"} and len(cells) == 4
    assert "ES-DRL (alpha / 2)" in (out / "atlas.md").read_text()  # the spec's label


def test_a_plugins_controller_runs_in_reproduce_and_its_report_names_it(tmp_path: Path) -> None:
    """reproduce, like the atlas: the plugin's controller is a column of the report, with
    its spec's label, and is compared with RL-only."""
    out = tmp_path / "results"
    r = _esdrl("--plugin", str(PLUGIN), "reproduce", "--experiments", "E0",
               "--controllers", "rl,es-drl-half", "--seeds", "2", "--max-horizon", "4",
               "--jobs", "1", "--no-progress", "--no-figures", "--out", str(out))
    assert r.returncode == 0, r.stderr
    rows = json.loads((out / "results.json").read_text())
    assert {x["controller"] for x in rows} == {"rl", "es-drl-half"} and len(rows) == 8
    report = (out / "report.md").read_text()
    assert "| ES-DRL (alpha / 2) |" in report  # a column of the headline table
    assert "ES-DRL (alpha / 2) − RL-only" in report


def test_a_missing_plugin_is_one_line_naming_it() -> None:
    r = _esdrl("--plugin", "no_such_plugin_module", "atlas", "--plan")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "esdrl atlas: error: plugin 'no_such_plugin_module': no module named "
        f"'no_such_plugin_module' ({WITHOUT_PLUGINS})"]


@pytest.mark.parametrize(("body", "said"), [
    ("import sys\nsys.exit(3)\n", "called sys.exit(3) while loading (quitter.py:2)"),
    ("raise KeyboardInterrupt\n", "raised KeyboardInterrupt while loading (quitter.py:1)"),
])
def test_a_plugin_that_exits_or_interrupts_is_reported_as_the_plugins(
        tmp_path: Path, body: str, said: str) -> None:
    """sys.exit() in a plugin ended the command with no message; KeyboardInterrupt with a
    traceback: both are the plugin's one line, saying how to start without plugins."""
    (tmp_path / "quitter.py").write_text(body)
    r = _esdrl("--plugin", str(tmp_path / "quitter.py"), "atlas", "--plan")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"esdrl atlas: error: plugin {str(tmp_path / 'quitter.py')!r}: {said} "
        f"({WITHOUT_PLUGINS})"]


def test_two_plugin_files_of_the_same_name_are_both_loaded(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """a/ext.py then b/ext.py: the second was silently skipped (one module name for both)."""
    monkeypatch.setattr(plugins, "_LOADED", [])
    monkeypatch.delenv(plugins.ENV_VAR, raising=False)
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "ext.py").write_text(f"import builtins\nbuiltins._esdrl_ext_{d} = 1\n")
    try:
        load_plugin(str(tmp_path / "a" / "ext.py"))
        load_plugin(str(tmp_path / "b" / "ext.py"))
        assert builtins.__dict__.get("_esdrl_ext_a") == builtins.__dict__.get("_esdrl_ext_b") == 1
    finally:
        for d in ("a", "b"):
            builtins.__dict__.pop(f"_esdrl_ext_{d}", None)


def test_a_plugin_that_raises_is_one_line_with_its_file_and_line(tmp_path: Path) -> None:
    bad = tmp_path / "badplugin.py"
    bad.write_text("from esdrl.control import REGISTRY, register\n\n"
                   "register(REGISTRY['rl'])\n")
    with pytest.raises(PluginError) as err:
        load_plugin(str(bad))
    msg = str(err.value)
    assert "\n" not in msg and str(bad) in msg and "badplugin.py:3" in msg
    assert "'rl' is already registered" in msg
    with pytest.raises(PluginError, match="no such file"):
        load_plugin(str(tmp_path / "missing.py"))
    with pytest.raises(PluginError, match="has no function 'nope'"):
        (tmp_path / "okplugin.py").write_text("X = 1\n")
        load_plugin(f"{tmp_path / 'okplugin.py'}:nope")


# -- the registries' doors --------------------------------------------------------------------
def test_registries_refuse_a_taken_name_and_list_the_known_ones() -> None:
    with pytest.raises(ValueError, match="already registered"):
        register(ControllerSpec("rl", lambda pol, p, t, ra: RLController(pol), None, None))
    with pytest.raises(ValueError, match="baseline is already 'rl'"):
        register(ControllerSpec("rl2", lambda pol, p, t, ra: RLController(pol), None, None,
                                baseline=True))
    rl_spec = controller_spec("rl")
    for role in ("baseline", "method"):  # replace=True left no RL-only (runs exited 0)
        name = rl_spec.name if role == "baseline" else "es-drl"
        with pytest.raises(ValueError, match=f"leaves no {role}"):
            register(ControllerSpec(name, lambda pol, p, t, ra: RLController(pol), None, None),
                     replace=True)
        assert getattr(controller_spec(name), role)
    with pytest.raises(ValueError, match=r"es-drl.*es-goal"):
        controller_spec("nope")
    with pytest.raises(ValueError, match=r"known: .*MassScale"):
        wrapper_class("NoSuchWrapper")
    with pytest.raises(ValueError, match="push-friction-patches"):
        resolve_scenario("nope")
    with pytest.raises(ValueError, match=r"known: .*push-mass"):
        family("nope")
    with pytest.raises(ValueError, match="already scenario"):
        register_scenario(Scenario("other", "esdrl/FetchPushFrictionPatches-v0", "x:y", "x:y",
                                   10, (0.0, 0.0)))
    assert "push-friction-patches" in SCENARIOS


def test_a_family_is_checked_when_registered_not_in_a_worker() -> None:
    sev = [Severity(str(i), float(i), EnvSpec("esdrl/FetchPush-v0")) for i in range(4)]
    with pytest.raises(ValueError, match="settings_key 'nope' unknown"):
        register_family(Family("f", "push", "", "", "nope", "final_d2", tuple(sev)))
    bad = (*sev[:3], Severity("3", 3.0, EnvSpec("esdrl/FetchPush-v0",
                                                wrappers=(("NoSuchWrapper", {}),))))
    with pytest.raises(ValueError, match="unknown wrapper 'NoSuchWrapper'"):
        register_family(Family("f", "push", "", "", "push", "final_d2", bad))
    with pytest.raises(ValueError, match="neither a registered Gymnasium id"):
        register_family(Family("f", "push", "", "", "push", "final_d2",
                               (*sev[:3], Severity("3", 3.0, EnvSpec("esdrl/Nope-v0")))))
    nan = (*sev[:3], Severity("3", float("nan"), EnvSpec("esdrl/FetchPush-v0")))
    with pytest.raises(ValueError, match=r"severity values .* must be finite"):
        register_family(Family("f", "push", "", "", "push", "final_d2", nan))
    zigzag = tuple(Severity(str(v), v, EnvSpec("esdrl/FetchPush-v0")) for v in (1., 3., 2., 5.))
    with pytest.raises(ValueError, match="strictly increasing or strictly decreasing"):
        register_family(Family("f", "push", "", "", "push", "final_d2", zigzag))
    with pytest.raises(ValueError, match="split 'x'"):
        Family("f", "push", "", "", "push", "final_d2", tuple(sev), split="x")
    sized = family("push-mass").sized(quick=True, max_horizon=7)
    assert {s.env.horizon for s in sized.severities} == {7}


def test_the_registry_gripper_starts_are_scenario_bases() -> None:
    from esdrl.envs.scenario_base import GRIPPER_START_PICK_AND_PLACE, GRIPPER_START_PUSH

    assert SCENARIOS["push-friction-patches"].gripper_start_xy == GRIPPER_START_PUSH
    assert SCENARIOS["pick-and-place-track3d"].gripper_start_xy == GRIPPER_START_PICK_AND_PLACE


# -- policies as callables, Gymnasium ids ------------------------------------------------------
def test_eval_takes_a_callable_policy_and_any_registered_id(capsys: pytest.CaptureFixture[str],
                                                            monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    monkeypatch.syspath_prepend(str(ROOT / "tests"))
    rc = main(["eval", "plugins.policies:towards_goal", "--task", "push", "--episodes", "2",
               "--env", "esdrl/FetchPushFrictionPatches-v0", "--env-kwargs",
               '{"mu": [0.5, 1.0, 2.0]}', "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["env_id"] == "esdrl/FetchPushFrictionPatches-v0" and res["episodes"] == 2
    assert res["env_kwargs"] == {"mu": [0.5, 1.0, 2.0]}
    assert main(["eval", "plugins.policies:make_still()", "--task", "push",
                 "--episodes", "1", "--json"]) == 0


def test_an_unknown_id_lists_the_esdrl_ids(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "push", "--env", "esdrl/Nope-v0"]) == 2
    err = capsys.readouterr().err
    assert "esdrl/Nope-v0" in err and "esdrl/FetchPushFrictionPatches-v0" in err
    assert len(err.strip().splitlines()) == 1


def test_a_policy_no_loader_takes_lists_what_each_takes() -> None:
    from esdrl.rl.loaders import load_policy_arg

    with pytest.raises(ValueError, match=r"no loader takes it.*esdrl: .*callable: "):
        load_policy_arg("definitely not a policy")


@pytest.mark.parametrize(("source", "spec", "expected"), [
    ("def pi(:\n", "p_syntax:pi",
     r"module 'p_syntax' has a syntax error: .*p_syntax\.py:1: "),
    ("raise RuntimeError('no GPU\\nhere')\n", "p_raises:pi",
     r"importing module 'p_raises' failed: RuntimeError: no GPU here$"),
    ("import sys\nsys.exit(3)\n", "p_exits:pi",
     r"importing module 'p_exits' failed: SystemExit: 3$"),
    ("import not_a_module_anywhere\n", "p_imports:pi",
     r"importing module 'p_imports' failed: ModuleNotFoundError: No module named "
     r"'not_a_module_anywhere'"),
    ("def pi(obs):\n    return obs\n", "p_nofunc:act", r"module 'p_nofunc' has no 'act'"),
    ("pi = 3\n", "p_notcallable:pi",
     r"p_notcallable\.pi is of type int, not a callable obs -> action"),
    ("def make():\n    raise OSError('no file')\n", "p_factory:make()",
     r"the factory p_factory\.make\(\) failed: OSError: no file"),
    ("", "p_absent_here:pi", r"no module named 'p_absent_here' \(the current folder"),
])
def test_a_users_module_that_fails_is_one_line_naming_module_and_exception(
    source: str, spec: str, expected: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Before: a traceback (a syntax error, a module that raises on import), no message (a
    module calling sys.exit), or the exception's text alone."""
    module = spec.partition(":")[0]
    if source:
        (tmp_path / f"{module}.py").write_text(source)
    monkeypatch.chdir(tmp_path)  # the current folder is importable, as with python -m
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", os.getcwd())])
    try:
        code, err = cli("eval", spec, "--task", "push", "--episodes", "1", capsys=capsys)
    finally:
        sys.modules.pop(module, None)
    line = one_line(err)
    assert code == 2 and line.startswith(f"esdrl eval: error: policy {spec!r}: "), line
    assert re.search(expected, line), line


def test_a_callable_policy_is_the_function_its_module_defines(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch
                                                              ) -> None:
    """``module:function`` imports the module and acts with that function (the episode
    store takes policy folders and SB3 zips, identified by their bytes: jobs.policy_digest)."""
    from esdrl.rl.loaders import load_policy_arg

    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "mypol.py").write_text("def pi(obs):\n    return [0, 0, 1, 0]\n")
    try:
        assert load_policy_arg("mypol:pi")({}) == [0, 0, 1, 0]
    finally:
        sys.modules.pop("mypol", None)


def test_rollout_resolves_a_gymnasium_id_to_its_cell_and_adds_env_kwargs() -> None:
    from esdrl.experiments.rollout import resolve_target

    assert resolve_target("esdrl/FetchPushFrictionPatches-v0") == resolve_target("E1")
    assert resolve_target("esdrl/FetchPickAndPlace-v0") == resolve_target("E0/pick-and-place")
    v = resolve_target("esdrl/FetchPushFrictionPatchesCircle-v0",
                       env_kwargs={"circle_radius": 0.1})
    assert v.experiment == "E2" and v.env.kwargs["circle_radius"] == 0.1
    with pytest.raises(ValueError, match="does not know its task; name it with task= or --task"):
        resolve_target("FetchSlide-v4")
    assert resolve_target("FetchPush-v4").task == "push"  # Gymnasium-Robotics' own push
    with pytest.raises(ValueError, match="is a 'push' "):
        resolve_target("esdrl/FetchPushFrictionPatches-v0", task="pick-and-place")
    assert resolve_target("FetchPush-v4", task="push").env.name == "FetchPush-v4"
    with pytest.raises(ValueError, match=r"registered Gymnasium id: .*esdrl/FetchPush-v0"):
        resolve_target("esdrl/Nope-v0")


def test_esdrl_rollout_renders_a_gymnasium_id(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    gif = tmp_path / "e1.gif"
    assert main(["rollout", "esdrl/FetchPushFrictionPatches-v0", "--controller", "rl",
                 "--steps", "3", "--width", "48", "--height", "32", "--video", str(gif),
                 "--env-kwargs", '{"mu": [0.5, 1.0, 2.0]}']) == 0
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 4 and im.size == (48, 32)
    assert "4 frames (3 steps)" in capsys.readouterr().out

