"""es-rescue: the policy acts until its progress fails; only then does bounded ES take over.

The paper's ES-DRL hands over at the first contact, which puts ES in charge exactly where a
policy that still works would have finished the task. es-rescue keeps the policy in charge
and watches its progress on the measured cost d2_t = |p_obj - g_t|; ES takes the three
Cartesian channels only when the policy stops making progress after it has touched (push)
or grasped (pick-and-place) the block, and gives them back as soon as ES itself stops
helping. With a policy that succeeds, the trigger never fires and every action is the
policy's, bit for bit.

Trigger (RL mode, beta_t = 1). Let t_s be the last step carrying the task's switch signal
(contact for push, grasp for pick-and-place; :data:`esdrl.control.base.SWITCH_SIGNAL`) and
n_t the number of RL steps since the first signal or since the last return to RL. ES takes
over at step t (beta_t = 0) when

    d2_t > d*,   t - t_s <= R,   n_t > W,   |g_t - g_{t-W}| < s,   and
    stall:   d2_{t-W} - d2_t < eps                      (less than eps of progress in W steps)
    or growth: d2_t - min_{t-W <= j <= t} d2_j > delta  (the block is being carried away)

with d* the success distance (0.05 m). Before the first signal the trigger is disarmed: the
approach is the policy's, whatever it does. With a moving goal (|g_t - g_{t-W}| >= s) d2
carries the goal's motion rather than the policy's progress, so the policy keeps the arm.

Handoff, and the two ES halves (``RescueParams.half``):

``"action"``
    ES takes the three Cartesian channels: the action at the handoff is the policy's,
    a^ES_{t_h} = a^RL_{t_h} (eq. es_init), the gripper command a^RL_{t_h,3} is held (a grasp
    is kept), and then bounded ES of eq. (es_update) in the ``direct`` reading
    (:class:`~esdrl.control.es_action.ActionES`) moves the commanded gripper position on
    J_t = d2_t, at most dt sqrt(alpha omega_i) action units (times 5 cm) per step on axis i,
    which :class:`RescueParams` keeps well under one action unit.
``"goal"``
    The policy keeps acting, on the goal g_t + theta_t (es-goal's shift, started only now):
    theta_{t_h} = 0, theta_{t+1} = clip(theta_t + dt sqrt(alpha omega_i) cos(omega_i s_t +
    k d2_t), -rho, rho) (eq. uESopt), so the policy's own skill carries the correction of a
    steady offset: a biased goal or block reading, a weak or drifting gain.

Release (ES mode), checked at every ES step, in this order:

    trust region: d2_t > d2_{t_h} + Delta   -> RL, and no new handoff in this episode
    ES stall:     no eps improvement of min d2 since t_h for 2W steps  -> RL  (action half)
    contact lost: t - t_s > L                                       -> RL  (action half)

so ES never keeps the arm once it has made d2 more than Delta worse than where the policy
had left it (the trust region), and a return to RL re-arms the trigger only after another W
RL steps. The goal
half is released by the trust region only: its policy is in the loop and may leave the block
to walk around it.

The approach arm (optional, ``RescueParams.reach_alpha > 0``; off by default, on in the
shipped pick-and-place setting since settings version 8).
Settings version 9 turns the plant watch (below) on for push and pick-and-place, with the
action half on push. Before the
first switch signal the trigger above is disarmed, so a policy that never reaches the block
(a rotated or reversed action frame from the first step) is never rescued. The approach
arm watches the reaching distance d1_t = |p_ee - p_obj| instead: ES takes the three
Cartesian channels at step t (beta_t = 0, reason ``reach-stall`` or ``reach-growth``) when

    no switch signal yet,   d1_t > d1*,   n_t > W,   and
    stall:   d1_{t-W} - d1_t < eps    or    growth: d1_t - min_{t-W <= j <= t} d1_j > delta

with d1* = :data:`REACH_NEAR` (the gripper is at the block), and n_t the RL steps since the
start or the last return. ES is then eq. (es_update), direct reading, on J_t = d1_t with
its own alpha and k (``reach_alpha``, ``reach_k``), warm-started at a^RL_t (eq. es_init);
the gripper channel stays the policy's, which opens and closes as it sees the gripper at
the block. It returns the arm to the policy at the first switch signal (which arms the
trigger above), when d1_t > d1_{t_h} + Delta (trust region: no approach arm again this
episode), or when min d1 has not improved by eps for 2W steps.

The plant watch (optional, three parts; every one off by default, and off the
controller's actions and records are what they were before it existed). The controller
knows what it commanded and the observation gives the gripper position p_t =
``obs["observation"][:3]`` at every step, so with the commanded displacement
u_t = 0.05 ``a_t[:3]``
(metres; a_t the action sent, whoever chose it) and the realised one d_t = p_{t+1} - p_t,

    flip step:   |u_t| >= u_min   and   d_t . u_t < -c |u_t|^2                   (eq. flip)

says the plant moved against the command. Steps with |u_t| < u_min neither count nor break
a run (a still or dithering command says nothing about the plant's sign); a step of
|u_t| >= u_min that is not a flip step ends it.

``flip_steps`` (n > 0): the flip detector. Once n flip steps have come in a row, the plant
is taken to be reversed (a policy handed the arm back would carry the block the wrong way):
in RL mode, armed as the trigger is (a switch signal within R steps, d2_t > d*, no trust
region spent), ES takes over at once (reason ``"flip"``: no W-step wait, no stall needed);
from then on, and also when the run completes while ES already holds the arm, the es-stall
and contact-lost releases are dropped for the rest of the episode, so only the trust region
gives the arm back. The detector watches every step, whoever commands: ES's own commands
(direct reading: the action is theta, started at a^RL) count as the policy's do. Before the
first switch signal it counts but hands nothing over (ES on d2 has no block to move): a
plant reversed from step 0 is left to the approach arm, and a run still complete at the
first signal hands over at once. A flip needs d_t . u_t < 0: a weak or slow plant (d_t
along u_t) never makes one, nor does a frame rotated by less than 90 degrees.

``probation`` (P > 0): after an es-stall release at t_b, for P steps, a rise
d2_t > d2_{t_b} + r (``probation_rise``) hands the arm to ES for good (reason
``"probation"``, the same for-good ES as after a flip): the policy took the arm back and made
things worse, which a reversed plant does within a few steps.

``slow_gain`` (g_s > 0): the slow-plant guard of the stall trigger. At a low actuation gain
(pnp-gain 0.1: the wrapper scales the command by 0.1, the plant cannot move faster) the
policy needs many steps for what takes it one at full gain, a regrasp above all, and d2
stays flat meanwhile; the stall trigger, whose eps and W are calibrated at full gain, fires
in the middle of such a regrasp, and ES, whose dither moves d2 through the same weak plant,
then loses a block the policy would have carried to the goal. Measured on diagnosis seeds
3,000,000-3,000,019 (pnp-gain 0.1, the shipped policy, the committed setting): RL-only 7/20,
es-rescue 5/20; the two lost successes were stall handoffs at t = 43-49, in a regrasp, after
which RL-only's policy carried the block 1 cm a step to the goal. The gain is measured where
the plant can be read cleanly: on the approach (every step before the first switch signal,
free motion, the policy commanding large moves), over the steps with |u_t| >= u_min,

    g_hat = sum d_t . u_t / sum |u_t|^2,    e^2 = sum |d_t - g_hat u_t|^2 / sum |u_t|^2

(least squares of d on u along the command). The plant is slow when at least W such steps
were seen and 0 < g_hat <= g_s, e <= g_hat (the gripper moved along the command, within 45
degrees of it on average, at a gain of at most g_s); from then on no "stall" handoff is made
in the episode, neither the trigger's on d2 nor the approach arm's on d1, whose approach is
slow for the same reason (each one vetoed is recorded in :attr:`RescueSupervisor.vetoes`).
"Growth" is not vetoed (a weak plant that carries the block away is still a failure), nor
is the flip detector (a weak plant is not a reversed one: d_t . u_t > 0, so eq. flip does
not hold). Even at full gain the mocap realises about 0.63 of the command in one step
(g_hat 0.60-0.64 on nominal approaches), 0.06 at gain 0.1 and 0.16 at 0.25, so g_s is on
that scale; a rotated frame at 60 degrees has g_hat about 0.3 but e about 0.47 (outside the
cone), and a short approach (fewer than W counted steps) is not a slow one. With g_s = 0.2
the committed setting is RL-only's at pnp-gain 0.1 on 50 diagnosis seeds (17/50, mean final
d2 0.1370 against 0.1369 m; es-rescue without it 14/50, 0.1550 m) and on the 90 rung
(16/50, 0.1372 m, both; without it 14/50, 0.1560 m), where the last differences had been
the approach arm's stall handoffs until they were vetoed too
(``benchmarks/rescue_watch.py pnp-gain 0.1 --episodes 50``, ``--policy`` for the rung).

Where it helps and where it cannot: it rescues failures that happen after contact or grasp
(a reversed or weakened actuation, a biased observation the policy acts on) while the block
can still be moved by moving the gripper or by aiming the policy. Without the approach
arm it cannot rescue a policy that never touches the block (a rotated action frame before
contact, a block position seen centimetres off): the trigger stays disarmed and the
episode is RL-only's. The approach arm is for the first of those; a block seen off where
it is fools d1 as little as it fools the policy, since d1 is measured, not observed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from esdrl.control.base import (
    FloatArray,
    Obs,
    PolicyFn,
    as_action,
    check_int,
    check_number,
    check_obs,
    check_policy_task,
    info_float,
    info_value,
    switch_signal,
)
from esdrl.control.es_action import (
    REF_DT,
    REF_OMEGAS,
    ActionES,
    ESParams,
    HeldGripperES,
    check_es_fields,
    params_from_dict,
)
from esdrl.es import BoundedES

__all__ = [
    "MAX_STEP_BOUND",
    "MOTION_SCALE",
    "REACH_NEAR",
    "ESRescueController",
    "RescueParams",
    "RescueSupervisor",
    "flip_step",
    "slow_plant",
]

#: Largest per-step ES bound dt*sqrt(alpha*max(omega)) accepted, in action units (one unit
#: commands 5 cm of gripper motion): ES moves the arm gently, never bang-bang.
MAX_STEP_BOUND = 0.5
#: d* (m): the task's success distance; no handoff once the block is this close.
SUCCESS_D2 = 0.05
#: d1* (m): the gripper this close to the block's centre is at the block; the approach arm
#: never takes over nearer than this.
REACH_NEAR = 0.05
#: The approach arm's fields, left out of :meth:`RescueParams.to_dict` while it is off, so
#: a setting without it keeps the episode keys it had before the arm existed.
_REACH_FIELDS = ("reach_alpha", "reach_k")
#: The plant watch's fields (module docstring), each left out of
#: :meth:`RescueParams.to_dict` while its part is off and it holds its default, so a
#: setting without it keeps the episode keys it had before the watch existed.
_FLIP_FIELDS = ("flip_steps", "flip_c")
_PROBATION_FIELDS = ("probation", "probation_rise")
_SLOW_FIELDS = ("slow_gain",)
_WATCH_MIN_FIELDS = ("flip_min",)
#: u_t = MOTION_SCALE ``a_t[:3]``: one action unit commands 5 cm of gripper motion a step.
MOTION_SCALE = 0.05
Half = Literal["action", "goal"]
HALVES: tuple[Half, ...] = ("action", "goal")


@dataclass(frozen=True)
class RescueParams:
    """The trigger's thresholds and the ES half's parameters (validated at construction).

    Example:
        >>> p = RescueParams(alpha=0.05, k=30.0)
        >>> round(p.step_bound, 4)
        0.1062
        >>> RescueParams(alpha=4.0, k=30.0)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: RescueParams: the ES step bound ... = 0.9499 must be <= 0.5 action units
    """

    alpha: float = 0.05
    """ES dither-amplitude parameter alpha (>= 0)."""
    k: float = 30.0
    """ES gain k (> 0 minimises d2, metres)."""
    dt: float = REF_DT
    """ES time per env step."""
    window: int = 20
    """W (steps): the progress window of the trigger; ES stalls after 2W."""
    eps: float = 0.005
    """eps (m): less progress than this over W steps is a stall."""
    growth: float = 0.03
    """delta (m): d2 this far above its minimum over the last W steps is growth."""
    recency: int = 10
    """R (steps): a handoff needs the switch signal within the last R steps."""
    release: int = 10
    """L (steps): ES returns the arm after this many steps without the switch signal."""
    trust: float = 0.03
    """Delta (m): the trust region; ES ends for good once d2 exceeds its handoff value
    by more than this."""
    still: float = 0.01
    """(m) a handoff needs the goal to have moved less than this over the last W steps: with
    a moving goal d2 carries the goal's motion, not the policy's progress."""
    half: Half = "action"
    """What ES tunes after the handoff: ``"action"`` (the arm, policy out of the loop) or
    ``"goal"`` (the goal the policy sees, policy in the loop)."""
    bound: float = 0.1
    """rho (m): the per-axis bound of the goal offset of the ``"goal"`` half."""
    omegas: tuple[float, float, float] = field(default=REF_OMEGAS)
    """Dither frequencies omega_1..3, pairwise distinct."""
    dither: str = "cos"
    """Dither shape, one of :data:`esdrl.es.DITHERS`."""
    reach_alpha: float = 0.0
    """alpha of the approach arm's ES on d1 (module docstring); 0 (the default) turns the
    approach arm off."""
    reach_k: float = 30.0
    """k of the approach arm's ES (> 0 minimises d1, metres)."""
    flip_steps: int = 0
    """n: flip steps in a row (eq. flip) that make ES take over for good; 0 (the default)
    turns the flip detector off."""
    flip_c: float = 0.3
    """c (>= 0): a flip step has d_t . u_t < -c |u_t|^2."""
    flip_min: float = 0.01
    """u_min (m, > 0): the least commanded displacement |u_t| of a step that the flip
    detector and the slow-plant guard count."""
    probation: int = 0
    """P (steps): the probation after an es-stall release; 0 (the default) turns it off."""
    probation_rise: float = 0.03
    """r (m, > 0): a rise of d2 above its value at the release, within the probation, that
    sends the arm back to ES for good."""
    slow_gain: float = 0.0
    """g_s in [0, 1): the slow-plant guard vetoes the stall handoffs (on d2 and the approach
    arm's on d1) once the approach has moved the gripper along the command at a realised
    gain in (0, g_s]; 0 (the default) turns it off."""

    def __post_init__(self) -> None:
        o = "RescueParams"
        om = check_es_fields(o, self)
        check_int(o, "window", self.window, low=1)
        check_number(o, "eps", self.eps, low=0.0)
        check_number(o, "growth", self.growth, low=0.0, strict_low=True)
        check_int(o, "recency", self.recency, low=0)
        check_int(o, "release", self.release, low=0)
        check_number(o, "trust", self.trust, low=0.0, strict_low=True)
        check_number(o, "still", self.still, low=0.0)
        check_number(o, "bound", self.bound, low=0.0, strict_low=True)
        if self.half not in HALVES:
            raise ValueError(f"RescueParams.half must be one of {HALVES}, got {self.half!r}")
        object.__setattr__(self, "omegas", om)
        self.es_params()  # ESParams validates omegas and dt, naming the bad value
        if self.half == "action" and self.step_bound > MAX_STEP_BOUND:
            raise ValueError(
                f"RescueParams: the ES step bound dt*sqrt(alpha*max(omegas)) = "
                f"{self.step_bound:.4f} must be <= {MAX_STEP_BOUND:g} action units")
        check_number(o, "reach_alpha", self.reach_alpha, low=0.0)
        check_number(o, "reach_k", self.reach_k, low=0.0, strict_low=True)
        check_int(o, "flip_steps", self.flip_steps, low=0)
        check_number(o, "flip_c", self.flip_c, low=0.0)
        check_number(o, "flip_min", self.flip_min, low=0.0, strict_low=True)
        check_int(o, "probation", self.probation, low=0)
        check_number(o, "probation_rise", self.probation_rise, low=0.0, strict_low=True)
        check_number(o, "slow_gain", self.slow_gain, low=0.0)
        if self.slow_gain >= 1.0:
            raise ValueError(f"RescueParams.slow_gain must be < 1 (a plant at full gain is "
                             f"not slow), got {self.slow_gain!r}")
        if self.half == "goal" and (self.flip_steps or self.probation):
            raise ValueError(
                "RescueParams: flip_steps and probation need half='action' (the goal half "
                f"keeps the policy in the loop), got flip_steps={self.flip_steps!r}, "
                f"probation={self.probation!r} with half='goal'")
        if self.reach_step_bound > MAX_STEP_BOUND:
            raise ValueError(
                f"RescueParams: the approach arm's step bound dt*sqrt(reach_alpha*max(omegas))"
                f" = {self.reach_step_bound:.4f} must be <= {MAX_STEP_BOUND:g} action units")

    @property
    def step_bound(self) -> float:
        """The largest per-step ES move, dt*sqrt(alpha*max(omega_i)), in action units."""
        return self.dt * math.sqrt(self.alpha * max(self.omegas))

    @property
    def reach_step_bound(self) -> float:
        """The approach arm's largest per-step move, dt*sqrt(reach_alpha*max(omega_i))."""
        return self.dt * math.sqrt(self.reach_alpha * max(self.omegas))

    @property
    def reaches(self) -> bool:
        """The approach arm is on (``reach_alpha > 0``)."""
        return self.reach_alpha > 0.0

    @property
    def flips(self) -> bool:
        """The flip detector is on (``flip_steps > 0``)."""
        return self.flip_steps > 0

    @property
    def watches(self) -> bool:
        """Some part of the plant watch is on (it needs the gripper's motion)."""
        return self.flips or self.slow_gain > 0.0

    def es_params(self) -> ESParams:
        """The action half: bounded ES on channels 0-2 in the ``direct`` reading."""
        return ESParams(alpha=self.alpha, k=self.k, dt=self.dt, omegas=self.omegas,
                        reading="direct", dither=self.dither)

    def reach_params(self) -> ESParams:
        """The approach arm: bounded ES on channels 0-2, direct reading, J = d1 (needs
        :attr:`reaches`)."""
        return ESParams(alpha=self.reach_alpha, k=self.reach_k, dt=self.dt,
                        omegas=self.omegas, reading="direct", dither=self.dither)

    def goal_es(self) -> BoundedES:
        """The goal half: bounded ES on the goal offset theta, clipped to [-rho, rho]."""
        return BoundedES(alpha=self.alpha, k=self.k, omegas=self.omegas, dt=self.dt,
                         low=-self.bound, high=self.bound, dither=self.dither)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["omegas"] = list(self.omegas)
        if not self.reaches:  # off: the dict (and the episode keys) of before the arm
            for name in _REACH_FIELDS:
                del d[name]
        # The plant watch: a part that is off, at its defaults, leaves the dict as it was.
        for off, names in ((not self.flips, _FLIP_FIELDS),
                           (self.probation == 0, _PROBATION_FIELDS),
                           (self.slow_gain == 0.0, _SLOW_FIELDS),
                           (not self.watches, _WATCH_MIN_FIELDS)):
            if off and all(d[n] == _DEFAULTS[n] for n in names):
                for n in names:
                    del d[n]
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RescueParams:
        return params_from_dict(cls, d)


_DEFAULTS: dict[str, Any] = {
    f.name: f.default for f in fields(RescueParams)
    if f.name in (*_FLIP_FIELDS, *_PROBATION_FIELDS, *_SLOW_FIELDS, *_WATCH_MIN_FIELDS)}


def flip_step(d: NDArray[np.floating[Any]], u: NDArray[np.floating[Any]], c: float,
              u_min: float) -> bool | None:
    """Eq. (flip) for one step: True if the realised displacement ``d`` went against the
    commanded ``u`` (d . u < -c |u|^2), False if not, None if |u| < ``u_min`` (the step
    does not count).

    >>> u = np.array([0.02, 0.0, 0.0])
    >>> flip_step(-u, u, 0.3, 0.01), flip_step(0.1 * u, u, 0.3, 0.01)
    (True, False)
    >>> flip_step(-u, 0.2 * u, 0.3, 0.01) is None
    True
    """
    uu = float(np.dot(u, u))
    if uu < u_min * u_min:
        return None
    return bool(float(np.dot(d, u)) < -c * uu)


def slow_plant(sdu: float, suu: float, sdd: float, g_s: float) -> bool:
    """The slow-plant test of the module docstring from the approach's sums
    ``sdu`` = sum d.u, ``suu`` = sum |u|^2, ``sdd`` = sum |d|^2: 0 < g_hat <= ``g_s`` and
    e <= g_hat, with g_hat = sdu / suu and e^2 = sum |d - g_hat u|^2 / suu.

    >>> u = np.array([0.03, 0.02, -0.01])
    >>> slow_plant(0.06 * u @ u, u @ u, 0.0036 * u @ u, 0.2)  # d = 0.06 u
    True
    >>> slow_plant(0.63 * u @ u, u @ u, 0.4 * u @ u, 0.2)  # full gain
    False
    >>> slow_plant(0.3 * u @ u, u @ u, 0.3 * u @ u, 0.4)  # g_hat 0.3, e 0.45: rotated
    False
    """
    sdu, suu, sdd = float(sdu), float(suu), float(sdd)
    if suu <= 0.0:
        return False
    g = sdu / suu
    if not 0.0 < g <= g_s:
        return False
    e2 = max(sdd - g * sdu, 0.0) / suu  # sum |d - g u|^2 = sdd - 2 g sdu + g^2 suu
    return e2 <= g * g


class RescueSupervisor:
    """The switch beta_t of es-rescue (module docstring): trigger, trust region, release.

    Feed it one step at a time with :meth:`update`; it only decides beta, the actions are
    the controller's business.

    Example (W = 2, eps = 0.01): the policy touches the block at t = 0, then stalls.
        >>> s = RescueSupervisor(RescueParams(window=2, eps=0.01, recency=5, release=5))
        >>> [s.update(t, d2, True) for t, d2 in enumerate([0.3, 0.2, 0.2, 0.2])]
        [1, 1, 1, 0]
        >>> s.handoffs
        [3]
    """

    def __init__(self, params: RescueParams) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        self.beta = 1
        self.mode: Literal["rl", "es", "reach"] = "rl"
        self.handoffs: list[int] = []
        self.reasons: list[str] = []
        self._d2: list[float] = []
        self._d1: list[float] = []
        self._goal: list[NDArray[np.float64] | None] = []
        self._last_signal: int | None = None
        self._rl_steps = self._reach_steps = 0
        self._disabled = False
        self._reach_disabled = False
        self._at_handoff = math.inf
        self._best = math.inf
        self._best_t = 0
        self._approach = [0.0, 0.0, 0.0, 0]  # sum d.u, sum |u|^2, sum |d|^2, counted steps
        self._slow = False
        self._flip_run = 0
        self.flips: list[int] = []
        """Steps at which a run of n flip steps (eq. flip) was completed."""
        self._for_good = False
        self._probation_end: int | None = None
        self._probation_ref = math.inf
        self.vetoes: list[int] = []
        """Steps at which the slow-plant guard vetoed a stall handoff."""

    @property
    def for_good(self) -> bool:
        """ES holds the arm for good once it has it: a flip or a failed probation dropped
        the es-stall and contact-lost releases for the rest of the episode."""
        return self._for_good

    def update(self, t: int, d2: float, signal: bool,
               goal: NDArray[np.floating[Any]] | None = None, d1: float | None = None,
               motion: tuple[NDArray[np.floating[Any]], NDArray[np.floating[Any]]] | None
               = None) -> int:
        """beta_t at step ``t`` (steps come in order from 0) given d2_t, the switch signal
        and the goal g_t observed at t, and d1_t (needed by the approach arm only); a step
        where beta goes 1 -> 0 is appended to :attr:`handoffs`. ``goal=None`` means a goal
        that does not move. :attr:`mode` says which ES holds the arm while beta is 0:
        ``"es"`` (on d2) or ``"reach"`` (the approach arm, on d1). ``motion`` is
        (d_{t-1}, u_{t-1}): the gripper's realised displacement p_t - p_{t-1} and the
        commanded one 0.05 ``a_{t-1}[:3]`` (metres), read by the plant watch only (None: no
        step before, or not watched)."""
        p = self.params
        self._d2.append(d2)
        self._d1.append(math.nan if d1 is None else float(d1))
        self._goal.append(None if goal is None else np.asarray(goal, dtype=np.float64))
        self._watch(t, motion)  # before the signal: the step that brought it is approach
        if signal:
            self._last_signal = t
        if self.mode == "reach":
            assert d1 is not None
            if self._last_signal is not None:
                self._to_rl("reached")
            elif d1 > self._at_handoff + p.trust:
                self._to_rl("reach-trust", reach_off=True)
            else:
                if d1 < self._best - p.eps:
                    self._best, self._best_t = d1, t
                if t - self._best_t >= 2 * p.window:
                    self._to_rl("reach-stall")
            if self.beta == 0:
                return 0
        if self.mode == "es":
            if d2 > self._at_handoff + p.trust:
                self._to_rl("trust", disable=True)
            elif p.half == "action":  # the goal half keeps the policy in the loop: no release
                if self._flipped():  # the plant is reversed: ES keeps the arm (but trust)
                    self._for_good = True
                if d2 < self._best - p.eps:
                    self._best, self._best_t = d2, t
                assert self._last_signal is not None
                if self._for_good:
                    pass  # after a flip or a failed probation only the trust region releases
                elif t - self._best_t >= 2 * p.window:
                    self._to_rl("es-stall")
                    if p.probation:  # d2 may not rise by r within P steps of the release
                        self._probation_end, self._probation_ref = t + p.probation, d2
                elif t - self._last_signal > p.release:
                    self._to_rl("lost")
            if self.beta == 0:
                return 0
            # Returned to RL at this step: the trigger waits W more RL steps.
        if self._last_signal is None:
            return self._reach_trigger(t, d1)  # not armed: the approach is the policy's
        self._rl_steps += 1
        if self._disabled:
            return 1
        recent = t - self._last_signal <= p.recency
        if self._flipped() and recent and d2 > SUCCESS_D2:  # eq. (flip): hand over at once
            self._hand_over(t, "es", "flip", d2, for_good=True)
            return 0
        if self._probation_end is not None:
            if t > self._probation_end:
                self._probation_end = None
            elif d2 > self._probation_ref + p.probation_rise:  # the policy made it worse
                self._hand_over(t, "es", "probation", d2, for_good=True)
                return 0
        if d2 <= SUCCESS_D2 or not recent:
            return 1
        w = p.window
        if self._rl_steps <= w or len(self._d2) <= w:
            return 1
        g0, g1 = self._goal[-w - 1], self._goal[-1]
        if g0 is not None and g1 is not None and float(np.linalg.norm(g1 - g0)) >= p.still:
            return 1  # a moving goal: d2 does not measure the policy's progress
        fired = self._unless_slow(t, self._fails(self._d2[-w - 1:], d2), self._d2[-w - 1:])
        if fired:
            self._hand_over(t, "es", fired, d2)
        return self.beta

    def _watch(self, t: int, motion: tuple[NDArray[np.floating[Any]],
                                           NDArray[np.floating[Any]]] | None) -> None:
        """Read the last step's motion: the approach's gain sums (until the first switch
        signal) and the run of flip steps (eq. flip)."""
        p = self.params
        if not p.watches or motion is None:
            return
        d = np.asarray(motion[0], dtype=np.float64)
        u = np.asarray(motion[1], dtype=np.float64)
        uu = float(np.dot(u, u))
        if uu < p.flip_min * p.flip_min:
            return  # too small a command: it says nothing, and neither counts nor breaks a run
        if p.slow_gain > 0.0 and self._last_signal is None:  # the approach: free motion
            a = self._approach
            a[0] += float(np.dot(d, u))
            a[1] += uu
            a[2] += float(np.dot(d, d))
            a[3] += 1
            self._slow = a[3] >= p.window and slow_plant(a[0], a[1], a[2], p.slow_gain)
        if p.flips:
            self._flip_run = self._flip_run + 1 if flip_step(d, u, p.flip_c, p.flip_min) else 0
            if self._flip_run == p.flip_steps:
                self.flips.append(t)

    def _flipped(self) -> bool:
        """The last n commands of at least u_min all moved the gripper against them."""
        p = self.params
        return p.flips and self._flip_run >= p.flip_steps

    @property
    def slow(self) -> bool:
        """The approach showed a slow plant (module docstring): stall handoffs are vetoed."""
        return self._slow

    def _fails(self, past: list[float], now: float) -> str | None:
        """"stall" or "growth" of a distance over the window ``past`` (oldest first,
        ending with ``now``), else None."""
        if past[0] - now < self.params.eps:
            return "stall"
        if now - min(past) > self.params.growth:
            return "growth"
        return None

    def _reach_trigger(self, t: int, d1: float | None) -> int:
        """The approach arm's trigger, before the first switch signal (module docstring)."""
        p, w = self.params, self.params.window
        if not p.reaches or self._reach_disabled:
            return 1
        if d1 is None:
            raise ValueError("es-rescue's approach arm needs d1_t (the gripper-to-block "
                             "distance, info['d1']) at every step")
        self._reach_steps += 1
        if d1 <= REACH_NEAR or self._reach_steps <= w or len(self._d1) <= w:
            return 1
        fired = self._unless_slow(t, self._fails(self._d1[-w - 1:], d1), self._d1[-w - 1:])
        if fired:
            self._hand_over(t, "reach", "reach-" + fired, d1)
        return self.beta

    def _unless_slow(self, t: int, fired: str | None, past: list[float]) -> str | None:
        """The slow-plant guard (module docstring): on a slow plant a "stall" of the window
        ``past`` (oldest first, ending now) is vetoed, its "growth" is not."""
        if fired != "stall" or not self._slow:
            return fired
        if past[-1] - min(past) > self.params.growth:
            return "growth"  # (a rise is a stall too, and _fails names it so first)
        self.vetoes.append(t)  # the plant carrying out the policy's plan: no handoff
        return None

    def _hand_over(self, t: int, mode: Literal["es", "reach"], why: str, at: float, *,
                   for_good: bool = False) -> None:
        self._for_good = self._for_good or for_good
        self._probation_end = None
        self.beta, self.mode = 0, mode
        self.handoffs.append(t)
        self.reasons.append(why)
        self._at_handoff = self._best = at  # the handoff's value of the distance ES is on
        self._best_t = t

    def _to_rl(self, why: str, *, disable: bool = False, reach_off: bool = False) -> None:
        self.beta, self.mode = 1, "rl"
        self._rl_steps = self._reach_steps = 0
        self._disabled = self._disabled or disable
        self._reach_disabled = self._reach_disabled or reach_off
        self.reasons.append(why)


class ESRescueController:
    """The policy, with bounded ES taking channels 0-2 only while the policy fails.

    Args:
        policy: The frozen actor (observation dict -> action).
        params: Trigger thresholds and ES parameters (:class:`RescueParams`).
        task: ``"push"`` (armed by the first contact) or ``"pick-and-place"`` (first grasp).
    """

    name = "es-rescue"

    def __init__(self, policy: PolicyFn, params: RescueParams, *, task: str) -> None:
        if not isinstance(params, RescueParams):
            raise TypeError(f"es-rescue needs RescueParams, got {type(params).__name__}")
        self.signal_key = switch_signal(task)
        check_policy_task(policy, task)
        self.policy, self.params, self.task = policy, params, task
        self.supervisor = RescueSupervisor(params)
        self._es = HeldGripperES(params.es_params())
        self._reach = ActionES(params.reach_params()) if params.reaches else None
        self._goal_es = params.goal_es()
        self._theta = np.zeros(3)
        self._t = 0
        self._p_prev: FloatArray | None = None
        self._u_prev: FloatArray | None = None

    @property
    def beta(self) -> int:
        return self.supervisor.beta

    @property
    def handoffs(self) -> list[int]:
        return list(self.supervisor.handoffs)

    @property
    def theta(self) -> FloatArray:
        """The goal offset of the ``"goal"`` half (metres; zero in RL mode)."""
        return self._theta.copy() if self.supervisor.beta == 0 else np.zeros(3)

    def reset(self, obs: Obs, info: Mapping[str, Any]) -> None:
        self.supervisor.reset()
        self._theta = np.zeros(3)
        self._t = 0
        self._p_prev = self._u_prev = None

    def act(self, obs: Obs, info: Mapping[str, Any]) -> FloatArray:
        a = self._act(obs, info)
        if self.params.watches:  # u_t = 0.05 a_t[:3], the command the plant is judged on
            self._u_prev = MOTION_SCALE * a[:3]
        return a

    def _motion(self, obs: Obs) -> tuple[FloatArray, FloatArray] | None:
        """(d_{t-1}, u_{t-1}) for the plant watch: p_t - p_{t-1} and 0.05 ``a_{t-1}[:3]``."""
        if not self.params.watches:
            return None
        p = np.asarray(obs["observation"], dtype=np.float64)[:3].copy()
        prev, self._p_prev = self._p_prev, p
        if prev is None or self._u_prev is None:
            return None
        return p - prev, self._u_prev

    def _act(self, obs: Obs, info: Mapping[str, Any]) -> FloatArray:
        check_obs(obs)
        prev = self.supervisor.mode
        d2 = info_float(info, "d2")
        d1 = info_float(info, "d1") if self._reach is not None else None
        beta = self.supervisor.update(self._t, d2, bool(info_value(info, self.signal_key)),
                                      obs.get("desired_goal"), d1, self._motion(obs))
        self._t += 1
        if beta == 1:
            return as_action(self.policy(obs))
        if self.supervisor.mode == "reach":  # the approach arm: ES on d1, the policy's gripper
            assert self._reach is not None and d1 is not None
            a_rl = as_action(self.policy(obs))
            if prev != "reach":  # the handoff: a^ES_{t_h} = a^RL_{t_h} (eq. es_init)
                xyz = self._reach.reset(a_rl[:3])
            else:  # eq. (es_update), direct reading, on J_t = d1_t
                xyz = self._reach.step(d1)
            return np.append(xyz, a_rl[3])
        prev_beta = 0 if prev == "es" else 1
        if self.params.half == "goal":
            if prev_beta == 1:  # the handoff: theta_{t_h} = 0, so a_{t_h} = a^RL_{t_h}
                self._theta = self._goal_es.reset(np.zeros(3))
            else:  # eq. (uESopt) on J_t = d2_t, theta clipped to [-rho, rho] per axis
                self._theta = self._goal_es.step(d2)
            seen = dict(obs)
            seen["desired_goal"] = np.asarray(obs["desired_goal"]) + self._theta  # g + theta
            return as_action(self.policy(seen))
        if prev_beta == 1:  # the handoff: a^ES_{t_h} = a^RL_{t_h} (eq. es_init), gripper held
            return self._es.handoff(as_action(self.policy(obs)))
        return self._es.step(d2)  # eq. (es_update), direct
