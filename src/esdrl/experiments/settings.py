"""The ES settings ``esdrl reproduce`` and the atlas use: one per scenario and controller
kind, versioned.

Chosen by ``esdrl sweep`` (:mod:`esdrl.experiments.sweep`: one Optuna study per scenario
and kind) on sweep seeds disjoint from the evaluation seeds, each setting judged on every
severity of its settings key's *tuning* families against RL-only, never on a held-out
family (:mod:`esdrl.experiments.sweep.spaces`). The evidence is committed in ``sweeps/``:
``sweeps/tuning/optuna_sweep.json`` for the five older kinds (version 7),
``sweeps/rescue/rescue_sweep.json`` for es-rescue, whose approach arm (kind
``rescue-reach``) version 8 adds on pick-and-place, and ``sweeps/rescue-watch/`` for
es-rescue with its plant watch on push and pick-and-place (version 9);
``sweeps/adapt/optuna_sweep.json`` for the adaptation laws (:data:`ADAPT_SETTINGS`);
:data:`SWEEP_FILES` says which file chose which kind (and key), and
``tests/test_settings.py`` checks that the tables below are those files' choices. One
setting serves every seed of a scenario (never tuned per seed).
``"es-drl"`` is used by both ES-DRL controllers, ``"es"`` by ES-only; which kind a
controller reads is its ``settings_kind`` in :data:`esdrl.control.REGISTRY`. ``"es-goal"``
and ``"es-residual"`` have bound = rho or Delta and start = t0 or t_c. E4 uses the nominal
task's setting (chosen without the shift). The sweeps that chose versions 3-6
(``sweeps/history/``) are kept as history. Bump :data:`ES_SETTINGS_VERSION` with any
change: every ``run.json`` records it. An episode's key hashes the episode's own setting,
not the version, so a new version recomputes exactly the episodes whose setting changed
and reuses every other one. :func:`settings_sha256` is the content hash that every
``run.json`` records beside the version (:mod:`esdrl.experiments.provenance`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from esdrl.control import AdaptedParams, ControllerParams, controller_spec
from esdrl.control.adapt import law_spec
from esdrl.control.es_action import REF_DT, REF_OMEGAS

__all__ = [
    "ADAPT_SETTINGS",
    "ADAPT_SWEEP_FILE",
    "ALT_READING_SETTINGS",
    "ES_SETTINGS",
    "ES_SETTINGS_VERSION",
    "SETTINGS_KEYS",
    "SWEEP_FILES",
    "es_params",
    "settings_sha256",
    "sweep_file",
    "sweep_files",
]

def _p(alpha: float, k: float, dt: float, reading: str) -> Mapping[str, Any]:
    """An ES-DRL or ES-only setting (every :class:`~esdrl.control.ESParams` field, so the
    table's content hash is the sweep's choice's)."""
    return MappingProxyType({"alpha": alpha, "k": k, "dt": dt, "omegas": REF_OMEGAS,
                             "reading": reading, "dither": "cos"})


def _o(alpha: float, k: float, dt: float, bound: float, start: str) -> Mapping[str, Any]:
    """An es-goal or es-residual setting (every :class:`~esdrl.control.OffsetESParams`
    field)."""
    return MappingProxyType({"alpha": alpha, "k": k, "dt": dt, "bound": bound, "start": start,
                             "omegas": REF_OMEGAS, "dither": "cos"})


def _r(**kw: Any) -> Mapping[str, Any]:
    """An es-rescue setting (:class:`esdrl.control.RescueParams` fields)."""
    return MappingProxyType(kw)


# es-rescue on push and pick-and-place: the choice of sweeps/rescue-watch/rescue_sweep.json,
# the action half with the plant watch (flip detector, probation, slow-plant guard), with
# the approach arm (ES on d1 before contact) on pick-and-place (version 9); on push it beat
# the goal half that version 8 shipped (sweeps/rescue/) on the same seeds, cells and
# objective. The other keys: the choice of sweeps/rescue/rescue_sweep.json (version 8).
_RESCUE_PUSH = _r(
    alpha=0.11322371298989871, k=18.11477563446849, dt=0.7180783208205241, window=20,
    eps=0.002, growth=0.05, recency=10, release=10, trust=0.1, still=0.01, half="action",
    bound=0.1, omegas=(1.0, 1.375, 1.75), dither="cos",
    flip_steps=3, flip_c=0.5, flip_min=0.005, probation=10, probation_rise=0.05,
    slow_gain=0.1,
)
_RESCUE_PICK_AND_PLACE = _r(
    alpha=0.07144144916420499, k=156.2762724107782, dt=0.7180783208205241, window=30,
    eps=0.005, growth=0.03, recency=20, release=20, trust=0.1, still=0.01, half="action",
    bound=0.1, omegas=(1.0, 1.375, 1.75), dither="cos",
    reach_alpha=0.04970244545111909, reach_k=454.4640397041921,
    flip_steps=2, flip_c=0.1, flip_min=0.02, probation=10, probation_rise=0.05,
    slow_gain=0.2,
)
_RESCUE_PUSH_FRICTION_PATCHES = _r(
    alpha=2.2929376727007286e-05, k=477.3905932713817, dt=0.7180783208205241, window=20,
    eps=0.005, growth=0.02, recency=50, release=10, trust=0.05, still=0.01, half="goal",
    bound=0.09033870183637283,
    omegas=(1.0, 1.375, 1.75), dither="cos",
)
_RESCUE_PUSH_FRICTION_PATCHES_CIRCLE = _r(
    alpha=0.05816690967022541, k=396.8489459063094, dt=0.7180783208205241, window=10, eps=0.005,
    growth=0.05, recency=10, release=20, trust=0.03, still=0.01, half="action", bound=0.1,
    omegas=(1.0, 1.375, 1.75), dither="cos",
)
_RESCUE_PICK_AND_PLACE_TRACK3D = _r(
    alpha=0.06681252643241749, k=43.3687168069999, dt=1.4361566416410483, window=20, eps=0.005,
    growth=0.05, recency=5, release=10, trust=0.05, still=0.01, half="action", bound=0.1,
    omegas=(1.0, 1.375, 1.75), dither="cos",
)


_RESCUE_V8, _RESCUE_V9 = "rescue/rescue_sweep.json", "rescue-watch/rescue_sweep.json"

#: settings kind -> the committed sweep results file (in ``sweeps/``) whose choice it is, or,
#: for a kind whose keys two sweeps chose, settings key -> file (:func:`sweep_file`). Every
#: sweep judged each setting on every severity of the key's tuning families against RL-only
#: (:mod:`esdrl.experiments.sweep.spaces`), on the same sweep seeds.
SWEEP_FILES: Mapping[str, str | Mapping[str, str]] = MappingProxyType({
    "es-drl": "tuning/optuna_sweep.json", "es": "tuning/optuna_sweep.json",
    "es-goal": "tuning/optuna_sweep.json", "es-residual": "tuning/optuna_sweep.json",
    "es-rescue": MappingProxyType({
        "push": _RESCUE_V9, "pick-and-place": _RESCUE_V9,
        "push-friction-patches": _RESCUE_V8, "push-friction-patches-circle": _RESCUE_V8,
        "pick-and-place-track3d": _RESCUE_V8,
    }),
})


def sweep_file(kind: str, key: str) -> str:
    """The committed sweep results file (in ``sweeps/``) that chose ``kind`` in ``key``."""
    f = SWEEP_FILES[kind]
    return f if isinstance(f, str) else f[key]


def sweep_files() -> tuple[str, ...]:
    """Every file of :data:`SWEEP_FILES`, once each, in its order (the ES settings'
    evidence; the adaptation laws' is :data:`ADAPT_SWEEP_FILE`)."""
    out: dict[str, None] = {}
    for f in SWEEP_FILES.values():
        out.update(dict.fromkeys([f] if isinstance(f, str) else f.values()))
    return tuple(out)


SETTINGS_KEYS = (
    "push", "pick-and-place", "push-friction-patches", "push-friction-patches-circle",
    "pick-and-place-track3d",
)

ES_SETTINGS_VERSION = "9"

ES_SETTINGS: Mapping[str, Mapping[str, Mapping[str, Any]]] = MappingProxyType({
    "push": {
        "es-drl": _p(0.19810196189828097, 26.707906128481273, REF_DT, "increment"),
        "es": _p(0.41796216620854915, 1.2806934530035434, 2 * REF_DT, "direct"),
        "es-goal": _o(
            8.103653893098864e-05, 4.815744393813202, 2 * REF_DT, 0.02211481242647902, "t0"),
        "es-residual": _o(
            0.01, 100.0, 2 * REF_DT, 0.05, "t0"),
        "es-rescue": _RESCUE_PUSH,
    },
    "pick-and-place": {
        "es-drl": _p(0.31837297273275067, 67.3292994875695, 2 * REF_DT, "direct"),
        "es": _p(0.07668322343760564, 1.305554326990823, REF_DT, "direct"),
        "es-goal": _o(
            0.00019348460123937053, 154.1158039221248, REF_DT / 2, 0.0073877739329479665, "t_c"),
        "es-residual": _o(
            0.0029479256926785496, 5.76988399177199, REF_DT, 0.0959946040038823, "t_c"),
        "es-rescue": _RESCUE_PICK_AND_PLACE,
    },
    "push-friction-patches": {
        "es-drl": _p(0.08518009396431775, 1.809910286573059, REF_DT / 2, "increment"),
        "es": _p(1.5365709548865887, 339.6605485688396, REF_DT / 2, "direct"),
        "es-goal": _o(
            0.0014711690869678, 1.0245958987705899, 2 * REF_DT, 0.012449303631593883, "t_c"),
        "es-residual": _o(
            0.04916854818288374, 1.3448020850907734, 4 * REF_DT, 0.026729109041091985, "t0"),
        "es-rescue": _RESCUE_PUSH_FRICTION_PATCHES,
    },
    "push-friction-patches-circle": {
        "es-drl": _p(0.0018938594430157136, 7.1833938466178235, REF_DT, "increment"),
        "es": _p(3.0, 30.0, REF_DT, "direct"),
        "es-goal": _o(
            0.0014706932846897912, 3.08137202857961, REF_DT, 0.010457695115406484, "t_c"),
        "es-residual": _o(
            0.004224944734251951, 111.04879400503573, REF_DT / 2, 0.07530025295077959, "t_c"),
        "es-rescue": _RESCUE_PUSH_FRICTION_PATCHES_CIRCLE,
    },
    "pick-and-place-track3d": {
        "es-drl": _p(0.1997501487092767, 201.5844025341112, REF_DT, "direct"),
        "es": _p(0.051018661681220726, 362.07251349382705, REF_DT / 2, "direct"),
        "es-goal": _o(
            0.0005774081627933362, 49.367899719306344, REF_DT / 4, 0.0061827420057041695, "t_c"),
        "es-residual": _o(
            0.0009924891747556217, 44.467032949148546, REF_DT / 2, 0.6504781229634612, "t_c"),
        "es-rescue": _RESCUE_PICK_AND_PLACE_TRACK3D,
    },
})

#: The best ES-DRL setting of the *other* reading of eq. es_update per scenario (the same
#: sweep's study of the reading that lost there), run beside the default on the evaluation
#: seeds so the report compares both readings.
ALT_READING_SETTINGS: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    "push": _p(4.669414281879769, 95.38743452538769, REF_DT / 4, "direct"),
    "pick-and-place": _p(0.9941500758065795, 2.3289565285376717, 4 * REF_DT, "increment"),
    "push-friction-patches": _p(6.546579755868357, 77.57568123143982, REF_DT / 4, "direct"),
    "push-friction-patches-circle": _p(7.340969147542464, 4.283763730784549, REF_DT / 2, "direct"),
    "pick-and-place-track3d": _p(0.03296570909263788, 88.18754473805382, 4 * REF_DT, "increment"),
})


def _law(**kw: Any) -> Mapping[str, Any]:
    return MappingProxyType(kw)


# The adaptation laws' settings, the choice of the committed sweep (ADAPT_SWEEP_FILE):
# one per task, judged on every tuning family of the task on sweep seeds.
_ID_PUSH = _law(
    model="full", lam=0.9, p0=0.9304321429596657, u_min=0.4, reach_margin=0.02,
    table_clearance=0.03, s_min=2.0, sigma_min=0.05, engage=0.6, release=0.1, full_ratio=0.25,
    err_lam=0.85, resid_rel=0.6, resid_abs=0.1, reset_after=1, arm_after=5,
)
_FRAME_PUSH = _law(
    alpha=0.011952127659438878, k=0.5081577812929117, dt=0.35903916041026207,
    omegas=[1.0, 1.1875, 1.375, 1.5625, 1.75], dither="cos", cost="prediction", signs=True,
    phi_max=3.141592653589793, log_gain_max=1.3862943611198906, u_min=0.25,
    table_clearance=0.03, ema=0.85, engage_error=0.1, release_error=0.03, engage_steps=2,
    release_steps=10,
)
_ID_PICK_AND_PLACE = _law(
    model="hybrid", lam=0.8, p0=0.07404450713611323, u_min=0.4, reach_margin=0.02,
    table_clearance=0.03, s_min=2.0, sigma_min=0.05, engage=0.3, release=0.1, full_ratio=0.75,
    err_lam=0.85, resid_rel=0.6, resid_abs=0.1, reset_after=2, arm_after=5,
)
_FRAME_PICK_AND_PLACE = _law(
    alpha=0.01013179944799242, k=2.5979281912869734, dt=0.35903916041026207,
    omegas=[1.0, 1.375, 1.75], dither="cos", cost="prediction", signs=False,
    phi_max=3.141592653589793, log_gain_max=1.3862943611198906, u_min=0.4,
    table_clearance=0.03, ema=0.7, engage_error=0.1, release_error=0.0625, engage_steps=3,
    release_steps=3,
)

#: The committed sweep results file (in ``sweeps/``) whose choice :data:`ADAPT_SETTINGS` is:
#: ``esdrl sweep --kinds adapt-id,adapt-es-frame`` (``sweeps/README.md``), its
#: ``adapt_settings`` keyed as this table is; ``tests/test_settings.py`` checks the two agree.
ADAPT_SWEEP_FILE = "adapt/optuna_sweep.json"

#: An adaptation law's setting per settings key and law kind (esdrl.control.adapt.LAWS): what
#: every composed controller (``rl+id``, ``es-rescue+es-frame``, ...) runs. One setting per
#: task: the push one serves push and its friction scenarios, the pick-and-place one
#: pick-and-place and its 3-D track.
ADAPT_SETTINGS: Mapping[str, Mapping[str, Mapping[str, Any]]] = MappingProxyType({
    key: MappingProxyType({"id": ident, "es-frame": frame})
    for keys, ident, frame in (
        (("push", "push-friction-patches", "push-friction-patches-circle"), _ID_PUSH,
         _FRAME_PUSH),
        (("pick-and-place", "pick-and-place-track3d"), _ID_PICK_AND_PLACE,
         _FRAME_PICK_AND_PLACE),
    )
    for key in keys
})


def es_params(
    settings_key: str, controller: str,
    settings: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
    adapt: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
) -> ControllerParams | None:
    """The ES parameters of ``controller`` in scenario ``settings_key`` (None for RL-only);
    for a composed controller, its inner controller's and its law's (``adapt``, default
    :data:`ADAPT_SETTINGS`; a key or law without one: the law's defaults)."""
    spec = controller_spec(controller)
    if spec.inner is not None and spec.law is not None:
        inner = es_params(settings_key, spec.inner, settings)
        lspec = law_spec(spec.law)
        table = ADAPT_SETTINGS if adapt is None else adapt
        chosen = table.get(settings_key, {}).get(spec.law)
        return AdaptedParams(
            inner=inner if not isinstance(inner, AdaptedParams) else None, law=spec.law,
            law_params=None if chosen is None else lspec.params_type.from_dict(chosen))
    if spec.settings_kind is None:
        return None
    table = ES_SETTINGS if settings is None else settings
    if settings_key not in table:
        raise ValueError(f"no ES setting for {settings_key!r}; known: {sorted(table)}")
    if spec.settings_kind not in table[settings_key]:
        raise ValueError(f"no {spec.settings_kind!r} setting for {settings_key!r}; known: "
                         f"{sorted(table[settings_key])}")
    return spec.params_from_dict(table[settings_key][spec.settings_kind])


def _canonical(x: Any) -> Any:
    """Plain JSON values, every number a float (``30`` and ``30.0`` are one setting)."""
    if isinstance(x, Mapping):
        return {str(k): _canonical(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_canonical(v) for v in x]
    if isinstance(x, int | float) and not isinstance(x, bool):
        return float(x)
    return x


def settings_sha256(
    settings: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
    alt_reading: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    """sha256 of a settings table's content (default :data:`ES_SETTINGS`) together with the
    other reading's table (default :data:`ALT_READING_SETTINGS`): the two halves of one
    settings version. Numbers compare as floats; key order does not matter."""
    blob = json.dumps({"es_settings": _canonical(ES_SETTINGS if settings is None else settings),
                       "alt_reading": _canonical(ALT_READING_SETTINGS if alt_reading is None
                                                 else alt_reading)},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()
