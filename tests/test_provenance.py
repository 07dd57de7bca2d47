"""What a run records about itself (esdrl.experiments.provenance), against what the package
ships: every committed result folder's run.json (settings, policies, version, episode
definition), a doctored run.json that must fail, the episode definition's hash, the refusal
to render a store that mixes evidence, and the seeds a run records."""

from __future__ import annotations

import hashlib
import json
import pathlib
from dataclasses import dataclass
from typing import Any

import pytest

import esdrl
from esdrl.experiments import ReproduceConfig, RunOptions, reproduce
from esdrl.experiments import provenance as prov
from esdrl.experiments.episode import EnvSpec
from esdrl.experiments.provenance import (
    check_one_evidence_base,
    episode_definition_sha256,
    read_run_json,
    stale_fields,
)
from esdrl.experiments.settings import ES_SETTINGS_VERSION, settings_sha256

ROOT = pathlib.Path(__file__).resolve().parents[1]


#: The committed result folders that predate the package as it is now, to be rerun (and
#: then struck from this list, which the tests below enforce). The one place that says so.
#: ES settings version 9 (es-rescue's plant watch on push and pick-and-place) left the
#: docs folders on version 8 until they are rerun on the final code (the full atlas, its
#: confirmation block, reproduce); a change to the settings, the policies or the episode
#: definition fails the test below until the folders are rerun or listed here.
KNOWN_STALE: tuple[str, ...] = ("docs/atlas", "docs/atlas-dr", "docs/atlas-quick",
                                "docs/atlas-rescue", "docs/results")

#: A sweep's evidence records the settings version it was exported under; what makes it the
#: evidence of a shipped setting is that the setting is its choice (tests/test_settings.py),
#: so a new version elsewhere in the table does not make it stale. Its episodes' definition
#: and policies must still be the package's.
_SWEEP_EXEMPT = ("provenance.es_settings_version:", "provenance.es_settings_sha256:")


#: Folders kept as the record of earlier settings versions (the sweeps that chose versions
#: 3-5): history by design, never checked as current, never counted as a result folder.
HISTORY = ("sweeps/history",)


def _result_folders() -> list[str]:
    """Every folder under docs/ and sweeps/ that holds results of reproduce, atlas or
    sweep: an esdrl output marker, a run.json or an Optuna sweep's results (HISTORY aside)."""
    found = set()
    for top in ("docs", "sweeps"):
        for p in (ROOT / top).rglob("*"):
            if p.name in (".esdrl-output.json", "run.json", "optuna_sweep.json"):
                found.add(p.parent.relative_to(ROOT).as_posix())
    return sorted(f for f in found if not any(f == h or f.startswith(h + "/")
                                               for h in HISTORY))


def test_history_folders_hold_only_earlier_versions() -> None:
    """What HISTORY sets aside really is history: no shipped setting's evidence is there,
    and each of its sweeps chose something other than what ships now."""
    from esdrl.experiments.settings import ES_SETTINGS, sweep_files

    for h in HISTORY:
        rel = h.removeprefix("sweeps/")
        assert not [f for f in sweep_files() if f.startswith(rel + "/")], (
            f"{h}: the evidence of a shipped setting, not history")
        files = list((ROOT / h).glob("*.json"))
        assert files, f"{h}: no sweep results"
        for f in files:
            chosen = json.loads(f.read_text())["settings"]
            assert any(dict(ES_SETTINGS.get(key, {}).get(kind, {})) != dict(v)
                       for key, kinds in chosen.items() for kind, v in kinds.items()
                       if isinstance(v, dict)), f"{h}/{f.name}: chose what ships now"


def _assert_current(folder: pathlib.Path, name: str) -> None:
    problems = stale_fields(read_run_json(folder))
    if name.startswith("sweeps/"):
        problems = [p for p in problems if not p.startswith(_SWEEP_EXEMPT)]
    assert not problems, f"{name}: provenance differs from the package:\n  " + "\n  ".join(
        problems)


# -- the committed folders ------------------------------------------------------------------
def test_every_committed_result_folder_matches_what_the_package_ships() -> None:
    folders = _result_folders()
    assert {"docs/results", "docs/atlas", "sweeps/tuning"} <= set(folders)  # the finder finds them
    for name in folders:
        if name not in KNOWN_STALE:
            _assert_current(ROOT / name, name)


def test_the_known_stale_list_names_only_result_folders_still_stale() -> None:
    """Rerun a folder and this fails until it leaves KNOWN_STALE (so the list empties)."""
    folders = set(_result_folders())
    for name in KNOWN_STALE:
        assert name in folders, f"{name}: not a committed result folder"
        assert stale_fields(read_run_json(ROOT / name)), (
            f"{name} is current now: remove it from KNOWN_STALE")


# -- a run.json the writer wrote, then doctored ---------------------------------------------
@pytest.fixture(scope="module")
def fresh(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """A tiny reproduce run with the shipped policies on fresh seeds (5,000,000 on)."""
    out = tmp_path_factory.mktemp("fresh")
    reproduce(out, ReproduceConfig(
        experiments=("E0",), controllers=("rl", "es-drl"), compare_readings=False,
        figures=False, seeds=2, first_seed=5_000_000, max_horizon=3,
        run=RunOptions(progress=False)))
    return out


def _policy(run: dict[str, Any], name: str) -> dict[str, Any]:
    """The provenance block's entry for the policy ``name`` (a task or a rung)."""
    return next(p for p in run["provenance"]["policies"] if p["name"] == name)


def _doctored(fresh: pathlib.Path, tmp: pathlib.Path, change: Any) -> pathlib.Path:
    run = json.loads((fresh / "run.json").read_text())
    change(run)
    (tmp / "run.json").write_text(json.dumps(run))
    return tmp


def test_a_fresh_run_json_records_the_shipped_provenance_and_passes(
    fresh: pathlib.Path
) -> None:
    run = read_run_json(fresh)
    assert run is not None and stale_fields(run) == []
    block = run["provenance"]
    assert block["es_settings_version"] == ES_SETTINGS_VERSION
    assert block["esdrl_version"] == esdrl.__version__
    assert block["es_settings_sha256"] == settings_sha256()
    shipped = {"push": ROOT / "policies" / "fetch-push",
               "pick-and-place": ROOT / "policies" / "fetch-pick-and-place"}
    # The digest as a reader would compute it: sha256 of the weights' then the metadata's bytes.
    for p in block["policies"]:
        folder = shipped[p["name"]]
        assert p["source"] == f"esdrl:policies/{folder.name}"
        assert p["sha256"] == hashlib.sha256((folder / "policy.safetensors").read_bytes()
                                             + (folder / "policy.json").read_bytes()).hexdigest()
    assert {"cpu", "numpy", "torch", "versions", "os"} <= set(run["machine"])
    assert run["seeds"] == [5_000_000, 5_000_001] and run["config"]["first_seed"] == 5_000_000


@pytest.mark.parametrize(("change", "field"), [
    (lambda r: r["provenance"].update(es_settings_version="4"),
     f"provenance.es_settings_version: recorded 4, package ships {ES_SETTINGS_VERSION}"),
    (lambda r: r["provenance"].update(es_settings_sha256="0" * 64),
     "provenance.es_settings_sha256: recorded 000000000000..."),
    (lambda r: r["provenance"].update(esdrl_version="0.0.9"),
     "provenance.esdrl_version: recorded 0.0.9"),
    (lambda r: r["provenance"].update(episode_definition_sha256="f" * 64),
     "provenance.episode_definition_sha256: recorded ffffffffffff..."),
    (lambda r: _policy(r, "pick-and-place").update(
        sha256="41ec525e3dbd1e8d36053ab7714f4dea595c13e38816db63d761f70fc1866a77"),
     "provenance.policies[pick-and-place].sha256: recorded 41ec525e3dbd..."),
    (lambda r: _policy(r, "push").update(source="policies/push-1234"),
     "provenance.policies[push].source: 'policies/push-1234' is not a policy shipped"),
    (lambda r: r.pop("machine"), "machine: missing"),
    (lambda r: r.pop("provenance"), "provenance: missing"),
])
def test_a_doctored_run_json_fails_naming_the_folder_and_the_field(
    fresh: pathlib.Path, tmp_path: pathlib.Path, change: Any, field: str
) -> None:
    folder = _doctored(fresh, tmp_path, change)
    with pytest.raises(AssertionError) as err:
        _assert_current(folder, "docs/doctored")
    assert "docs/doctored: provenance differs" in str(err.value)
    assert field in str(err.value)


def test_a_folder_without_run_json_is_stale(tmp_path: pathlib.Path) -> None:
    assert stale_fields(read_run_json(tmp_path)) == ["run.json: missing or not a JSON object"]


# -- the episode definition -----------------------------------------------------------------
def test_the_episode_definition_changes_with_envspec_fields_config_keys_and_metrics(
    monkeypatch: pytest.MonkeyPatch
) -> None:
    base = episode_definition_sha256()
    assert episode_definition_sha256() == base  # deterministic

    @dataclass(frozen=True)
    class GuardedSpec(EnvSpec):  # a field added to EnvSpec, as the workspace guard will
        workspace: bool = True

    with monkeypatch.context() as m:
        m.setattr(prov, "EnvSpec", GuardedSpec)
        assert episode_definition_sha256() != base
    with monkeypatch.context() as m:
        config = prov.EpisodeJob.config
        m.setattr(prov.EpisodeJob, "config", lambda self: {**config(self), "new_key": 1})
        assert episode_definition_sha256() != base
    with monkeypatch.context() as m:
        m.setattr(prov, "METRICS_VERSION", prov.METRICS_VERSION + 1)
        assert episode_definition_sha256() != base
    with monkeypatch.context() as m:
        m.setattr(prov, "EPISODE_FORMAT", prov.EPISODE_FORMAT + 1)
        assert episode_definition_sha256() != base
    assert episode_definition_sha256() == base


def test_the_episode_definition_does_not_depend_on_the_settings_or_the_registry_size(
    monkeypatch: pytest.MonkeyPatch
) -> None:
    base = episode_definition_sha256()
    from esdrl.experiments import settings

    monkeypatch.setattr(settings, "ES_SETTINGS_VERSION", "99")
    monkeypatch.setattr(settings, "ES_SETTINGS", {})
    assert episode_definition_sha256() == base


# -- a store that mixes evidence is not rendered --------------------------------------------
def _cfg(alpha: float | None, sha: str = "a" * 64, variant: str = "push") -> dict[str, Any]:
    return {"experiment": "E0", "variant": variant, "controller": "es-drl",
            "es": None if alpha is None else {"alpha": alpha}, "metrics_version": 3,
            "policy": {"sha256": sha}, "policy_forward": "f"}


def test_records_mixing_settings_or_one_roles_policies_are_refused_in_one_line() -> None:
    check_one_evidence_base([("push", _cfg(0.1)), ("push", _cfg(None)),
                             ("push", _cfg(0.2, variant="other")),  # another cell
                             ("push/other-reading", _cfg(0.3)),  # another role
                             ("pnp-30", _cfg(0.1, "b" * 64))])  # two rungs: two policies
    with pytest.raises(ValueError, match=r"mix 2 ES settings of es-drl in E0/push as push"):
        check_one_evidence_base([("push", _cfg(0.1)), ("push", _cfg(0.2))])
    with pytest.raises(ValueError, match=r"mix policies \['aaaaaaaaaaaa\.\.\.', "
                                         r"'bbbbbbbbbbbb\.\.\.'\] as push") as err:
        check_one_evidence_base([("push", _cfg(0.1)), ("push", _cfg(0.1, "b" * 64))])
    assert "\n" not in str(err.value)


def test_reproduce_refuses_to_render_records_of_two_settings_of_one_cell(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from esdrl.experiments.reproduce import run as reproduce_run

    real = reproduce_run.execute

    def mixed(jobs: Any, out: Any, *a: Any, **kw: Any) -> tuple[list[dict[str, Any]], int]:
        recs, n = real(jobs, out, *a, **kw)
        es = {**recs[-1]["config"]["es"], "alpha": 123.0}
        old = {**recs[-1], "config": {**recs[-1]["config"], "es": es}}
        return [*recs[:-1], old], n

    monkeypatch.setattr(reproduce_run, "execute", mixed)
    with pytest.raises(ValueError, match=r"mix 2 ES settings of es-drl in E0/"):
        reproduce(tmp_path, ReproduceConfig(
            experiments=("E0",), controllers=("rl", "es-drl"), compare_readings=False,
            figures=False, seeds=2, max_horizon=2, run=RunOptions(progress=False)))
    assert not (tmp_path / "report.md").exists()


def test_the_atlas_refuses_to_render_a_rung_whose_episodes_ran_two_policies(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from esdrl.experiments.atlas import AtlasConfig, run_atlas
    from esdrl.experiments.atlas import run as atlas_run

    real = atlas_run.execute

    def mixed(jobs: Any, out: Any, *a: Any, **kw: Any) -> tuple[list[dict[str, Any]], int]:
        recs, n = real(jobs, out, *a, **kw)
        i = next(i for i, r in enumerate(recs) if r["config"]["policy"])
        pol = {**recs[i]["config"]["policy"], "sha256": "c" * 64}
        recs[i] = {**recs[i], "config": {**recs[i]["config"], "policy": pol}}
        return recs, n

    monkeypatch.setattr(atlas_run, "execute", mixed)
    with pytest.raises(ValueError, match=r"mix policies .* as push/push-top"):
        run_atlas(tmp_path, AtlasConfig(
            families=("push-mass",), controllers=("rl",), rungs=("push-top",), figures=False,
            seeds=1, max_horizon=2, run=RunOptions(progress=False)), announce=False)
    assert not (tmp_path / "atlas.md").exists()


# -- the seeds a run records ----------------------------------------------------------------
def test_records_and_the_report_say_which_seeds_they_ran(fresh: pathlib.Path) -> None:
    recs = json.loads((fresh / "results.json").read_text())
    assert {r["seed"] for r in recs} == {5_000_000, 5_000_001}
    assert "seeds 5000000..5000001" in (fresh / "report.md").read_text()


def test_an_atlas_on_fresh_seeds_records_them_and_the_shipped_provenance(
    tmp_path: pathlib.Path
) -> None:
    from esdrl.experiments.atlas import AtlasConfig, run_atlas

    run_atlas(tmp_path, AtlasConfig(
        families=("push-mass",), controllers=("rl",), rungs=("push-top",), figures=False,
        seeds=1, first_seed=5_000_000, max_horizon=2, run=RunOptions(progress=False)),
        announce=False)
    run = read_run_json(tmp_path)
    assert stale_fields(run) == [] and run is not None
    assert [p["name"] for p in run["provenance"]["policies"]] == ["push-top"]
    assert run["seeds"] == [5_000_000]
    assert {r["seed"] for r in json.loads((tmp_path / "atlas.json").read_text())} == {5_000_000}
    assert "seeds (5000000..5000000)" in (tmp_path / "atlas.md").read_text()
