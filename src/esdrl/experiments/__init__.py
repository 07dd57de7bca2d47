"""The paper's experiments (E0-E4) and beyond, run for every controller, in one command.

=================  =============================================================
module             what it holds
=================  =============================================================
``specs``          the experiments' envs, horizons and seeds (E0-E4)
``episode``        building an env from a spec, running one episode
``metrics``        per-episode metrics and their across-seed summaries
                   (the intervals and tests themselves: :mod:`esdrl.stats`)
``runner``         episode jobs, worker processes, the resumable JSONL store
``settings``       the committed, versioned ES settings (chosen by the sweep)
``optuna_sweep``   ``esdrl sweep``: Optuna studies (TPE or the old grid) that choose
                   the settings of every controller on sweep seeds
``sweep``          the old fixed grid (ES-DRL, ES-only) and the horizons it shares
``variant_sweep``  the old successive-halving grid of es-goal and es-residual
``labels``         controllers' display names and colours
``figures``        Fig. push, Fig. PickAndPlace, d2(t) bands, the forest plot
``report``         report.md / report.html: the answer first, then the claims
                   checked from the data
``reproduce``      ``esdrl reproduce``: all of the above
``atlas``          ``esdrl atlas``: controllers x policy rungs x shifts x severities
``commands``       the ``reproduce``, ``sweep`` and ``atlas`` subcommands of ``esdrl``
=================  =============================================================
"""

from __future__ import annotations

from esdrl.experiments.metrics import Trajectory, episode_metrics, mean_ci, wilson_interval
from esdrl.experiments.reproduce import ReproduceConfig, ReproduceResult, reproduce
from esdrl.experiments.specs import EXPERIMENTS, eval_seeds, experiment_variants, sweep_seeds

__all__ = [
    "EXPERIMENTS",
    "ReproduceConfig",
    "ReproduceResult",
    "Trajectory",
    "episode_metrics",
    "eval_seeds",
    "experiment_variants",
    "mean_ci",
    "reproduce",
    "sweep_seeds",
    "wilson_interval",
]
