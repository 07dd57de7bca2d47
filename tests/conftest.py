import importlib
import os
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture
def no_sweep_figure(monkeypatch: pytest.MonkeyPatch) -> None:
    """A sweep's exports without their figure (~2 s of matplotlib layout an export), for
    tests that compare trials; tests/test_sweep.py draws and checks it. Drivers forked in
    the test inherit the patch."""
    export = importlib.import_module("esdrl.experiments.sweep.export")  # not the function

    def undrawn(rows: Any, best: Any, scenario: str, path: Path) -> Path:
        return path

    monkeypatch.setattr(export, "plot_optuna_sweep", undrawn)


# -- the order in which xdist hands out modules ------------------------------------------------
#: Test modules, heaviest first: the sum of their tests' durations in one idle run of the
#: suite on 2 workers (2026-12-18; `pytest --durations=0`), in seconds: faults 61, rl 51,
#: collector 51, docs 35, plugins 32, install 31, ray_backend 30, reproduce 27, sweep 27,
#: envs 22, levers 20, scenarios 16; the rest 12 or less. `make test` runs
#: `--dist loadscope --no-loadscope-reorder`, so xdist gives each free worker the next
#: module of the collection order, and this order is longest processing time first: the
#: workers finish within a few seconds of each other instead of one waiting for the other
#: (xdist's own reorder, by number of tests, left 20-25 s of imbalance). Modules not listed
#: keep their collection order, after these. Order within a module is unchanged.
HEAVY_FIRST = ("test_faults", "test_rl", "test_collector", "test_docs", "test_plugins",
               "test_install", "test_ray_backend", "test_reproduce", "test_sweep",
               "test_envs", "test_levers", "test_scenarios", "test_rollout", "test_rescue",
               "test_sb3", "test_es", "test_randomize", "test_guarantees", "test_atlas")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    rank = {m: i for i, m in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.stem, len(rank)))  # stable
