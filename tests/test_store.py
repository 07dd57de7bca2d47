"""The episode store (esdrl.experiments.store): checksummed, append-only records; a torn last
line never swallows the next record, and an edited, damaged or unchecksummed record is
refused naming the file and the line."""

from __future__ import annotations

import json
import pathlib

import pytest
from _helpers import _store_jobs

from esdrl.experiments.store import EPISODES_FILE, StoreError, read_store


def test_a_torn_last_line_never_swallows_the_next_record(tmp_path: pathlib.Path) -> None:
    from esdrl.experiments.runner import RunOptions, execute
    from esdrl.experiments.store import EPISODES_FILE, read_jsonl

    quiet = RunOptions(progress=False)
    jobs = _store_jobs(3)
    execute(jobs[:1], tmp_path, quiet)
    store = tmp_path / EPISODES_FILE
    with store.open("a") as f:
        f.write('{"key": "F|push|es|1|torn", "final_d2": 0.')  # a write cut short
    records, new = execute(jobs[:2], tmp_path, quiet)
    assert new == 1 and [r["seed"] for r in records] == [0, 1]
    assert [r["seed"] for r in read_jsonl(store)] == [0, 1]
    assert execute(jobs[:2], tmp_path, quiet)[1] == 0  # nothing lost, nothing redone


def test_an_edited_or_damaged_record_is_refused_naming_file_and_line(
    tmp_path: pathlib.Path,
) -> None:
    from esdrl.experiments.runner import RunOptions, execute
    from esdrl.experiments.store import EPISODES_FILE, StoreError, read_jsonl

    quiet = RunOptions(progress=False)
    jobs = _store_jobs(2)
    execute(jobs, tmp_path, quiet)
    store = tmp_path / EPISODES_FILE
    good = store.read_text()
    lines = good.splitlines(keepends=True)
    rec = json.loads(lines[1])
    rec["final_d2"] = 999.0
    store.write_text(lines[0] + json.dumps(rec) + "\n")
    with pytest.raises(StoreError, match=rf"{EPISODES_FILE}:2: .*does not match its sha256"):
        list(read_jsonl(store))
    store.write_text("not json\n" + good)
    with pytest.raises(StoreError, match=rf"{EPISODES_FILE}:1: not a JSON record"):
        execute(jobs, tmp_path, quiet)
    from esdrl.cli.migrate import migrate

    legacy = [{k: v for k, v in json.loads(x).items() if k != "sha256"} for x in lines]
    store.write_text("".join(json.dumps(r) + "\n" for r in legacy))  # before checksums
    with pytest.raises(StoreError, match=rf"{EPISODES_FILE}:1: .*no sha256.*esdrl migrate"):
        execute(jobs, tmp_path, quiet)
    assert f"{EPISODES_FILE}: sha256 added to 2 of 2 records" in migrate(tmp_path)
    assert execute(jobs, tmp_path, quiet)[1] == 0 and store.read_text() == good


def test_a_record_with_its_checksum_deleted_is_refused_naming_migrate(
    tmp_path: pathlib.Path,
) -> None:
    from esdrl.experiments.store import appender

    with appender(tmp_path) as put:
        put({"key": "k1", "final_d2": 0.01})
    rec = json.loads((tmp_path / EPISODES_FILE).read_text())
    rec["final_d2"] = 123.0
    del rec["sha256"]
    (tmp_path / EPISODES_FILE).write_text(json.dumps(rec) + "\n")
    with pytest.raises(StoreError, match=r"episodes\.jsonl:1: record 'k1' has no sha256; run "
                                         r"`esdrl migrate"):
        read_store(tmp_path)
