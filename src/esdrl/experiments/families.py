"""The shift families: one distribution shift each, at four or more severities, and the split.

Shared by the atlas (which maps every controller over them) and the sweep (which chooses
every ES setting on sweep seeds of the *tuning* families only). Every family names its
task, the ES setting it uses (its settings key's), the metric its comparisons use (final d2
for a fixed goal, mean d2 for a moving one), which side of the split it is on
(:data:`SPLIT`) and its severities, mildest first; the first is the
nominal one (no shift, or the paper's setting where the family extends a paper scenario).

==========================  ====================================================  =========
family                      shift (severities, nominal first)                     horizon
==========================  ====================================================  =========
``push-far-friction``       E1's layout, far band's mu 1.5 (E1), 3, 5, 10         250 / 120
``push-offgoal-friction``   goal outside the training goal box, >= 2/3 of the     250 / 120
                            path on the far band; its mu 1 (stock), 3, 5, 10
``push-mass``               block mass x1, x3, x10, x30 (2 kg stock)              100 / 60
``push-gain``               Cartesian gain on x, y, z: 1, 0.5, 0.25, 0.1          100 / 60
``push-reverse-x|y|xy``     sign of x / y / both reversed from step k: never,     100 / 60
                            30, 10, 0
``push-circle-speed``       E2's circle (r 0.05 m), period 200 (E2), 100, 50, 25  300 / 150
``push-circle-radius``      E2's patches, circle about (1.30, 0.75), period 200,  300 / 150
                            radius 0.05, 0.10, 0.15, 0.20 m
``pnp-mass``                as push                                               100 / 60
``pnp-gain``                as push                                               100 / 60
``pnp-reverse-x|y|xy``      as push                                               100 / 60
``pnp-track-speed``         eq. goalPP with T_xy 500 (E3), 250, 125, 62.5 steps   500 / 200
``push|pnp-rotation``       planar command rotated by 0, 30, 60, 90, 135 degrees  100 / 60
``push|pnp-goal-bias``      the goal the policy sees is 0, 2, 4, 8 cm off         100 / 60
``push|pnp-block-bias``     the block the policy sees is 0, 1, 2, 4 cm off        100 / 60
``push|pnp-gain-drift``     gain drifting over 50 steps from 1 to 1, 0.5, 0.2,    100 / 60
                            0.05
``push|pnp-latency``        the whole action applied k = 0, 1, 2, 3 steps late    100 / 60
``push|pnp-deadzone``       Cartesian commands |a_i| below w dropped (the rest    100 / 60
                            kept): w = 0, 0.1, 0.2, 0.4 action units
``push|pnp-rotation-late``  planar command rotated 90 degrees from step k:        100 / 60
                            never, 40, 20, 10
``push|pnp-gain-x|y``       gain on x (y) alone 1, 0.5, 0.3, 0.1, the other 1     100 / 60
``push|pnp-action-bias``    (b, b, 0) added to the Cartesian command, b = 0,      100 / 60
                            0.1, 0.2, 0.4 action units
``push|pnp-gripper-noise``  white noise on the gripper position seen, sigma 0,    100 / 60
                            0.005, 0.01, 0.02 m
``pnp-friction-low|high``   block-table mu 1 (stock), 0.5, 0.2, 0.1 / 1, 2, 5,    100 / 60
                            10 (the pick-and-place DR policy's 0.1-10)
==========================  ====================================================  =========

**The split** (:data:`SPLIT`, the one place it is written down). Every ES setting and every
supervisor parameter is chosen by ``esdrl sweep`` on sweep seeds of the *tuning* families,
shifted severities included (a setting chosen on the nominal task alone is tuned for the
regime where ES is not needed); nothing is chosen on evaluation seeds or on *held-out*
families, which the atlas reports apart ("never tuned here"). The held-out side holds two
mechanisms that no tuning family has (a biased block reading, a drifting gain) and sisters
of tuned ones (reversal of y or of both axes where x is tuned; the off-goal friction layout
where the far-friction one is tuned; the circle's radius where its speed is tuned). Every
settings key keeps at least one tuning family. The bias wrappers draw the bias's direction
per episode from the episode's generator (:mod:`esdrl.envs.wrappers`).

Issue 36's new families (latency through friction in the table) are held out, every one:
they were written into :data:`SPLIT` before any controller had run on them, chosen to break
the assumptions of an adaptation layer that estimates a fixed linear map from the command to
the gripper's motion (a delay, a deadzone, a map that changes mid-episode, unequal axes, an
offset, a noisy position reading) and, for friction, the shift the pick-and-place DR policy
was trained on. They are not in the quick atlas (:attr:`Family.quick`): ``atlas --quick``
runs what it ran before; the full atlas runs every registered family, these included.

Horizons (full / quick) are sized to the task: a trained push takes about 50 steps on the
nominal task, so the nominal-task families get twice that; the friction families carry a
27-30 cm push that slowed or adapting controllers need longer for (E1 uses 400); the moving
goals get 1.5 circles of the nominal period and one xy period of the track.

Every family is one :func:`register_family` call, the package's own as a plugin's
(:mod:`esdrl.plugins`): a :class:`Family` with its task, severities, metric, ES settings
key, horizons (full / quick) and its side of the tuning split. :func:`atlas_families`
lists them in registration order, sized for the run; an unknown name lists the known ones.

Physics: friction above about mu 3 is soft in MuJoCo's default contacts (the block sinks
at rest) until the per-band contact settings of issue 8 section 2 land in
:mod:`esdrl.envs`; the families ask for the severities regardless.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from itertools import pairwise
from types import MappingProxyType
from typing import Any, Literal

from esdrl.control.base import Task
from esdrl.envs.registry import (
    SCENARIOS,
    TASKS,
    check_env_kwargs,
    env_task,
    is_registered,
    scenario_config,
    wrapper_class,
)
from esdrl.experiments.episode import EnvSpec

__all__ = [
    "FAMILIES",
    "METRICS",
    "OFFGOAL_EDGES",
    "OFFGOAL_GOAL",
    "OFFGOAL_START",
    "RADIUS_CENTER",
    "SPLIT",
    "SPLITS",
    "Family",
    "Severity",
    "atlas_families",
    "families_on_env",
    "family",
    "family_names",
    "is_wrapper_shift",
    "register_family",
    "select_families",
]

#: What a family's comparisons read: final d2 (fixed goal) or mean d2 (moving goal).
METRICS = ("final_d2", "mean_d2")
#: The sides of the tuning split: families ES settings may be chosen on, and those kept
#: out of every choice (reported apart as never tuned on).
Split = Literal["tuning", "held-out"]
SPLITS: tuple[Split, ...] = ("tuning", "held-out")


@dataclass(frozen=True)
class Severity:
    """One severity of a family: its label, value (for axes; None if not numeric), env."""

    label: str
    value: float | None
    env: EnvSpec


@dataclass(frozen=True)
class Family:
    """A shift at increasing severities (``severities[0]`` is the nominal one).

    The severities' env specs take their horizon from ``horizons`` when the atlas sizes
    the family for a run (:meth:`sized`).
    """

    name: str
    task: Task
    description: str
    axis: str
    """What the severity is, with its unit (figure axis label)."""
    settings_key: str
    """The ES setting (:mod:`esdrl.experiments.settings`) used at every severity."""
    metric: str
    """``final_d2`` (fixed goal) or ``mean_d2`` (moving goal): what comparisons use."""
    severities: tuple[Severity, ...]
    horizons: tuple[int, int] = (100, 60)
    """Episode length in steps of the full run and of ``--quick``."""
    split: Split = "tuning"
    """``"tuning"`` (settings are chosen on its sweep seeds) or ``"held-out"`` (never)."""
    quick: bool = True
    """Whether ``atlas --quick`` runs it (:func:`atlas_families`); the full atlas runs all."""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or "," in self.name:
            raise ValueError(f"family name must be a non-empty string without ',', got "
                             f"{self.name!r}")
        if self.task not in TASKS:
            raise ValueError(f"family {self.name!r}: task {self.task!r} unknown; known: "
                             f"{sorted(TASKS)}")
        if self.metric not in METRICS:
            raise ValueError(f"family {self.name!r}: metric {self.metric!r} must be one of "
                             f"{METRICS}")
        if self.split not in SPLITS:
            raise ValueError(f"family {self.name!r}: split {self.split!r} must be one of "
                             f"{SPLITS}")
        if not isinstance(self.quick, bool):
            raise ValueError(f"family {self.name!r}: quick {self.quick!r} must be True or "
                             "False")
        h = self.horizons
        if (len(h) != 2 or any(isinstance(x, bool) or not isinstance(x, int) or x < 1
                               for x in h)):
            raise ValueError(f"family {self.name!r}: horizons {h!r} must be two integers "
                             ">= 1 (full, quick)")
        if len(self.severities) < 4:
            raise ValueError(f"family {self.name!r} needs >= 4 severities, got "
                             f"{len(self.severities)}")
        labels = [s.label for s in self.severities]
        if len(set(labels)) != len(labels):
            raise ValueError(f"family {self.name!r} repeats a severity label: {labels}")
        values = [s.value for s in self.severities if s.value is not None]
        if any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
               for v in values):
            raise ValueError(f"family {self.name!r}: severity values {values} must be finite "
                             "numbers (or None)")
        steps = [b - a for a, b in pairwise(values)]
        if not (all(d > 0 for d in steps) or all(d < 0 for d in steps)):
            raise ValueError(f"family {self.name!r}: severity values {values} must be strictly "
                             "increasing or strictly decreasing (the figures' axis)")

    def sized(self, *, quick: bool = False, max_horizon: int | None = None) -> Family:
        """This family with every severity's horizon set for a full or quick run (cut to
        ``max_horizon`` if given)."""
        h = self.horizons[1] if quick else self.horizons[0]
        h = h if max_horizon is None else min(h, max_horizon)
        return replace(self, severities=tuple(
            replace(s, env=replace(s.env, horizon=h)) for s in self.severities))


_FAMILIES: dict[str, Family] = {}
#: The registered families' names, rebound by :func:`register_family` (a name imported
#: before a plugin registers one is a snapshot: :func:`family_names` is always current).
FAMILIES: tuple[str, ...] = ()


def _check_env(fam: str, env: EnvSpec) -> None:
    """An env a family names must exist now, not fail later in a worker."""
    if env.name in SCENARIOS or any(s.env_id == env.name for s in SCENARIOS.values()):
        scenario_config(env.name, **dict(env.kwargs))
    elif not is_registered(env.name):
        raise ValueError(f"family {fam!r}: env {env.name!r} is neither a registered "
                         f"Gymnasium id nor a scenario ({sorted(SCENARIOS)})")
    else:
        check_env_kwargs(env.name, env.kwargs, f"family {fam!r}: env {env.name!r} kwargs")
    for w, _ in env.wrappers:
        wrapper_class(w)


def register_family(fam: Family, *, replace: bool = False) -> Family:
    """Add a shift family to the atlas (after the registered ones).

    Checked now: the settings key is one the ES settings have, every severity's env is a
    registered id or scenario (scenario parameters validated) and its wrappers are
    registered. A taken name is an error unless ``replace``.
    """
    global FAMILIES
    from esdrl.experiments.settings import ES_SETTINGS

    if not isinstance(fam, Family):
        raise TypeError(f"register_family needs a Family, got {type(fam).__name__}")
    if fam.name in _FAMILIES and not replace:
        raise ValueError(f"family {fam.name!r} is already registered (pass replace=True to "
                         "replace it)")
    if fam.settings_key not in ES_SETTINGS:
        raise ValueError(f"family {fam.name!r}: settings_key {fam.settings_key!r} unknown; "
                         f"known: {sorted(ES_SETTINGS)}")
    for sev in fam.severities:
        _check_env(fam.name, sev.env)
    _FAMILIES[fam.name] = fam
    FAMILIES = tuple(_FAMILIES)
    return fam


def family(name: str) -> Family:
    """The registered family ``name`` (unsized); an unknown name lists the known ones."""
    if name not in _FAMILIES:
        raise ValueError(f"unknown atlas family {name!r}; known: {list(_FAMILIES)}")
    return _FAMILIES[name]


def family_names() -> tuple[str, ...]:
    """The registered families' names, in the order the atlas lists them."""
    return tuple(_FAMILIES)


#: Geometry of ``push-offgoal-friction``: a near band x 1.05-1.24 at the stock mu 1 and a
#: far band x 1.24-1.55; the block starts at x 1.16 (+-2 cm) and is pushed +x to x 1.46,
#: so 0.22 of the 0.28-0.32 m path (69-79%) is on the far band; y 0.98 is outside the
#: training goals' y 0.599-0.899 (and x 1.46 inside their x 1.213-1.513).
OFFGOAL_EDGES = (1.05, 1.24, 1.55)
OFFGOAL_GOAL = (1.46, 0.98)
OFFGOAL_START = (1.16, 0.98)
#: Centre of the radius family's circle: radius 0.20 m still keeps every goal 5 cm inside
#: the table edges and within the reach box (x 1.10-1.50, y 0.55-0.95).
RADIUS_CENTER = (1.30, 0.75)

#: Steps over which the gain-drift family's gain goes from 1 to its final value.
GAIN_DRIFT_STEPS = 50
#: The late-rotation families' angle (degrees) about z.
LATE_ROTATION_DEGREES = 90.0

_TAG = {"push": "push", "pick-and-place": "pnp"}
#: Horizons (full, quick) by kind of family (module docstring).
_H_FRICTION, _H_NOMINAL, _H_CIRCLE, _H_TRACK = (250, 120), (100, 60), (300, 150), (500, 200)


def _g(x: float) -> str:
    return f"{x:g}"


def _scenario(name: str, kwargs: Mapping[str, Any]) -> EnvSpec:
    return EnvSpec(name, kwargs=dict(kwargs))


def _wrapped(env_id: str, wrapper: str, kw: Mapping[str, Any]) -> EnvSpec:
    """The task ``env_id`` under one registered wrapper with keywords ``kw``."""
    return EnvSpec(env_id, wrappers=((wrapper, dict(kw)),))


def _nominal_task_families(task: Task) -> list[Family]:
    env_id, tag = TASKS[task], _TAG[task]
    nominal = EnvSpec(env_id)

    out = [
        Family(
            f"{tag}-mass", task, f"{task}, block mass scaled (stock 2 kg)", "block mass scale",
            task, "final_d2",
            (Severity("x1", 1.0, nominal),
             *(Severity(f"x{_g(s)}", s, _wrapped(env_id, "MassScale", {"scale": s}))
               for s in (3.0, 10.0, 30.0))),
            horizons=_H_NOMINAL,
        ),
        Family(
            f"{tag}-gain", task, f"{task}, Cartesian actuation gain on x, y and z",
            "actuation gain on x, y, z", task, "final_d2",
            (Severity("1", 1.0, nominal),
             *(Severity(_g(g), g, _wrapped(env_id, "ActuationGain", {"gains": [g, g, g]}))
               for g in (0.5, 0.25, 0.1))),
            horizons=_H_NOMINAL,
        ),
    ]
    for axes, gains in (("x", [-1.0, 1.0, 1.0]), ("y", [1.0, -1.0, 1.0]),
                        ("xy", [-1.0, -1.0, 1.0])):
        out.append(Family(
            f"{tag}-reverse-{axes}", task,
            f"{task}, sign of the {axes} command(s) reversed from step k on",
            "reversal step k (steps)", task, "final_d2",
            (Severity("never", None, nominal),
             *(Severity(f"k={k}", float(k),
                        _wrapped(env_id, "ActuationGain", {"gains": gains, "switch_step": k}))
               for k in (30, 10, 0))),
            horizons=_H_NOMINAL,
        ))
    out += [
        Family(
            f"{tag}-rotation", task, f"{task}, planar (x, y) command rotated about z",
            "rotation of the planar command (degrees)", task, "final_d2",
            (Severity("0", 0.0, nominal),
             *(Severity(_g(d), d, _wrapped(env_id, "ActionRotation", {"degrees": d}))
               for d in (30.0, 60.0, 90.0, 135.0))),
        ),
        Family(
            f"{tag}-goal-bias", task,
            f"{task}, the goal the policy sees off by a fixed distance (direction per episode)",
            "goal bias (m)", task, "final_d2",
            (Severity("0", 0.0, nominal),
             *(Severity(_g(b), b, _wrapped(env_id, "GoalBias", {"distance": b}))
               for b in (0.02, 0.04, 0.08))),
        ),
        Family(
            f"{tag}-block-bias", task,
            f"{task}, the block the policy sees off by a fixed distance (direction per episode)",
            "block bias (m)", task, "final_d2",
            (Severity("0", 0.0, nominal),
             *(Severity(_g(b), b, _wrapped(env_id, "BlockBias", {"distance": b}))
               for b in (0.01, 0.02, 0.04))),
        ),
        Family(
            f"{tag}-gain-drift", task,
            f"{task}, Cartesian gain drifting from 1 to a final value over {GAIN_DRIFT_STEPS} "
            "steps", "final gain of the drift", task, "final_d2",
            (Severity("1", 1.0, nominal),
             *(Severity(_g(g), g, _wrapped(env_id, "GainDrift", {"final_gain": g,
                                                        "steps": GAIN_DRIFT_STEPS}))
               for g in (0.5, 0.2, 0.05))),
        ),
    ]
    return [replace(f, split=SPLIT[f.name]) for f in out]


def _plant_families(task: Task) -> list[Family]:
    """The held-out families of ``task`` written to break the adaptation layer's
    assumptions (module docstring); none is in the quick atlas."""
    env_id, tag = TASKS[task], _TAG[task]
    nominal = EnvSpec(env_id)

    out = [
        Family(
            f"{tag}-latency", task,
            f"{task}, the whole action applied k steps late (zero action for the first k)",
            "action latency k (steps)", task, "final_d2",
            (Severity("0", 0.0, nominal),
             *(Severity(str(k), float(k), _wrapped(env_id, "ActionLatency", {"steps": k}))
               for k in (1, 2, 3))),
        ),
        Family(
            f"{tag}-deadzone", task,
            f"{task}, Cartesian commands below a width dropped per axis (the rest kept)",
            "deadzone width (action units)", task, "final_d2",
            (Severity("0", 0.0, nominal),
             *(Severity(_g(w), w, _wrapped(env_id, "ActionDeadzone", {"width": w}))
               for w in (0.1, 0.2, 0.4))),
        ),
        Family(
            f"{tag}-rotation-late", task,
            f"{task}, planar command rotated {_g(LATE_ROTATION_DEGREES)} degrees about z from "
            "step k on", "rotation start k (steps)", task, "final_d2",
            (Severity("never", None, nominal),
             *(Severity(f"k={k}", float(k), _wrapped(
                 env_id, "ActionRotation", {"degrees": LATE_ROTATION_DEGREES, "switch_step": k}))
               for k in (40, 20, 10))),
        ),
    ]
    for axis, i in (("x", 0), ("y", 1)):
        def gains(g: float, i: int = i) -> list[float]:
            return [g if j == i else 1.0 for j in range(3)]

        out.append(Family(
            f"{tag}-gain-{axis}", task,
            f"{task}, Cartesian gain on {axis} alone (the other axes' 1)",
            f"actuation gain on {axis}", task, "final_d2",
            (Severity("1", 1.0, nominal),
             *(Severity(_g(g), g, _wrapped(env_id, "ActuationGain", {"gains": gains(g)}))
               for g in (0.5, 0.3, 0.1))),
        ))
    out += [
        Family(
            f"{tag}-action-bias", task,
            f"{task}, a constant (b, b, 0) added to the Cartesian command, then clipped",
            "action bias b on x and y (action units)", task, "final_d2",
            (Severity("0", 0.0, nominal),
             *(Severity(_g(b), b, _wrapped(env_id, "ActionBias", {"bias": [b, b, 0.0]}))
               for b in (0.1, 0.2, 0.4))),
        ),
        Family(
            f"{tag}-gripper-noise", task,
            f"{task}, white Gaussian noise on the gripper position the policy sees",
            "gripper position noise sigma (m)", task, "final_d2",
            (Severity("0", 0.0, nominal),
             *(Severity(_g(s), s, _wrapped(env_id, "GripperNoise", {"sigma": s}))
               for s in (0.005, 0.01, 0.02))),
        ),
    ]
    if task == "pick-and-place":
        for side, mus in (("low", (0.5, 0.2, 0.1)), ("high", (2.0, 5.0, 10.0))):
            out.append(Family(
                f"{tag}-friction-{side}", task,
                f"{task}, block-table friction mu on the whole table (stock 1)",
                "block-table mu", task, "final_d2",
                (Severity("1", 1.0, nominal),
                 *(Severity(_g(m), m, _wrapped(env_id, "BlockFriction", {"mu": m})) for m in mus)),
            ))
    return [replace(f, split=SPLIT[f.name], quick=False) for f in out]


def _package_families() -> list[Family]:
    fp, fpc = "push-friction-patches", "push-friction-patches-circle"
    push: list[Family] = [
        Family(
            "push-far-friction", "push",
            "push over E1's bands (mu 0.8 / 1.2 / far), fixed goal (1.47, 0.75) on the far band",
            "far band's mu", fp, "final_d2",
            tuple(Severity(_g(m), m, _scenario(fp, {"mu": (0.8, 1.2, m)}))
                  for m in (1.5, 3.0, 5.0, 10.0)),
            horizons=_H_FRICTION,
        ),
        Family(
            "push-offgoal-friction", "push",
            f"push from {OFFGOAL_START} to {OFFGOAL_GOAL} (outside the training goal box), "
            ">= 2/3 of the path on the far band",
            "far band's mu", fp, "final_d2",
            tuple(Severity(_g(m), m, _scenario(fp, {
                "mu": (1.0, m), "edges": OFFGOAL_EDGES, "goal_xy": OFFGOAL_GOAL,
                "block_start": OFFGOAL_START})) for m in (1.0, 3.0, 5.0, 10.0)),
            horizons=_H_FRICTION,
        ),
        *_nominal_task_families("push"),
        Family(
            "push-circle-speed", "push",
            "push over E2's bands, goal circling (1.45, 1.00) at r 0.05 m",
            "circle period (steps)", fpc, "mean_d2",
            tuple(Severity(_g(p), p, _scenario(fpc, {"circle_period": p}))
                  for p in (200.0, 100.0, 50.0, 25.0)),
            horizons=_H_CIRCLE,
        ),
        Family(
            "push-circle-radius", "push",
            f"push over E2's bands, goal circling {RADIUS_CENTER} with period 200 steps",
            "circle radius (m)", fpc, "mean_d2",
            tuple(Severity(_g(r), r, _scenario(fpc, {
                "circle_center": RADIUS_CENTER, "circle_radius": r}))
                for r in (0.05, 0.10, 0.15, 0.20)),
            horizons=_H_CIRCLE,
        ),
        *_plant_families("push"),
    ]
    pnp: list[Family] = [
        *_nominal_task_families("pick-and-place"),
        Family(
            "pnp-track-speed", "pick-and-place",
            "pick-and-place, goal on eq. goalPP (r 0.15 m, A_z 0.2 m, T_z 4000) at faster T_xy",
            "track period T_xy (steps)", "pick-and-place-track3d", "mean_d2",
            tuple(Severity(_g(t), t, _scenario("pick-and-place-track3d", {"t_xy": t}))
                  for t in (500.0, 250.0, 125.0, 62.5)),
            horizons=_H_TRACK,
        ),
        *_plant_families("pick-and-place"),
    ]
    return [replace(f, split=SPLIT[f.name]) for f in push + pnp]


#: Which side of the split each family is on (module docstring): the one place it is written.
SPLIT: Mapping[str, Split] = MappingProxyType({
    # push
    "push-far-friction": "tuning", "push-offgoal-friction": "held-out",
    "push-mass": "tuning", "push-gain": "tuning",
    "push-reverse-x": "tuning", "push-reverse-y": "held-out", "push-reverse-xy": "held-out",
    "push-circle-speed": "tuning", "push-circle-radius": "held-out",
    "push-rotation": "tuning", "push-goal-bias": "tuning",
    "push-block-bias": "held-out", "push-gain-drift": "held-out",
    # pick-and-place
    "pnp-mass": "tuning", "pnp-gain": "tuning",
    "pnp-reverse-x": "tuning", "pnp-reverse-y": "held-out", "pnp-reverse-xy": "held-out",
    "pnp-track-speed": "tuning",
    "pnp-rotation": "tuning", "pnp-goal-bias": "tuning",
    "pnp-block-bias": "held-out", "pnp-gain-drift": "held-out",
    # issue 36 item 6: written here before any controller had run on them (every one
    # held out; none is in the quick atlas)
    **{f"{tag}-{name}": "held-out" for tag in ("push", "pnp")
       for name in ("latency", "deadzone", "rotation-late", "gain-x", "gain-y",
                    "action-bias", "gripper-noise")},
    "pnp-friction-low": "held-out", "pnp-friction-high": "held-out",
})


for _fam in _package_families():
    register_family(_fam)


def atlas_families(*, quick: bool = False, max_horizon: int | None = None,
                   every: bool = False) -> list[Family]:
    """The registered families, with the full or quick horizons (cut to ``max_horizon`` if
    given): every one for a full run, those with :attr:`Family.quick` for a quick one (all of
    them, quick-sized, with ``every``: families a quick run names explicitly)."""
    return [f.sized(quick=quick, max_horizon=max_horizon) for f in _FAMILIES.values()
            if f.quick or not quick or every]


def is_wrapper_shift(fam: Family) -> bool:
    """Whether every severity of ``fam`` is its task's nominal env under wrappers (so the
    family can shift any env of the task, :func:`families_on_env`)."""
    return all(s.env.name == TASKS[fam.task] and not s.env.kwargs for s in fam.severities)


def families_on_env(families: Sequence[Family], env_id: str,
                    env_kwargs: Mapping[str, Any] | None = None, *,
                    task: str | None = None) -> list[Family]:
    """The families as shifts of your env: each family of ``env_id``'s task whose every
    severity builds the task's nominal env (the wrapper shifts: mass, gain, reversal,
    rotation, the biases, the drift, and issue 36's latency, deadzone, late rotation,
    per-axis gain, action bias, gripper noise and block friction) gets ``env_id`` with
    ``env_kwargs`` in its place,
    the wrappers kept. Families on a scenario's own env (friction bands, moving goals) and
    the other task's are left out. ``task`` is needed for an id esdrl does not know.

    >>> fams = families_on_env(atlas_families(), "esdrl/FetchPushFrictionPatches-v0",
    ...                        {"mu": [1.0, 1.0, 2.0]})
    >>> fams[0].name, fams[0].severities[1].env.name, dict(fams[0].severities[1].env.kwargs)
    ('push-mass', 'esdrl/FetchPushFrictionPatches-v0', {'mu': [1.0, 1.0, 2.0]})
    """
    t = env_task(env_id, task)
    kw = dict(env_kwargs or {})
    out = []
    for f in families:
        if f.task != t or not is_wrapper_shift(f):
            continue
        sevs = tuple(replace(s, env=replace(s.env, name=env_id, kwargs=kw))
                     for s in f.severities)
        for s in sevs:
            _check_env(f.name, s.env)
        out.append(replace(f, severities=sevs,
                           description=f"{f.description}, on {env_id}"
                           + (f" {json.dumps(kw, sort_keys=True)}" if kw else "")))
    if not out:
        raise ValueError(f"env {env_id!r}: none of the families "
                         f"{[f.name for f in families]} is a wrapper shift of the {t} task, "
                         "so none can run on it")
    return out


def select_families(names: Sequence[str] | None, families: Sequence[Family]) -> list[Family]:
    """The named families (all if None); an unknown name lists the known ones."""
    if names is None:
        return list(families)
    known = {f.name: f for f in families}
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"unknown atlas famil{'y' if len(bad) == 1 else 'ies'} {bad}; "
                         f"known: {list(known)}")
    return [known[n] for n in names]
