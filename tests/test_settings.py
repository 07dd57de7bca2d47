"""The committed ES settings (esdrl.experiments.settings): every controller's, in every
settings key, is the choice of the committed sweep named for its kind."""

from __future__ import annotations

import json
import pathlib

import esdrl  # noqa: F401  (registers the envs)
from esdrl.control import ESParams, OffsetESParams
from esdrl.experiments.settings import ALT_READING_SETTINGS, ES_SETTINGS


def test_committed_settings_are_the_sweeps_choice() -> None:
    """Every controller's committed setting, and the other ES-DRL reading's, is the choice
    of the committed sweep named for its kind in ``SWEEP_FILES`` (the old grid files are
    history)."""
    from esdrl.control import REGISTRY
    from esdrl.experiments.settings import SWEEP_FILES, sweep_file, sweep_files
    from esdrl.experiments.sweep import read_results

    sweeps = pathlib.Path(__file__).resolve().parents[1] / "sweeps"
    kinds = {s.settings_kind: s for s in REGISTRY.values() if s.settings_kind is not None}
    assert set(SWEEP_FILES) == set(kinds)
    files = {f: read_results(sweeps / f) for f in sweep_files()}
    used = set()
    for key, per in ES_SETTINGS.items():
        assert set(per) == set(kinds), key
        for kind, params in per.items():
            spec = kinds[kind]
            used.add(sweep_file(kind, key))
            chosen = files[sweep_file(kind, key)]["settings"][key][kind]
            assert spec.params_from_dict(params) == spec.params_from_dict(chosen), (key, kind)
    assert used == set(files)  # no file named that chose nothing
    data = files[sweep_file("es-drl", "push")]
    assert set(data["alt_reading"]) == set(ALT_READING_SETTINGS)
    for key, params in ALT_READING_SETTINGS.items():
        assert ESParams.from_dict(params) == ESParams.from_dict(data["alt_reading"][key])
        # the other reading: not the one the sweep chose for this key (per key, not one for all)
        assert params["reading"] != data["chosen"][key]["es-drl"] == ES_SETTINGS[key]["es-drl"][
            "reading"]


def test_es_rescue_on_push_beats_the_goal_half_it_replaced_on_the_same_footing() -> None:
    """Version 9's push es-rescue (the action half with the plant watch, from the
    rescue-watch sweep, which ran the action-half kinds only) against version 8's (the goal
    half, from the rescue sweep): the same sweep seeds, tuning cells and RL-only baseline,
    so their objective values compare, and the new one is lower."""
    from esdrl.experiments.settings import sweep_file
    from esdrl.experiments.sweep import read_results

    sweeps = pathlib.Path(__file__).resolve().parents[1] / "sweeps"
    new = read_results(sweeps / sweep_file("es-rescue", "push"))
    old = read_results(sweeps / "rescue/rescue_sweep.json")
    assert new["seeds"] == old["seeds"]
    assert new["cells"]["push"] == old["cells"]["push"]
    assert new["rl_baseline"]["push"] == old["rl_baseline"]["push"]
    goal = old["best"]["push"]["es-rescue goal"]
    assert goal["kind"] == "rescue-goal" and goal["is_chosen"]
    chosen = [b for label, b in new["best"]["push"].items()
              if label != "chosen" and b["is_chosen"]]
    assert len(chosen) == 1 and chosen[0]["kind"] == "rescue-action"
    assert chosen[0]["n"] == goal["n"] and chosen[0]["mean"] < goal["mean"]
    assert ES_SETTINGS["push"]["es-rescue"]["half"] == "action"


def test_adaptation_settings_are_the_adaptation_sweeps_choice() -> None:
    """ADAPT_SETTINGS is the committed adaptation sweep's ``adapt_settings``, law by law and
    key by key, each a valid setting of its law (the dataclass round trip)."""
    from esdrl.control.adapt import law_spec
    from esdrl.experiments.settings import ADAPT_SETTINGS, ADAPT_SWEEP_FILE, SETTINGS_KEYS
    from esdrl.experiments.sweep import read_results

    sweeps = pathlib.Path(__file__).resolve().parents[1] / "sweeps"
    chosen = read_results(sweeps / ADAPT_SWEEP_FILE)["adapt_settings"]
    assert set(ADAPT_SETTINGS) == set(chosen) == set(SETTINGS_KEYS)
    for key, per in ADAPT_SETTINGS.items():
        assert set(per) == set(chosen[key]) == {"id", "es-frame"}, key
        for law, params in per.items():
            cls = law_spec(law).params_type
            assert cls.from_dict(dict(params)) == cls.from_dict(chosen[key][law]), (key, law)
            assert cls.from_dict(dict(params)) != cls(), (key, law)  # a choice, not defaults


def test_committed_variant_settings_are_the_sweeps_choice() -> None:
    from esdrl.experiments.settings import SWEEP_FILES

    sweeps = pathlib.Path(__file__).resolve().parents[1] / "sweeps"
    assert SWEEP_FILES["es-goal"] == SWEEP_FILES["es-residual"]
    data = json.loads((sweeps / SWEEP_FILES["es-goal"]).read_text())
    for key, per in data["settings"].items():
        for name in ("es-goal", "es-residual"):
            assert OffsetESParams.from_dict(ES_SETTINGS[key][name]) == OffsetESParams.from_dict(
                per[name])
