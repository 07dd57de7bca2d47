"""The robustness atlas: where, across shifts, severities and policy strengths, ES-DRL helps.

=================  =============================================================
module             what it holds
=================  =============================================================
``families``       the shift families and their severities (mass, gain, ...)
``ladder``         the policy ladder: every policy folder with a ``rung.json``
``plan``           :class:`AtlasConfig` and the plan: rungs, jobs, record layout
``run``            ``esdrl atlas``: the jobs, the records, the outputs
``claims``         what the atlas states, computed first: the heatmap's paired
                   cells, the domain-randomisation questions, cell summaries
``writeup``        ``atlas.md``: the findings laid out as blocks, in sentences
``figures``        per-family severity curves, the heatmap of differences
=================  =============================================================

A recipe on the shared layer (jobs, store, runner); it imports no other recipe.
"""

from __future__ import annotations

from esdrl.experiments.atlas.claims import compare_cells
from esdrl.experiments.atlas.families import FAMILIES, Family, Severity, atlas_families
from esdrl.experiments.atlas.ladder import policy_rungs
from esdrl.experiments.atlas.plan import AtlasConfig, plan_atlas
from esdrl.experiments.atlas.run import AtlasResult, run_atlas

__all__ = [
    "FAMILIES",
    "AtlasConfig",
    "AtlasResult",
    "Family",
    "Severity",
    "atlas_families",
    "compare_cells",
    "plan_atlas",
    "policy_rungs",
    "run_atlas",
]
