"""Fixtures the test files share, and the order in which xdist hands the files out (helper
functions they share: tests/_helpers.py)."""

import importlib
import os
import pathlib
import shutil
import signal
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
