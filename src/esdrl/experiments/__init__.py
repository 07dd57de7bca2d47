"""The paper's experiments (E0-E4) and beyond, run for every controller, in one command.

In layers, bottom up; a layer imports only those below it, and the three recipes on top
(``reproduce``, ``atlas``, ``sweep``) never import each other.

=================  =============================================================
module             what it holds
=================  =============================================================
*what an episode is*
``episode``        building an env from a spec, running one episode
``metrics``        per-episode metrics and their across-seed summaries
                   (the intervals and tests themselves: :mod:`esdrl.stats`)
``specs``          the experiments' envs, horizons and seeds (E0-E4)
``settings``       the committed, versioned ES settings (chosen by the sweep)
``user_settings``  a user's settings file (``--settings FILE``)
*the shared layer: where episodes run and where records live*
``jobs``           :class:`EpisodeJob`, policy snapshots, running one job
``store``          the checksummed, resumable episode store (``episodes.jsonl``)
``runner``         :class:`RunOptions`, :func:`execute` and the backends
``recipe``         :class:`RecipeConfig`: what every recipe's config shares
``ray_backend``    the ``ray`` backend: episodes as Ray tasks
``policies``       resolving ``--policy-push`` / ``--policy-pnp`` to snapshots
``provenance``     ``run.json``: what every run records about itself
``machine``        the machine and libraries behind a result, inside ``run.json``
*comparing and writing up*
``compare``        one paired comparison, Holm's correction, one outcome vocabulary
``document``       one document model (blocks) and its Markdown and HTML renderers
``palette``        one palette: names and colours (from the controller registry),
                   intervals, the figure saver
*recipes*
``reproduce``      ``esdrl reproduce``: E0-E4, claims, report and figures
``atlas``          ``esdrl atlas``: controllers x policy rungs x shifts x severities
``sweep``          ``esdrl sweep``: Optuna studies that choose the ES settings
``rollout``        ``esdrl rollout``: one rendered episode per controller
=================  =============================================================
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from esdrl import _lazy

if TYPE_CHECKING:
    from esdrl.experiments.metrics import Trajectory, episode_metrics, mean_ci, wilson_interval
    from esdrl.experiments.reproduce import ReproduceConfig, ReproduceResult, reproduce
    from esdrl.experiments.runner import RunOptions
    from esdrl.experiments.specs import (
        EXPERIMENTS,
        eval_seeds,
        experiment_variants,
        sweep_seeds,
    )

__all__ = [
    "EXPERIMENTS",
    "ReproduceConfig",
    "ReproduceResult",
    "RunOptions",
    "Trajectory",
    "episode_metrics",
    "eval_seeds",
    "experiment_variants",
    "mean_ci",
    "reproduce",
    "sweep_seeds",
    "wilson_interval",
]

# Handed on when first used, so that importing one submodule (a plugin importing
# esdrl.experiments.families, esdrl.cli its commands) loads only what that one needs.
__getattr__, __dir__ = _lazy.attributes(__name__, {
    "Trajectory": "esdrl.experiments.metrics",
    "episode_metrics": "esdrl.experiments.metrics",
    "mean_ci": "esdrl.experiments.metrics",
    "wilson_interval": "esdrl.experiments.metrics",
    "ReproduceConfig": "esdrl.experiments.reproduce",
    "ReproduceResult": "esdrl.experiments.reproduce",
    "reproduce": "esdrl.experiments.reproduce",
    "RunOptions": "esdrl.experiments.runner",
    "EXPERIMENTS": "esdrl.experiments.specs",
    "eval_seeds": "esdrl.experiments.specs",
    "experiment_variants": "esdrl.experiments.specs",
    "sweep_seeds": "esdrl.experiments.specs",
})
