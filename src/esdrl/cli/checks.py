"""The ``esdrl`` command line's options, each checked once, at the boundary.

The command functions of :mod:`esdrl.cli` and :mod:`esdrl.cli.recipes` call these
before any work, so a bad value is one line naming the option and the value (exit 2),
never a traceback or a silent default:

* **seeds** lie in [0, 2^32 - 1] (:func:`seed`, the one bound
  :data:`esdrl.rl.seeding.SEED_MAX`); ``esdrl train`` hands its options to
  :class:`~esdrl.rl.TrainConfig` and :func:`~esdrl.rl.train`, which check them there, once;
* **lists** (``--families a,b``, ``--controllers``, ``--rungs``, ``--targets``, ...) hold no
  empty string, no empty item and no duplicate (:func:`names`, :func:`ints`,
  :func:`floats`): ``--families push-mass,push-mass`` would count one cell twice, and
  ``--rungs ''`` is not "all" (leave the option out for that);
* ``--env-kwargs`` is a JSON object (:func:`env_kwargs`), nested no deeper than Python
  reads; its keywords are checked against the env's constructor where the env is known
  (:func:`esdrl.envs.registry.check_env_kwargs`);
* a **policy** argument (``esdrl eval POLICY``, every ``--policy*``) is whatever the loader
  registry takes (:data:`POLICY_HELP` says what, for the help of each), checked by the
  loader that takes it (:mod:`esdrl.rl.loaders`);
* a rollout's **frame** is finite and within what MuJoCo's offscreen framebuffer allows
  (:func:`frame`, bounds from :mod:`esdrl.experiments.rollout`).

What each value means is the configs' business: a value a config checks (a recipe's seeds,
jobs, backend) is checked there alone, and the CLI names its flag in the config's error;
this module only turns the command line's strings into checked values.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from typing import Any, TypeVar

from esdrl.rl.seeding import check_seed

#: What every policy argument takes (:mod:`esdrl.rl.loaders`), for the options' help.
POLICY_HELP = ("policy folder, shipped name (push, pick-and-place, push-30, push-dr, dr/push, "
               "...), SB3 .zip, module:function (any callable obs -> action) or a plugin "
               "loader's argument")

__all__ = ["env_kwargs", "floats", "frame", "ints", "ladder", "names",
           "rollout_options", "seed"]

T = TypeVar("T")


def seed(option: str, value: int) -> int:
    """A seed option: an integer in [0, 2^32 - 1] (:func:`esdrl.rl.seeding.check_seed`)."""
    return check_seed(option, value)


def env_kwargs(raw: str | None) -> dict[str, Any]:
    """``--env-kwargs '{"mu": [0.5, 1, 2]}'``: a JSON object of ``gym.make`` keywords (none
    when the option is left out)."""
    if raw is None:
        return {}
    shown = raw if len(raw) <= 80 else f"{raw[:60]}...({len(raw)} characters)"
    try:
        kw = json.loads(raw)
    except json.JSONDecodeError as err:
        raise ValueError(f"--env-kwargs {shown!r}: not JSON ({err.msg})") from None
    except RecursionError:
        raise ValueError(f"--env-kwargs {shown!r}: nested too deeply to read") from None
    if not isinstance(kw, dict):
        raise ValueError(f"--env-kwargs {shown!r}: must be a JSON object of gym.make keywords")
    return kw


def _items(option: str, raw: str, parse: Callable[[str], T], what: str) -> tuple[T, ...]:
    if not raw.strip():
        raise ValueError(f"{option} {raw!r}: empty; name at least one {what} (or leave the "
                         "option out for the default)")
    parts = [p.strip() for p in raw.split(",")]
    if any(not p for p in parts):
        raise ValueError(f"{option} {raw!r}: an empty item; separate {what}s by single commas")
    out: list[T] = []
    for p in parts:
        try:
            v = parse(p)
        except ValueError:
            raise ValueError(f"{option} {raw!r}: {p!r} is not a {what}") from None
        if v in out:
            raise ValueError(f"{option} {raw!r}: {p} is given twice")
        out.append(v)
    return tuple(out)


def names(option: str, raw: str) -> tuple[str, ...]:
    """A comma-separated list of names: none empty, none twice."""
    return _items(option, raw, str, "name")


def ints(option: str, raw: str, *, minimum: int = 1) -> tuple[int, ...]:
    """A comma-separated list of integers >= ``minimum``, none twice."""
    def parse(p: str) -> int:
        n = int(p)
        if n < minimum:
            raise ValueError(p)
        return n

    return _items(option, raw, parse, f"integer >= {minimum}")


def floats(option: str, raw: str) -> tuple[float, ...]:
    """A comma-separated list of finite numbers, none twice."""
    def parse(p: str) -> float:
        x = float(p)
        if not math.isfinite(x):
            raise ValueError(p)
        return x

    return _items(option, raw, parse, "finite number")


def frame(width: int, height: int, fps: float | None) -> None:
    """``rollout --width/--height/--fps``: sizes MuJoCo can render, a finite frame rate."""
    from esdrl.experiments.rollout import MAX_FPS, MAX_SIDE, MIN_SIDE

    for opt, v in (("--width", width), ("--height", height)):
        if not MIN_SIDE <= v <= MAX_SIDE:
            raise ValueError(f"{opt} {v}: must be in [{MIN_SIDE}, {MAX_SIDE}] pixels (MuJoCo's "
                             "offscreen framebuffer)")
    if fps is not None and not (math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise ValueError(f"--fps {fps}: must be a finite number in (0, {MAX_FPS:g}]")


def rollout_options(args: argparse.Namespace) -> tuple[str, ...]:
    """``esdrl rollout``'s options; returns the controllers."""
    seed("--seed", args.seed)
    frame(args.width, args.height, args.fps)
    return names("--controller", args.controller)


def ladder(args: argparse.Namespace) -> tuple[float, ...]:
    """``esdrl ladder``'s options; returns the target successes."""
    seed("--seed", args.seed)
    seed("--select-seed", args.select_seed)
    return floats("--targets", args.targets)
