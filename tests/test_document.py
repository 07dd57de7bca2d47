"""The one document model of the reports (esdrl.experiments.document): the same content as
Markdown and HTML, and the HTML page's table of contents linking every section."""

from __future__ import annotations

import re
from html.parser import HTMLParser

import pytest

from esdrl.experiments.document import Block, render_html


def test_one_document_renders_the_same_content_as_markdown_and_html() -> None:
    import html.parser

    from esdrl.experiments.document import Block, render_html, render_markdown

    blocks = [Block("h1", "Title"), Block("lead", ("Answer.", "a < b & c")),
              Block("ul", ["one", "two"]), Block("h4", "Small"),
              Block("table", (["x", "y"], [["1", "2"]])), Block("img", ("f/a.png", "cap")),
              Block("imgs", [("f/b.png", "b"), ("f/c.png", "c")]), Block("p", "end")]
    md = render_markdown(blocks)
    assert md == ("# Title\n\n**Answer.** a < b & c\n\n- one\n- two\n\n#### Small\n\n"
                  "| x | y |\n|---|---|\n| 1 | 2 |\n\n![cap](f/a.png)\n\n"
                  "![b](f/b.png)\n![c](f/c.png)\n\nend\n")

    class Text(html.parser.HTMLParser):
        def __init__(self) -> None:
            super().__init__()
            self.text: list[str] = []
            self.srcs: list[str] = []
            self.tag = ""

        def handle_data(self, data: str) -> None:
            if data.strip() and self.tag != "style":
                self.text.append(data.strip())

        def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
            self.tag = tag
            self.srcs += [v for k, v in attrs if k == "src" and v]

    page = Text()
    page.feed(render_html(blocks, title="T"))
    assert page.text == ["T", "Title", "Answer.", "a < b & c", "one", "two", "Small", "x", "y",
                         "1", "2", "cap", "b", "c", "end"]
    assert page.srcs == ["f/a.png", "f/b.png", "f/c.png"]
    with pytest.raises(ValueError, match=r"Block\.kind must be one of"):
        Block("h9", "x")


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
