"""The suite's own check (tests/conftest.py): a session that leaves anything in its
``TMPDIR`` or new entries in the home folder fails, naming them, and removes its private
temporary folder, so that a run leaves /tmp and the home folder as it found them.

Checked on an inner session with this conftest (``--basetemp`` and ``HOME`` in this test's
own folder, so that nothing of it lands anywhere else)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

_TESTS = '''
import tempfile
from pathlib import Path


def test_writes_into_its_tmp_path(tmp_path):
    (tmp_path / "fine.txt").write_text("kept by pytest, as every tmp_path")


def test_leaves_a_temporary_folder():
    tempfile.mkdtemp(prefix="left-behind-")


def test_leaves_a_file_in_the_home_folder():
    (Path.home() / ".left-in-home").write_text("x")
'''


def _session(tmp_path: Path, *select: str) -> subprocess.CompletedProcess[str]:
    tmp_path.mkdir()
    shutil.copy(HERE / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "test_inner.py").write_text(_TESTS)
    (tmp_path / "home").mkdir()
    env = {**os.environ, "HOME": str(tmp_path / "home")}
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:xdist", "-p", "no:cacheprovider",
         "--basetemp", str(tmp_path / "basetemp"), "test_inner.py", *select],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)


def test_a_session_that_leaves_files_outside_its_temporary_folders_fails_naming_them(
    tmp_path: Path,
) -> None:
    temp = Path(tempfile.gettempdir())
    before = set(temp.glob("esdrl-t*"))
    r = _session(tmp_path / "dirty")
    assert r.returncode == 1 and "3 passed" in r.stdout, r.stdout + r.stderr
    litter = [line for line in r.stdout.splitlines() if line.startswith("LITTER")]
    assert len(litter) == 2, r.stdout
    assert "in $TMPDIR: left-behind-" in litter[0]
    assert litter[1].endswith(f"in the home folder {tmp_path / 'dirty' / 'home'}: "
                              ".left-in-home")
    # the inner session's private folder (and the litter in it) is gone
    assert set(temp.glob("esdrl-t*")) == before

    clean = _session(tmp_path / "clean", "-k", "tmp_path")
    assert clean.returncode == 0 and "LITTER" not in clean.stdout, clean.stdout
