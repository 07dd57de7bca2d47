"""Follow one parameter of one function through the source; count the files it visits.

Usage: ``python tests/param_walk.py [--root DIR] FILE:FUNCTION:PARAM [--stops N] [--verbose]
[--json]``, e.g. ``python tests/param_walk.py src/esdrl/cli.py:_cmd_train:args``; FILE relative
to ROOT (default: this repository), FUNCTION maybe ``Class.method``. Only the standard library;
the source is parsed (``ast``), never imported. Semantics, simple and deterministic:

* Index: the top-level functions, classes and methods of the modules under ROOT/src; nested
  defs, lambdas, comprehensions belong to the parent. Walk: from FUNCTION with {PARAM}
  tracked, through the body once in evaluation order (arguments before their call, a value
  before its targets). An assignment (plain, annotated, augmented, walrus, for/with/
  comprehension target, unpacking) whose value is a part of a tracked name (the name, an
  attribute or item of it, ``getattr``/``replace`` of it, a branch or tuple holding one)
  tracks its bare-name targets ("parts of me"); what a call computes from me is a new
  value, not me. Nothing is ever untracked.
* Calls: followed when an argument mentions a tracked name, or for ``P.m(...)`` with P
  tracked. The callee resolves statically to a def of the module, or through ``from X import
  Y [as Z]`` (relative, in the function, re-exports followed to the defining module),
  ``mod.f``, a class (its or a src base's ``__init__``; else a dataclass's ``__post_init__``
  with ``self`` tracked; else a stop at the class), ``self.m``/``cls.m`` (src bases too) and
  ``P.m`` where P's annotation in the signature names a class in src. Anything else is "lost
  sight of", listed with file:line; calls of the function's nested defs are skipped.
* Arguments map by position, keyword, ``*args``/``**kwargs`` (a starred tracked argument
  binds all it could fill); ``P.m(...)`` with P tracked tracks ``self``. Depth first; each
  (function, parameter) pair is walked once: a call bringing no new pair is a revisit.
* Events: one per entry (start, enter, revisit, class stop), at most ``--stops``. A stay is a
  maximal run of events in one file; rooms: distinct files; returns: stays in a file left
  before (stays = rooms + returns). Output: per stay ``function(parameters -> aliases)``
  (``*`` revisit, ``[C]`` class stop), the lost calls, then ``stays S; rooms R; returns T``.
* Not modelled: attribute stores (``self.x = cfg``), decorators, ``super()``, methods of
  values whose class is not annotated (``t = Trainer(cfg); t.run()``).
"""

from __future__ import annotations

import argparse
import ast
import itertools
import json
import sys
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path

Fn = ast.FunctionDef | ast.AsyncFunctionDef
DEFS = (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)
Ref = tuple[str, str]  # (module, qualname in it); qualname "" is the module itself
SOURCE = {ast.Assign: "value", ast.AnnAssign: "value", ast.AugAssign: "value",
          ast.NamedExpr: "value", ast.For: "iter", ast.AsyncFor: "iter",
          ast.comprehension: "iter", ast.withitem: "context_expr"}  # what binds the targets


class WalkError(Exception):
    """A FILE:FUNCTION:PARAM that names no parameter (one line, exit code 2)."""


@dataclass
class Module:
    name: str
    path: str  # relative to the root
    defs: dict[str, ast.AST] = field(default_factory=dict)  # "f", "C", "C.m"
    imports: dict[str, Ref] = field(default_factory=dict)


@dataclass
class Event:
    file: str
    function: str
    names: list[str]  # the parameters entered with ([] for a class stop)
    aliases: list[str]  # the names taken there
    kind: str  # start | enter | revisit | stop
    site: str  # file:line of the call
    depth: int

    def label(self) -> str:
        mark, aliases = "*" if self.kind == "revisit" else "", " -> " + ", ".join(self.aliases)
        names = f"({', '.join(self.names)}{aliases if self.aliases else ''})"
        return f"{self.function}{names}{mark}" if self.names else f"[{self.function}]{mark}"


@dataclass
class Frame:
    mod: Module
    tracked: set[str]
    scope: dict[str, Ref]  # imports inside the function
    types: dict[str, Ref]  # names whose class in src is known
    inline: set[str]  # nested defs
    event: Event


def _bind_imports(nodes: Iterable[ast.AST], mod: Module) -> dict[str, Ref]:
    out: dict[str, Ref] = {}
    for node in nodes:
        if isinstance(node, ast.Import):
            for a in node.names:
                top = a.name.partition(".")[0]
                out[a.asname or top] = (a.name if a.asname else top, "")
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                is_pkg = mod.path.endswith("__init__.py")
                parts = (mod.name if is_pkg else mod.name.rpartition(".")[0]).split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
            out.update({a.asname or a.name: (base, a.name) for a in node.names if a.name != "*"})
    return out


def _children(node: ast.AST, source: ast.AST | None) -> list[ast.AST]:
    """The children of ``node`` in evaluation order (``source`` first, then the rest)."""
    if isinstance(node, ast.ListComp | ast.SetComp | ast.GeneratorExp | ast.DictComp):
        parts = [node.key, node.value] if isinstance(node, ast.DictComp) else [node.elt]
        return [*node.generators, *parts]
    return ([source] if source else []) + [c for c in ast.iter_child_nodes(node) if c is not source]


def _mentions(node: ast.AST | None, tracked: set[str]) -> bool:
    return any(isinstance(n, ast.Name) and n.id in tracked for n in ast.walk(node or ast.Pass()))


def _is_part(node: ast.AST | None, tracked: set[str]) -> bool:
    """Is ``node`` a tracked value or a part of one (not something computed from it)?"""
    if isinstance(node, ast.Name):
        return node.id in tracked
    if isinstance(node, ast.Attribute | ast.Subscript | ast.Starred):
        return _is_part(node.value, tracked)
    if isinstance(node, ast.Tuple | ast.List):
        return any(_is_part(e, tracked) for e in node.elts)
    if isinstance(node, ast.IfExp):
        return _is_part(node.body, tracked) or _is_part(node.orelse, tracked)
    if isinstance(node, ast.BoolOp):
        return any(_is_part(v, tracked) for v in node.values)
    if isinstance(node, ast.Call) and node.args and ast.unparse(node.func).rpartition(".")[2] in (
            "getattr", "replace", "vars", "iter", "enumerate", "sorted", "list", "tuple"):
        return _is_part(node.args[0], tracked)
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in (
            "items", "values", "get", "replace", "copy"):
        return _is_part(node.func.value, tracked)
    return False


def _decorators(node: ast.AST) -> set[str]:
    return {ast.unparse(d.func if isinstance(d, ast.Call) else d).rpartition(".")[2]
            for d in getattr(node, "decorator_list", [])}


class Index:
    """The modules under ROOT/src and static name resolution between them."""

    def __init__(self, root: Path) -> None:
        self.modules: dict[str, Module] = {}
        self.by_path: dict[str, Module] = {}
        for path in sorted((root / "src").rglob("*.py")):
            parts = list(path.relative_to(root / "src").with_suffix("").parts)
            parts = parts[:-1] if parts[-1] == "__init__" else parts
            try:
                tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            except (SyntaxError, UnicodeDecodeError):
                continue
            mod = Module(".".join(parts), path.relative_to(root).as_posix())
            mod.defs = {n.name: n for n in tree.body if isinstance(n, DEFS)}
            mod.defs.update({f"{c.name}.{m.name}": m for c in tree.body
                             if isinstance(c, ast.ClassDef) for m in c.body if isinstance(m, Fn)})
            inner = {id(n) for d in ast.walk(tree) if isinstance(d, DEFS) for n in ast.walk(d)}
            mod.imports = _bind_imports((n for n in ast.walk(tree) if id(n) not in inner), mod)
            self.modules[mod.name] = self.by_path[mod.path] = mod

    def node(self, ref: Ref) -> ast.AST:
        return self.modules[ref[0]].defs[ref[1]]

    def is_class(self, ref: Ref | None) -> bool:
        return ref is not None and bool(ref[1]) and isinstance(self.node(ref), ast.ClassDef)

    def resolve(self, ref: Ref, seen: frozenset[Ref] = frozenset()) -> Ref | None:
        """Where a binding is defined: a module (qualname "") or a def in src, else None."""
        mod, name = self.modules.get(ref[0]), ref[1]
        if mod is None or ref in seen:
            return None
        if not name or name in mod.defs:
            return ref
        if name in mod.imports:  # before submodules, as Python's attribute lookup does
            return self.resolve(mod.imports[name], seen | {ref})
        return (f"{mod.name}.{name}", "") if f"{mod.name}.{name}" in self.modules else None

    def member(self, cls: Ref, name: str, seen: frozenset[Ref] = frozenset()) -> Ref | None:
        """A method of a class in src, its own or a base class's in src."""
        mod, node = self.modules[cls[0]], self.node(cls)
        if f"{cls[1]}.{name}" in mod.defs:
            return (cls[0], f"{cls[1]}.{name}")
        for ref in (self.lookup(base, mod, {}) for base in getattr(node, "bases", [])):
            if ref and ref not in seen and self.is_class(ref) and (
                    found := self.member(ref, name, seen | {cls})):
                return found
        return None

    def lookup(self, expr: ast.expr, mod: Module, scope: dict[str, Ref]) -> Ref | None:
        """``name`` or ``a.b.c`` through the modules and classes of src."""
        if isinstance(expr, ast.Name):
            return self.resolve(scope.get(expr.id, (mod.name, expr.id)))
        if not isinstance(expr, ast.Attribute) or not (ref := self.lookup(expr.value, mod, scope)):
            return None
        if not ref[1]:  # a module
            return self.resolve((ref[0], expr.attr))
        return self.member(ref, expr.attr) if self.is_class(ref) else None

    def annotation_class(self, ann: ast.expr | None, mod: Module) -> Ref | None:
        """The first class in src of ``X``, ``X | None``, ``Optional[X]``, ``Union[X, Y]``."""
        if isinstance(ann, ast.BinOp):
            return self.annotation_class(ann.left, mod) or self.annotation_class(ann.right, mod)
        if isinstance(ann, ast.Subscript) and ast.unparse(ann.value).endswith(
                ("Optional", "Union")):
            elts = ann.slice.elts if isinstance(ann.slice, ast.Tuple) else [ann.slice]
            return next(filter(None, (self.annotation_class(e, mod) for e in elts)), None)
        ref = self.lookup(ann, mod, {}) if isinstance(ann, ast.Name | ast.Attribute) else None
        return ref if self.is_class(ref) else None


class Walker:
    """The depth-first walk: ``events`` is the trip, ``lost`` the calls not followed."""

    def __init__(self, index: Index, stops: int) -> None:
        self.index, self.stops = index, stops
        self.events: list[Event] = []
        self.lost: list[tuple[str, str]] = []  # (callee, file:line)
        self.entered: set[tuple[Ref, str]] = set()

    def enter(self, ref: Ref, names: list[str], kind: str, site: str, depth: int) -> None:
        if len(self.events) >= self.stops:
            return
        mod, fn = self.index.modules[ref[0]], self.index.node(ref)
        pairs = {(ref, n) for n in names or [""]}  # "": a class the walk stops at
        kind = "revisit" if kind != "start" and pairs <= self.entered else kind
        self.entered |= pairs
        self.events.append(event := Event(mod.path, ref[1], names, [], kind, site, depth))
        if kind == "revisit" or not isinstance(fn, Fn):
            return
        nested = {n.name for n in ast.walk(fn) if isinstance(n, Fn) and n is not fn}
        params = fn.args.posonlyargs + fn.args.args + fn.args.kwonlyargs
        types = {p.arg: t for p in params if (t := self.index.annotation_class(p.annotation, mod))}
        fr = Frame(mod, set(names), _bind_imports(ast.walk(fn), mod), types, nested, event)
        if (cls := ref[1].rpartition(".")[0]) and params and "staticmethod" not in _decorators(fn):
            fr.types[params[0].arg] = (ref[0], cls)  # self or cls
        for stmt in fn.body:
            self.visit(stmt, fr)

    def bind(self, targets: list[ast.AST | None], fr: Frame) -> None:
        new = [n.id for t in targets if t for n in ast.walk(t) if isinstance(n, ast.Name)
               and isinstance(n.ctx, ast.Store) and n.id not in fr.tracked]
        fr.tracked.update(new)
        fr.event.aliases.extend(new)

    def visit(self, node: ast.AST, fr: Frame) -> None:
        """Walk ``node`` in evaluation order, binding aliases and following calls."""
        if len(self.events) >= self.stops:
            return
        source = getattr(node, SOURCE.get(type(node), "-"), None)
        for child in _children(node, source):
            self.visit(child, fr)
            if child is source and _is_part(source, fr.tracked):
                self.bind(getattr(node, "targets", [getattr(node, "target", None)
                                                    or getattr(node, "optional_vars", None)]), fr)
        if isinstance(node, ast.Call):
            self.call(node, fr)

    def call(self, call: ast.Call, fr: Frame) -> None:
        func, args = call.func, [*call.args, *(k.value for k in call.keywords)]
        recv = ast.unparse(func.value) if isinstance(func, ast.Attribute) else None
        via_tracked = recv in fr.tracked
        if (not via_tracked and not any(_mentions(a, fr.tracked) for a in args)) or (
                isinstance(func, ast.Name) and func.id in fr.inline):
            return
        site, depth = f"{fr.mod.path}:{call.lineno}", fr.event.depth + 1
        typ = fr.types.get(recv) if recv else None  # self.m(...), P.m(...) with P annotated
        ref = self.index.member(typ, func.attr) if typ and isinstance(func, ast.Attribute) else (
            self.index.lookup(func, fr.mod, fr.scope))
        bound = typ is not None
        if ref is None or not ref[1]:
            self.lost.append((ast.unparse(func), site))
            return
        node = self.index.node(ref)
        if isinstance(node, ast.ClassDef):  # a constructor: __init__, __post_init__ or stop
            init, post = self.index.member(ref, "__init__"), self.index.member(ref, "__post_init__")
            if init is None:
                is_dc = post is not None and "dataclass" in _decorators(node)
                self.enter(post if post and is_dc else ref, ["self"] if is_dc else [],
                           "enter" if is_dc else "stop", site, depth)
                return
            ref, node, bound, via_tracked = init, self.index.node(init), True, False
        assert isinstance(node, Fn)
        if names := self.map_args(call, node, bound, via_tracked and bound, fr.tracked):
            self.enter(ref, names, "enter", site, depth)
        else:
            self.lost.append((f"{ref[1]} (no parameter takes it)", site))

    @staticmethod
    def map_args(call: ast.Call, fn: Fn, bound: bool, self_tracked: bool,
                 tracked: set[str]) -> list[str]:
        """The parameters of ``fn`` that receive a tracked value in ``call``."""
        a, decs = fn.args, _decorators(fn)
        positional = [p.arg for p in a.posonlyargs + a.args]
        out: list[str] = []
        if positional and ("classmethod" in decs or (bound and "staticmethod" not in decs)):
            first = positional.pop(0)  # self or cls, passed implicitly
            out += [first] if self_tracked and "classmethod" not in decs else []
        star, kwarg = [a.vararg.arg] if a.vararg else [], [a.kwarg.arg] if a.kwarg else []
        for i, arg in enumerate(call.args):
            if _mentions(arg, tracked):
                out += positional[i:] + star if isinstance(arg, ast.Starred) else (
                    positional[i:i + 1] or star)
        by_kw = positional[len(a.posonlyargs):] + [p.arg for p in a.kwonlyargs]
        for kw in (k for k in call.keywords if _mentions(k.value, tracked)):
            out += by_kw[len(call.args):] + kwarg if kw.arg is None else (
                [kw.arg] if kw.arg in by_kw else kwarg)
        return list(dict.fromkeys(out))


def walk(root: Path, spec: str, stops: int = 400) -> Walker:
    """Walk FILE:FUNCTION:PARAM under ``root``; WalkError when it names no parameter."""
    if spec.count(":") != 2 or "" in (parts := spec.split(":")):
        raise WalkError(f"{spec!r}: expected FILE:FUNCTION:PARAM")
    file, function, param = parts
    index = Index(root)
    if (mod := index.by_path.get(Path(file).as_posix())) is None:
        raise WalkError(f"{file}: no such module under {root / 'src'}")
    if not isinstance(fn := mod.defs.get(function), Fn):
        raise WalkError(f"{file}: no function {function!r}")
    if param not in {p.arg for p in ast.walk(fn.args) if isinstance(p, ast.arg)}:
        raise WalkError(f"{file}:{function}: no parameter {param!r}")
    walker = Walker(index, stops)
    walker.enter((mod.name, function), [param], "start", "", 0)
    return walker


def stays(events: list[Event]) -> tuple[list[tuple[str, list[Event]]], dict[str, int]]:
    """The trip as stays (file, its consecutive events), and the counts."""
    trip = [(file, list(evs)) for file, evs in itertools.groupby(events, lambda e: e.file)]
    rooms = len({file for file, _ in trip})
    return trip, {"stays": len(trip), "rooms": rooms, "returns": len(trip) - rooms}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("spec", metavar="FILE:FUNCTION:PARAM")
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parent.parent)
    parser.add_argument("--stops", type=int, default=400, help="most events (default 400)")
    parser.add_argument("--verbose", action="store_true", help="every event and lost call")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    opts = parser.parse_args(argv)
    try:
        walker = walk(opts.root, opts.spec, opts.stops)
    except WalkError as err:
        parser.exit(2, f"param_walk: error: {err}\n")
    trip, summary = stays(walker.events)
    if opts.json:
        stays_json = [{"file": f, "events": [asdict(e) for e in evs]} for f, evs in trip]
        print(json.dumps({**summary, "trip": stays_json, "lost": walker.lost}, indent=1))
        return 0
    for i, (file, evs) in enumerate(trip, 1):
        print(f"{i:3}  {file}: {'  '.join(e.label() for e in evs)}")
        for e in evs if opts.verbose else []:
            print(f"{'':7}{'  ' * e.depth}{e.kind} {e.label()}  {e.site}".rstrip())
    sites = {callee: [s for c, s in walker.lost if c == callee] for callee, _ in walker.lost}
    print(f"lost sight of {len(walker.lost)} calls of {len(sites)} callees:")
    for callee, where in sites.items():
        shown = where if opts.verbose or len(where) < 4 else [*where[:3], f"+{len(where) - 3} more"]
        print(f"     {callee}  {', '.join(shown)}")
    print(f"(stopped after {opts.stops} events)\n" if len(walker.events) >= opts.stops else "",
          "; ".join(f"{k} {v}" for k, v in summary.items()), sep="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
