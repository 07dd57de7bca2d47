"""The robustness atlas: where, across shifts, severities and policy strengths, ES-DRL helps.

=================  =============================================================
module             what it holds
=================  =============================================================
``families``       the shift families and their severities (mass, gain, ...)
``ladder``         the policy ladder: every policy folder with a ``rung.json``
``compare``        paired ES-DRL-variant-minus-RL tests, Holm-corrected
``run``            ``esdrl atlas``: the jobs, the records, the outputs
``writeup``        ``atlas.md``, its answer in sentences generated from the numbers
``figures``        per-family severity curves, the heatmap of differences
=================  =============================================================
"""

from __future__ import annotations

from esdrl.experiments.atlas.compare import Comparison, compare_cells, holm
from esdrl.experiments.atlas.families import FAMILIES, Family, Severity, atlas_families
from esdrl.experiments.atlas.ladder import RUNG_FILE, Rung, policy_rungs, read_rung
from esdrl.experiments.atlas.run import AtlasConfig, AtlasResult, plan_atlas, run_atlas

__all__ = [
    "FAMILIES",
    "RUNG_FILE",
    "AtlasConfig",
    "AtlasResult",
    "Comparison",
    "Family",
    "Rung",
    "Severity",
    "atlas_families",
    "compare_cells",
    "holm",
    "plan_atlas",
    "policy_rungs",
    "read_rung",
    "run_atlas",
]
