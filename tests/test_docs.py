"""The documentation's examples run as written: every ```python block of the docs site
(``docs/site/``) and of the README, and every ``esdrl ...`` line of their ```bash blocks;
the site builds, every public module has an API page, and no docstring shows raw reST.

A page's Python blocks run in order in one fresh process, in an empty folder outside the
checkout, as for a user who installed the package (esdrl imports; no other file of the
repository is found from there); its command lines are parsed by the real parser
(nothing runs). The processes are forked from one interpreter that has imported the
third-party libraries only (numpy, torch with the optimiser's ``torch._dynamo``, MuJoCo,
Gymnasium, matplotlib, SciPy), never esdrl: a page still has to import everything it
names (its namespace is fresh, and ``import esdrl`` is what registers the esdrl ids), but
it does not pay the 3-5 s of those imports again. :func:`test_the_site_builds` builds the
site as ``make docs`` does (mkdocs, ``--strict``), into a temporary folder, and reads the
built pages for reST that did not become HTML (``docs/griffe_docstrings.py`` converts
the docstrings); mkdocs and its plugins come with the dev extra, so the default run
builds it (10-15 s on 2 shared cores).
"""

from __future__ import annotations

import importlib.util
import os
import re
import select
import shlex
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from esdrl.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
SITE = ROOT / "docs" / "site"
PAGES = sorted([*SITE.rglob("*.md"), ROOT / "README.md"])
_BLOCK = re.compile(r"^( *)```(\w+)[^\n]*\n(.*?)^\1```", re.S | re.M)


def _blocks(page: Path, lang: str) -> list[str]:
    out = []
    for m in _BLOCK.finditer(page.read_text()):
        if m.group(2) == lang:
            indent = len(m.group(1))
            out.append("\n".join(line[indent:] for line in m.group(3).splitlines()))
    return out


def _commands(page: Path) -> list[str]:
    """The ``esdrl`` command lines of a page's bash blocks (continuations joined)."""
    cmds = []
    for block in _blocks(page, "bash"):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.strip()
            if line.startswith(("esdrl ", "RAY_AUTH_MODE=token esdrl ")):
                cmds.append(line.split("esdrl ", 1)[1])
    return cmds


def _name(p: Path) -> str:
    return str(p.relative_to(ROOT))


PY_PAGES = [p for p in PAGES if _blocks(p, "python")]
CMD_PAGES = [p for p in PAGES if _commands(p)]


def test_every_howto_of_the_issue_has_a_page_with_examples() -> None:
    for name in ("policy", "shift-family", "controller", "plugins", "ray", "report"):
        page = SITE / "howto" / f"{name}.md"
        assert _blocks(page, "python") or _commands(page), name


_ZYGOTE = r"""
import os, runpy, sys, traceback
import gymnasium, matplotlib.figure, mujoco, numpy, scipy.stats, torch, torch._dynamo
assert not any(m == "esdrl" or m.startswith("esdrl.") for m in sys.modules)
print("ready", flush=True)
for line in sys.stdin:
    script, log, cwd = line.rstrip("\n").split("\t")
    pid = os.fork()
    if pid == 0:  # the page, as `python script` would run it from cwd
        os.chdir(cwd)
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        sys.argv = [script]
        sys.path[0] = os.path.dirname(script)
        code = 0
        try:
            runpy.run_path(script, run_name="__main__")
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        except BaseException:
            traceback.print_exc()
            code = 1
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    print(os.waitstatus_to_exitcode(status), flush=True)
"""


@pytest.fixture(scope="module")
def zygote(tmp_path_factory: pytest.TempPathFactory) -> Iterator[subprocess.Popen[str]]:
    """The interpreter the pages' processes are forked from (see the module docstring).
    Their temporary files (``tempfile.mkdtemp()``, SB3's logger folders) go to this
    module's temporary folder."""
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "ESDRL_DISABLE_PLUGIN_AUTOLOAD": "1",
           "TMPDIR": str(tmp_path_factory.mktemp("pages-tmp"))}
    proc = subprocess.Popen([sys.executable, "-c", _ZYGOTE], env=env,
                            cwd=tmp_path_factory.mktemp("zygote"),
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    yield proc
    proc.kill()
    proc.wait()


@pytest.mark.parametrize("page", PY_PAGES, ids=_name)
def test_the_python_blocks_of_a_page_run_in_order(page: Path, tmp_path: Path,
                                                  zygote: subprocess.Popen[str]) -> None:
    script = "\n\n".join(_blocks(page, "python"))
    (tmp_path / "page.py").write_text(script)
    log = tmp_path / "page.log"
    cwd = tmp_path / "cwd"  # empty, and outside the checkout
    cwd.mkdir()
    assert not cwd.resolve().is_relative_to(ROOT)
    assert zygote.stdin is not None and zygote.stdout is not None
    zygote.stdin.write(f"{tmp_path / 'page.py'}\t{log}\t{cwd}\n")
    zygote.stdin.flush()
    ready, _, _ = select.select([zygote.stdout], [], [], 900)
    assert ready, f"{_name(page)}: no answer in 900 s"
    code = int(zygote.stdout.readline())
    assert code == 0, f"{_name(page)}:\n{log.read_text()[-3000:]}"


@pytest.mark.parametrize("page", CMD_PAGES, ids=_name)
def test_the_command_lines_of_a_page_parse(page: Path) -> None:
    parser = build_parser()
    for cmd in _commands(page):
        args = shlex.split(cmd, comments=True)
        try:
            parser.parse_args(args)
        except SystemExit as e:  # --help, --version: exit 0 is fine
            assert e.code == 0, f"{_name(page)}: esdrl {cmd}"


def test_the_site_navigation_names_every_page_and_only_existing_ones() -> None:
    nav = re.findall(r":\s*([\w/.-]+\.md)\s*$", (ROOT / "mkdocs.yml").read_text(), re.M)
    assert sorted(nav) == sorted(str(p.relative_to(SITE)) for p in SITE.rglob("*.md"))


def test_the_docstring_converter_writes_markdown() -> None:
    """``docs/griffe_docstrings.py`` on one docstring of each construct (the site test
    below sees only that nothing shows raw, not that rows and links are right)."""
    spec = importlib.util.spec_from_file_location("griffe_docstrings",
                                                  ROOT / "docs" / "griffe_docstrings.py")
    assert spec is not None and spec.loader is not None
    conv = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(conv)
    paths = {"mean_ci": "esdrl.stats.mean_ci",
             "esdrl.control.ESParams": "esdrl.control.es_action.ESParams"}
    text = """Summary with :func:`mean_ci`, :class:`~esdrl.control.ESParams`, :func:`json.loads`
and :math:`a^2`; a bound dt*sqrt(alpha*omega_i), *emphasis* kept.

=======  ==================
name     what
=======  ==================
*a group of rows*
``a|b``  one row, wrapped
         onto two lines
=======  ==================

* an item
  wrapped::

      x <- y
"""
    assert conv.to_markdown(text, paths.get) == """\
Summary with <autoref identifier="esdrl.stats.mean_ci" optional><code>mean_ci</code></autoref>, \
<autoref identifier="esdrl.control.es_action.ESParams" optional><code>ESParams</code></autoref>, \
``json.loads``
and ``a^2``; a bound dt\\*sqrt(alpha\\*omega_i), *emphasis* kept.

| name | what |
|---|---|
| *a group of rows* |  |
| ``a|b`` | one row, wrapped onto two lines |

* an item
    wrapped:

    ```text
    x <- y
    ```
"""


def _public_modules() -> set[str]:
    """Every module of the package whose name has no part starting with ``_``."""
    src = ROOT / "src"
    names = set()
    for path in (src / "esdrl").rglob("*.py"):
        parts = path.relative_to(src).with_suffix("").parts
        parts = parts[:-1] if parts[-1] == "__init__" else parts
        if not any(part.startswith("_") for part in parts):
            names.add(".".join(parts))
    return names


def test_every_public_module_has_an_api_page() -> None:
    documented = set()
    for page in (SITE / "api").glob("*.md"):
        documented.update(re.findall(r"^::: ([\w.]+)\s*$", page.read_text(), re.M))
    modules = _public_modules()
    assert not modules - documented, f"no API page: {sorted(modules - documented)}"
    assert not documented - modules, f"not a public module: {sorted(documented - modules)}"


# What shows wrong where the docs converter did not turn a docstring's reST into HTML (or a
# page's Markdown went wrong): a role (":func:`x`" renders as ":func:<code>x</code>"), a
# simple table's rule, a literal block's "::", a doctest prompt or a list item left in a
# paragraph, and a formula's "*" taken for emphasis ("dt*sqrt(a*w)" as "dt<em>sqrt(a</em>w)").
_RAW_REST = {
    "role": re.compile(r":(?:py:)?[a-z]+:(?:<code>|`)"),
    "table rule": re.compile(r"={3,} +={3,}"),
    "'::'": re.compile(r"::(?:</p>|\s*$)", re.M),
    "doctest prompt": re.compile(r"&gt;&gt;&gt; "),
    "list item": re.compile(r"^[ \t]*[*+-] \S", re.M),
    "'*' as emphasis": re.compile(r"[\w)]<em>|</em>[\w(]"),
}


def _prose(html: str) -> str:
    """A built page's text outside code: ``<pre>`` blocks, scripts and the content of
    ``<code>`` spans cut out."""
    html = re.sub(r"<(pre|script|style)\b.*?</\1>", "", html, flags=re.S)
    return re.sub(r"<code\b[^>]*>.*?</code>", "<code></code>", html, flags=re.S)


def test_the_site_builds(tmp_path: Path) -> None:
    """Not skipped where mkdocs is missing: the dev extra installs it, and a skip here left
    the default run without a site build (``make test`` runs ``.venv/bin/pytest`` with no
    ``mkdocs`` on PATH). ``ESDRL_MKDOCS`` names another mkdocs executable."""
    mkdocs = [os.environ["ESDRL_MKDOCS"]] if os.environ.get("ESDRL_MKDOCS") else [
        sys.executable, "-m", "mkdocs"]
    r = subprocess.run([*mkdocs, "build", "--strict", "--site-dir", str(tmp_path / "site")],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    for page in ("index.html", "howto/controller/index.html", "api/control/index.html"):
        assert (tmp_path / "site" / page).is_file(), page
    api = (tmp_path / "site" / "api" / "control" / "index.html").read_text()
    assert "ControllerSpec" in api and "register" in api
    raw = []
    for page in sorted((tmp_path / "site").rglob("*.html")):
        text = _prose(page.read_text())
        for what, pattern in _RAW_REST.items():
            raw += [f"{page.relative_to(tmp_path / 'site')}: {what} {m.group(0)!r} in "
                    f"{text[max(0, m.start() - 60) : m.end() + 20]!r}"
                    for m in pattern.finditer(text)]
    assert not raw, f"{len(raw)} raw reST on the built site, e.g.\n" + "\n".join(raw[:20])
    # A role links to its object's entry: :func:`mean_ci` in esdrl.stats's docstrings.
    assert ('<a class="autorefs autorefs-internal" href="#esdrl.stats.mean_ci">'
            "<code>mean_ci</code></a>") in (tmp_path / "site/api/esdrl/index.html").read_text()
