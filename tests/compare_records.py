"""Compare the episode records of two output folders, field by field.

Usage: ``python tests/compare_records.py A B [--ignore wall_s,sha256]``: A and B are folders
``esdrl reproduce``, ``esdrl atlas`` or ``esdrl sweep`` wrote (each with ``episodes.jsonl``),
or two ``episodes.jsonl`` / ``atlas.csv`` files. Prints the keys only one side has, then
every differing field of the records both have (key, field, A's value, B's value; a list
field counts once), then one line ``keys A/B/both; fields compared F; fields differing D``,
and exits 1 when any key or field differs. The fields named by ``--ignore`` (by default
``wall_s``, the episode's wall-clock, and ``sha256``, the record's checksum, which covers
wall_s) are left out. It reads the files as data (JSON lines, CSV) and imports nothing of
esdrl, so it compares the output of any two versions of the code.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any


def read_records(path: Path) -> dict[str, dict[str, Any]]:
    """key -> record of an ``episodes.jsonl`` or ``atlas.csv`` (or a folder holding one)."""
    if path.is_dir():
        path = path / "episodes.jsonl" if (path / "episodes.jsonl").exists() else (
            path / "atlas.csv")
    if path.suffix == ".csv":
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
        key = [c for c in ("family", "task", "severity", "policy", "controller", "seed") if rows
               and c in rows[0]]
        return {"|".join(r[c] for c in key): dict(r) for r in rows}
    out: dict[str, dict[str, Any]] = {}
    for line in path.read_text().splitlines():
        if line.strip():
            rec = json.loads(line)
            out[str(rec["key"])] = rec
    return out


def compare(a: dict[str, dict[str, Any]], b: dict[str, dict[str, Any]],
            ignore: set[str]) -> tuple[list[str], int, int]:
    """(lines describing every difference, fields compared, fields differing)."""
    lines = [f"only in A: {k}" for k in sorted(set(a) - set(b))]
    lines += [f"only in B: {k}" for k in sorted(set(b) - set(a))]
    compared = differing = 0
    for k in sorted(set(a) & set(b)):
        ra, rb = a[k], b[k]
        for field in sorted((set(ra) | set(rb)) - ignore):
            compared += 1
            va, vb = ra.get(field, "<absent>"), rb.get(field, "<absent>")
            if va != vb:
                differing += 1
                lines.append(f"{k}: {field}: {va!r} != {vb!r}")
    return lines, compared, differing


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    p.add_argument("--ignore", default="wall_s,sha256",
                   help="comma-separated fields left out (default: wall_s,sha256)")
    p.add_argument("--most", type=int, default=50, help="difference lines printed at most")
    args = p.parse_args(argv)
    a, b = read_records(args.a), read_records(args.b)
    lines, compared, differing = compare(a, b, set(filter(None, args.ignore.split(","))))
    for line in lines[:args.most]:
        print(line)
    if len(lines) > args.most:
        print(f"... and {len(lines) - args.most} more")
    both = len(set(a) & set(b))
    print(f"keys {len(a)}/{len(b)}/{both}; fields compared {compared}; "
          f"fields differing {differing}")
    return 1 if differing or len(a) != both or len(b) != both else 0


if __name__ == "__main__":
    sys.exit(main())
