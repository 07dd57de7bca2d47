"""TensorBoard logging of a training run's epoch rows (``esdrl train --tensorboard DIR``).

One scalar per numeric column of ``metrics.csv`` (tag ``train/<column>``), at step =
epoch, plus the run's config as text once. ``metrics.csv`` stays the record; this is a
view of it for people who watch runs in TensorBoard. It needs the ``tensorboard`` package
(``pip install 'esdrl[tensorboard]'``); the writer itself is torch's.

Not for: anything the trainer reads back (resume relies on the checkpoint only). A resumed
run appends a new event file to the same folder; epochs redone after a kill are logged
again at the same step.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["TensorBoardLogger"]


class TensorBoardLogger:
    """Writes epoch rows to TensorBoard event files in ``log_dir``.

    Args:
        log_dir: Folder for the event files (created if missing).
        config: Written once as the ``config`` text (JSON), if given.
    """

    def __init__(self, log_dir: str | Path, config: Mapping[str, Any] | None = None) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise ValueError("--tensorboard needs the tensorboard package: "
                             "pip install 'esdrl[tensorboard]'") from None
        self.log_dir = Path(log_dir)
        self._writer = SummaryWriter(log_dir=str(self.log_dir))
        if config is not None:
            text = json.dumps(dict(config), indent=1, default=str)
            self._writer.add_text("config", f"```\n{text}\n```", global_step=0)

    def log_epoch(self, row: Mapping[str, Any]) -> None:
        """One metrics row: every number in it except ``epoch``, which is the step."""
        step = int(row["epoch"])
        for key, value in row.items():
            if key == "epoch" or isinstance(value, bool) or not isinstance(value, int | float):
                continue
            self._writer.add_scalar(f"train/{key}", float(value), global_step=step)
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()
