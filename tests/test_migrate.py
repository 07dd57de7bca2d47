"""``esdrl migrate`` (esdrl.cli.migrate): what an older esdrl wrote is refused, each refusal
naming the command, until migrate gives it what this esdrl requires (markers, checksums,
version-free episode keys); then it resumes as if written now. Folders esdrl did not write,
and the package, are never migrated."""

from __future__ import annotations

import json
import pathlib
import shutil

import pytest
import torch
from _helpers import SHIPPED, _edit_meta, _store_jobs, cli, one_line, tiny

from esdrl.cli.migrate import migrate
from esdrl.rl import Trainer, load_policy, train
from esdrl.rl.checkpoint import checkpoint_candidates
from esdrl.storage import atomic
from esdrl.storage.outdir import (
    MARKER,
    OutputDirError,
    claim_output_dir,
    output_kind,
    release_output_dir,
)


def test_a_run_from_before_the_marker_and_generations_still_resumes(
    tmp_path: pathlib.Path,
) -> None:
    """The layout of esdrl <= 0.1 (checkpoint/ + checkpoint.old/, no marker, no
    checksums), as the runs now in progress have: refused until `esdrl migrate` lists its
    files, then resumed bit-exact."""
    from esdrl.cli.migrate import migrate

    cfg = tiny(n_epochs=2)
    straight = Trainer(cfg, tmp_path / "straight")
    straight.run(progress=False)
    run = tmp_path / "old"
    train(tiny(n_epochs=1), run, progress=False)
    (run / MARKER).unlink()
    (gen,) = run.glob("checkpoint-*")
    state = json.loads((gen / "state.json").read_text())
    state["format"] = "esdrl-checkpoint/1"
    del state["files"], state["generation"]
    (gen / "state.json").write_text(json.dumps(state))
    gen.rename(run / "checkpoint")
    shutil.copytree(run / "checkpoint", run / "checkpoint.old")
    (run / "checkpoint.old" / "replay.safetensors").unlink()  # the half-removed old
    with pytest.raises(OutputDirError, match="esdrl migrate"):
        train(cfg, run, resume=True, progress=False)
    assert any("marked as esdrl train output" in line for line in migrate(run))
    result = train(cfg, run, resume=True, progress=False)
    assert result.finished and output_kind(run) == "train"
    assert next(p.name for p in checkpoint_candidates(run)).startswith("checkpoint-")
    assert not (run / "checkpoint").exists() and not (run / "checkpoint.old").exists()
    for k, v in straight.agent.actor.state_dict().items():
        torch.testing.assert_close(load_policy(run).actor.state_dict()[k], v, rtol=0, atol=0)


def test_migrate_gives_old_keys_the_version_free_form_and_the_episodes_are_reused(
    tmp_path: pathlib.Path
) -> None:
    """Records whose key hashed the settings version (as stores written before keys became
    version-free): `esdrl migrate` re-keys them (a duplicate dropped), a run then computes
    nothing, and its records are the ones it would have computed (an independent run)."""
    import hashlib

    from esdrl.cli.migrate import migrate
    from esdrl.experiments.runner import RunOptions, execute
    from esdrl.experiments.store import EPISODES_FILE, appender, read_jsonl

    quiet = RunOptions(progress=False)
    jobs = _store_jobs(2)
    fresh, _ = execute(jobs, tmp_path / "fresh", quiet)

    def old_form(rec: dict, version: str) -> dict:  # type: ignore[type-arg]
        cfg = {k: v for k, v in rec["config"].items() if k != "controller_revision"}
        cfg["es_settings_version"] = version
        blob = json.dumps(cfg, sort_keys=True, separators=(",", ":"))
        h = hashlib.sha256(blob.encode()).hexdigest()[:16]
        return {**rec, "config": cfg, "config_hash": h,
                "key": f"F|push|es|{rec['seed']}|{h}"}

    old = tmp_path / "old"
    old.mkdir()
    execute(jobs[:0], old, quiet)  # marks the folder as esdrl's
    with appender(old) as append:
        for rec in (old_form(fresh[0], "6"), old_form(fresh[1], "6"), old_form(fresh[1], "5")):
            append(rec)
    assert not {j.key() for j in jobs} & {r["key"] for r in read_jsonl(old / EPISODES_FILE)}
    lines = migrate(old)
    assert f"{EPISODES_FILE}: 3 of 3 records given version-free keys (1 duplicates dropped)" \
        in lines
    records, new = execute(jobs, old, quiet)
    assert new == 0
    assert [r["key"] for r in read_jsonl(old / EPISODES_FILE)] == [j.key() for j in jobs]
    strip = ("wall_s", "sha256")
    assert [{k: v for k, v in r.items() if k not in strip} for r in records] == [
        {k: v for k, v in r.items() if k not in strip} for r in fresh]
    assert migrate(old) == [f"{old}: nothing to do (its marker lists its files; every "
                            "checksum is in place)"]


def test_a_policy_without_its_checksum_is_refused_and_migrate_adds_it(
    policy_copy: pathlib.Path, capsys: pytest.CaptureFixture[str],
) -> None:
    d = policy_copy
    _edit_meta(d, weights_sha256=None)
    weights = d / "policy.safetensors"
    good = weights.read_bytes()
    weights.write_bytes(good[:-1] + bytes([good[-1] ^ 1]))  # a flipped weight bit
    code, err = cli("eval", str(d), "--episodes", "1", capsys=capsys)
    assert code == 2 and "esdrl migrate" in one_line(err) and "weights_sha256" in err
    weights.write_bytes(good)
    assert migrate(d) == ["policy.json: weights_sha256 added"]
    assert load_policy(d).meta["weights_sha256"] == atomic.sha256_file(weights)


def test_migrate_with_nothing_to_do_writes_nothing(
    tmp_path: pathlib.Path, policy_copy: pathlib.Path,
) -> None:
    """Not even its lock file: a folder it finds current is as it was (read-only media:
    tests/test_outdir.py)."""
    d = claim_output_dir(tmp_path / "atlas", "atlas")
    atomic.write_file(d / "atlas.md", "# atlas\n")
    release_output_dir(d)
    for folder, said in ((d, "nothing to do (its marker lists its files"),
                         (policy_copy, "the policy has its checksum; nothing to do")):
        before = sorted(p.name for p in folder.iterdir())
        (line,) = migrate(folder)
        assert said in line
        assert sorted(p.name for p in folder.iterdir()) == before


def test_migrate_refuses_folders_esdrl_did_not_write_and_the_package(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str],
) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    code, err = cli("migrate", str(tmp_path), capsys=capsys)
    assert code == 2 and "not a folder esdrl wrote" in one_line(err)
    code, err = cli("migrate", str(SHIPPED / "ladder"), capsys=capsys)
    assert code == 2 and "inside the esdrl package" in one_line(err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
