"""Policy loaders: how a policy argument (``--policy P``, ``esdrl eval P``, ``--policy-push
P``) becomes a callable ``obs -> action``.

A loader says which arguments it takes (``accepts``) and how to load one for a task
(``load``). They are tried in the order registered, the package's own first:

============  ==============================================================================
loader        argument
============  ==============================================================================
``esdrl``     a policy folder (``policy.json``), a Stable-Baselines3 ``.zip`` or a shipped
              name (``push``, ``push-30``, ``push-dr``, ``dr/push``, ...):
              :mod:`esdrl.rl.pretrained`
``callable``  ``module:function``: any importable callable taking the observation dict
              (``observation``, ``achieved_goal``, ``desired_goal``) and returning the
              4 actions in [-1, 1]; ``module:factory()`` calls a zero-argument factory
              first and uses what it returns. The current folder is importable, as with
              ``python -m``
============  ==============================================================================

Your own kind of policy (an ONNX file, a policy server) is one :func:`register_policy_loader`
call, usually in a plugin (:mod:`esdrl.plugins`). This registry is the one door: ``esdrl
eval POLICY``, every ``--policy*`` option of every command (``rollout``, ``atlas``,
``reproduce``, ``sweep``), :func:`esdrl.rl.pretrained_policy` for shipped names and
:func:`load_policy_arg` in Python all resolve a policy here. A run whose episodes run in
workers snapshots a policy a loader of its own makes by its argument
(:func:`esdrl.experiments.jobs.snapshot_policy`); the workers load it through the same
loader.

Loading a *file* never runs code from it (the ``esdrl`` loader parses JSON, safetensors
and SB3 zips); ``module:function`` imports that module, as ``--plugin`` does: it is code
you name, on purpose.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from esdrl.control.base import PolicyFn

__all__ = [
    "LOADERS",
    "PolicyLoader",
    "find_loader",
    "load_policy_arg",
    "register_policy_loader",
]


@dataclass(frozen=True)
class PolicyLoader:
    """One way to turn a policy argument into a policy."""

    name: str
    accepts: Callable[[str], bool]
    """Whether this loader takes the argument (cheap: no loading)."""
    load: Callable[[str, str | None], PolicyFn]
    """(argument, task or None) -> the policy; a bad argument is a ValueError."""
    description: str = ""


_LOADERS: dict[str, PolicyLoader] = {}
#: Registered loaders, in the order they are tried (read-only view).
LOADERS = _LOADERS


def register_policy_loader(loader: PolicyLoader, *, replace: bool = False) -> PolicyLoader:
    """Add ``loader`` after the registered ones; a taken name is an error unless
    ``replace``."""
    if not isinstance(loader, PolicyLoader):
        raise TypeError(f"register_policy_loader needs a PolicyLoader, got "
                        f"{type(loader).__name__}")
    if loader.name in _LOADERS and not replace:
        raise ValueError(f"policy loader {loader.name!r} is already registered (pass "
                         "replace=True to replace it)")
    _LOADERS[loader.name] = loader
    return loader


def find_loader(spec: str) -> PolicyLoader:
    """The first loader that accepts ``spec``; none is an error listing what each takes."""
    for loader in _LOADERS.values():
        if loader.accepts(spec):
            return loader
    kinds = "; ".join(f"{lo.name}: {lo.description}" for lo in _LOADERS.values())
    raise ValueError(f"policy {spec!r}: no loader takes it ({kinds})")


def load_policy_arg(spec: str | Path, *, task: str | None = None) -> PolicyFn:
    """The policy ``spec`` names, for ``task`` (checked where the policy says its task)."""
    s = str(spec)
    return find_loader(s).load(s, task)


# -- the package's loaders ----------------------------------------------------------------
def _esdrl_accepts(spec: str) -> bool:
    from esdrl.rl.pretrained import resolve_policy_source

    try:
        resolve_policy_source(spec)
    except ValueError:
        return False
    return True


def _esdrl_load(spec: str, task: str | None) -> PolicyFn:
    from esdrl.rl.pretrained import load_policy_source

    return load_policy_source(spec, task=task)


def _split_callable(spec: str) -> tuple[str, str, bool]:
    module, _, attr = spec.partition(":")
    call = attr.endswith("()")
    return module, attr[:-2] if call else attr, call


def _callable_accepts(spec: str) -> bool:
    module, attr, _ = _split_callable(spec)
    if ":" not in spec or not module or not attr or Path(spec).exists():
        return False
    return all(p.isidentifier() for p in (*module.split("."), *attr.split(".")))


def _import_user_module(module: str) -> Any:
    """Import ``module`` with the current folder importable (appended to ``sys.path``,
    like ``python -m``; worker processes inherit it). What the module's import raises is
    the caller's to word."""
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.append(cwd)
    importlib.invalidate_caches()
    return importlib.import_module(module)


def _callable_load(spec: str, task: str | None) -> PolicyFn:
    module, attr, call = _split_callable(spec)
    try:
        obj: Any = _import_user_module(module)
    except ModuleNotFoundError as err:
        if err.name is not None and module.startswith(err.name) and (
                module == err.name or module[len(err.name)] == "."):
            raise ValueError(f"policy {spec!r}: no module named {err.name!r} (the current "
                             "folder and the installed packages were searched)") from None
        raise ValueError(f"policy {spec!r}: importing module {module!r} failed: "
                         f"{_one_line(err)}") from None
    except SyntaxError as err:
        raise ValueError(f"policy {spec!r}: module {module!r} has a syntax error: "
                         f"{err.filename}:{err.lineno}: {err.msg}") from None
    except (Exception, SystemExit, KeyboardInterrupt) as err:
        raise ValueError(f"policy {spec!r}: importing module {module!r} failed: "
                         f"{_one_line(err)}") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"policy {spec!r}: module {module!r} has no {attr!r}")
        obj = getattr(obj, part)
    if call:
        if not callable(obj):
            raise ValueError(f"policy {spec!r}: {module}.{attr} is of type "
                             f"{type(obj).__name__}, not a factory to call")
        try:
            obj = obj()
        except (Exception, SystemExit, KeyboardInterrupt) as err:
            raise ValueError(f"policy {spec!r}: the factory {module}.{attr}() failed: "
                             f"{_one_line(err)}") from None
    if not callable(obj):
        raise ValueError(f"policy {spec!r}: {module}.{attr}{'()' if call else ''} is of type "
                         f"{type(obj).__name__}, not a callable obs -> action")
    policy: PolicyFn = obj
    return policy


def _one_line(err: BaseException) -> str:
    """``Type: message`` on one line."""
    msg = " ".join(str(err).split())
    return f"{type(err).__name__}: {msg}" if msg else type(err).__name__


register_policy_loader(PolicyLoader(
    "esdrl", _esdrl_accepts, _esdrl_load,
    description="a policy folder, an SB3 .zip or a shipped name (push, push-30, push-dr, "
    "dr/push, ...)"))
register_policy_loader(PolicyLoader(
    "callable", _callable_accepts, _callable_load,
    description="module:function, any callable obs -> action (module:factory() to call a "
    "factory first)"))
