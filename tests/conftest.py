"""Fixtures the test files share, the order in which xdist hands the files out (helper
functions they share: tests/_helpers.py), and the session's check that tests write only into
their temporary folders."""

import importlib
import os
import pathlib
import secrets
import shutil
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

#: The policies the package ships (tests/_helpers.py's SHIPPED; not imported from there, so
#: that this file loads nothing of esdrl before MUJOCO_GL is set).
SHIPPED = Path(__file__).resolve().parents[1] / "src" / "esdrl" / "policies"


@pytest.fixture
def no_sweep_figure(monkeypatch: pytest.MonkeyPatch) -> None:
    """A sweep's exports without their figure (~2 s of matplotlib layout an export), for
    tests that compare trials; tests/test_sweep.py draws and checks it. Drivers forked in
    the test inherit the patch."""
    export = importlib.import_module("esdrl.experiments.sweep.export")  # not the function

    def undrawn(rows: Any, best: Any, scenario: str, path: Path) -> Path:
        return path

    monkeypatch.setattr(export, "plot_optuna_sweep", undrawn)


@pytest.fixture
def default_sigint() -> Iterator[None]:
    """Python's own SIGINT handler for the test, whatever the shell gave pytest (a job
    started in the background of a non-interactive shell inherits SIGINT ignored)."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


@pytest.fixture
def policy_copy(tmp_path: pathlib.Path) -> pathlib.Path:
    d = tmp_path / "pol"
    shutil.copytree(SHIPPED / "fetch-push", d)
    return d


# -- the order in which xdist hands out modules ------------------------------------------------
#: Test modules, heaviest first: the sum of their tests' durations (setup, call, teardown)
#: in one run of the whole suite on 2 workers (issue 38; `pytest --durations=0`), on a
#: machine shared with other jobs, so about three times the idle figures (test_collector
#: 157 s here, 51 s idle on 2026-12-18), in seconds: train 196, docs 173 (the site build
#: 45 of them), collector 157, install 130, checkpoint 112, ray_backend 92, sweep 83,
#: plugins 67, reproduce 45, cli 40, envs 36, policy 24; the rest 21 or less. `make test`
#: runs `--dist loadscope --no-loadscope-reorder`, so xdist gives each free worker the next
#: module of the collection order, and this order is longest processing time first: the
#: workers finish within a few seconds of each other instead of one waiting for the other
#: (xdist's own reorder, by number of tests, left 20-25 s of imbalance). Modules not listed
#: keep their collection order, after these. Order within a module is unchanged.
HEAVY_FIRST = ("test_train", "test_docs", "test_collector", "test_install", "test_checkpoint",
               "test_ray_backend", "test_sweep", "test_plugins", "test_reproduce", "test_cli",
               "test_envs", "test_policy", "test_randomize", "test_grasp_start",
               "test_scenarios", "test_atlas", "test_es", "test_layers", "test_ladder")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    rank = {m: i for i, m in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.stem, len(rank)))  # stable


# -- no litter: tests write only into their temporary folders -----------------------------------
#: The session's private folder (its ``tmp/`` is every test process's ``TMPDIR``), set by
#: the process that runs the session (xdist's controller, or the one process without xdist).
_PRIVATE: Path | None = None
#: Where, under it, each library writes what it would otherwise leave in /tmp or the home
#: folder (torch writes ``torchinductor_<user>`` when the optimiser imports torch._dynamo).
_PRIVATE_VARS = {"TMPDIR": "tmp", "MPLCONFIGDIR": "mpl", "MESA_SHADER_CACHE_DIR": "mesa",
                 "TORCHINDUCTOR_CACHE_DIR": "inductor"}
_HOME_BEFORE: set[str] = set()
_LITTER: list[str] = []


def _home_entries(home: Path) -> set[str]:
    """The home folder's entries and those of its folders, one level down (``.ray/...``,
    ``.cache/...``): where libraries put their caches and configuration."""
    out: set[str] = set()
    try:
        tops = list(home.iterdir())
    except OSError:
        return out
    for p in tops:
        out.add(p.name)
        if p.is_dir() and not p.is_symlink():
            try:
                out.update(f"{p.name}/{q.name}" for q in p.iterdir())
            except OSError:
                pass
    return out


def pytest_configure(config: pytest.Config) -> None:
    """Point the session's temporary folders at a private one, before any worker starts
    (workers, and the processes tests start, inherit the environment): ``TMPDIR``
    (tempfile, so SB3's logger folders and Ray's session folders too) and the caches of
    :data:`_PRIVATE_VARS` in it, and a Ray token in ``RAY_AUTH_TOKEN`` (else a local Ray
    writes ``~/.ray/auth_token``). pytest's own folders stay where they are (``tmp_path``,
    kept for the last 3 sessions). The folder's name is short: Ray's sockets live in it."""
    global _PRIVATE, _HOME_BEFORE
    if hasattr(config, "workerinput"):  # an xdist worker: the controller did it
        return
    temproot = tempfile.gettempdir()
    _PRIVATE = Path(tempfile.mkdtemp(prefix="esdrl-t"))
    for var, sub in _PRIVATE_VARS.items():
        (_PRIVATE / sub).mkdir()
        os.environ[var] = str(_PRIVATE / sub)
    os.environ.setdefault("PYTEST_DEBUG_TEMPROOT", temproot)
    os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(16))
    tempfile.tempdir = None  # gettempdir() reads TMPDIR again
    _HOME_BEFORE = _home_entries(Path.home())


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Fail the session if it left anything in its ``TMPDIR`` or new entries in the home
    folder, naming them; then remove the private folder, so that /tmp is as it was."""
    if _PRIVATE is None:
        return
    left = sorted(p.name for p in (_PRIVATE / "tmp").iterdir())
    if left:
        _LITTER.append(f"in $TMPDIR: {', '.join(left)}")
    new = sorted(_home_entries(Path.home()) - _HOME_BEFORE)
    if new:
        _LITTER.append(f"in the home folder {Path.home()}: {', '.join(new)}")
    shutil.rmtree(_PRIVATE, ignore_errors=True)
    if _LITTER and session.exitstatus == 0:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter: Any) -> None:
    for line in _LITTER:
        terminalreporter.write_line(f"LITTER: the tests left files outside their temporary "
                                    f"folders (tmp_path), {line}", red=True)
