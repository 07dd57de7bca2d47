"""``reproduce --settings FILE``: a user's ES settings replace the shipped ones entry by
entry, reach every episode's config, and a bad entry is an error naming key and value;
``--sweep-file`` puts the user's sweep in the report."""

from __future__ import annotations

import json
import pathlib

import pytest

from esdrl.cli import main
from esdrl.experiments.settings import ES_SETTINGS, ES_SETTINGS_VERSION
from esdrl.experiments.user_settings import load_settings_file, merge_settings


def test_entries_left_out_keep_the_shipped_setting_and_the_version_tracks_content() -> None:
    merged = merge_settings({"push-friction-patches": {"es-drl": {"alpha": 0.5}}})
    assert merged["push-friction-patches"]["es-drl"]["alpha"] == 0.5
    assert merged["push-friction-patches"]["es-drl"]["k"] == \
        ES_SETTINGS["push-friction-patches"]["es-drl"]["k"]
    assert merged["push"] == {k: dict(v) for k, v in ES_SETTINGS["push"].items()}
    from esdrl.experiments.user_settings import settings_version

    assert settings_version(merge_settings({})) == ES_SETTINGS_VERSION
    v = settings_version(merged)
    assert v.startswith(ES_SETTINGS_VERSION + "+") and v != settings_version(
        merge_settings({"push-friction-patches": {"es-drl": {"alpha": 0.6}}}))


@pytest.mark.parametrize(("user", "message"), [
    ({"E1": {}}, r"unknown scenario key 'E1'; known: \['pick-and-place'"),
    ({"push": {"ddpg": {}}}, r"push\.ddpg: unknown controller kind 'ddpg'"),
    ({"push": {"es": {"alpha": -1.0}}}, r"push\.es: ESParams\.alpha must be >= 0, got -1\.0"),
    ({"push": {"es": {"gain": 1.0}}}, r"push\.es: ESParams: unknown keys \['gain'\]"),
    ({"push": {"es": {"k": "fast"}}}, r"push\.es: .*'fast'"),
    ([1, 2], r"expected a JSON object"),
])
def test_a_bad_entry_names_its_key_and_value(user: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        merge_settings(user, source="mine.json")


def test_cli_reproduce_runs_the_users_settings(tmp_path: pathlib.Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "mine.json"
    f.write_text(json.dumps({"push-friction-patches": {"es-drl": {"alpha": 0.7, "k": 11}}}))
    out = tmp_path / "out"
    import esdrl

    shipped = pathlib.Path(esdrl.__file__).parent / "sweeps" / "history" / "es_sweep.json"
    sweep = tmp_path / "my_sweep.json"
    sweep.write_bytes(shipped.read_bytes())
    # In this process and cut short: the settings reach the episodes through their jobs
    # (the config each record carries), whatever the horizon; that worker processes give
    # the same records as one process is test_reproduce's.
    rc = main(["reproduce", "--quick", "--experiments", "E1", "--seeds", "1", "--settings",
               str(f), "--sweep-file", str(sweep), "--no-figures", "--no-progress",
               "--jobs", "1", "--max-horizon", "10", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    recs = json.loads((out / "results.json").read_text())
    esdrl = [r for r in recs if r["controller"] == "es-drl"]
    assert esdrl and all(r["config"]["es"]["alpha"] == 0.7 and r["config"]["es"]["k"] == 11
                         for r in esdrl)
    assert "From `my_sweep.json`" in (out / "report.md").read_text()
    run = json.loads((out / "run.json").read_text())
    assert run["config"]["settings_version"] == load_settings_file(f)[1]
    f.write_text('{"push": {"es": {"dt": 0}}}')
    assert main(["reproduce", "--settings", str(f), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "mine.json: push.es: " in err and "dt" in err and "Traceback" not in err
