"""The package faces (esdrl/__init__.py and the faces built with esdrl._lazy): each hands on,
at run time, every name it imports for type checkers, and ``import esdrl`` makes rendering
work headless unless MUJOCO_GL or a display is set."""

from __future__ import annotations

import ast
import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
from _helpers import ROOT

FACES = ("esdrl.envs", "esdrl.rl", "esdrl.experiments", "esdrl.experiments.atlas")


@pytest.mark.parametrize("face", FACES)
def test_a_lazy_face_hands_on_every_name_it_types(face: str) -> None:
    """The names under ``if TYPE_CHECKING:`` (what mypy sees) are the names handed on at
    run time, each the object its module defines."""
    mod = importlib.import_module(face)
    path = Path(mod.__file__ or "")
    typed: dict[str, str] = {}
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.If) and ast.unparse(node.test) == "TYPE_CHECKING":
            for imp in node.body:
                assert isinstance(imp, ast.ImportFrom) and imp.module
                typed.update({a.name: imp.module for a in imp.names})
    for name in mod.__all__:
        value = getattr(mod, name)
        if name in typed:
            assert value is getattr(importlib.import_module(typed[name]), name)
    assert set(typed) <= set(mod.__all__)


@pytest.mark.parametrize(("env", "expect"), [
    ({}, "egl"), ({"MUJOCO_GL": "osmesa"}, "osmesa"), ({"DISPLAY": ":0"}, None)])
def test_mujoco_gl_is_egl_headless_unless_chosen(env: dict[str, str],
                                                 expect: str | None) -> None:
    base = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    code = "import os, esdrl; print(os.environ.get('MUJOCO_GL'))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env={**base, **env, "PYTHONPATH": str(ROOT / "src")}, timeout=120)
    assert r.stdout.strip() == str(expect)
