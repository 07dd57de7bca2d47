"""The one document model of the experiments: a list of :class:`Block`, rendered to Markdown
or HTML.

The report (``report.md`` and ``report.html``) and the atlas (``atlas.md``) are filled as
blocks from numbers and sentences computed before (the recipes' ``claims`` modules); the
renderers only lay them out. A block is a heading (``h1`` to ``h4``), a paragraph (``p``),
a paragraph opening with a bold label (``lead``: ``(label, text)``), a bullet list
(``ul``: the items), a table (``table``: ``(head, rows)``), one image (``img``:
``(src, caption)``) or several on consecutive lines (``imgs``: a list of those).

Not a place where numbers are made or formatted.
"""

from __future__ import annotations

import html
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["KINDS", "Block", "render_html", "render_markdown"]

KINDS = ("h1", "h2", "h3", "h4", "p", "lead", "ul", "table", "img", "imgs")
_HEADINGS = ("h1", "h2", "h3", "h4")


@dataclass(frozen=True)
class Block:
    """One element of a document: heading, paragraph, bullet list, table or image(s).

    ``lead`` is a paragraph that opens with a bold label: ``(label, text)``.
    """

    kind: str
    content: Any

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Block.kind must be one of {KINDS}, got {self.kind!r}")


def render_markdown(blocks: Sequence[Block]) -> str:
    """The blocks as Markdown, each followed by a blank line."""
    lines: list[str] = []
    for b in blocks:
        if b.kind in _HEADINGS:
            lines += ["#" * int(b.kind[1]) + " " + str(b.content), ""]
        elif b.kind == "p":
            lines += [str(b.content), ""]
        elif b.kind == "lead":
            lines += [f"**{b.content[0]}** {b.content[1]}", ""]
        elif b.kind == "ul":
            lines += [f"- {item}" for item in b.content] + [""]
        elif b.kind == "table":
            head, rows = b.content
            lines.append("| " + " | ".join(head) + " |")
            lines.append("|" + "|".join("---" for _ in head) + "|")
            lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
            lines.append("")
        elif b.kind == "img":
            src, cap = b.content
            lines += [f"![{cap}]({src})", ""]
        elif b.kind == "imgs":
            lines += [f"![{cap}]({src})" for src, cap in b.content] + [""]
    return "\n".join(lines)


def _e(s: Any) -> str:
    return html.escape(str(s))


def _figure(src: str, cap: str) -> str:
    return (f"<figure><img src='{_e(src)}' alt='{_e(cap)}'>"
            f"<figcaption>{_e(cap)}</figcaption></figure>")


def _anchors(blocks: Sequence[Block]) -> dict[int, str]:
    """An id per heading below ``h1`` (block index -> id), unique, from its text."""
    out: dict[int, str] = {}
    seen: set[str] = set()
    for i, b in enumerate(blocks):
        if b.kind in ("h2", "h3", "h4"):
            base = re.sub(r"[^a-z0-9]+", "-", str(b.content).lower()).strip("-") or "section"
            slug, k = base, 2
            while slug in seen:
                slug, k = f"{base}-{k}", k + 1
            seen.add(slug)
            out[i] = slug
    return out


def _toc(blocks: Sequence[Block], anchors: dict[int, str]) -> str:
    """The table of contents: every ``h2``, with its ``h3`` nested under it."""
    items: list[str] = []
    open_sub = False
    for i, slug in anchors.items():
        kind = blocks[i].kind
        link = f"<a href='#{slug}'>{_e(blocks[i].content)}</a>"
        if kind == "h2":
            if open_sub:
                items.append("</ul></li>")
                open_sub = False
            elif items:
                items.append("</li>")
            items.append(f"<li>{link}")
        elif kind == "h3":
            if not open_sub:
                items.append("<ul>")
                open_sub = True
            items.append(f"<li>{link}</li>")
    if not items:
        return ""
    items.append("</ul></li>" if open_sub else "</li>")
    return "<nav class='toc'><b>Contents</b><ul>" + "".join(items) + "</ul></nav>"


def render_html(blocks: Sequence[Block], *, title: str = "ES-DRL report") -> str:
    """The blocks as one self-contained HTML page, with a table of contents (every ``h2``
    and ``h3``, linked) after the first ``h1`` (or at the top)."""
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{_e(title)}</title>",
             "<style>body{font-family:sans-serif;max-width:1200px;margin:auto}"
             "table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #aaa;"
             "padding:2px 6px}img{max-width:100%}nav.toc{border:1px solid #ccc;"
             "padding:4px 12px;margin:8px 0;display:inline-block}nav.toc ul{margin:2px 0}"
             "</style></head><body>"]
    anchors = _anchors(blocks)
    toc = _toc(blocks, anchors)
    if toc and not any(b.kind == "h1" for b in blocks):
        parts.append(toc)
    for i, b in enumerate(blocks):
        if b.kind in _HEADINGS:
            ident = f" id='{anchors[i]}'" if i in anchors else ""
            parts.append(f"<{b.kind}{ident}>{_e(b.content)}</{b.kind}>")
            if b.kind == "h1" and toc:
                parts.append(toc)
                toc = ""
        elif b.kind == "p":
            parts.append(f"<p>{_e(b.content)}</p>")
        elif b.kind == "lead":
            parts.append(f"<p><b>{_e(b.content[0])}</b> {_e(b.content[1])}</p>")
        elif b.kind == "ul":
            parts.append("<ul>" + "".join(f"<li>{_e(i)}</li>" for i in b.content) + "</ul>")
        elif b.kind == "table":
            head, rows = b.content
            parts.append("<table><tr>" + "".join(f"<th>{_e(h)}</th>" for h in head) + "</tr>")
            parts += ["<tr>" + "".join(f"<td>{_e(c)}</td>" for c in row) + "</tr>"
                      for row in rows]
            parts.append("</table>")
        elif b.kind == "img":
            parts.append(_figure(*b.content))
        elif b.kind == "imgs":
            parts += [_figure(src, cap) for src, cap in b.content]
    parts.append("</body></html>")
    return "\n".join(parts)
