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

from typing import TYPE_CHECKING

from esdrl import _lazy

if TYPE_CHECKING:
    from esdrl.experiments.atlas.claims import compare_cells
    from esdrl.experiments.atlas.plan import AtlasConfig, plan_atlas
    from esdrl.experiments.atlas.run import AtlasResult, run_atlas
    from esdrl.experiments.atlas.rungs import policy_rungs
    from esdrl.experiments.families import (
        FAMILIES,
        Family,
        Severity,
        atlas_families,
        family_names,
        register_family,
    )

__all__ = [
    "FAMILIES",
    "AtlasConfig",
    "AtlasResult",
    "Family",
    "Severity",
    "atlas_families",
    "compare_cells",
    "family_names",
    "plan_atlas",
    "policy_rungs",
    "register_family",
    "run_atlas",
]

# Handed on when first used: a plugin registering a family loads families.py alone.
__getattr__, __dir__ = _lazy.attributes(__name__, {
    "compare_cells": "esdrl.experiments.atlas.claims",
    "FAMILIES": "esdrl.experiments.families",
    "Family": "esdrl.experiments.families",
    "Severity": "esdrl.experiments.families",
    "atlas_families": "esdrl.experiments.families",
    "family_names": "esdrl.experiments.families",
    "register_family": "esdrl.experiments.families",
    "policy_rungs": "esdrl.experiments.atlas.rungs",
    "AtlasConfig": "esdrl.experiments.atlas.plan",
    "plan_atlas": "esdrl.experiments.atlas.plan",
    "AtlasResult": "esdrl.experiments.atlas.run",
    "run_atlas": "esdrl.experiments.atlas.run",
})
