"""Controllers for the Fetch tasks, all behind one interface (``reset``, ``act``, ``beta``).

=====================  ==============================================================
module                 what it holds
=====================  ==============================================================
``base``               the :class:`Controller` protocol, task switch signals
``es_action``          :class:`ESParams`, bounded ES on action channels 0-2 (2 readings)
``supervisor``         the switch beta_t (eq. beta_switch) and its re-acquiring variant
``rl``                 :class:`RLController`: the frozen actor
``es_only``            :class:`ESController`: bounded ES from the first step
``esdrl``              :class:`ESDRLController`: RL until contact, then ES
``es_offset``          :class:`OffsetESParams`, bounded ES on a zero-started 3-D offset
``es_goal``            :class:`ESGoalController`: the policy on the goal g + theta_t
``es_residual``        :class:`ESResidualController`: the policy's action + delta_t
``es_rescue``          :class:`ESRescueController`: the policy until its progress fails,
                       then bounded ES inside a trust region
``adapt``              :class:`AdaptedController`: any controller with an actuation-
                       adaptation law (:class:`ActuationID`) correcting its command
``adapt_es``           :class:`FrameES`: bounded ES adapting the action frame, the
                       paper's method as the rival adaptation law
=====================  ==============================================================

Controllers are built by name with :func:`make_controller`; :data:`REGISTRY` is the one
table that lists them (name -> builder, parameter type, ES-settings kind, and what the
controller is: whether it runs the policy, uses ES, has a switch, re-acquires contact, is
the baseline or the paper's method, and how reports show it), and
:func:`controller_names` its names in report order. It is a read-only view; the one door
in is :func:`register`, which the package's own entries use as a plugin's do
(:mod:`esdrl.plugins`). Adding a controller is one file and one :func:`register` call:
reproduce, the sweep and the atlas iterate over the registry and ask its
:class:`ControllerSpec`, never its name.
:data:`BASELINE` (RL-only) and :data:`METHOD` (the paper's one-way ES-DRL) are the two
entries that comparisons are measured against.

:func:`compose` makes ``<inner>+<law>`` of any registered controller and any adaptation law
of :data:`esdrl.control.adapt.LAWS` (``rl+id``, ``es-rescue+id``, ``rl+es-frame`` and
``es-rescue+es-frame`` are registered here, in the atlas's default controllers and not in
reproduce's, which are the paper's experiments (:func:`default_controllers`); a composed
entry a plugin makes is in neither until it asks (``in_atlas``, ``in_reproduce``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any, Literal

from esdrl.control.adapt import (
    LAWS,
    ActuationID,
    AdaptationLaw,
    AdaptedController,
    AdaptedParams,
    IDParams,
    law_spec,
)
from esdrl.control.adapt_es import FrameES, FrameESParams
from esdrl.control.base import (
    ACTION_DIM,
    GRIPPER_CLOSED,
    SWITCH_SIGNAL,
    Controller,
    PolicyFn,
    check_policy_task,
    switch_signal,
)
from esdrl.control.es_action import READINGS, ActionES, ESParams
from esdrl.control.es_goal import ESGoalController
from esdrl.control.es_offset import OffsetES, OffsetESParams
from esdrl.control.es_only import ESController
from esdrl.control.es_rescue import ESRescueController, RescueParams, RescueSupervisor
from esdrl.control.es_residual import ESResidualController
from esdrl.control.esdrl import ESDRLController
from esdrl.control.rl import RLController
from esdrl.control.supervisor import Supervisor, beta_switch, reacquire_switch

__all__ = [
    "ACTION_DIM",
    "BASELINE",
    "CONTROLLERS",
    "DEFAULT_REACQUIRE_AFTER",
    "GRIPPER_CLOSED",
    "LAWS",
    "METHOD",
    "READINGS",
    "REGISTRY",
    "SWITCH_SIGNAL",
    "ActionES",
    "ActuationID",
    "AdaptationLaw",
    "AdaptedController",
    "AdaptedParams",
    "Controller",
    "ControllerParams",
    "ControllerSpec",
    "ESController",
    "ESDRLController",
    "ESGoalController",
    "ESParams",
    "ESRescueController",
    "ESResidualController",
    "FrameES",
    "FrameESParams",
    "IDParams",
    "OffsetES",
    "OffsetESParams",
    "PolicyFn",
    "RLController",
    "RescueParams",
    "RescueSupervisor",
    "Supervisor",
    "beta_switch",
    "compose",
    "controller_names",
    "controller_spec",
    "default_controllers",
    "info_needs",
    "make_controller",
    "reacquire_switch",
    "register",
    "switch_signal",
]

#: Contact-free ES steps tolerated before the re-acquiring supervisor returns to RL (0.4 s).
#: Measured with the shipped push policy on 60 nominal episodes (seeds 2,000,000+, disjoint
#: from evaluation and sweep): gaps between contact steps while it pushes have median 2
#: steps and 87% of them last <= 10 steps (p95 14, max 30), so 10 rides out the flicker.
DEFAULT_REACQUIRE_AFTER = 10

ControllerParams = ESParams | OffsetESParams | RescueParams | AdaptedParams
Builder = Callable[[PolicyFn | None, Any, str, int], Controller]


@dataclass(frozen=True)
class ControllerSpec:
    """One registered controller: how to build it, and what it is.

    Code outside this package asks these fields instead of comparing names, so a new
    controller is one entry. ``settings_kind`` is the key of its ES setting within a
    scenario's entry of :data:`esdrl.experiments.settings.ES_SETTINGS` (None: no ES
    parameters, RL-only); ``params_type`` parses that setting.
    """

    name: str
    build: Builder
    """(policy, params, task, reacquire_after) -> controller."""
    settings_kind: str | None
    params_type: (type[ESParams] | type[OffsetESParams] | type[RescueParams]
                  | type[AdaptedParams] | None)
    needs_policy: bool = True
    """It runs the policy (every controller but ES-only); one without runs once per cell
    of the atlas, not once per policy rung."""
    has_switch: bool = False
    """It has a supervisor whose beta_t marks t_c (the metrics read t_c from beta)."""
    hands_over_on: Literal["contact", "failure"] = "contact"
    """What its switch waits for: the first contact or grasp (the paper's ES-DRL), or the
    policy's progress failing after it (es-rescue); meaningful with ``has_switch``."""
    reacquires: bool = False
    """Its supervisor returns to RL after ``reacquire_after`` contact-free ES steps (the
    debounce is then part of the episode's config)."""
    baseline: bool = False
    """The policy alone (RL-only): the reference every comparison is measured against.
    Exactly one entry."""
    method: bool = False
    """The paper's method (one-way ES-DRL): the second reference of the report, the arm of
    the atlas's domain-randomisation questions, the controller the paper's claims are about.
    Exactly one entry."""
    label: str | None = None
    """Display name in reports and figures (None: the name)."""
    color: str | None = None
    """Matplotlib colour in figures (None: a spare one of its own)."""
    needs: tuple[str, ...] = ("switch",)
    """The ``info`` keys it reads besides ``d2`` (``"switch"``: the task's switch signal,
    contact or grasp; ``"d1"``: the gripper-to-block distance). An env without one is
    refused in one line (:func:`info_needs`, ``esdrl check-env``)."""
    forks: bool = False
    """Its episode may fork from the policy's (:mod:`esdrl.experiments.prefix`): it is a
    deterministic function of the observations and infos it has seen (no clock, no
    unseeded random stream, no state outside the controller). Then every episode it acts
    exactly as the policy alone up to some step is computed from that step on, not from
    reset, and its record is the same bit for bit. True for the package's controllers."""
    revision: int | None = None
    """The version of what the controller's code does with its parameters: part of every
    episode's config, so bumping it after a change that alters its episodes recomputes
    those episodes, and no other controller's. None: 1 for the package's controllers; a
    plugin's is then a digest of the file that defines its ``build``
    (:func:`esdrl.plugins.code_revision`), so editing it recomputes its episodes."""
    in_atlas: bool = True
    """Run by ``esdrl atlas`` when no controllers are named (:func:`default_controllers`);
    False keeps a new entry out of the committed plans until it is asked for by name."""
    in_reproduce: bool = True
    """Run by ``esdrl reproduce`` when no controllers are named (the same for
    ``default_controllers("reproduce")``)."""
    inner: str | None = None
    """A composed controller (:func:`compose`): the registered controller it wraps ..."""
    law: str | None = None
    """... and the kind of its adaptation law (:data:`esdrl.control.adapt.LAWS`); its
    parameters are then :class:`~esdrl.control.adapt.AdaptedParams` (the inner's and the
    law's), and the law's calibration enters its episodes' keys (:meth:`key_data`)."""

    @property
    def takes_params(self) -> bool:
        """It takes parameters (ES parameters, or a composed controller's)."""
        return self.params_type is not None

    @property
    def uses_es(self) -> bool:
        """It runs bounded ES (it takes ES parameters; a composed controller: its inner
        one does, or its law is ES)."""
        if self.inner is not None:
            return controller_spec(self.inner).uses_es or law_spec(str(self.law)).uses_es
        return self.params_type is not None

    def key_data(self, task: str) -> dict[str, Any] | None:
        """What the controller reads besides its parameters that enters its episodes' key
        (a composed controller's law calibration, e.g. M0); None for the others."""
        if self.law is None:
            return None
        ls = law_spec(self.law)
        data = {} if ls.key_data is None else dict(ls.key_data(task))
        if ls.revision != 1:  # revision 1 is implied (the keys from before it existed)
            data["revision"] = ls.revision
        return {self.law: data} if data else None

    @property
    def es_with_policy(self) -> bool:
        """An ES-DRL variant: it uses both the policy and ES (compared with RL in the atlas)."""
        return self.needs_policy and self.uses_es

    def params_from_dict(self, d: Mapping[str, Any]) -> ControllerParams:
        if self.params_type is None:
            raise ValueError(f"controller {self.name!r} takes no ES parameters")
        return self.params_type.from_dict(d)


def _need(policy: PolicyFn | None, name: str) -> PolicyFn:
    if policy is None:
        raise ValueError(f"controller {name!r} needs a policy")
    return policy


_REGISTRY: dict[str, ControllerSpec] = {}
#: name -> spec, in report order; read-only (:func:`register` adds to it).
REGISTRY: Mapping[str, ControllerSpec] = MappingProxyType(_REGISTRY)
#: Controller names at import, in report order (a snapshot: plugins registered later are
#: in :func:`controller_names`).
CONTROLLERS: tuple[str, ...] = ()


def register(spec: ControllerSpec, *, replace: bool = False) -> ControllerSpec:
    """Add a controller to :data:`REGISTRY` (after the registered ones).

    Checked now: the name is new (unless ``replace``), ``build`` is callable, an ES
    controller's ``settings_kind`` is given, and the registry keeps exactly one baseline
    and one method (a plugin cannot mark a second one, nor replace the baseline or the
    method with a controller that is not one).
    """
    global CONTROLLERS
    if not isinstance(spec, ControllerSpec):
        raise TypeError(f"register needs a ControllerSpec, got {type(spec).__name__}")
    if not isinstance(spec.name, str) or not spec.name or "," in spec.name:
        raise ValueError(f"controller name must be a non-empty string without ',', got "
                         f"{spec.name!r}")
    if spec.name in _REGISTRY and not replace:
        raise ValueError(f"controller {spec.name!r} is already registered (pass "
                         "replace=True to replace it)")
    if not callable(spec.build):
        raise TypeError(f"controller {spec.name!r}: build must be callable (policy, params, "
                        f"task, reacquire_after) -> controller, got {spec.build!r}")
    if spec.params_type is not None and spec.settings_kind is None and spec.law is None:
        raise ValueError(f"controller {spec.name!r} takes ES parameters, so it needs a "
                         "settings_kind (whose ES setting it reads, e.g. 'es-drl')")
    old = _REGISTRY.get(spec.name)
    for role in ("baseline", "method"):
        taken = [n for n, s in _REGISTRY.items() if getattr(s, role) and n != spec.name]
        if getattr(spec, role) and taken:
            raise ValueError(f"controller {spec.name!r}: {role} is already {taken[0]!r} "
                             "(exactly one controller is)")
        if old is not None and getattr(old, role) and not getattr(spec, role):
            raise ValueError(f"controller {spec.name!r}: replacing it with a controller that "
                             f"is not the {role} leaves no {role}, which every comparison "
                             f"needs (give the replacement {role}=True)")
    _REGISTRY[spec.name] = spec
    CONTROLLERS = tuple(_REGISTRY)
    return spec


def controller_names() -> tuple[str, ...]:
    """Every registered controller's name, in report order (plugins' included)."""
    return tuple(_REGISTRY)


def default_controllers(recipe: str = "atlas") -> tuple[str, ...]:
    """The controllers ``esdrl atlas`` (``recipe="atlas"``) or ``esdrl reproduce``
    (``"reproduce"``) runs when none are named: every registered one with ``in_atlas``,
    or with ``in_reproduce`` (the composed ones are in the atlas only)."""
    if recipe not in ("atlas", "reproduce"):
        raise ValueError(f"recipe must be 'atlas' or 'reproduce', got {recipe!r}")
    return tuple(n for n, s in _REGISTRY.items()
                 if (s.in_atlas if recipe == "atlas" else s.in_reproduce))


for _spec in (
    ControllerSpec(
        "rl", lambda pol, p, task, ra: RLController(_need(pol, "rl")), None, None,
        needs=(), baseline=True, label="RL-only", color="#1f77b4"),
    ControllerSpec(
        "es", lambda pol, p, task, ra: ESController(p), "es", ESParams, needs_policy=False,
        needs=(), label="ES-only", color="#7f7f7f"),
    ControllerSpec(
        "es-drl", lambda pol, p, task, ra: ESDRLController(_need(pol, "es-drl"), p, task=task),
        "es-drl", ESParams, has_switch=True, method=True, label="ES-DRL", color="#d62728"),
    ControllerSpec(
        "es-drl-reacquire",
        lambda pol, p, task, ra: ESDRLController(
            _need(pol, "es-drl-reacquire"), p, task=task, reacquire_after=ra),
        "es-drl", ESParams, has_switch=True, reacquires=True, label="ES-DRL + re-acquire",
        color="#2ca02c"),
    ControllerSpec(
        "es-goal", lambda pol, p, task, ra: ESGoalController(_need(pol, "es-goal"), p, task=task),
        "es-goal", OffsetESParams, label="ES-goal", color="#9467bd"),
    ControllerSpec(
        "es-residual",
        lambda pol, p, task, ra: ESResidualController(_need(pol, "es-residual"), p, task=task),
        "es-residual", OffsetESParams, label="ES-residual", color="#ff7f0e"),
    ControllerSpec(
        "es-rescue",
        lambda pol, p, task, ra: ESRescueController(_need(pol, "es-rescue"), p, task=task),
        "es-rescue", RescueParams, has_switch=True, hands_over_on="failure",
        needs=("switch", "d1"), label="ES-rescue",
        color="#17becf"),
):
    # Every package controller is a deterministic function of what it has seen: it forks.
    register(replace(_spec, forks=True))


def _the_one(role: str) -> str:
    names = [n for n, s in REGISTRY.items() if getattr(s, role)]
    if len(names) != 1:
        raise RuntimeError(f"the registry must mark exactly one controller {role}, got {names}")
    return names[0]


#: The baseline every comparison is measured against (RL-only).
BASELINE: str = _the_one("baseline")
#: The paper's method, the report's second reference (one-way ES-DRL).
METHOD: str = _the_one("method")


def controller_spec(name: str) -> ControllerSpec:
    """The registry entry of ``name``; an unknown name lists the known ones."""
    if name not in REGISTRY:
        raise ValueError(f"controller must be one of {controller_names()}, got {name!r}")
    return REGISTRY[name]


def info_needs(name: str, task: str) -> tuple[str, ...]:
    """The ``info`` keys controller ``name`` reads on ``task`` besides ``d2``
    (:attr:`ControllerSpec.needs`, the switch signal named).

    >>> info_needs("es-rescue", "pick-and-place")
    ('grasp', 'd1')
    """
    signal = switch_signal(task)
    return tuple(signal if k == "switch" else k for k in controller_spec(name).needs)


def make_controller(
    name: str,
    *,
    task: str,
    policy: PolicyFn | None,
    params: ControllerParams | None = None,
    reacquire_after: int = DEFAULT_REACQUIRE_AFTER,
) -> Controller:
    """Build a controller by name; ``policy`` may be None only for ``"es"``.

    ``params`` must be of the controller's ``params_type`` (default: that type's defaults;
    ignored by ``"rl"``).
    """
    spec = controller_spec(name)
    switch_signal(task)  # validates task
    if spec.params_type is not None:
        if params is None:
            params = (spec.params_type() if spec.law is None
                      else AdaptedParams(law=spec.law))
        elif not isinstance(params, spec.params_type):
            raise TypeError(f"controller {name!r} needs {spec.params_type.__name__}, got "
                            f"{type(params).__name__}")
    if spec.needs_policy and policy is not None:
        check_policy_task(policy, task)  # policies carry their task in meta
    return spec.build(policy, params, task, reacquire_after)


def compose(inner: str, law: str, *, in_atlas: bool = False, in_reproduce: bool = False,
            replace: bool = False) -> ControllerSpec:
    """Register ``<inner>+<law>``: the registered controller ``inner`` with the adaptation
    law of kind ``law`` on its command (:class:`~esdrl.control.adapt.AdaptedController`).

    What it is (policy, switch, hand-over, re-acquisition, info needs) is the inner
    controller's; its parameters are an :class:`~esdrl.control.adapt.AdaptedParams` holding
    the inner controller's (checked against its type) and the law's.
    """
    ispec = controller_spec(inner)
    if ispec.inner is not None:
        raise ValueError(f"controller {inner!r} is composed already; compose a plain one")
    lspec = law_spec(law)
    name = f"{inner}+{law}"

    def build(pol: PolicyFn | None, p: Any, task: str, ra: int) -> Controller:
        if p is None:
            p = AdaptedParams(law=law)
        if not isinstance(p, AdaptedParams) or p.law != law:
            raise TypeError(f"controller {name!r} needs AdaptedParams of law {law!r}, got {p!r}")
        if ispec.params_type is None and p.inner is not None:
            raise TypeError(f"controller {name!r}: {inner!r} takes no parameters, got "
                            f"{p.inner!r}")
        ctrl = make_controller(inner, task=task, policy=pol, params=p.inner,
                               reacquire_after=ra)
        return AdaptedController(ctrl, lspec.build(p.law_params, task))

    return register(ControllerSpec(
        name, build, None, AdaptedParams, needs_policy=ispec.needs_policy,
        has_switch=ispec.has_switch, hands_over_on=ispec.hands_over_on,
        reacquires=ispec.reacquires, label=f"{ispec.label or inner} + {lspec.label}",
        needs=ispec.needs, revision=ispec.revision, forks=ispec.forks and lspec.forks,
        in_atlas=in_atlas, in_reproduce=in_reproduce, inner=inner, law=law), replace=replace)


# Both adaptation laws under RL-only and under es-rescue, side by side in the atlas.
compose("rl", "id", in_atlas=True)
compose("es-rescue", "id", in_atlas=True)
compose("rl", "es-frame", in_atlas=True)
compose("es-rescue", "es-frame", in_atlas=True)
