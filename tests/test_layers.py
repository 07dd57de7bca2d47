"""The package's layers, read from its code: no import circle anywhere in ``src/esdrl``, no
recipe of ``esdrl.experiments`` that imports another, and the registry asked instead of
controller names.

The import graph is built with :mod:`ast` from every ``import`` and ``from ... import``
in every module, at module level, inside functions and under ``if TYPE_CHECKING:`` alike
(a type-only import is a dependency of the design too). An import names the module it
imports: ``from a.b import c`` is an arrow to ``a.b.c`` when that is a module, else to
``a.b``. The ``__init__`` Python runs before a submodule is not an arrow: a package's
``__init__`` only hands names on (a *face*), which :func:`test_package_faces_only_hand_names_on`
checks.

``python tests/test_layers.py`` prints the graph floor by floor (a module stands above
everything it imports).
"""

from __future__ import annotations

import ast
import itertools
import pathlib
from collections.abc import Iterator

SRC = pathlib.Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "esdrl"
#: The recipes of esdrl.experiments: each hands the runner jobs and reads records back.
RECIPES = ("esdrl.experiments.reproduce", "esdrl.experiments.atlas", "esdrl.experiments.sweep")
#: Exactly this many comparisons with a controller-name string are left in experiments/
#: (sweep/spaces.py's two of ``"es-rescue"``): a new one fails, and so does one removed
#: (then lower the number).
NAME_COMPARISONS = 2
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


if __name__ == "__main__":
    g = import_graph()
    for name, fl in sorted(floors(g).items(), key=lambda kv: (-kv[1], kv[0])):
        print(f"floor {fl:2d}  {name}  ->  {', '.join(sorted(g[name])) or '-'}")
    print(f"{len(g)} modules, {sum(len(v) for v in g.values())} arrows, circles: {cycles(g)}")
