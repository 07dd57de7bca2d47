"""``esdrl sweep``: the ES settings of every controller, and the adaptation laws' settings
(one per task, for ``ADAPT_SETTINGS``), chosen by Optuna on sweep seeds.

=============  ===============================================================
module         what it holds
=============  ===============================================================
``spaces``     the studies' kinds, search spaces, the old grids, the objective
``study``      the config, the journal the studies live in, their samplers
``run``        worker processes running trials, pruning, resume
``export``     every trial and each study's choice: JSON, CSV, one figure each
=============  ===============================================================

A recipe on the shared layer (jobs, store, runner, policies); it imports no other recipe.
The committed evidence is ``sweeps/tuning/optuna_sweep.json`` (the older kinds) and
``sweeps/rescue/rescue_sweep.json`` (es-rescue); the settings they chose are
:data:`esdrl.experiments.settings.ES_SETTINGS` (which file chose which kind:
:data:`esdrl.experiments.settings.SWEEP_FILES`).
"""

from __future__ import annotations

from esdrl.experiments.sweep.export import FORMAT, choose, export, read_results
from esdrl.experiments.sweep.run import run_optuna_sweep
from esdrl.experiments.sweep.spaces import (
    ADAPT_KINDS,
    DEFAULT_TRIALS,
    DTS,
    KINDS,
    OBJECTIVE,
    OLD_GRIDS,
    SPACES,
    TASK_KEYS,
    committed_params,
    grid_size,
    parse_trials,
    study_name,
)
from esdrl.experiments.sweep.study import JOURNAL_FILE, OptunaSweepConfig

__all__ = [
    "ADAPT_KINDS",
    "DEFAULT_TRIALS",
    "DTS",
    "FORMAT",
    "JOURNAL_FILE",
    "KINDS",
    "OBJECTIVE",
    "OLD_GRIDS",
    "SPACES",
    "TASK_KEYS",
    "OptunaSweepConfig",
    "choose",
    "committed_params",
    "export",
    "grid_size",
    "parse_trials",
    "read_results",
    "run_optuna_sweep",
    "study_name",
]
