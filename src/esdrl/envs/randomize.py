"""Domain randomisation: every episode on new block friction, block mass and actuation gain.

:class:`DomainRandomization` samples, at each ``reset``, one value of each randomised
parameter from its range and applies it for the whole episode, through the single-shift
wrappers of :mod:`esdrl.envs.wrappers` (the atlas's shift families, here as ranges):

==========  ===============================================  =======  ==================
parameter   what it scales                                   nominal  applied by
==========  ===============================================  =======  ==================
friction    block-table sliding friction mu (dimensionless)  1        :class:`BlockFriction`
mass        block mass and inertia, x stock 2 kg (kg/kg)     1        :class:`MassScale`
gain        Cartesian command gain on x, y and z (1/1)       1        :class:`ActuationGain`
==========  ===============================================  =======  ==================

Each value is drawn log-uniformly from [LO, HI] (``exp(U(ln LO, ln HI))``: these are scale
parameters, so x0.5-x1 gets the same probability as x1-x2), in the order friction, mass,
gain, from the episode's own generator (the env's ``np_random`` right after the inner
reset, so ``reset(seed=s)`` reproduces both the episode's start and its dynamics, and the
episode's start is exactly the unrandomised env's). A parameter without a range is not
touched; so is one whose range is its nominal value alone (LO = HI = 1), so a wrapper with
only degenerate nominal ranges *is* the plain env, bit for bit.

The sampled values are in ``info["randomization"]`` (a dict, friction/mass/gain) at reset
and at every step.

**Curriculum.** :meth:`DomainRandomization.set_width` narrows the ranges, in log space, about
the nominal value 1: with width w in [0, 1] a value is ``exp(w * U(ln LO, ln HI))``, the same
draw as at full width raised to the power w, so w = 0 is the nominal task, w = 1 the full
ranges (bit for bit the draw without a curriculum) and the generator is consumed the same
way at every width. The trainer's ``randomize_ramp`` widens it episode by episode
(:meth:`esdrl.rl.config.TrainConfig.randomize_width`).

Ranges: friction within the validated :data:`~esdrl.envs.friction_patches.MU_RANGE`
(0.1-10; the contact is stiffened above mu = 1 like a friction patch's), mass and gain
finite and > 0. :func:`parse_randomize` reads the CLI's ``friction=LO:HI,mass=LO:HI,
gain=LO:HI``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from esdrl.envs.friction_patches import MU_RANGE
from esdrl.envs.wrappers import ActuationGain, BlockFriction, MassScale

__all__ = ["NOMINAL", "PARAMETERS", "DomainRandomization", "RandomizeRanges", "parse_randomize"]

#: The randomisable parameters, in sampling order.
PARAMETERS = ("friction", "mass", "gain")
#: Their nominal (training-task) values.
NOMINAL = {"friction": 1.0, "mass": 1.0, "gain": 1.0}


@dataclass(frozen=True)
class RandomizeRanges:
    """Closed ranges [LO, HI] per parameter; None: not randomised (stays nominal)."""

    friction: tuple[float, float] | None = None
    mass: tuple[float, float] | None = None
    gain: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in PARAMETERS:
            r = getattr(self, name)
            if r is None:
                continue
            if not (isinstance(r, tuple | list) and len(r) == 2):
                raise ValueError(f"randomize {name}={r!r}: expected (LO, HI)")
            lo, hi = (_finite(f"randomize {name}", r, v) for v in r)
            if lo > hi:
                raise ValueError(f"randomize {name}={lo:g}:{hi:g}: LO must be <= HI")
            if name == "friction":
                a, b = MU_RANGE
                if lo < a or hi > b:
                    raise ValueError(
                        f"randomize friction={lo:g}:{hi:g} leaves the validated friction range "
                        f"[{a:g}, {b:g}] (see esdrl.envs.friction_patches)"
                    )
            elif lo <= 0:
                raise ValueError(f"randomize {name}={lo:g}:{hi:g}: LO must be > 0")
            object.__setattr__(self, name, (lo, hi))

    def active(self) -> dict[str, tuple[float, float]]:
        """The parameters that are really randomised (not None, not nominal-only)."""
        out = {}
        for name in PARAMETERS:
            r = getattr(self, name)
            if r is not None and r != (NOMINAL[name], NOMINAL[name]):
                out[name] = r
        return out

    def spec(self) -> str:
        """The canonical ``friction=LO:HI,...`` form (what :func:`parse_randomize` reads)."""
        return ",".join(
            f"{name}={r[0]:g}:{r[1]:g}"
            for name in PARAMETERS if (r := getattr(self, name)) is not None
        )

    def to_dict(self) -> dict[str, list[float]]:
        return {n: list(r) for n in PARAMETERS if (r := getattr(self, n)) is not None}


def _finite(what: str, r: Any, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | np.floating) or not math.isfinite(v):
        raise ValueError(f"{what}={r!r}: {v!r} is not a finite number")
    return float(v)


def parse_randomize(spec: str) -> RandomizeRanges:
    """``"friction=0.5:5,mass=1:10,gain=0.25:1"`` (any subset, any order) as ranges.

    >>> parse_randomize("mass=1:10,friction=0.5:5").spec()
    'friction=0.5:5,mass=1:10'
    """
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"randomize spec {spec!r}: expected NAME=LO:HI[,NAME=LO:HI...] with "
                         f"NAME one of {list(PARAMETERS)}")
    ranges: dict[str, tuple[float, float]] = {}
    for item in spec.split(","):
        name, sep, rng = item.strip().partition("=")
        if not sep or name not in PARAMETERS:
            raise ValueError(f"randomize {item.strip()!r}: expected NAME=LO:HI with NAME one of "
                             f"{list(PARAMETERS)}")
        if name in ranges:
            raise ValueError(f"randomize {item.strip()!r}: {name} is given twice")
        lo_s, sep, hi_s = rng.partition(":")
        try:
            if not sep:
                raise ValueError(rng)
            ranges[name] = (float(lo_s), float(hi_s))
        except ValueError:
            raise ValueError(f"randomize {item.strip()!r}: expected {name}=LO:HI with two "
                             "numbers, e.g. 0.5:5") from None
    return RandomizeRanges(**ranges)


class DomainRandomization(gym.Wrapper[Any, Any, Any, Any], gym.utils.RecordConstructorArgs):
    """Per-episode friction, mass and gain from ``ranges`` (module docstring).

    Args:
        env: an esdrl Fetch task (the block is ``object0``, the table ``table0``).
        ranges: a :class:`RandomizeRanges`, a mapping ``name -> (LO, HI)`` or a spec string.

    >>> import esdrl, gymnasium as gym
    >>> env = DomainRandomization(gym.make("esdrl/FetchPush-v0"), "mass=1:10,gain=0.25:1")
    >>> _, info = env.reset(seed=3)
    >>> sorted(info["randomization"])
    ['gain', 'mass']
    >>> env.close()
    """

    def __init__(
        self, env: gym.Env[Any, Any], ranges: RandomizeRanges | Mapping[str, Any] | str
    ) -> None:
        if isinstance(ranges, str):
            ranges = parse_randomize(ranges)
        elif not isinstance(ranges, RandomizeRanges):
            unknown = set(ranges) - set(PARAMETERS)
            if unknown:
                raise ValueError(f"randomize: unknown parameters {sorted(unknown)}; known: "
                                 f"{list(PARAMETERS)}")
            ranges = RandomizeRanges(**{k: tuple(v) for k, v in ranges.items()})
        gym.utils.RecordConstructorArgs.__init__(self, ranges=ranges.spec())
        self.ranges = ranges
        self.active = ranges.active()
        self.values: dict[str, float] = {}
        self.width = 1.0
        inner = env
        self._mass: MassScale | None = None
        self._friction: BlockFriction | None = None
        self._gain = 1.0
        # BlockFriction first: it rebuilds the model that MassScale then edits.
        if "friction" in self.active:
            inner = self._friction = BlockFriction(inner, 1.0)
        if "mass" in self.active:
            inner = self._mass = MassScale(inner, 1.0)
        if "gain" in self.active:
            # a'[0:3] = g * a[0:3], g fixed for the episode (ActuationGain's callable form)
            inner = ActuationGain(inner, lambda _t: (self._gain,) * 3)
        super().__init__(inner)

    def set_width(self, width: float) -> None:
        """Narrow the ranges to ``width`` of their log width about 1 from the next reset on
        (module docstring, *Curriculum*); 1 is the full ranges."""
        w = _finite("randomize width", width, width)
        if not 0.0 <= w <= 1.0:
            raise ValueError(f"randomize width={width!r}: must lie in [0, 1]")
        self.width = w

    def _sample(self) -> None:
        rng = self.np_random
        w = self.width
        for name, (lo, hi) in self.active.items():
            # log-uniform on [lo, hi]: exp(U(ln lo, ln hi)); lo == hi gives lo exactly.
            # Width w < 1 (a curriculum) scales the exponent: exp(w * U(ln lo, ln hi)).
            if lo == hi:
                v = lo if w == 1.0 else float(math.exp(w * math.log(lo)))
            else:
                v = float(math.exp(w * rng.uniform(math.log(lo), math.log(hi))))  # 1.0 * u == u
            self.values[name] = v
        if self._friction is not None:
            self._friction.set_mu(self.values["friction"])
        if self._mass is not None:
            self._mass.set_scale(self.values["mass"])
        if "gain" in self.values:
            self._gain = self.values["gain"]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = super().reset(seed=seed, options=options)
        self._sample()
        info["randomization"] = dict(self.values)
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, r, terminated, truncated, info = super().step(action)
        info["randomization"] = dict(self.values)
        return obs, r, terminated, truncated, info
