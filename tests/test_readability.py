"""What a reader of the reports trips on: the HTML report's table of contents, and the
heatmap's significance marks, readable on dark and light cells."""

from __future__ import annotations

import re
from html.parser import HTMLParser

import matplotlib

from esdrl.experiments.atlas.figures import _mark_color
from esdrl.experiments.document import Block, render_html


class _Ids(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.ids: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.ids += [v for k, v in attrs if k == "id" and v]


def test_the_html_report_links_every_section_from_its_table_of_contents() -> None:
    blocks = [Block("h1", "Report"), Block("p", "x"), Block("h2", "E1"),
              Block("h3", "E1 friction-fixed"), Block("h2", "E1"), Block("h2", "Claims & more")]
    page = render_html(blocks)
    parser = _Ids()
    parser.feed(page)
    toc = page.split("<nav class='toc'>")[1].split("</nav>")[0]
    links = re.findall(r"href='#([^']+)'", toc)
    assert links == ["e1", "e1-friction-fixed", "e1-2", "claims-more"]
    assert sorted(parser.ids) == sorted(links)  # each link lands on one heading
    assert page.index("<h1>") < page.index("<nav class='toc'>") < page.index("<h2 ")


def test_significance_marks_contrast_with_the_cell_they_are_on() -> None:
    """WCAG contrast of the mark against the cell, for cells across the heatmap's colour map
    (the luminance formula of WCAG 2.x is the oracle, not the threshold we chose)."""
    cmap = matplotlib.colormaps["RdBu_r"]

    def lum(rgb: tuple[float, ...]) -> float:
        lin = [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in rgb[:3]]
        return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]

    for x in [i / 20 for i in range(21)]:
        cell = cmap(x)
        mark = (0.0, 0.0, 0.0) if _mark_color(cell) == "k" else (1.0, 1.0, 1.0)
        hi, lo = sorted((lum(cell), lum(mark)), reverse=True)
        assert (hi + 0.05) / (lo + 0.05) >= 3.0, (x, _mark_color(cell))
