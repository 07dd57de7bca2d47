"""The ``esdrl`` command line (esdrl.cli.app, esdrl.cli.checks): every bad value is one line
naming the option and the value (exit 2) before any work, an interrupt or a full disk is one
line too, never a traceback; the parser takes every TrainConfig field and loads nothing heavy.

Commands run in this process through ``esdrl.cli.main`` (tests/_helpers.py's ``cli``), except
where a real signal has to reach a real process.
"""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import uuid
from collections.abc import Callable

import pytest
from _helpers import ROOT, SHIPPED, _esdrl, cli, leftovers, one_line, saved_epoch

import esdrl  # noqa: F401
from esdrl.cli import main as cli_main
from esdrl.cli.app import _NO_FLAG, _field_flags, build_parser
from esdrl.experiments.specs import SWEEP_SEED0
from esdrl.rl.config import TrainConfig


# -- train and eval -------------------------------------------------------------------------
def test_cli_train_then_eval_json(tmp_path: pathlib.Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    sets = ["--set", "episodes_per_epoch=2", "--set", "updates_per_cycle=2", "--set",
            "batch_size=16", "--set", "buffer_episodes=20", "--set", "eval_episodes=1"]
    code, _, err = _esdrl(capsys, "train", "push", "--preset", "fast", "--out", str(out),
                          "--epochs", "1", "--no-progress", *sets)
    assert code == 0, err
    code, stdout, err = _esdrl(capsys, "eval", str(out), "--episodes", "3", "--json")
    assert code == 0, err
    res = json.loads(stdout.strip().splitlines()[-1])
    assert res["episodes"] == 3 and 0.0 <= res["success_rate"] <= 1.0
    assert "mean_final_d2" in res


def test_cli_errors_are_one_line_not_tracebacks(tmp_path: pathlib.Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _esdrl(capsys, "eval", str(tmp_path / "missing"))
    assert code == 2 and "missing': no loader takes it" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    code, _, err = _esdrl(capsys, "train", "push", "--out", str(tmp_path / "x"), "--set",
                          "gamma=2")
    assert code == 2 and "gamma=2.0" in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()  # refused before anything is written


def test_a_refused_train_answers_before_torch_loads(tmp_path: pathlib.Path) -> None:
    """A bad seed or budget took 7-9 s: torch was imported before the options were checked."""
    code = ("import sys; from esdrl.cli import main; "
            f"rcs = [main(['train', 'push', '--out', {str(tmp_path / 'o')!r}, *a]) for a in "
            "(['--seed', '-3'], ['--max-minutes', 'nan'], ['--set', 'gamma=2'])]; "
            "print(rcs, 'torch' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert r.stdout.split() == ["[2,", "2,", "2]", "False"], r.stdout + r.stderr
    assert not (tmp_path / "o").exists()


def test_a_budget_that_ends_before_the_first_epoch_says_so(
        tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--max-minutes shorter than an epoch ended in "0 epochs ... success nan"."""
    code, out, err = _esdrl(capsys, "train", "push", "--out", str(tmp_path / "run"),
                            "--max-minutes", "0.0001", "--no-progress", "--set",
                            "episodes_per_epoch=50", "--set", "eval_episodes=1")
    assert code == 0, err
    assert "before the first epoch ended" in out and "nan" not in out, out


# -- every bad value: one line naming the option and the value ------------------------------
@pytest.mark.parametrize(("args", "expected"), [
    (["train", "push", "--set", "seed=5"], "--set 'seed=5': seed is not set with --set; use "
     "--seed"),
    (["train", "push", "--set", "task=pick-and-place"], "--set 'task=pick-and-place'"),
    (["train", "push", "--set", "preset=paper"], "use --preset"),
    (["train", "push", "--max-minutes", "nan"], "max_minutes=nan"),
    (["train", "push", "--max-minutes", "-1"], "max_minutes=-1.0"),
    (["train", "push", "--seed", str(2**70)], f"seed={2**70}"),
    (["train", "push", "--seed", "-3"], "seed=-3"),
    (["train", "push", "--epochs", "0"], "n_epochs=0"),
    (["train", "push", "--snapshot-every", "0"], "snapshot_every must be a positive integer"),
    (["eval", "SHIPPED", "--seed", "-1"], "--seed -1"),
    (["eval", "SHIPPED", "--episodes", "0"], "episodes=0"),
    (["reproduce", "--experiments", ","], "--experiments ','"),
    (["reproduce", "--experiments", "E9"], "['E9'] unknown"),
    (["reproduce", "--jobs", "0"], "jobs must be >= 1"),
])
def test_bad_cli_values_are_one_line_naming_parameter_and_value(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str], args: list[str], expected: str,
) -> None:
    args = [str(SHIPPED / "fetch-push") if a == "SHIPPED" else a for a in args]
    if args[0] in ("train", "reproduce"):
        args += ["--out", str(tmp_path / "out")]
    code, err = cli(*args, capsys=capsys)
    assert code == 2 and expected in one_line(err)
    assert not (tmp_path / "out").exists() or args[0] == "train"


@pytest.mark.parametrize(("args", "expected"), [
    (["atlas", "--plan", "--families", "push-mass,push-mass"], "--families 'push-mass,push-mass'"),
    (["atlas", "--plan", "--controllers", "rl,rl,es-drl"], "--controllers 'rl,rl,es-drl'"),
    (["atlas", "--plan", "--families", ""], "--families ''"),
    (["atlas", "--plan", "--controllers", ""], "--controllers ''"),
    (["atlas", "--plan", "--rungs", ""], "--rungs ''"),
    (["sweep", "--rungs", ""], "--rungs ''"),
    (["sweep", "--rungs", "2,2"], "--rungs '2,2'"),
    (["sweep", "--kinds", "es,es"], "--kinds 'es,es'"),
    (["sweep", "--max-horizon", "0"], "--max-horizon 0"),
    (["sweep", "--seed", str(2**32)], f"--seed {2**32}"),
    (["sweep", "--seed", str(2**64)], f"--seed {2**64}"),
    (["reproduce", "--experiments", "E1,E1"], "--experiments 'E1,E1'"),
    (["rollout", "E1", "--video", "x.gif", "--seed", "-1"], "--seed -1"),
    (["rollout", "E1", "--video", "x.gif", "--seed", str(2**32)], f"--seed {2**32}"),
    (["rollout", "E1", "--video", "x.gif", "--fps", "inf"], "--fps inf"),
    (["rollout", "E1", "--video", "x.gif", "--fps", "nan"], "--fps nan"),
    (["rollout", "E1", "--video", "x.gif", "--width", "100000"], "--width 100000"),
    (["rollout", "E1", "--video", "x.gif", "--controller", "rl,rl"], "--controller 'rl,rl'"),
    (["eval", "push", "--seed", str(2**32)], f"--seed {2**32}"),
    (["train", "push", "--out", "o", "--seed", "-1"], "seed=-1"),
    (["ladder", "r", "--out", "o", "--select-seed", "-1"], "--select-seed -1"),
    (["ladder", "r", "--out", "o", "--targets", "0.5,0.5"], "--targets '0.5,0.5'"),
    # accepted by the atlas (--seed refuses it elsewhere)
    (["atlas", "--plan", "--quick", "--first-seed", str(2**32 - 1)],
     f"--first-seed {2**32 - 1} with 3 seeds gives seeds {2**32 - 1}..{2**32 + 1}, past"),
    (["reproduce", "--first-seed", str(2**32 - 1), "--seeds", "2", "--out", "o"],
     f"past the largest reset seed {2**32 - 1}; choose --first-seed <= {2**32 - 2}"),
    # a keyword the env's constructor does not take: a TypeError (eval), a plan (atlas)
    (["eval", "push", "--env-kwargs", '{"bogus": 1}'],
     "--env-kwargs {\"bogus\": 1}: esdrl/FetchPush-v0 takes no keyword 'bogus'"),
    (["atlas", "--plan", "--env", "esdrl/FetchPush-v0", "--env-kwargs", '{"bogus": 1}'],
     "env_kwargs {'bogus': 1}: esdrl/FetchPush-v0 takes no keyword 'bogus'"),
    (["rollout", "push-friction-patches", "--video", "x.gif", "--env-kwargs", '{"bogus": 1}'],
     "esdrl/FetchPushFrictionPatches-v0 takes no keyword 'bogus'"),
    (["eval", "push", "--env-kwargs", '{"a":' * 5000 + "1" + "}" * 5000],
     "nested too deeply to read"),  # a RecursionError
])
def test_bad_options_are_refused_in_one_line_before_any_work(
    args: list[str], expected: str, tmp_path: pathlib.Path,
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    code, err = cli(*args, capsys=capsys)
    line = one_line(err)
    assert code == 2 and expected in line, line
    assert list(tmp_path.iterdir()) == []  # nothing written, nothing marked


@pytest.mark.parametrize("argv", [
    ["reproduce", "--first-seed", str(SWEEP_SEED0 - 3), "--seeds", "5", "--out", "OUT"],
    ["atlas", "--first-seed", str(SWEEP_SEED0), "--plan"],
])
def test_cli_refuses_a_first_seed_in_the_sweep_range_in_one_line(
    argv: list[str], tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in argv]
    assert cli_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "overlap the sweep's seeds" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv", [
    ["eval", "push", "--env-kwargs", '{"render_mode": "human"}'],
    ["rollout", "E1", "--video", "x.gif", "--env-kwargs", '{"render_mode": "human"}'],
])
def test_render_mode_human_without_a_display_is_refused_before_mujoco_aborts(
    argv: list[str], tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """GLFW's assertion ended the process (exit 134) with no line of esdrl's."""
    monkeypatch.chdir(tmp_path)
    for var in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(var, raising=False)
    code, err = cli(*argv, capsys=capsys)
    assert code == 2 and "render_mode 'human' needs a display" in one_line(err)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("argv", "expected"), [
    # read by the report after every episode had run, then a bare "Expecting value: ..."
    (["reproduce", "--sweep-file", "sweep.txt", "--out", "o"],
     "--sweep-file 'sweep.txt': not JSON (Expecting value, line 1)"),
    (["reproduce", "--sweep-file", "latin1.csv", "--out", "o"],
     "--sweep-file 'latin1.csv': not UTF-8 text (byte 0)"),
    # "'utf-8' codec can't decode byte 0xff", no file named
    (["atlas", "--plan", "--quick", "--reuse", "latin1.csv"], "latin1.csv: not UTF-8 text"),
    # "policies folder sweep.txt does not exist": it does, as a file
    (["atlas", "--plan", "--quick", "--ladder", "sweep.txt"],
     "policies folder 'sweep.txt': is a file, not a folder"),
])
def test_a_bad_file_is_one_line_naming_it_before_any_work(
    argv: list[str], expected: str, tmp_path: pathlib.Path,
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sweep.txt").write_text("not json\n")
    (tmp_path / "latin1.csv").write_bytes(b"\xff\xfe config_hash,seed\n")
    code, err = cli(*argv, capsys=capsys)
    assert code == 2 and expected in one_line(err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["latin1.csv", "sweep.txt"]


@pytest.mark.parametrize(("gl", "argv", "expected"), [
    # blamed on the first plugin that imported MuJoCo, or a traceback
    ("bogus", ["atlas", "--plan", "--plugin", str(ROOT / "tests" / "plugins" / "myplugin.py")],
     "MUJOCO_GL='bogus': not a value MuJoCo takes here"),
    ("bogus", ["eval", "push"], "MUJOCO_GL='bogus': not a value MuJoCo takes here"),
    # an AttributeError in MuJoCo's offscreen viewer
    ("glx", ["rollout", "E1", "--video", "x.gif"], "MUJOCO_GL='glx' needs a display"),
])
def test_a_mujoco_gl_that_cannot_work_is_one_line_naming_it(
    gl: str, argv: list[str], expected: str, tmp_path: pathlib.Path,
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MUJOCO_GL", gl)
    for var in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(var, raising=False)
    code, err = cli(*argv, capsys=capsys)
    assert code == 2 and expected in one_line(err)
    assert list(tmp_path.iterdir()) == []


# -- the last resort: the operating system refusing, an interrupt ---------------------------
def test_a_full_disk_in_any_command_is_one_line_not_a_traceback(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import errno

    import esdrl.envs.maps as maps

    def full(name: str, path: object, **kw: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(maps, "plot_scenario_map", full)
    code, err = cli("scenarios", "--out", str(tmp_path / "maps"), capsys=capsys)
    assert code == 1 and "No space left on device" in one_line(err) and "maps" in err


def _wait_for(cond: Callable[[], bool], proc: subprocess.Popen[str], timeout: float) -> None:
    import time

    end = time.monotonic() + timeout
    while not cond():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "timed out"
        time.sleep(0.2)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_in_the_cli_gives_one_line_and_keeps_the_work(
    tmp_path: pathlib.Path, sig: signal.Signals
) -> None:
    """Ctrl-C, and a plain ``kill`` (SIGTERM takes the same path), stop training at a
    checkpoint with one line on stderr.

    Ctrl-C goes to the whole process group, as from a terminal, while a collector runs:
    the learner and the collector (and multiprocessing's tracker) all exit. The plain
    ``kill`` reaches the learner alone, which trains in its own process here."""
    from test_collector import marked, wait_until  # tests/ is on sys.path

    run, marker = tmp_path / "run", uuid.uuid4().hex
    sets = ["episodes_per_epoch=2", "updates_per_cycle=2", "batch_size=16",
            "buffer_episodes=20", "eval_episodes=1", "hidden=32,32",
            f"collectors={1 if sig == signal.SIGINT else 0}"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "esdrl.cli", "train", "push", "--out", str(run), "--epochs",
         "100000", "--no-progress", *[x for s in sets for x in ("--set", s)]],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "ESDRL_TEST_MARKER": marker}, start_new_session=True,
    )
    try:
        _wait_for(lambda: (run / "metrics.csv").is_file(), proc, 120)
        if sig == signal.SIGINT:
            assert len(marked(marker)) >= 2  # learner and collector (and mp's tracker)
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "interrupted" in err and "--resume" in err
    assert saved_epoch(run) >= 1 and leftovers(run) == []
    wait_until(lambda: not marked(marker), 30, "every process of the run to exit")


@pytest.mark.usefixtures("default_sigint")
def test_sigterm_takes_the_ctrl_c_path() -> None:
    from esdrl.cli.app import _sigterm_as_ctrl_c

    with pytest.raises(KeyboardInterrupt):  # no SIGINT handler of the command's own
        _sigterm_as_ctrl_c(signal.SIGTERM, None)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a background job's inherited SIGINT
    with pytest.raises(KeyboardInterrupt):
        _sigterm_as_ctrl_c(signal.SIGTERM, None)
    seen: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, frame: seen.append(signum))  # training's
    _sigterm_as_ctrl_c(signal.SIGTERM, None)
    assert seen == [signal.SIGINT]


def test_the_cli_leaves_no_sigterm_handler_behind(capsys: pytest.CaptureFixture[str]) -> None:
    from esdrl.cli import main

    before = signal.getsignal(signal.SIGTERM)
    assert main(["eval", "/nonexistent/policy"]) != 0
    assert signal.getsignal(signal.SIGTERM) is before


# -- the parser -----------------------------------------------------------------------------
def test_train_help_lists_every_trainconfig_field_with_its_docstring() -> None:
    train = build_parser()._subparsers._group_actions[0].choices["train"]  # type: ignore[union-attr]
    text = " ".join(train.format_help().split())
    docs = TrainConfig.field_docs()
    import dataclasses

    for f in dataclasses.fields(TrainConfig):
        assert docs.get(f.name), f"TrainConfig.{f.name} has no docstring"
        if f.name not in _NO_FLAG:
            assert f"--{f.name.replace('_', '-')}" in text
            assert " ".join(docs[f.name].split()[:4]) in text, f.name


def test_train_flags_set_the_fields_and_refuse_a_field_given_twice() -> None:
    p = build_parser()
    a = p.parse_args(["train", "push", "--out", "x", "--batch-size", "512", "--no-normalize",
                      "--hidden", "64,64", "--lr-schedule", "cosine", "--epochs", "3"])
    assert _field_flags(a, set()) == {"batch_size": 512, "normalize": False,
                                      "hidden": (64, 64), "lr_schedule": "cosine",
                                      "n_epochs": 3}
    with pytest.raises(ValueError, match="give it once"):
        _field_flags(a, {"batch_size"})


def test_building_the_parser_imports_nothing_heavy() -> None:
    """Why ``esdrl --help`` answers at once (benchmarks/cli_startup.py times it)."""
    heavy = ("torch", "mujoco", "matplotlib", "scipy", "gymnasium_robotics", "optuna",
             "esdrl.experiments.reproduce", "esdrl.experiments.atlas.run", "esdrl.rl.train")
    code = ("import sys; from esdrl.cli import build_parser; build_parser()"
            ".parse_args(['atlas', '--plan']); "
            f"print([m for m in {heavy!r} if m in sys.modules])")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT / "src")}, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def test_jobs_default_to_every_available_core() -> None:
    cores = len(os.sched_getaffinity(0))
    p = build_parser()
    for cmd in ("reproduce", "atlas", "sweep"):
        assert p.parse_args([cmd]).jobs == cores


def test_check_env_says_what_a_stock_fetch_id_supports(
        capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _esdrl(capsys, "check-env", "FetchPush-v4")
    assert code == 0, err
    assert "FetchPush-v4 (task push): a goal env" in out
    lines = {ln.split()[0]: ln for ln in out.splitlines()[1:] if ln.startswith("  ")}
    assert "derived" in lines["d1"] and "derived" in lines["contact"]
    assert lines["es-rescue"].endswith("yes") and lines["push-mass"].endswith("yes")
    assert "not a wrapper shift" in lines["push-far-friction"]


def test_check_env_refuses_contact_controllers_on_a_goal_env_without_contact(
        capsys: pytest.CaptureFixture[str]) -> None:
    from test_goal_env import POINT_ID

    code, out, err = _esdrl(capsys, "check-env", POINT_ID, "--task", "push")
    assert code == 0, err
    lines = {ln.split()[0]: ln for ln in out.splitlines()[1:] if ln.startswith("  ")}
    assert lines["rl"].endswith("yes") and lines["es"].endswith("yes")
    assert "no: needs info['contact']" in lines["es-drl"] and "no MuJoCo" in lines["es-drl"]
    assert "no: needs info['contact']" in lines["es-rescue"]
    assert "missing" in lines["d1"]


def test_check_env_of_no_goal_env_exits_1_and_bad_input_2(
        capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _esdrl(capsys, "check-env", "CartPole-v1", "--task", "push")
    assert code == 1 and "is not a goal env" in out and len(out.strip().splitlines()) == 1
    code, err = cli("check-env", "Nope-v0", capsys=capsys)
    assert code == 2 and "'Nope-v0': not a registered Gymnasium id" in one_line(err)
    code, err = cli("check-env", "FetchPush-v4", "--env-kwargs", "[1]", capsys=capsys)
    assert code == 2 and "--env-kwargs" in one_line(err)


def test_atlas_plans_the_wrapper_shifts_on_a_stock_fetch_id(
        capsys: pytest.CaptureFixture[str], tmp_path: pathlib.Path) -> None:
    code, out, err = _esdrl(capsys, "atlas", "--plan", "--rungs", "push-top", "--env",
                            "FetchPush-v4", "--out", str(tmp_path / "a"))
    assert code == 0, err
    assert "on env FetchPush-v4" in out and "push-mass" in out and "push-far-friction" not in out
