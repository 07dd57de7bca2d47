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
