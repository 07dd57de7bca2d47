"""A Griffe extension for the docs site: the package's docstrings, written for ``help()``
and Sphinx-style readers, as the Markdown that mkdocstrings renders.

The docstrings are reST-flavoured by design, with Google-style sections (``Args:``,
``Attributes:``, ``Example:``), which mkdocstrings parses itself (``docstring_style:
google`` in mkdocs.yml). Read as Markdown, the rest would show raw or lose characters, so
once the package is loaded, before mkdocstrings parses a docstring, this rewrites it:

* a role of the Python domain (``:func:``, ``:class:``, ``:mod:``, ``:data:``, ``:meth:``,
  ``:attr:``, ...) becomes a cross-reference to the object's API entry where its name
  resolves in the package (looked up from the docstring's scope, as Python would), else
  the name as code; ``~`` keeps the name's last part, as in Sphinx. Any other role
  (``:math:``, ...) becomes its text as code, the way the docstrings write formulas;
* a simple table (columns marked by rules of ``=``) becomes a Markdown table;
* a paragraph ending in ``::`` loses one ``:`` and its indented block becomes a code block,
  and so do ``>>>`` lines with their output (a ``pycon`` block);
* a list's continuation lines are indented as Markdown needs (4 columns, not 2);
* a ``*`` between two words or brackets, a product in a formula (``dt*sqrt(alpha*w)``),
  stays a ``*`` instead of opening an emphasis;
* the ``#:`` comment lines right above a constant become its docstring.

Code (inline code, fenced and literal blocks, doctests) is left as written. Named in
mkdocs.yml; used only by the site build (``make docs``, ``tests/test_docs.py``).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from contextlib import suppress
from functools import partial
from pathlib import Path
from typing import Any

import griffe

#: The Python-domain roles: their target is an object name. Any other role keeps its text.
OBJECT_ROLES = frozenset({"attr", "class", "const", "data", "exc", "func", "meth", "mod",
                          "obj", "type"})

_ROLE = re.compile(r":(?:py:)?([a-z]+):`([^`]+)`")
_TITLED = re.compile(r"^(.*?)\s*<([^<>]+)>$")  # :role:`title <target>`
_CODE_OR_REF = re.compile(r"(``.+?``|`[^`\n]+`|<autoref [^>]*>.*?</autoref>)", re.S)
# A `*` between two word characters (or a closing and an opening bracket) is
# multiplication, never the start or end of an emphasis (``*word*,`` keeps its emphasis).
_TIMES = re.compile(r"(?<=[\w)\]])\*(?=[\w(\[])")
_RULE = re.compile(r"^ *=+( +=+)+ *$")
_BULLET = re.compile(r"^( *)([*+-]|\d+[.)]) +\S")
_SECTION = re.compile(r"^ *(Args|Arguments|Attributes|Examples?|Keyword Args|Notes?|Other "
                      r"Parameters|Parameters|Raises|Receives|Returns|Warns|Warnings?|"
                      r"Yields):\s*$")

Resolver = Callable[[str], "str | None"]


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def role_to_markdown(role: str, text: str, resolve: Resolver) -> str:
    """One role as Markdown: an optional autorefs cross-reference (linked where the object
    has an entry on the site, code otherwise) or a code span."""
    titled = _TITLED.match(text)
    title, target = (titled.group(1), titled.group(2)) if titled else (text, text)
    if role not in OBJECT_ROLES:
        return f"``{title}``"
    if not titled and target.startswith("~"):
        target = target[1:]
        title = target.rsplit(".", 1)[-1]
    path = resolve(target.removesuffix("()"))
    if path is None:
        return f"``{title}``"
    return f'<autoref identifier="{path}" optional><code>{title}</code></autoref>'


def prose_to_markdown(text: str, resolve: Resolver) -> str:
    """Roles replaced and multiplication signs escaped, code spans left as written."""
    text = _ROLE.sub(lambda m: role_to_markdown(m.group(1), m.group(2), resolve), text)
    parts = _CODE_OR_REF.split(text)
    for k in range(0, len(parts), 2):  # the even parts are outside code
        parts[k] = _TIMES.sub(r"\*", parts[k])
    return "".join(parts)


def _cell(text: str, resolve: Resolver) -> str:
    """A table cell's Markdown: prose, with its ``|`` escaped outside code spans."""
    parts = _CODE_OR_REF.split(prose_to_markdown(text, resolve))
    return "".join(p if k % 2 else p.replace("|", r"\|") for k, p in enumerate(parts))


def _table_end(lines: list[str], start: int) -> list[int] | None:
    """The rule lines of the simple table whose top rule is ``lines[start]`` (two or
    three), or ``None`` where no table starts there."""
    rules = [start]
    for j in range(start + 1, len(lines)):
        if not lines[j].strip():
            return None
        if _RULE.match(lines[j]):
            rules.append(j)
            if j + 1 == len(lines) or not lines[j + 1].strip():
                return rules if len(rules) <= 3 else None
    return None


def table_to_markdown(lines: list[str], resolve: Resolver) -> list[str]:
    """A reST simple table (its rule lines included) as Markdown table lines.

    Columns are where the top rule's ``=`` runs start; the last column takes the rest of
    the line. A row whose first cell is empty continues the row above it, a row whose text
    crosses a gap between columns (a group's title) is one cell; without a header (two
    rules only) the Markdown table gets an empty one."""
    top = lines[0]
    pad = " " * _indent(top)
    starts = [m.start() for m in re.finditer(r"=+", top)]
    ends = [m.end() for m in re.finditer(r"=+", top)]
    rules = [k for k, line in enumerate(lines) if _RULE.match(line)]
    head_end = rules[1] if len(rules) == 3 else 0

    def cells(line: str) -> list[str]:
        if any(line[a:b].strip() for a, b in zip(ends, starts[1:], strict=False)):
            return [line.strip()] + [""] * (len(starts) - 1)  # text across a column gap
        bounds = [*starts[1:], None]
        return [line[a:b].strip() for a, b in zip(starts, bounds, strict=True)]

    def rows(block: list[str]) -> list[list[str]]:
        out: list[list[str]] = []
        for line in block:
            row = cells(line)
            if out and not row[0]:
                out[-1] = [f"{a} {b}".strip() for a, b in zip(out[-1], row, strict=True)]
            else:
                out.append(row)
        return out

    def md(row: list[str]) -> str:
        return f"{pad}| {' | '.join(_cell(c, resolve) for c in row)} |"

    head = rows(lines[1:head_end]) if head_end else [[""] * len(starts)]
    body = rows(lines[head_end + 1 : rules[-1]])
    out = [md(r) for r in head]
    out.append(pad + "|" + "---|" * len(starts))
    out.extend(md(r) for r in body)
    return out


def lists_to_markdown(lines: list[str]) -> list[str]:
    """Bullet and numbered lists laid out for Markdown: what continues an item (its wrapped
    lines, paragraphs, blocks, nested lists) indented to 4 columns past its marker, as
    Python-Markdown needs, where reST needs only the marker's width; a blank line before
    a list that follows a paragraph, and before an item that follows a paragraph of the
    item above it."""
    out: list[str] = []
    items: list[tuple[int, int]] = []  # open items: the marker's column, the added indent
    tight = True  # no blank line since the last marker
    for line in lines:
        if not line.strip():
            out.append(line)
            tight = False
            continue
        col = _indent(line)
        while items and col <= items[-1][0]:
            items.pop()
        shift = sum(extra for _, extra in items)
        if bullet := _BULLET.match(line):
            if out and out[-1].strip() and not (items and tight) and not (
                    _BULLET.match(out[-1]) and _indent(out[-1]) == col + shift):
                out.append("")
            items.append((col, max(0, 4 - len(bullet.group(2)) - 1)))
            tight = True
        out.append(" " * shift + line)
    return out


def _context(line: str) -> int:
    """The column a block that follows ``line`` belongs at: inside a Google-style section
    or a list item, 4 past it; else the line's own."""
    if _SECTION.match(line) or _BULLET.match(line):
        return _indent(line) + 4
    return _indent(line)


def to_markdown(text: str, resolve: Resolver) -> str:
    """A docstring's text as Markdown (see the module docstring)."""
    lines = lists_to_markdown(text.splitlines())
    out: list[str] = []
    prose: list[str] = []
    context = 0  # the column of the text the next block belongs to

    def flush() -> None:
        if prose:
            out.extend(prose_to_markdown("\n".join(prose), resolve).split("\n"))
            prose.clear()

    def code(block: list[str], lang: str) -> None:
        flush()
        first = min(_indent(x) for x in block if x.strip())
        pad = " " * min(context, first)
        if out and out[-1].strip() and not _SECTION.match(out[-1]):
            out.append("")
        out.extend([f"{pad}```{lang}", *(pad + x[first:] for x in block), f"{pad}```", ""])

    i = 0
    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        if stripped.startswith("```"):  # a fence already: copied to its end
            j = next((k for k in range(i + 1, len(lines))
                      if lines[k].strip().startswith("```")), len(lines) - 1)
            flush()
            out.extend(lines[i : j + 1])
            i = j + 1
        elif stripped.startswith(">>>"):  # a doctest, up to the next blank line
            j = next((k for k in range(i, len(lines)) if not lines[k].strip()), len(lines))
            code(lines[i:j], "pycon")
            i = j
        elif _RULE.match(line) and (rules := _table_end(lines, i)):
            flush()
            if out and out[-1].strip():
                out.append("")
            out.extend(table_to_markdown(lines[i : rules[-1] + 1], resolve))
            i = rules[-1] + 1
        elif stripped.endswith("::") and not stripped.startswith(".."):
            j = i + 1
            while j < len(lines) and not lines[j].strip():
                j += 1
            k = j
            while k < len(lines) and (not lines[k].strip() or _indent(lines[k]) > _indent(line)):
                k += 1
            while k > j and not lines[k - 1].strip():
                k -= 1
            head = line.rstrip()[:-2]
            if head.strip():
                prose.append(head if head[-1].isspace() else head + ":")
            context = _context(line)
            if k > j:  # the literal block
                code(lines[j:k], "text")
                i = k
            else:
                i += 1
        else:
            prose.append(line)
            if stripped:
                context = _context(line)
            i += 1
    flush()
    return "\n".join(out)


def comment_docstring(attr: griffe.Attribute, source: list[str]) -> str | None:
    """The ``#:`` comment lines right above an attribute's assignment, as its docstring."""
    if attr.lineno is None:
        return None
    found: list[str] = []
    k = attr.lineno - 2  # the line above, 0-based
    while k >= 0 and source[k].lstrip().startswith("#:"):
        found.append(source[k].lstrip()[2:].strip())
        k -= 1
    return "\n".join(reversed(found)) or None


def _objects(obj: griffe.Object) -> Iterator[griffe.Object]:
    """``obj`` and every object defined in it (not the names it imports)."""
    yield obj
    for member in obj.members.values():
        if isinstance(member, griffe.Object):
            yield from _objects(member)


class ReSTDocstrings(griffe.Extension):
    """Rewrites every docstring of the loaded package as Markdown (see the module
    docstring), and gives constants documented by ``#:`` comments their docstring."""

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader,
                   **kwargs: Any) -> None:
        objects = list(_objects(pkg))
        by_path = {o.path: o for o in objects}
        for obj in objects:
            if (isinstance(obj, griffe.Attribute) and obj.docstring is None
                    and isinstance(obj.filepath, Path)):
                if doc := comment_docstring(obj, loader.lines_collection[obj.filepath]):
                    obj.docstring = griffe.Docstring(doc, lineno=obj.lineno, parent=obj)
        for obj in objects:
            if obj.docstring is not None:
                resolve = partial(_resolve, obj, pkg=pkg, by_path=by_path)
                obj.docstring.value = to_markdown(obj.docstring.value, resolve)


def _resolve(scope: griffe.Object, name: str, *, pkg: griffe.Module,
             by_path: dict[str, griffe.Object]) -> str | None:
    """The full path of the package object ``name`` means in ``scope``'s docstring, or
    ``None`` (not the package's, or not found). ``name`` is looked up as Python would from
    there (its first part: members, inherited ones included, imports, enclosing scopes),
    then as a full path, then (as Sphinx does for a leading ``.``) as the end of exactly
    one object's path."""
    first, _, rest = name.lstrip(".").partition(".")
    candidates = [name]
    with suppress(griffe.NameResolutionError, ValueError):
        candidates.insert(0, scope.resolve(first) + (f".{rest}" if rest else ""))
    for obj in _scopes(scope):
        if isinstance(obj, griffe.Class) and first in obj.all_members:
            candidates.insert(0, obj.all_members[first].path + (f".{rest}" if rest else ""))
            break
    for path in candidates:
        if path != pkg.path and not path.startswith(pkg.path + "."):
            continue
        try:
            found = pkg.modules_collection[path]
            target = found.final_target if found.is_alias else found
        except (KeyError, griffe.AliasResolutionError, griffe.CyclicAliasError):
            continue
        return str(target.path)
    ends = [p for p in by_path if p.endswith("." + name.lstrip("."))]
    return ends[0] if len(ends) == 1 else None


def _scopes(obj: griffe.Object | None) -> Iterator[griffe.Object]:
    """``obj`` and the objects it is defined in, innermost first."""
    while obj is not None:
        yield obj
        obj = obj.parent
