"""``esdrl sweep`` (`esdrl.experiments.sweep`) on Optuna: journal resume, reproducible TPE, the
old grids (checked against the committed evidence they produced) through GridSampler,
pruning, export round trip, CLI errors. Tiny horizons (a few steps), shipped policies."""

from __future__ import annotations

import itertools
import json
import math
import os
import pathlib
import signal
from typing import Any

import pytest

from esdrl.cli import main
from esdrl.experiments.runner import RunOptions
from esdrl.experiments.settings import (
    ALT_READING_SETTINGS,
    ES_SETTINGS,
    ES_SETTINGS_VERSION,
    settings_sha256,
)
from esdrl.experiments.store import EPISODES_FILE
from esdrl.experiments.sweep import (
    JOURNAL_FILE,
    KINDS,
    OLD_GRIDS,
    SPACES,
    OptunaSweepConfig,
    choose,
    committed_params,
    grid_size,
    read_results,
    run_optuna_sweep,
    spaces,
)
from esdrl.experiments.sweep import run as sweep_run
from esdrl.experiments.sweep.study import open_journal

SWEEPS = pathlib.Path(__file__).resolve().parents[1] / "sweeps"


#: One tuning family of "push": its 4 severities are the cells.
FAMS = ("push-mass",)
N_CELLS = 4


def _cfg(**kw: Any) -> OptunaSweepConfig:
    base: dict[str, Any] = dict(keys=("push",), kinds=("es",), trials={"push": 4},
                                rungs=(1, 3), run=RunOptions(progress=False), max_horizon=6,
                                n_startup_trials=2, families=FAMS)
    base.update(kw)
    return OptunaSweepConfig(**base)


def _trials(summary: dict[str, Any], kind: str = "es") -> list[dict[str, Any]]:
    return sorted((t for t in summary["trials"] if t["kind"] == kind),
                  key=lambda t: t["number"])


def _params(t: dict[str, Any]) -> tuple[Any, ...]:
    return tuple(t[p] for p in ("alpha", "k", "dt", "bound", "start"))


def _episode_lines(out: pathlib.Path) -> int:
    return sum(p.read_text().count("\n") for p in (out / "episodes").rglob(EPISODES_FILE))


def test_search_spaces_contain_the_old_grids_within_the_legal_limits() -> None:
    for kind, grid in OLD_GRIDS.items():
        for name, values in grid.items():
            spec = SPACES[kind][name]
            for v in values:
                if spec[0] == "choice":
                    assert v in spec[1], (kind, name, v)
                else:
                    assert spec[1] <= v <= spec[2], (kind, name, v)
        if KINDS[kind].reading == "direct":  # dt*sqrt(alpha*1.75) <= 1 on the old grid
            for a, dt in itertools.product(grid["alpha"], grid["dt"]):
                assert a <= spaces._alpha_max_direct(dt)
    assert max(spaces.DTS) * 1.75 < math.pi and SPACES["es-residual"]["bound"][2] <= 1.0
    assert len(spaces.DTS) > 2  # dt is searched over more than the old grid's two values


def test_the_rescue_kinds_suggest_legal_settings_and_each_claims_only_its_own_setting(
) -> None:
    """Every trial of the three es-rescue kinds builds (both step bounds <= 0.5 action
    units); rescue-reach's have the approach arm on, the others off; a committed setting
    is trial 0 of exactly the kind it is."""
    import optuna

    from esdrl.control import RescueParams
    from esdrl.control.es_rescue import MAX_STEP_BOUND

    for kind in ("rescue-action", "rescue-goal", "rescue-reach"):
        study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
        for _ in range(40):
            p = spaces.suggest(study.ask(), kind)
            assert isinstance(p, RescueParams) and p.reaches == (kind == "rescue-reach")
            assert p.half == ("goal" if kind == "rescue-goal" else "action")
            if p.half == "action":
                assert p.step_bound <= MAX_STEP_BOUND
            assert p.reach_step_bound <= MAX_STEP_BOUND
    assert "rescue-reach" in spaces.COMPETING["es-rescue"]
    from esdrl.experiments.settings import ES_SETTINGS

    for key, per in ES_SETTINGS.items():
        claimed = [k for k in ("rescue-action", "rescue-goal", "rescue-reach")
                   if committed_params(key, k) is not None]
        assert len(claimed) == 1, (key, claimed, per["es-rescue"])


def test_an_interrupted_sweep_resumes_from_the_journal_keeping_finished_trials(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch, no_sweep_figure: None
) -> None:
    out = tmp_path / "run"
    first = run_optuna_sweep(out, _cfg(trials={"push": 2}))
    assert (out / JOURNAL_FILE).is_file()
    kept = [_params(t) for t in _trials(first)]
    assert len(kept) == 2 and first["studies"]["push/es"]["finished"]
    # Cut the next trial short after its second episode (as --max-minutes or Ctrl-C would).
    calls = {"n": 0}
    real = sweep_run._stopping

    def stop_soon(ctx: Any) -> bool:
        calls["n"] += 1
        return calls["n"] > 2 or real(ctx)

    monkeypatch.setattr(sweep_run, "_stopping", stop_soon)
    cut = run_optuna_sweep(out, _cfg())
    monkeypatch.setattr(sweep_run, "_stopping", real)
    rows = _trials(cut)
    # The cut trial and its parameters queued again are one trial, number 2.
    assert [r["state"] for r in rows] == ["COMPLETE", "COMPLETE", "WAITING"]
    assert rows[2]["cuts"] == 1 and not cut["studies"]["push/es"]["finished"]
    cut_params = _params(rows[2])
    lines = _episode_lines(out)
    done = run_optuna_sweep(out, _cfg())  # the same command again
    rows = _trials(done)
    assert [_params(r) for r in rows[:2]] == kept  # finished trials kept as they were
    retry = rows[2]
    assert _params(retry) == cut_params and retry["state"] in ("COMPLETE", "PRUNED")
    assert retry["cuts"] == 1 and [r["number"] for r in rows] == [0, 1, 2, 3]
    assert sum(r["state"] in ("COMPLETE", "PRUNED") for r in rows) == 4
    assert done["studies"]["push/es"]["finished"]
    # The retried trial reused the 2 episodes the interrupted one had finished.
    new = _episode_lines(out) - lines
    per_trial = {r["number"]: r["n"] for r in rows if r["state"] in ("COMPLETE", "PRUNED")}
    assert new == N_CELLS * sum(n for k, n in per_trial.items() if k not in (0, 1)) - 2
    # A finished sweep reruns nothing.
    assert _trials(run_optuna_sweep(out, _cfg())) == rows


def test_tpe_with_a_fixed_seed_and_one_worker_repeats_its_trials(
    tmp_path: pathlib.Path, no_sweep_figure: None
) -> None:
    cfg = _cfg(trials={"push": 4})
    a = _trials(run_optuna_sweep(tmp_path / "a", cfg))
    b = _trials(run_optuna_sweep(tmp_path / "b", cfg))
    c = _trials(run_optuna_sweep(tmp_path / "c", _cfg(trials={"push": 4}, seed=1)))
    assert [_params(t) for t in a] == [_params(t) for t in b]
    assert [t["value"] for t in a] == [t["value"] for t in b]
    assert [_params(t) for t in a] != [_params(t) for t in c]


def test_grid_sampler_runs_exactly_the_documented_old_grid(
    tmp_path: pathlib.Path, no_sweep_figure: None
) -> None:
    s = run_optuna_sweep(tmp_path, _cfg(sampler="grid", max_horizon=2))
    got = sorted((t["alpha"], t["k"], t["dt"]) for t in _trials(s))
    # ES-only: the old grid's direct alphas and ks (sweeps/history/es_sweep.json), dt 2 pi / 17.5
    alphas, ks, _ = json.loads((SWEEPS / "history" / "es_sweep.json").read_text())["grid"]["direct"]
    want = sorted(itertools.product(alphas, ks, (2 * math.pi / 17.5,)))
    assert got == want and len(got) == grid_size("es") == 20
    assert grid_size("es-residual") == 162 and grid_size("direct") == 40


def test_the_old_grids_are_the_ones_the_committed_history_ran() -> None:
    """OLD_GRIDS is data now; the oracle is the evidence the old runners committed: the
    fixed grid in ``es_sweep.json``, every grid point of the successive halving (its rows
    but the edge extensions) in ``variants_sweep.json``."""
    old = json.loads((SWEEPS / "history" / "es_sweep.json").read_text())["grid"]
    for reading in ("direct", "increment"):
        assert [list(OLD_GRIDS[reading][a]) for a in ("alpha", "k", "dt")] == old[reading]
    rows = json.loads((SWEEPS / "history" / "variants_sweep.json").read_text())["rows"]
    for name in ("es-goal", "es-residual"):
        first = [r for r in rows if r["controller"] == name and r["round"] != "edge"]
        ran = {a: sorted({r[a] for r in first}) for a in ("alpha", "k", "dt", "bound", "start")}
        assert ran == {a: sorted(v) for a, v in OLD_GRIDS[name].items()}, name
        assert len(first) == 5 * grid_size(name)  # every point, once per scenario


def test_pruned_trials_stop_at_the_first_rung_and_survivors_get_every_seed(
    tmp_path: pathlib.Path
) -> None:
    # es-residual acts from t = 0, so its parameters change d2 within 15 steps.
    s = run_optuna_sweep(tmp_path, _cfg(kinds=("es-residual",), trials={"push": 8},
                                        max_horizon=15))
    rungs = s["studies"]["push/es-residual"]["rungs"]
    assert rungs == [1, 3]
    rows = _trials(s, "es-residual")
    pruned = [r for r in rows if r["state"] == "PRUNED"]
    complete = [r for r in rows if r["state"] == "COMPLETE"]
    assert pruned and complete
    assert all(r["n"] == rungs[0] for r in pruned)
    assert all(r["n"] == rungs[-1] and r["seeds"] == list(range(10**6, 10**6 + 3))
               and len(r["pairs"]) == N_CELLS * 3 and len(r["deltas"]) == N_CELLS
               for r in complete)
    best = s["best"]["push"]["es-residual"]
    assert best["n"] == rungs[-1]
    assert best["mean"] == min(r["mean"] for r in complete)
    # The committed setting is the first trial, on every seed, and the choice is compared
    # with it on the same seeds.
    assert rows[0]["committed"] == ES_SETTINGS_VERSION and rows[0]["n"] == rungs[-1]
    assert {p: rows[0][p] for p in ("alpha", "k", "dt", "bound", "start")} == \
        committed_params("push", "es-residual")
    vs = best["vs_committed"]
    assert vs["trial"] == 0 and vs["n"] == rungs[-1]
    chosen = next(r for r in rows if r["number"] == best["number"])
    old = {(c, s): d for c, s, d in rows[0]["pairs"]}
    diffs = [d - old[(c, s)] for c, s, d in chosen["pairs"]]
    assert vs["diff"] == pytest.approx(sum(diffs) / len(diffs))
    # The value is the objective of the cells' mean paired differences to RL-only.
    assert chosen["value"] == pytest.approx(spaces.objective_value(
        list(chosen["deltas"].values())))


def test_the_choice_is_the_best_trial_among_those_with_the_most_seeds() -> None:
    def row(number: int, mean: float, n: int, kind: str = "es", key: str = "push"
            ) -> dict[str, Any]:
        return {"scenario": key, "kind": kind, "number": number, "state": "COMPLETE",
                "mean": mean, "n": n, "objective": "delta", "worse_cells": 0,
                "alpha": 0.1 * (number + 1), "k": 10.0, "dt": 0.359, "bound": None,
                "start": None}

    rows = [row(0, 0.01, 3), row(1, 0.05, 10), row(2, 0.04, 10),
            row(3, 0.02, 10, "direct"), row(4, 0.03, 10, "increment"),
            row(5, 0.02, 10, "direct", "pick-and-place"),
            row(6, -0.01, 10, "increment", "pick-and-place")]
    c = choose(rows, ("push", "pick-and-place"), ("es", "direct", "increment"))
    assert c["best"]["push"]["es-only direct"]["number"] == 2  # not trial 0 (3 seeds)
    # The reading is decided per settings key, by the same objective.
    assert c["chosen"]["push"]["es-drl"] == "direct"
    assert c["chosen"]["pick-and-place"]["es-drl"] == "increment"
    assert c["settings"]["push"]["es-drl"]["alpha"] == pytest.approx(0.4)
    assert c["settings"]["pick-and-place"]["es-drl"]["reading"] == "increment"
    alt = c["alt_reading"]["push"]
    assert (alt["alpha"], alt["k"], alt["dt"], alt["reading"]) == (0.5, 10.0, 0.359,
                                                                  "increment")
    assert c["alt_reading"]["pick-and-place"]["reading"] == "direct"


def test_a_held_out_family_is_never_a_sweep_cell() -> None:
    with pytest.raises(ValueError, match="held out"):
        _cfg(families=("push-mass", "push-reverse-y"))
    cells = spaces.sweep_cells(("push", "pick-and-place"))
    from esdrl.experiments.families import SPLIT

    assert {c.name.split("/")[0] for cs in cells.values() for c in cs} == {
        f for f, side in SPLIT.items() if side == "tuning" and not f.startswith(
            ("push-far", "push-circle", "pnp-track"))}


def test_export_round_trips_through_json_and_csv(
    tmp_path: pathlib.Path, request: pytest.FixtureRequest
) -> None:
    import csv

    import optuna

    out = tmp_path / "run"
    s = run_optuna_sweep(out, _cfg(kinds=("es", "es-goal"), trials={"push": 3}))
    data = read_results(out / "optuna_sweep.json")
    assert data["trials"] == json.loads(json.dumps(s["trials"]))
    storage = open_journal(out)
    for kind in ("es", "es-goal"):
        study = optuna.load_study(study_name=f"push/{kind}", storage=storage)
        got = {t["number"]: t for t in data["trials"] if t["kind"] == kind}
        for t in study.get_trials():
            assert {p: got[t.number][p] for p in t.params} == t.params
            if t.value is not None:
                assert got[t.number]["value"] == t.value
    with (out / "optuna_sweep.csv").open() as f:
        assert len(list(csv.DictReader(f))) == len(data["trials"]) == 6
    assert (out / "optuna_sweep_push.png").stat().st_size > 0
    assert set(data["settings"]["push"]) == {"es", "es-goal"}
    assert {c["name"] for c in data["cells"]["push"]} == {
        c.name for c in spaces.sweep_cells(("push",), families=FAMS)["push"]}
    assert str(tmp_path) not in (out / "optuna_sweep.json").read_text()  # no machine paths
    run = json.loads((out / "run.json").read_text())  # what the results were computed with
    block = run["provenance"]
    assert run["results"] == "optuna_sweep.json" and block["es_settings_role"] == "chosen"
    assert block["es_settings_version"] is None  # a two-kind push sweep is not the shipped table
    # the table the sweep leads to: the shipped one with its choices put in
    table = {k: {**per, **data["settings"].get(k, {})} for k, per in ES_SETTINGS.items()}
    assert block["es_settings_sha256"] == settings_sha256(
        table, {**ALT_READING_SETTINGS, **data["alt_reading"]})
    assert [p["name"] for p in block["policies"]] == ["push"] and "cpu" in run["machine"]
    assert str(tmp_path) not in (out / "run.json").read_text()
    request.getfixturevalue("no_sweep_figure")  # from here on; the figure was checked above
    again = run_optuna_sweep(out, _cfg(kinds=("es", "es-goal"), trials={"push": 3}),
                             export_only=True)
    assert again["trials"] == s["trials"] and again["settings"] == s["settings"]
    foreign = tmp_path / "mine"
    foreign.with_suffix(".json").write_text("{}")
    with pytest.raises(ValueError, match="not written by esdrl sweep"):
        run_optuna_sweep(out, _cfg(), foreign, export_only=True)
    assert foreign.with_suffix(".json").read_text() == "{}"


@pytest.mark.parametrize("argv, needle", [
    (["--rungs", "3,2"], "--rungs"),
    (["--rungs", "3,5"], "rungs"),
    (["--rungs", "x"], "--rungs"),
    (["--trials", "push=0"], "--trials"),
    (["--trials", "nowhere=3"], "--trials"),
    (["--kinds", "es,bogus"], "--kinds"),
    (["--scenarios", "mars"], "--scenarios"),
    (["--jobs", "0"], "--jobs"),
    (["--max-minutes", "-1"], "--max-minutes"),
    (["--address", "ray://h:1"], "--address"),
    (["--reduction-factor", "1"], "--reduction-factor"),
])
def test_bad_sweep_options_are_rejected_in_one_line(
    argv: list[str], needle: str, tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "never"
    assert main(["sweep", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("esdrl sweep: error:") and needle in err and "\n" not in err
    assert not out.exists()


def test_an_unknown_sampler_is_an_argparse_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["sweep", "--sampler", "random"])
    assert e.value.code == 2 and "--sampler" in capsys.readouterr().err


# -- a sweep killed N times runs the trials of an uninterrupted one -------------------------
def _sweep_cfg() -> Any:
    from esdrl.experiments.runner import RunOptions
    from esdrl.experiments.sweep import OptunaSweepConfig

    # One family (4 cells, 4 to 12 episodes a trial): the four kills below cut more than
    # one trial (trial 0 three times, trial 1 once), between episodes inside each.
    return OptunaSweepConfig(keys=("push",), kinds=("es",), trials={"push": 5}, rungs=(1, 3),
                             max_horizon=4, run=RunOptions(progress=False),
                             n_startup_trials=2, families=("push-mass",))


def _killed_at(out: pathlib.Path, k: int) -> int:
    """Run the sweep in a forked child that SIGKILLs itself at its k-th stop check (inside a
    trial, between episodes); return how it ended."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the killed driver
        from esdrl.experiments.sweep import run as sweep_run
        from esdrl.experiments.sweep import run_optuna_sweep

        calls = {"n": 0}
        real = sweep_run._stopping

        def kill_at_k(ctx: Any) -> bool:
            calls["n"] += 1
            if calls["n"] == k:
                os.kill(os.getpid(), signal.SIGKILL)
            return bool(real(ctx))

        sweep_run._stopping = kill_at_k  # type: ignore[assignment]
        try:
            run_optuna_sweep(out, _sweep_cfg())
        finally:
            os._exit(0)
    _, status = os.waitpid(pid, 0)
    return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)


def test_a_sweep_killed_four_times_runs_the_trials_of_an_uninterrupted_one(
    tmp_path: pathlib.Path, no_sweep_figure: None,
) -> None:
    from esdrl.experiments.sweep import run_optuna_sweep

    def params(summary: dict[str, Any]) -> list[tuple[Any, ...]]:
        rows = sorted(summary["trials"], key=lambda t: t["number"])
        return [(t["number"], t["state"], *(t[p] for p in ("alpha", "k", "dt", "bound",
                                                           "start"))) for t in rows]

    straight = params(run_optuna_sweep(tmp_path / "straight", _sweep_cfg()))
    out = tmp_path / "killed"
    kills = [k for k in (3, 5, 4, 6) if _killed_at(out, k) == -signal.SIGKILL]
    assert len(kills) == 4
    summary = run_optuna_sweep(out, _sweep_cfg())
    assert params(summary) == straight
    assert sum(t["cuts"] for t in summary["trials"]) >= 1  # some trial really was cut


def test_the_rescue_action_kinds_search_the_plant_watch_and_old_settings_stay_off() -> None:
    """flip_steps, probation and slow_gain are dimensions of both action-half kinds, each
    with its off value; a committed setting (chosen before the watch) is a point of the
    space with the watch off, and its parameters' dict (the episode key) is unchanged."""
    import optuna

    from esdrl.control import RescueParams
    from esdrl.experiments.settings import ES_SETTINGS, sweep_file

    watch = ("flip_steps", "flip_c", "flip_min", "probation", "probation_rise", "slow_gain")
    for kind in ("rescue-action", "rescue-reach"):
        for name in watch:
            assert name in SPACES[kind], (kind, name)
        for name in ("flip_steps", "probation", "slow_gain"):
            assert 0 in SPACES[kind][name][1]
    for name in watch:
        assert name not in SPACES["rescue-goal"]
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    seen = set()
    for _ in range(40):
        p = spaces.suggest(study.ask(), "rescue-action")
        seen.add((p.flips, p.probation > 0, p.slow_gain > 0))
    assert (True, True, True) in seen and any(not f for f, _, _ in seen)
    for key, per in ES_SETTINGS.items():
        d = per["es-rescue"]
        kind = next(k for k in ("rescue-action", "rescue-goal", "rescue-reach")
                    if committed_params(key, k) is not None)
        got = spaces.params_of(kind, committed_params(key, kind) or {})
        assert isinstance(got, RescueParams)
        assert got.to_dict() == RescueParams.from_dict(d).to_dict()
        if sweep_file("es-rescue", key) != "rescue/rescue_sweep.json":
            # version 9's, from the plant-watch sweep: every part on
            assert got.watches and got.probation > 0 and got.slow_gain > 0, key
            continue
        assert not got.watches and got.probation == 0 and got.slow_gain == 0, key
        # A results row of the old sweep (no watch columns, or None in them) reads as off.
        row = {p: d[p] for p in SPACES[kind] if p in d}
        assert spaces.params_of(kind, {**row, "slow_gain": None}) == got


# -- the adaptation laws' kinds: one setting per task, ADAPT_SETTINGS' entries ---------------
def test_the_adaptation_kinds_tune_each_law_under_rl_only_once_per_task() -> None:
    from esdrl.control import controller_spec

    assert spaces.ADAPT_KINDS == ("adapt-id", "adapt-es-frame")
    # run when named: a default sweep runs the ES kinds it ran before
    assert OptunaSweepConfig().kinds == tuple(k for k in KINDS if k not in spaces.ADAPT_KINDS)
    for kind, law in (("adapt-id", "id"), ("adapt-es-frame", "es-frame")):
        k = KINDS[kind]
        spec = controller_spec(k.controller)
        assert (k.law, spec.law, spec.inner) == (law, law, "rl")
    # An ES kind per settings key; an adaptation kind once per task of the keys, whatever
    # settings key of the task named it.
    got = spaces.studies(("push", "push-friction-patches", "pick-and-place-track3d"),
                         ("es", "adapt-id"))
    assert got == [("push", "es"), ("push-friction-patches", "es"),
                   ("pick-and-place-track3d", "es"), ("task-push", "adapt-id"),
                   ("task-pick-and-place", "adapt-id")]
    assert spaces.studies(("push",), ("adapt-es-frame",)) == [("task-push", "adapt-es-frame")]
    # The settings keys the one choice is written under: every key of the task.
    from esdrl.experiments.families import atlas_families

    for tk, task in spaces.TASK_KEYS.items():
        assert set(spaces.task_settings_keys(task)) == {
            f.settings_key for f in atlas_families(every=True) if f.task == task}
        assert spaces.DEFAULT_TRIALS[tk] >= 1
    assert spaces.parse_trials("task-push=5")["task-push"] == 5


def test_the_adaptation_spaces_build_only_valid_params_and_hold_the_committed_setting() -> None:
    """Random trials build (validation passes); every combination of the coupled choices
    is legal (release < engage, release_error < engage_error, dt max(omega) < pi with 3 or 5
    frequencies); the committed setting, the first trial, is a point of the space."""
    import optuna

    from esdrl.control import AdaptedParams
    from esdrl.control.adapt import law_spec
    from esdrl.experiments.settings import ADAPT_SETTINGS

    for kind in spaces.ADAPT_KINDS:
        law = KINDS[kind].law
        assert law is not None
        ptype = law_spec(law).params_type
        study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
        seen: set[Any] = set()
        for _ in range(60):
            t = study.ask()
            p = spaces.suggest(t, kind)
            assert isinstance(p, AdaptedParams) and p.inner is None and p.law == law
            assert isinstance(p.law_params, ptype)
            assert {n: getattr(p.law_params, n) for n in SPACES[kind]} == t.params
            # the settings entry round-trips through the law's own from_dict
            assert ptype.from_dict(p.law_params.to_dict()) == p.law_params
            seen.add(tuple(sorted(t.params.items())))
        assert len(seen) == 60
        space = SPACES[kind]
        choices = {n: s[1] for n, s in space.items() if s[0] == "choice"}
        lows = {n: s[1:] for n, s in space.items() if s[0] == "log"}
        coupled = [n for n in choices if n in ("engage", "release", "engage_error",
                                               "release_error", "dt", "signs")]
        for combo in itertools.product(*(choices[n] for n in coupled)):
            for ends in itertools.product(*lows.values()):
                vals = {**{n: choices[n][0] for n in choices},
                        **dict(zip(coupled, combo, strict=True)),
                        **dict(zip(lows, ends, strict=True))}
                spaces.params_of(kind, vals)  # raises if invalid
        committed = committed_params("task-push", kind)
        assert committed is not None
        for n, v in committed.items():
            spec = space[n]
            assert v in spec[1] if spec[0] == "choice" else spec[1] <= v <= spec[2], (n, v)
        built = spaces.params_of(kind, committed)
        assert isinstance(built, AdaptedParams)
        # the committed setting (ADAPT_SETTINGS, the sweep's choice) is a point of the space
        assert built.law_params == ptype.from_dict(dict(ADAPT_SETTINGS["push"][law]))
        assert committed_params("push", kind) is None  # only under a task key


def test_the_adaptation_cells_are_the_tasks_tuning_families_only() -> None:
    from esdrl.experiments.families import SPLIT, atlas_families

    cells = spaces.sweep_cells(tuple(spaces.TASK_KEYS))
    for tk, task in spaces.TASK_KEYS.items():
        fams = {c.name.split("/")[0] for c in cells[tk]}
        assert all(SPLIT[f] == "tuning" for f in fams)
        assert all(c.task == task for c in cells[tk])
        # every tuning family of the task, whatever its settings key (friction, tracking)
        assert fams == {f.name for f in atlas_families() if f.task == task
                        and f.split == "tuning"}
        # each cell on its own metric: a moving goal's mean d2 beside fixed goals' final d2
        assert {c.metric for c in cells[tk]} == {"final_d2", "mean_d2"}
    with pytest.raises(ValueError, match="held out"):
        _cfg(kinds=("adapt-id",), families=("push-mass", "push-latency"))


def test_a_tiny_adaptation_sweep_is_paired_with_rl_only_and_exports_adapt_settings(
    tmp_path: pathlib.Path, request: pytest.FixtureRequest
) -> None:
    """Two trials of each law on push-mass (4 cells), 1 sweep seed, 6 steps: each pair is
    the composed controller's metric minus RL-only's on the same cell and seed, the value
    the objective of their means, and the choice is written under every settings key of
    push, as ADAPT_SETTINGS is keyed."""
    from esdrl.control.adapt import law_spec
    from esdrl.experiments.settings import ADAPT_SETTINGS, es_params
    from esdrl.experiments.store import read_store

    out = tmp_path / "run"
    before = json.dumps(ADAPT_SETTINGS, default=dict, sort_keys=True)
    cfg = _cfg(kinds=("adapt-id", "adapt-es-frame"), trials={"task-push": 2}, rungs=(1,))
    s = run_optuna_sweep(out, cfg)
    assert set(s["studies"]) == {"task-push/adapt-id", "task-push/adapt-es-frame"}
    rl = read_store(out / "baseline")
    rl_metric = {(r["variant"], r["seed"]): r["final_d2"] for r in rl.values()}
    for kind in spaces.ADAPT_KINDS:
        rows = _trials(s, kind)
        assert len(rows) == 2 and all(r["state"] == "COMPLETE" for r in rows)
        assert rows[0]["committed"] == ES_SETTINGS_VERSION  # ADAPT_SETTINGS' is trial 0
        for r in rows:
            assert len(r["pairs"]) == N_CELLS and r["seeds"] == [10**6]
            p = spaces.params_of(kind, r)
            recs = read_store(out / "episodes" / f"task-push__{kind}" / spaces.params_hash(p))
            mine = {(x["variant"], x["seed"]): x for x in recs.values()}
            assert all(x["controller"] == KINDS[kind].controller for x in mine.values())
            for c, seed, d in r["pairs"]:
                assert d == pytest.approx(mine[(c, seed)]["final_d2"] - rl_metric[(c, seed)])
            assert r["value"] == pytest.approx(spaces.objective_value(
                list(r["deltas"].values())))
        best = s["best"]["task-push"][KINDS[kind].label]
        law = KINDS[kind].law
        assert law is not None
        for sk in spaces.task_settings_keys("push"):
            entry = s["adapt_settings"][sk][law]
            assert entry == best["params"]
            # what ADAPT_SETTINGS would hold: es_params reads it back as the law's params
            got = es_params(sk, KINDS[kind].controller, adapt={sk: {law: entry}})
            assert got.law_params == law_spec(law).params_type.from_dict(entry)  # type: ignore[union-attr]
    # the sweep writes results, never the table
    assert json.dumps(ADAPT_SETTINGS, default=dict, sort_keys=True) == before
    assert "task-push" not in s["settings"] and not s["settings"]
    data = read_results(out / "optuna_sweep.json")
    assert data["adapt_settings"] == json.loads(json.dumps(s["adapt_settings"]))
    assert {c["family"] for c in data["cells"]["task-push"]} == set(FAMS)
    assert (out / "optuna_sweep_task-push.png").stat().st_size > 0
