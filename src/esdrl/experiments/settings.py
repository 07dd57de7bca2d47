"""The ES settings ``esdrl reproduce`` uses: one per scenario and controller kind, versioned.

Chosen by ``esdrl sweep`` (:mod:`esdrl.experiments.optuna_sweep`: one Optuna study per
scenario and kind) on sweep seeds disjoint from the evaluation seeds; the evidence is
committed in ``sweeps/optuna_sweep.json`` (``.csv``, and a figure per scenario), and
``tests/test_experiments.py`` checks that the tables below are that file's choice. One
setting serves every seed of a scenario (never tuned per seed). ``"es-drl"`` is used by
both ES-DRL controllers, ``"es"`` by ES-only; which kind a controller reads is its
``settings_kind`` in :data:`esdrl.control.REGISTRY`. ``"es-goal"`` and ``"es-residual"``
have bound = rho or Delta and start = t0 or t_c. E4 uses the nominal task's setting
(chosen without the shift). Versions 3-4 came from the old fixed grids
(``sweeps/es_sweep.json``, ``sweeps/variants_sweep.json``, kept as history). Bump
:data:`ES_SETTINGS_VERSION` with any change: it is part of every episode's config hash, so
``reproduce`` recomputes the affected episodes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from esdrl.control import ControllerParams, controller_spec

__all__ = [
    "ALT_READING_SETTINGS",
    "ES_SETTINGS",
    "ES_SETTINGS_VERSION",
    "SETTINGS_KEYS",
    "es_params",
]

_REF_DT = 2.0 * math.pi / (10.0 * 1.75)  # 10 samples per period of the fastest dither


def _p(alpha: float, k: float, dt: float, reading: str) -> Mapping[str, Any]:
    return MappingProxyType({"alpha": alpha, "k": k, "dt": dt, "reading": reading})


def _o(alpha: float, k: float, dt: float, bound: float, start: str) -> Mapping[str, Any]:
    return MappingProxyType({"alpha": alpha, "k": k, "dt": dt, "bound": bound, "start": start})


SETTINGS_KEYS = (
    "push", "pick-and-place", "push-friction-patches", "push-friction-patches-circle",
    "pick-and-place-track3d",
)

ES_SETTINGS_VERSION = "4"

ES_SETTINGS: Mapping[str, Mapping[str, Mapping[str, Any]]] = MappingProxyType({
    "push": {
        "es-drl": _p(0.1, 3.0, _REF_DT, "direct"),
        "es": _p(3.0, 100.0, _REF_DT, "direct"),
        "es-goal": _o(0.0003, 10.0, _REF_DT, 0.015, "t0"),
        "es-residual": _o(0.01, 100.0, 2 * _REF_DT, 0.05, "t0"),
    },
    "pick-and-place": {
        "es-drl": _p(1.0, 30.0, _REF_DT, "direct"),
        "es": _p(3.0, 100.0, _REF_DT, "direct"),
        "es-goal": _o(0.0001, 100.0, _REF_DT, 0.015, "t0"),
        "es-residual": _o(0.03, 100.0, 2 * _REF_DT, 1.0, "t_c"),
    },
    "push-friction-patches": {
        "es-drl": _p(0.3, 30.0, _REF_DT / 2, "direct"),
        "es": _p(3.0, 100.0, _REF_DT, "direct"),
        "es-goal": _o(0.0003, 100.0, 2 * _REF_DT, 0.015, "t0"),
        "es-residual": _o(0.01, 30.0, 4 * _REF_DT, 0.05, "t0"),
    },
    "push-friction-patches-circle": {
        "es-drl": _p(1.0, 30.0, _REF_DT / 2, "direct"),
        "es": _p(3.0, 30.0, _REF_DT, "direct"),
        "es-goal": _o(0.0003, 10.0, _REF_DT, 0.015, "t_c"),
        "es-residual": _o(0.001, 10.0, _REF_DT, 0.05, "t0"),
    },
    "pick-and-place-track3d": {
        "es-drl": _p(0.3, 300.0, _REF_DT, "direct"),
        "es": _p(0.1, 300.0, _REF_DT, "direct"),
        "es-goal": _o(0.0001, 10.0, 4 * _REF_DT, 0.045, "t_c"),
        "es-residual": _o(0.01, 100.0, 2 * _REF_DT, 0.45, "t_c"),
    },
})

#: The best ES-DRL setting of the *other* reading of eq. es_update per scenario (the same
#: sweep's ``increment`` studies), run beside the default on the evaluation seeds so the
#: report compares both readings.
ALT_READING_SETTINGS: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    "push": _p(0.1, 100.0, _REF_DT, "increment"),
    "pick-and-place": _p(0.1, 300.0, _REF_DT, "increment"),
    "push-friction-patches": _p(0.1, 30.0, _REF_DT, "increment"),
    "push-friction-patches-circle": _p(0.1, 10.0, _REF_DT, "increment"),
    "pick-and-place-track3d": _p(0.1, 30.0, _REF_DT / 2, "increment"),
})


def es_params(
    settings_key: str, controller: str,
    settings: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
) -> ControllerParams | None:
    """The ES parameters of ``controller`` in scenario ``settings_key`` (None for RL-only)."""
    spec = controller_spec(controller)
    if spec.settings_kind is None:
        return None
    table = ES_SETTINGS if settings is None else settings
    if settings_key not in table:
        raise ValueError(f"no ES setting for {settings_key!r}; known: {sorted(table)}")
    if spec.settings_kind not in table[settings_key]:
        raise ValueError(f"no {spec.settings_kind!r} setting for {settings_key!r}; known: "
                         f"{sorted(table[settings_key])}")
    return spec.params_from_dict(table[settings_key][spec.settings_kind])
