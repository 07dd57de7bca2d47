"""Evidence that matches what the package ships: every committed result folder's run.json
against the package as it is now (settings, policies, version, episode definition), a
doctored run.json that must fail, the refusal to render a mixed store, and the evaluation
seeds a run can be asked for (``--first-seed``)."""

from __future__ import annotations

import hashlib
import json
import math
import pathlib
from dataclasses import dataclass
from typing import Any

import pytest

import esdrl
from esdrl.cli import main as cli_main
from esdrl.envs.scenario_base import BLOCK_HALF_SIZE, REACH, TABLE_X
from esdrl.envs.track3d import Track3DConfig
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
from esdrl.experiments.specs import (
    E3_INSET_X_SHIFT,
    SWEEP_SEED0,
    SWEEP_SEED_END,
    eval_seeds,
    experiment_variants,
)

ROOT = pathlib.Path(__file__).resolve().parents[1]

#: The committed result folders that predate the package as it is now, to be rerun (and
#: then struck from this list, which the tests below enforce). The one place that says so.
#: Empty since the full atlas (docs/atlas) was rerun on ES settings version 8: every
#: committed result folder is current, and a change to the settings, the policies or the
#: episode definition fails the test below until the folders are rerun or listed here.
KNOWN_STALE: tuple[str, ...] = ()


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
    from esdrl.experiments.settings import ES_SETTINGS, SWEEP_FILES

    for h in HISTORY:
        rel = h.removeprefix("sweeps/")
        assert not [f for f in SWEEP_FILES.values() if f.startswith(rel + "/")], (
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
    assert not problems, f"{name}: provenance differs from the package:\n  " + "\n  ".join(
        problems)


# -- the committed folders --------------------------------------------------------------------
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


# -- a run.json the writer wrote, then doctored -------------------------------------------------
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


# -- the episode definition ---------------------------------------------------------------------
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


# -- a store that mixes evidence is not rendered ---------------------------------------------------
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


def test_an_episode_key_hashes_its_setting_not_the_settings_version(
    monkeypatch: pytest.MonkeyPatch
) -> None:
    """A new settings version recomputes the episodes whose setting changed, and no others;
    a controller's revision recomputes its own."""
    import dataclasses

    from esdrl import control
    from esdrl.control.es_action import ESParams
    from esdrl.experiments.jobs import EpisodeJob, PolicyRef

    pol = PolicyRef(task="push", path="", sha256="0" * 64)
    p = ESParams(alpha=0.1, k=3.0, dt=0.3, reading="direct")

    def job(params: ESParams = p, version: str = "6") -> EpisodeJob:
        return EpisodeJob(experiment="E0", variant="push", task="push",
                          env=EnvSpec("push", horizon=5), controller="es-drl", seed=0,
                          params=params, reacquire_after=None, policy=pol,
                          settings_version=version)

    assert job().key() == job(version="7").key()
    assert job().key() != job(params=dataclasses.replace(p, alpha=0.2)).key()
    spec = control.controller_spec("es-drl")
    before = job().key()
    monkeypatch.setitem(control._REGISTRY, "es-drl",
                        dataclasses.replace(spec, revision=spec.revision + 1))
    assert job().key() != before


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


# -- fresh seeds on demand --------------------------------------------------------------------
def test_first_seed_gives_that_seed_range_and_a_range_into_the_sweeps_is_refused() -> None:
    assert eval_seeds(3, 5_000_000) == [5_000_000, 5_000_001, 5_000_002]
    assert eval_seeds(2) == [0, 1]
    assert eval_seeds(5, SWEEP_SEED0 - 5)[-1] == SWEEP_SEED0 - 1  # up to the sweep's, not in
    assert eval_seeds(1, SWEEP_SEED_END) == [SWEEP_SEED_END]
    for first, n in ((SWEEP_SEED0 - 4, 5), (SWEEP_SEED0 + 17, 3), (SWEEP_SEED_END - 1, 2),
                     (0, SWEEP_SEED0 + 1)):
        with pytest.raises(ValueError, match=rf"first_seed {first} with {n} seeds .* overlap "
                                             rf"the sweep's seeds {SWEEP_SEED0}\.\."):
            eval_seeds(n, first)
    with pytest.raises(ValueError, match="first_seed must be >= 0"):
        eval_seeds(3, -1)
    with pytest.raises(ValueError, match="overlap the sweep's seeds"):
        ReproduceConfig(seeds=5, first_seed=SWEEP_SEED0 - 2).eval_seeds()


@pytest.mark.parametrize("argv", [
    ["reproduce", "--first-seed", str(SWEEP_SEED0 - 3), "--seeds", "5", "--out", "OUT"],
    ["atlas", "--first-seed", str(SWEEP_SEED0), "--plan"],
])
def test_cli_refuses_a_first_seed_in_the_sweep_range_in_one_line(
    argv: list[str], tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in argv]
    assert cli_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "overlap the sweep's seeds" in err
    assert not (tmp_path / "out").exists()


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


def test_the_atlas_plans_its_episodes_on_the_first_seed_s_range(tmp_path: pathlib.Path) -> None:
    from esdrl.experiments.atlas import AtlasConfig
    from esdrl.experiments.atlas.plan import plan_atlas

    plan = plan_atlas(AtlasConfig(families=("push-mass",), controllers=("rl",),
                                  rungs=("push-top",),
                                  seeds=2, first_seed=3_000_000), tmp_path)
    assert {j.seed for j in plan.jobs} == {r["seed"] for r in plan.rows} == {3_000_000,
                                                                            3_000_001}


# -- E3 and its inset ---------------------------------------------------------------------------
def test_the_paper_track_is_beyond_the_near_edge_for_the_steps_its_sine_says() -> None:
    """x(t) = x_c + r sin(2 pi t / T_xy) < 1.05 exactly where sin < (1.05 - x_c) / r: in each
    period, t from T_xy (pi + asin(s)) / 2 pi to T_xy (2 pi - asin(s)) / 2 pi."""
    cfg = Track3DConfig()
    a = math.asin((cfg.x_c - TABLE_X[0]) / cfg.r)
    lo, hi = cfg.t_xy * (math.pi + a) / (2 * math.pi), cfg.t_xy * (2 * math.pi - a) / (2 * math.pi)
    per_period = [t for t in range(1, 501) if lo < t < hi]
    assert cfg.steps_beyond_table(2000) == [k * 500 + t for k in range(4) for t in per_period]
    assert len(per_period) == 115 and per_period[0] == 318  # 23% of the steps


def test_the_inset_track_keeps_a_held_block_over_the_table_and_in_reach() -> None:
    inset = Track3DConfig(x_shift=E3_INSET_X_SHIFT)
    assert E3_INSET_X_SHIFT == pytest.approx(Track3DConfig().inset_shift(), abs=1e-12)
    assert inset.steps_beyond_table(2000, margin=BLOCK_HALF_SIZE) == []
    assert inset.x_c + inset.r <= REACH.hi[0] and inset.start_xy[0] == inset.x_c
    (e3, e3i) = [v for v in experiment_variants(("E3",))]
    assert (e3.variant, e3i.variant, e3i.sensitivity_of) == ("track3d", "inset", "track3d")
    assert e3i.env.name == e3.env.name and e3i.settings_key == e3.settings_key
    assert dict(e3i.env.kwargs) == {"x_shift": E3_INSET_X_SHIFT}


def test_the_report_says_what_share_of_each_e3_track_is_beyond_the_table() -> None:
    from esdrl.experiments.reproduce.claims import track_note
    from esdrl.experiments.sweep.spaces import sweep_cells

    e3, e3i = experiment_variants(("E3",))
    assert "460 of the 2000 steps (23.0%), all of them beyond its near edge" in str(
        track_note(e3))
    assert "stays over the table top" in str(track_note(e3i))
    assert track_note(experiment_variants(("E1",))[0]) is None
    # the inset is a sensitivity check, never a cell the sweep judges a setting on
    assert not any("inset" in c.name for c in sweep_cells(("pick-and-place-track3d",))[
        "pick-and-place-track3d"])


def _marked_folders() -> list[str]:
    return sorted(str(p.parent.relative_to(ROOT)) for top in ("docs", "sweeps")
                  for p in (ROOT / top).rglob(".esdrl-output.json"))


def test_there_are_marked_result_folders() -> None:
    assert {"docs/atlas", "docs/atlas-dr", "docs/atlas-quick", "docs/results"} <= set(
        _marked_folders())


@pytest.mark.parametrize("folder", _marked_folders())
def test_a_committed_output_folder_can_be_rerun_in_place(folder: str) -> None:
    """Its marker (current format) lists every file at a name its kind writes with the
    digest the file has, so ``esdrl atlas --out docs/atlas --reuse docs/atlas/atlas.csv``
    (or ``reproduce --out docs/results``) resumes the folder instead of refusing it as
    another's. Files re-rendered elsewhere and copied in without their marker, or edited by
    hand, fail here (``esdrl migrate`` after removing the marker re-lists a folder that is
    esdrl's)."""
    from esdrl.storage.outdir import _foreign, read_marker

    d = ROOT / folder
    marker = read_marker(d)
    assert marker is not None and marker.get("format") == "esdrl-output/2", marker
    assert _foreign(d, marker["files"], marker["kind"]) == []
