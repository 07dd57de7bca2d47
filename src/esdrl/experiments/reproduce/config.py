"""What one ``esdrl reproduce`` run is: :class:`ReproduceConfig`, validated at construction.

Read by the run (:mod:`esdrl.experiments.reproduce.run`) and the report
(:mod:`esdrl.experiments.reproduce.report`), written to ``run.json``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from esdrl.control import (
    DEFAULT_REACQUIRE_AFTER,
    REGISTRY,
    controller_names,
    default_controllers,
)
from esdrl.experiments.recipe import RecipeConfig, refuse_duplicates
from esdrl.experiments.settings import ES_SETTINGS, ES_SETTINGS_VERSION
from esdrl.experiments.specs import EXPERIMENTS

__all__ = ["FULL_SEEDS", "QUICK_SEEDS", "ReproduceConfig", "read_sweep_file"]

FULL_SEEDS, QUICK_SEEDS = 30, 8


@dataclass(frozen=True)
class ReproduceConfig(RecipeConfig):
    """Settings of one ``reproduce`` run (written to ``run.json``); ``seeds`` per cell
    default to 30 full, 8 quick."""

    quick: bool = False
    """Fewer seeds and shorter horizons (specs' quick column)."""
    experiments: tuple[str, ...] = EXPERIMENTS
    controllers: tuple[str, ...] = field(
        default_factory=lambda: default_controllers("reproduce"))
    """Default: every registered controller with ``in_reproduce`` (a plugin's included; the
    composed ones, ``rl+id`` etc., only when named)."""
    policy_push: str | None = None
    """Policy for push, any policy argument (:mod:`esdrl.rl.loaders`); default the shipped
    one."""
    policy_pnp: str | None = None
    """Policy for pick-and-place; default the shipped one."""
    reacquire_after: int = DEFAULT_REACQUIRE_AFTER
    figures: bool = True
    es_settings: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None
    """Override of :data:`esdrl.experiments.settings.ES_SETTINGS` (e.g. by the sweep)."""
    settings_version: str = ES_SETTINGS_VERSION
    compare_readings: bool = True
    """Also run ES-DRL with the other reading's best setting on E0-E3 (``readings.json``)."""
    sweep_file: str | None = None
    """Sweep results to summarise in the report (default: the committed sweeps that chose the
    shipped settings, :data:`esdrl.experiments.settings.SWEEP_FILES`)."""
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        refuse_duplicates(self, ("experiments", "controllers"), "a cell would count twice")
        bad = [c for c in self.controllers if c not in REGISTRY]
        if bad:
            raise ValueError(f"controllers {bad} unknown; known: {list(controller_names())}")
        bad = [e for e in self.experiments if e not in EXPERIMENTS]
        if bad:
            raise ValueError(f"experiments {bad} unknown; known: {list(EXPERIMENTS)}")
        if not self.experiments or not self.controllers:
            raise ValueError(
                f"experiments={tuple(self.experiments)!r}, controllers="
                f"{tuple(self.controllers)!r}: name at least one of each"
            )
        if self.sweep_file is not None:
            read_sweep_file(self.sweep_file)  # read by the report, at the end: checked now
        super().__post_init__()  # the size, before any work

    def default_seeds(self) -> int:
        return QUICK_SEEDS if self.quick else FULL_SEEDS

    def to_dict(self) -> dict[str, Any]:
        """The config as ``run.json`` records it, the ES settings table written out."""
        d = super().to_dict()
        d["es_settings"] = _plain(self.es_settings if self.es_settings else ES_SETTINGS)
        return d


def _plain(m: Any) -> Any:
    if isinstance(m, Mapping):
        return {k: _plain(v) for k, v in m.items()}
    return m


def read_sweep_file(path: str | Path) -> dict[str, Any]:
    """A sweep results file (the ``.json`` ``esdrl sweep`` writes): a JSON object, else a
    ``ValueError`` naming the file and what is wrong with it."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as err:
        raise ValueError(f"sweep_file {str(path)!r}: cannot be read "
                         f"({err.strerror or err})") from None
    except UnicodeDecodeError as err:
        raise ValueError(f"sweep_file {str(path)!r}: not UTF-8 text (byte {err.start})") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"sweep_file {str(path)!r}: not JSON ({err.msg}, line {err.lineno}); "
                         "give the .json esdrl sweep wrote") from None
    except RecursionError:
        raise ValueError(f"sweep_file {str(path)!r}: nested too deeply to read") from None
    if not isinstance(data, dict):
        raise ValueError(f"sweep_file {str(path)!r}: not a JSON object; give the .json esdrl "
                         "sweep wrote")
    return data
