"""The package's layers, read from its code: no import circle anywhere in ``src/esdrl``, no
import running up the layers (:data:`LAYERS`), no recipe of ``esdrl.experiments`` that
imports another, the registry asked instead of controller names, and no module name used for
two concepts (:data:`SHARED_BASENAMES`).

The import graph is built with :mod:`ast` from every ``import`` and ``from ... import``
in every module, at module level, inside functions and under ``if TYPE_CHECKING:`` alike
(a type-only import is a dependency of the design too). An import names the module it
imports: ``from a.b import c`` is an arrow to ``a.b.c`` when that is a module, else to
``a.b``. The ``__init__`` Python runs before a submodule is not an arrow: a package's
``__init__`` only hands names on (a *face*), which :func:`test_package_faces_only_hand_names_on`
checks.

``python tests/test_layers.py`` prints the graph floor by floor (a module stands above
everything it imports), with each module's layer.
"""

from __future__ import annotations

import ast
import itertools
import pathlib
from collections.abc import Callable, Iterator

SRC = pathlib.Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "esdrl"
#: The recipes of esdrl.experiments: each hands the runner jobs and reads records back.
RECIPES = ("esdrl.experiments.reproduce", "esdrl.experiments.atlas", "esdrl.experiments.sweep")
#: Exactly this many comparisons with a controller-name string are left in experiments/
#: (sweep/spaces.py's two of ``"es-rescue"``): a new one fails, and so does one removed
#: (then lower the number).
NAME_COMPARISONS = 2
#: The package's layers, bottom to top, as the import graph stands (``python
#: tests/test_layers.py``): a module imports only from its own layer and the ones below
#: it, a type-only import included. Every module of the package is in exactly one layer.
LAYERS: tuple[frozenset[str], ...] = (
    frozenset({"esdrl.storage", "esdrl.es", "esdrl.stats", "esdrl._lazy", "esdrl.plugins"}),
    frozenset({"esdrl.envs", "esdrl.control"}),
    frozenset({"esdrl.rl"}),
    frozenset({"esdrl.experiments"}),
    frozenset({"esdrl.cli"}),
)
#: The top face, ``esdrl/__init__.py``, the one exception: it is in no layer. It imports
#: what it imports today (the envs, which ``import esdrl`` registers) and nothing more, and
#: whoever imports it (for ``__version__``) imports the envs with it, so it counts as the
#: envs' layer to them.
FACE, FACE_IMPORTS = "esdrl", frozenset({"esdrl.envs"})
FACE_LAYER = next(i for i, layer in enumerate(LAYERS) if "esdrl.envs" in layer)
#: Module basenames that occur more than once under src/esdrl, each naming one concept
#: wherever it occurs: basename -> (the concept, the packages that have such a module; None:
#: every package). Any other repeated basename fails, and so does an entry whose places
#: changed or whose name occurs once now.
SHARED_BASENAMES: dict[str, tuple[str, frozenset[str] | None]] = {
    "__init__": ("a package's face, which hands on the names of its modules", None),
    "run": ("a recipe's runner: what its command does, from config to written outputs",
            frozenset({"esdrl.experiments.atlas", "esdrl.experiments.reproduce",
                       "esdrl.experiments.sweep"})),
    "claims": ("what a recipe's write-up states, computed from the records before rendering",
               frozenset({"esdrl.experiments.atlas", "esdrl.experiments.reproduce"})),
    "figures": ("a recipe's figures, drawn from its findings",
                frozenset({"esdrl.experiments.atlas", "esdrl.experiments.reproduce"})),
    "config": ("what one run is: its config dataclass, validated at construction "
               "(TrainConfig, ReproduceConfig)",
               frozenset({"esdrl.rl", "esdrl.experiments.reproduce"})),
}
#: Circles known and being removed elsewhere, each as the set of its modules (none left:
#: the last, rl/collector <-> rl/train, went when episode_seed and the streams moved to
#: rl/seeding.py). A circle listed here that is gone fails the test too.
KNOWN_CIRCLES: set[frozenset[str]] = set()
#: Public names defined in two modules, known and being renamed elsewhere (none left: the
#: collector's ``rollout`` is ``run_episodes`` now). A name listed here that is defined
#: once fails the test too.
KNOWN_TWINS: set[str] = set()


def _module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, pathlib.Path]:
    return {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _imports(name: str, path: pathlib.Path, known: set[str]) -> Iterator[tuple[str, int]]:
    """(imported esdrl module, line) for every import in ``path``."""
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                target = alias.name
                while target and target not in known:  # a.b.C -> a.b
                    target = target.rpartition(".")[0]
                if target:
                    yield target, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from . import x, from ..a import y
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for alias in node.names:
                sub = f"{mod}.{alias.name}"
                if sub in known:
                    yield sub, node.lineno
                elif mod in known:
                    yield mod, node.lineno


def import_graph() -> dict[str, dict[str, int]]:
    """module -> {imported module: first line}, esdrl modules only, no self-arrows."""
    mods = _modules()
    known = set(mods)
    graph: dict[str, dict[str, int]] = {m: {} for m in mods}
    for name, path in mods.items():
        for target, line in _imports(name, path, known):
            if target != name:
                graph[name].setdefault(target, line)
    return graph


def cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each as a
    closed path through the component (first module repeated at the end)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(_path_through(graph, set(comp)))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _path_through(graph: dict[str, dict[str, int]], comp: set[str]) -> list[str]:
    """A shortest closed path from the component's first module back to itself (BFS)."""
    start = min(comp)
    prev: dict[str, str] = {}
    queue = [start]
    for v in queue:
        for w in sorted(graph[v]):
            if w == start:
                path = [v]
                while path[-1] != start:
                    path.append(prev[path[-1]])
                return [*reversed(path), start]
            if w in comp and w not in prev:
                prev[w] = v
                queue.append(w)
    return sorted(comp)  # not reached: every module of a component lies on a circle


def _recipe(module: str) -> str | None:
    return next((r for r in RECIPES if module == r or module.startswith(r + ".")), None)


def floors(graph: dict[str, dict[str, int]]) -> dict[str, int]:
    """Floor 1 imports nothing of esdrl; every other module stands one above the highest
    module it imports (an arrow that closes a circle is not counted)."""
    out: dict[str, int] = {}
    visiting: set[str] = set()

    def floor(v: str) -> int:
        if v not in out:
            visiting.add(v)
            out[v] = 1 + max((floor(w) for w in graph[v] if w not in visiting), default=0)
            visiting.discard(v)
        return out[v]

    for v in sorted(graph):
        floor(v)
    return out


def test_the_import_graph_of_esdrl_has_no_circle() -> None:
    graph = import_graph()
    assert len(graph) > 50 and graph["esdrl.experiments.runner"]  # it read the package
    found = cycles(graph)
    new = [c for c in found if frozenset(c) not in KNOWN_CIRCLES]
    assert not new, "import circles: " + "; ".join(
        " -> ".join(f"{a} (line {graph[a][b]})" for a, b in itertools.pairwise(c))
        + f" -> {c[-1]}" for c in new)
    gone = KNOWN_CIRCLES - {frozenset(c) for c in found}
    assert not gone, f"{sorted(map(sorted, gone))} no longer a circle: delete it from KNOWN_CIRCLES"


def test_the_cycle_finder_finds_a_circle_and_names_it() -> None:
    """The oracle for the test above: a graph with a known circle is caught."""
    g = {"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3, "d": 4}, "d": {}}
    assert cycles(g) == [["a", "b", "c", "a"]]
    assert cycles({"a": {"b": 1}, "b": {}}) == []
    assert floors({"a": {"b": 1}, "b": {"c": 1}, "c": {}}) == {"a": 3, "b": 2, "c": 1}


def test_no_recipe_imports_another() -> None:
    graph = import_graph()
    crossing = [f"{m} imports {t} (line {line})" for m, ts in graph.items()
                for t, line in ts.items()
                if _recipe(m) and _recipe(t) and _recipe(m) != _recipe(t)]
    assert all(any(_recipe(m) == r for m in graph) for r in RECIPES)  # each recipe exists
    assert not crossing, "; ".join(crossing)


def test_the_shared_layer_imports_no_recipe() -> None:
    """Below the recipes nothing of experiments reaches up into one (commands, the CLI's
    wiring, and the package faces that hand the recipes' names on are above them)."""
    graph = import_graph()
    above = {"esdrl.experiments", "esdrl.cli.recipes", "esdrl.cli"}
    up = [f"{m} imports {t} (line {line})" for m, ts in graph.items() for t, line in ts.items()
          if _recipe(t) and not _recipe(m) and m not in above]
    assert not up, "; ".join(up)


def test_package_faces_only_hand_names_on() -> None:
    """An ``__init__`` of experiments defines nothing (no function, no class): importing a
    submodule runs it, so it only hands the names of its submodules on."""
    for init in sorted((PKG / "experiments").rglob("__init__.py")):
        tree = ast.parse(init.read_text())
        defs = [n.name for n in tree.body if isinstance(n, ast.FunctionDef | ast.ClassDef)]
        assert not defs, f"{init.relative_to(SRC)} defines {defs}"


def test_no_class_or_public_function_is_defined_in_two_modules() -> None:
    where: dict[str, list[str]] = {}
    for name, path in _modules().items():
        for node in ast.parse(path.read_text()).body:
            if (isinstance(node, ast.FunctionDef | ast.ClassDef)
                    and not node.name.startswith("_")):
                where.setdefault(node.name, []).append(name)
    twins = {n: ms for n, ms in where.items() if len(ms) > 1}
    assert set(twins) <= KNOWN_TWINS, {n: ms for n, ms in twins.items() if n not in KNOWN_TWINS}
    gone = KNOWN_TWINS - set(twins)
    assert not gone, f"{sorted(gone)} is defined once now: delete it from KNOWN_TWINS"


def _names() -> set[str]:
    import esdrl.control

    return set(esdrl.control.CONTROLLERS)


def name_comparisons(root: pathlib.Path, names: set[str]) -> list[str]:
    """Every comparison (``==``, ``!=``, ``in``, ``not in``, ``startswith``) of a
    controller-name string literal in the modules under ``root``."""
    def literals(n: ast.AST) -> list[str]:
        if isinstance(n, ast.Constant) and isinstance(n.value, str):
            return [n.value]
        if isinstance(n, ast.Tuple | ast.List | ast.Set):
            return [s for e in n.elts for s in literals(e)]
        return []

    out = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Compare) and any(
                    isinstance(op, ast.Eq | ast.NotEq | ast.In | ast.NotIn) for op in node.ops):
                sides = [node.left, *node.comparators]
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                  and node.func.attr in ("startswith", "endswith")):
                sides = list(node.args)
            else:
                continue
            if any(s in names for side in sides for s in literals(side)):
                out.append(f"{path.relative_to(root)}:{node.lineno}: {ast.unparse(node)}")
    return out


def test_experiments_ask_the_registry_instead_of_comparing_controller_names() -> None:
    found = name_comparisons(PKG / "experiments", _names())
    assert len(found) == NAME_COMPARISONS, (
        f"{len(found)} comparisons, NAME_COMPARISONS is {NAME_COMPARISONS} (ask the registry "
        "instead; one removed: lower the number):\n" + "\n".join(found))


def test_the_name_comparison_counter_sees_every_form(tmp_path: pathlib.Path) -> None:
    (tmp_path / "m.py").write_text(
        'a = c == "rl"\nb = "es" != c\nd = c in ("es-drl", x)\ne = c.startswith("es-drl")\n'
        'f = c == "mars"\ng = {"rl": 1}\nh = c not in {"es-goal"}\n')
    found = name_comparisons(tmp_path, _names())
    assert [f.split(":")[1] for f in found] == ["1", "2", "3", "4", "7"]


# -- layers ---------------------------------------------------------------------------------
def layer_of(module: str) -> int | None:
    """The index in :data:`LAYERS` of the layer ``module`` is in (the face: the envs'); None
    where it is in none, or in more than one."""
    if module == FACE:
        return FACE_LAYER
    hits = [i for i, layer in enumerate(LAYERS) for top in layer
            if module == top or module.startswith(top + ".")]
    return hits[0] if len(hits) == 1 else None


def upward(graph: dict[str, dict[str, int]], layer: Callable[[str], int | None]) -> list[str]:
    """Every arrow from a module to one in a higher layer, as ``a (layer) imports b (layer)
    (line n)``; arrows out of the face are checked apart (the face imports what it did)."""
    return [f"{m} (layer {layer(m)}) imports {t} (layer {layer(t)}, line {line})"
            for m, ts in sorted(graph.items()) if m != FACE for t, line in sorted(ts.items())
            if (layer(m) or 0) < (layer(t) or 0)]


def test_every_module_is_in_one_layer() -> None:
    graph = import_graph()
    unplaced = sorted(m for m in graph if layer_of(m) is None)
    assert not unplaced, f"in no layer of LAYERS, or in two: {unplaced}"
    assert all(any(m == top or m.startswith(top + ".") for m in graph)
               for layer in LAYERS for top in layer)  # every listed package exists


def test_no_import_runs_up_the_layers() -> None:
    up = upward(import_graph(), layer_of)
    assert not up, "imports up the layers (LAYERS):\n" + "\n".join(up)


def test_the_face_imports_what_it_did() -> None:
    """The exception, kept as it is: ``esdrl/__init__.py`` imports the envs and nothing else."""
    assert set(import_graph()[FACE]) == FACE_IMPORTS


def test_the_layer_check_catches_an_arrow_up() -> None:
    """The oracle for the test above: an arrow up is caught, in a module's body or under
    ``if TYPE_CHECKING:`` (a type-only import counts), and arrows down or within a layer are
    not."""
    layer = {"low": 0, "low2": 0, "high": 1}.get
    g = {"low": {"low2": 1, "high": 7}, "low2": {}, "high": {"low": 2}}
    assert upward(g, layer) == ["low (layer 0) imports high (layer 1, line 7)"]
    assert upward({"low": {"low2": 1}, "low2": {}, "high": {"low": 2}}, layer) == []


def test_the_import_reader_sees_type_only_and_function_level_imports(
    tmp_path: pathlib.Path,
) -> None:
    path = tmp_path / "m.py"
    path.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import esdrl.rl\n"
                    "def f():\n    from esdrl.cli import app\n")
    known = {"esdrl.rl", "esdrl.cli", "esdrl.cli.app"}
    assert sorted(_imports("esdrl.es", path, known)) == [("esdrl.cli.app", 5), ("esdrl.rl", 3)]


# -- module names ---------------------------------------------------------------------------
def test_no_module_name_is_used_for_two_concepts() -> None:
    where: dict[str, set[str]] = {}
    for name, path in _modules().items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        where.setdefault(path.stem, set()).add(package)
    repeated = {base: places for base, places in where.items() if len(places) > 1}
    unlisted = {base: sorted(places) for base, places in repeated.items()
                if base not in SHARED_BASENAMES}
    assert not unlisted, (f"module names in more than one place: {unlisted}; rename one, or "
                          "add it to SHARED_BASENAMES with the one concept it names in each")
    for base, (concept, places) in SHARED_BASENAMES.items():
        assert base in repeated, f"{base!r} occurs once now: delete it from SHARED_BASENAMES"
        if places is not None:
            assert repeated[base] == places, (
                f"{base!r} ({concept}) is in {sorted(repeated[base])}, SHARED_BASENAMES says "
                f"{sorted(places)}")


if __name__ == "__main__":
    g = import_graph()
    for name, fl in sorted(floors(g).items(), key=lambda kv: (-kv[1], kv[0])):
        print(f"floor {fl:2d}  layer {layer_of(name)}  {name}  ->  "
              f"{', '.join(sorted(g[name])) or '-'}")
    print(f"{len(g)} modules, {sum(len(v) for v in g.values())} arrows, circles: {cycles(g)}")
