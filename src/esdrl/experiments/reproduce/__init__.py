"""``esdrl reproduce``: the paper's experiments E0-E4 for every controller, and the report.

=============  ===============================================================
module         what it holds
=============  ===============================================================
``config``     :class:`ReproduceConfig`, what one run is
``run``        :func:`reproduce`: the jobs, the records, the results files
``claims``     what the report states, computed first: summaries, comparisons,
               the paper's claims and their verdicts, the answer
``report``     ``report.md`` / ``report.html``: the findings laid out as blocks
``figures``    Fig. push, Fig. PickAndPlace, d2(t) bands, the forest plot
=============  ===============================================================

A recipe on the shared layer (jobs, store, runner, policies); it imports no other recipe.
"""

from __future__ import annotations

from esdrl.experiments.reproduce.config import FULL_SEEDS, QUICK_SEEDS, ReproduceConfig
from esdrl.experiments.reproduce.run import (
    CSV_FIELDS,
    ReproduceResult,
    build_jobs,
    build_reading_jobs,
    reproduce,
)

__all__ = [
    "CSV_FIELDS",
    "FULL_SEEDS",
    "QUICK_SEEDS",
    "ReproduceConfig",
    "ReproduceResult",
    "build_jobs",
    "build_reading_jobs",
    "reproduce",
]
