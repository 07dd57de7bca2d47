"""tests/param_walk.py on a small synthetic package whose trip is known by hand."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest
from param_walk import Walker, stays, walk

TOOL = Path(__file__).with_name("param_walk.py")
SPEC = "src/pkg/main.py:start:cfg"

FILES = {
    "__init__.py": "from .helpers import helper as helper\n",
    "helpers.py": "def helper(x, *rest):\n    return len(x)\n",
    "model.py": '''\
from dataclasses import dataclass


class Spec:
    pass


@dataclass
class Model:
    size: int

    def grow(self, by):
        return Spec(self.size * by)


def build(spec):
    return spec
''',
    "main.py": '''\
import pkg.model as model_mod
from pkg import helper
from pkg.model import Model


def start(cfg: Model, other):
    size = cfg.size
    helper(size)
    cfg.grow(2)
    local(cfg)
    helper(cfg)
    print(cfg)
    other.unknown(size)


def local(c):
    return model_mod.build(c)
''',
}
# (file, function, parameters, aliases, kind, call site), in trip order
EXPECTED = [
    ("src/pkg/main.py", "start", ["cfg"], ["size"], "start", ""),
    ("src/pkg/helpers.py", "helper", ["x"], [], "enter", "src/pkg/main.py:8"),
    ("src/pkg/model.py", "Model.grow", ["self"], [], "enter", "src/pkg/main.py:9"),
    ("src/pkg/model.py", "Spec", [], [], "stop", "src/pkg/model.py:13"),
    ("src/pkg/main.py", "local", ["c"], [], "enter", "src/pkg/main.py:10"),
    ("src/pkg/model.py", "build", ["spec"], [], "enter", "src/pkg/main.py:17"),
    ("src/pkg/helpers.py", "helper", ["x"], [], "revisit", "src/pkg/main.py:11"),
]
LOST = [("len", "src/pkg/helpers.py:2"), ("print", "src/pkg/main.py:12"),
        ("other.unknown", "src/pkg/main.py:13")]


@pytest.fixture
def root(tmp_path: Path) -> Path:
    pkg = tmp_path / "src" / "pkg"
    pkg.mkdir(parents=True)
    for name, text in FILES.items():
        (pkg / name).write_text(text)
    return tmp_path


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(TOOL), *args], capture_output=True, text=True,
                          timeout=60)


def test_trip_and_counts(root: Path) -> None:
    walker = walk(root, SPEC)
    got = [(e.file, e.function, e.names, e.aliases, e.kind, e.site) for e in walker.events]
    assert got == EXPECTED
    assert walker.lost == LOST
    trip, counts = stays(walker.events)
    assert [(f, len(evs)) for f, evs in trip] == [
        ("src/pkg/main.py", 1), ("src/pkg/helpers.py", 1), ("src/pkg/model.py", 2),
        ("src/pkg/main.py", 1), ("src/pkg/model.py", 1), ("src/pkg/helpers.py", 1)]
    assert counts == {"stays": 6, "rooms": 3, "returns": 3}


def test_stops_cuts_the_trip(root: Path) -> None:
    assert [e.function for e in walk(root, SPEC, stops=3).events] == [
        "start", "helper", "Model.grow"]


@pytest.mark.parametrize(("call", "bound", "self_tracked", "expected"), [
    ("f(1, t)", False, False, ["b"]),
    ("f(t.x, c=t)", False, False, ["a", "c"]),
    ("f(1, 2, 3, [t])", False, False, ["args"]),
    ("f(d=t)", False, False, ["kw"]),
    ("f(*t)", False, False, ["a", "b", "args"]),
    ("f(1, **t)", False, False, ["b", "c", "kw"]),
    ("o.m(t)", True, False, ["a"]),  # self is passed implicitly
    ("o.m(t)", True, True, ["self", "a"]),  # o is the tracked value
])
def test_arguments_map_to_parameters(call: str, bound: bool, self_tracked: bool,
                                     expected: list[str]) -> None:
    params = "self, a, b, *args, c, **kw" if bound else "a, b, *args, c, **kw"
    fn = ast.parse(f"def f({params}): pass").body[0]
    node = ast.parse(call, mode="eval").body
    assert isinstance(fn, ast.FunctionDef) and isinstance(node, ast.Call)
    assert Walker.map_args(node, fn, bound, self_tracked, {"t"}) == expected


def test_cli(root: Path) -> None:
    text = run("--root", str(root), SPEC)
    assert text.returncode == 0, text.stderr
    lines = text.stdout.splitlines()
    assert lines[:6] == [
        "  1  src/pkg/main.py: start(cfg -> size)",
        "  2  src/pkg/helpers.py: helper(x)",
        "  3  src/pkg/model.py: Model.grow(self)  [Spec]",
        "  4  src/pkg/main.py: local(c)",
        "  5  src/pkg/model.py: build(spec)",
        "  6  src/pkg/helpers.py: helper(x)*",
    ]
    assert lines[6] == "lost sight of 3 calls of 3 callees:"
    assert lines[-1] == "stays 6; rooms 3; returns 3"
    js = run("--root", str(root), SPEC, "--json")
    out = json.loads(js.stdout)
    assert (out["stays"], out["rooms"], out["returns"]) == (6, 3, 3)
    assert [s["file"] for s in out["trip"]] == [
        "src/pkg/main.py", "src/pkg/helpers.py", "src/pkg/model.py", "src/pkg/main.py",
        "src/pkg/model.py", "src/pkg/helpers.py"]
    assert [e["kind"] for s in out["trip"] for e in s["events"]] == [e[4] for e in EXPECTED]


@pytest.mark.parametrize("spec", [
    "src/pkg/main.py:start",  # no PARAM
    "src/pkg/mian.py:start:cfg",
    "src/pkg/main.py:strat:cfg",
    "src/pkg/main.py:start:cgf",
])
def test_mistyped_spec_is_one_line_and_exit_2(root: Path, spec: str) -> None:
    got = run("--root", str(root), spec)
    assert got.returncode == 2
    assert got.stdout == ""
    assert len(got.stderr.splitlines()) == 1
    assert got.stderr.startswith("param_walk: error: ")
