"""tests/compare_records.py, the field-by-field comparison of two runs' episode records."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

TOOL = Path(__file__).with_name("compare_records.py")


def _store(folder: Path, recs: list[dict[str, object]]) -> Path:
    folder.mkdir()
    (folder / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    return folder


def _run(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(TOOL), *map(str, args)], capture_output=True,
                          text=True, timeout=60)


def test_equal_but_for_wall_clock_is_equal_and_a_changed_field_is_named(tmp_path: Path) -> None:
    a = _store(tmp_path / "a", [{"key": "k1", "final_d2": 0.1, "wall_s": 1.0, "sha256": "x"},
                                {"key": "k2", "final_d2": 0.2, "wall_s": 1.0, "sha256": "y"}])
    b = _store(tmp_path / "b", [{"key": "k1", "final_d2": 0.1, "wall_s": 2.0, "sha256": "z"},
                                {"key": "k2", "final_d2": 0.2, "wall_s": 3.0, "sha256": "w"}])
    same = _run(a, b)
    assert same.returncode == 0
    assert same.stdout.splitlines() == ["keys 2/2/2; fields compared 4; fields differing 0"]
    c = _store(tmp_path / "c", [{"key": "k1", "final_d2": 0.1, "wall_s": 1.0},
                                {"key": "k2", "final_d2": 0.25, "wall_s": 1.0},
                                {"key": "k3", "final_d2": 0.3, "wall_s": 1.0}])
    diff = _run(a, c)
    assert diff.returncode == 1
    assert diff.stdout.splitlines() == [
        "only in B: k3", "k2: final_d2: 0.2 != 0.25",
        "keys 2/3/2; fields compared 4; fields differing 1"]


def test_atlas_csv_rows_are_keyed_by_their_cell_policy_controller_and_seed(tmp_path: Path) -> None:
    head = "family,task,severity,policy,controller,seed,final_d2,wall_s\n"
    (tmp_path / "a.csv").write_text(head + "f,push,1,p1,rl,0,0.1,1\nf,push,1,p2,rl,0,0.2,1\n")
    (tmp_path / "b.csv").write_text(head + "f,push,1,p1,rl,0,0.1,5\nf,push,1,p2,rl,0,0.3,1\n")
    out = _run(tmp_path / "a.csv", tmp_path / "b.csv")
    assert out.returncode == 1
    assert out.stdout.splitlines()[-2:] == [
        "f|push|1|p2|rl|0: final_d2: '0.2' != '0.3'",
        "keys 2/2/2; fields compared 14; fields differing 1"]
