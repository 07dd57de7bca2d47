"""Plugins: your controllers, shift families, scenarios, wrappers and policy loaders, in every
``esdrl`` command, without forking the package.

A plugin is a Python module that registers things when imported, through the same doors
the package's own entries use:

=====================================================  =====================================
door                                                   what it adds
=====================================================  =====================================
:func:`esdrl.control.register`                         a controller (a ``ControllerSpec``)
:func:`esdrl.experiments.families.register_family`  an atlas shift family
:func:`esdrl.envs.register_scenario`                   a scenario (a Gymnasium id + config)
:func:`esdrl.envs.register_wrapper`                    a wrapper env specs may name
:func:`esdrl.rl.loaders.register_policy_loader`        a kind of ``--policy`` argument
=====================================================  =====================================

It is loaded

* by ``--plugin MODULE`` on any command (repeatable): a module name (``mylab.esdrl_ext``;
  the current folder is searched last) or a path to a ``.py`` file; ``MODULE:FUNCTION``
  also calls ``FUNCTION()`` after the import;
* automatically, when installed with an entry point in the group ``esdrl.plugins``
  (``[project.entry-points."esdrl.plugins"] mylab = "mylab.esdrl_ext"``); set
  ``ESDRL_DISABLE_PLUGIN_AUTOLOAD=1`` to skip those;
* and in every worker process an esdrl command starts: the loaded plugins are listed in
  ``ESDRL_PLUGINS`` (``os.pathsep``-separated, the same forms as ``--plugin``), which the
  workers inherit and load before their first episode. Setting ``ESDRL_PLUGINS`` yourself
  loads them in every command. On a Ray cluster, install the plugin on the nodes with its
  entry point.

Every component a plugin registers is part of the key of each episode it takes part in
(:meth:`esdrl.experiments.jobs.EpisodeJob.config`), by :func:`code_revision`: the revision
it was registered with (``register_wrapper(..., revision=2)``, ``ControllerSpec(...,
revision=2)``, ``Scenario(..., revision=2)``), or else a digest of the source file that
defines it. So editing a plugin's wrapper and rerunning into the same folder recomputes
the episodes it is in; a revision, once given, is yours to bump (edits that change no
episode then recompute nothing). The digest covers the defining file, not what it imports:
code a component calls from another module needs a revision.

A plugin that cannot be loaded (not found, or raising while it registers, ``sys.exit()``
and ``KeyboardInterrupt`` included) is one :class:`PluginError` line naming the plugin and
what is wrong; the CLI prints it with how to start without plugins (:data:`WITHOUT_PLUGINS`)
and exits with status 2. Loading runs the plugin's code: name only plugins you trust, as with any
import. Nothing here is imported by ``esdrl --help``.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.util
import inspect
import os
import sys
import traceback
from collections.abc import Iterable
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path

__all__ = [
    "AUTOLOAD_OFF",
    "ENTRY_POINT_GROUP",
    "ENV_VAR",
    "WITHOUT_PLUGINS",
    "PluginError",
    "code_revision",
    "load_entry_points",
    "load_plugin",
    "load_plugins",
    "loaded_plugins",
]

#: The entry-point group installed plugins declare.
ENTRY_POINT_GROUP = "esdrl.plugins"
#: Plugins every esdrl process loads (and what worker processes inherit).
ENV_VAR = "ESDRL_PLUGINS"
#: Set to a non-empty value to skip the entry-point plugins.
AUTOLOAD_OFF = "ESDRL_DISABLE_PLUGIN_AUTOLOAD"

#: How to start a command without any plugin (the CLI's broken-plugin line ends with it).
WITHOUT_PLUGINS = (f"to start without plugins: drop --plugin, unset {ENV_VAR} and set "
                   f"{AUTOLOAD_OFF}=1")

_LOADED: list[str] = []
_ENTRY_POINTS_DONE = False


class PluginError(ValueError):
    """A plugin could not be loaded: one line naming it and what is wrong."""


def loaded_plugins() -> tuple[str, ...]:
    """The plugins loaded in this process, in load order (as given)."""
    return tuple(_LOADED)


def _where(err: BaseException, path: str | None) -> str:
    """`` (file.py:12)`` for the innermost frame of the plugin's own file, if any."""
    frames = traceback.extract_tb(err.__traceback__)
    mine = [f for f in frames if path and Path(f.filename).resolve() == Path(path).resolve()]
    chosen = mine or list(frames)
    if not chosen:
        return ""
    f = chosen[-1]
    return f" ({Path(f.filename).name}:{f.lineno})"


def _import(spec: str) -> object:
    """The module ``spec`` names: a ``.py`` path or a dotted module name."""
    if spec.endswith(".py") or os.sep in spec or "/" in spec:
        path = Path(spec)
        if not path.is_file():
            raise PluginError(f"plugin {spec!r}: no such file")
        # Named by the file's resolved path: two files both named ext.py are two plugins.
        resolved = str(path.resolve())
        digest = hashlib.sha256(resolved.encode()).hexdigest()[:12]
        name = f"esdrl_plugin_{path.stem}_{digest}"
        if name in sys.modules:
            return sys.modules[name]
        found = importlib.util.spec_from_file_location(name, path)
        if found is None or found.loader is None:
            raise PluginError(f"plugin {spec!r}: not a Python file Python can load")
        module = importlib.util.module_from_spec(found)
        sys.modules[name] = module
        try:
            found.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
        return module
    try:
        return importlib.import_module(spec)
    except ModuleNotFoundError as err:
        top = spec.split(".")[0]
        cwd = os.getcwd()
        if err.name != top or cwd in sys.path:
            raise
        sys.path.append(cwd)  # like `python -m`: the current folder (inherited by workers)
        return importlib.import_module(spec)


def load_plugin(spec: str) -> None:
    """Load one plugin: ``MODULE``, ``MODULE:FUNCTION`` or ``path/to/file.py[:FUNCTION]``.

    Loading the same spec twice is a no-op. Any failure is a :class:`PluginError`.
    """
    spec = spec.strip()
    if not spec:
        raise PluginError("plugin '': give a module name or a .py path")
    if spec in _LOADED:
        return
    target, _, func = spec.partition(":") if not _is_windows_drive(spec) else (spec, "", "")
    path = target if target.endswith(".py") else None
    try:
        module = _import(target)
        if func:
            fn = getattr(module, func, None)
            if not callable(fn):
                raise PluginError(f"plugin {spec!r}: module {target!r} has no function "
                                  f"{func!r}")
            fn()
    except PluginError:
        raise
    except ModuleNotFoundError as err:
        what = f"no module named {err.name!r}" if err.name else str(err)
        if err.name and err.name != target.split(".")[0]:
            what += " (imported by the plugin)"
        raise PluginError(f"plugin {spec!r}: {what}") from None
    except (SystemExit, KeyboardInterrupt) as err:
        what = (f"called sys.exit({err.code!r})" if isinstance(err, SystemExit)
                else "raised KeyboardInterrupt")
        raise PluginError(f"plugin {spec!r}: {what} while loading"
                          f"{_where(err, _origin(target, path))}") from None
    except Exception as err:
        path = _origin(target, path)
        raise PluginError(f"plugin {spec!r}: {type(err).__name__}: {err}"
                          f"{_where(err, path)}") from None
    _LOADED.append(spec)
    _publish()


def _origin(target: str, path: str | None) -> str | None:
    """The file of plugin ``target`` (its ``.py`` path, or the module's origin)."""
    if path is not None or not target:
        return path
    try:
        found = importlib.util.find_spec(target)
    except (ImportError, ValueError):
        return None
    return found.origin if found is not None else None


def _is_windows_drive(spec: str) -> bool:
    return len(spec) > 2 and spec[1] == ":" and spec[2] in "\\/"


def _publish() -> None:
    """List the loaded plugins in ``ESDRL_PLUGINS`` for the worker processes to inherit."""
    have = [s for s in os.environ.get(ENV_VAR, "").split(os.pathsep) if s]
    specs = have + [s for s in _LOADED if s not in have]
    # Paths absolute: a worker may start in another folder.
    os.environ[ENV_VAR] = os.pathsep.join(
        str(Path(s).resolve()) if s.endswith(".py") and Path(s).is_file() else s
        for s in specs)


def _entry_point_spec(ep: EntryPoint) -> str:
    return ep.value.replace(" ", "")


def load_entry_points() -> list[str]:
    """Load every installed plugin of the ``esdrl.plugins`` group (once per process);
    returns their specs. Skipped when ``ESDRL_DISABLE_PLUGIN_AUTOLOAD`` is set."""
    global _ENTRY_POINTS_DONE
    if _ENTRY_POINTS_DONE or os.environ.get(AUTOLOAD_OFF):
        return []
    _ENTRY_POINTS_DONE = True
    specs = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        spec = _entry_point_spec(ep)
        try:
            load_plugin(spec)
        except PluginError as err:
            raise PluginError(f"{err} (entry point {ep.name!r} of group "
                              f"{ENTRY_POINT_GROUP!r})") from None
        specs.append(spec)
    return specs


def load_plugins(specs: Iterable[str] = (), *, entry_points: bool = True) -> tuple[str, ...]:
    """What an esdrl command loads before it runs: the entry-point plugins (unless
    ``entry_points`` is false or autoload is off), those in ``ESDRL_PLUGINS``, then
    ``specs`` (``--plugin``), in that order. Returns every plugin loaded."""
    if entry_points:
        load_entry_points()
    for spec in [s for s in os.environ.get(ENV_VAR, "").split(os.pathsep) if s]:
        load_plugin(spec)
    for spec in specs:
        load_plugin(spec)
    return loaded_plugins()


_DIGESTS: dict[tuple[str, str], str] = {}


def _is_package(module: str) -> bool:
    return module == "esdrl" or module.startswith("esdrl.")


def code_revision(obj: object, revision: int | str | None = None, *,
                  what: str = "component") -> str | None:
    """What a registered component (a class, a function, or ``"module:attribute"``) adds
    to the key of the episodes it takes part in.

    ``rev:R`` where it was registered with revision ``R``; else None for the package's own
    code (its episodes' keys change by the package's own revisions: ``ControllerSpec``'s,
    the metrics version, the policy forward pass), so the keys of the package's episodes
    are what they were before plugins had any; else ``src:`` and a digest (16 hex) of the
    source file of the module that defines it (its ``inspect.getsource`` where that module
    has no file, as in a notebook). ``what`` names the component in the error raised when
    neither exists.
    """
    if revision is not None:
        return f"rev:{revision}"
    extra = b""
    if isinstance(obj, functools.partial):  # the function, and what the partial binds
        extra = repr((obj.args, sorted(obj.keywords.items()))).encode()
        obj = obj.func
    if isinstance(obj, str):
        module_name, _, qualname = obj.partition(":")
        if _is_package(module_name):
            return None
        module: object = importlib.import_module(module_name)
    else:
        module_name = getattr(obj, "__module__", None) or type(obj).__module__
        if _is_package(module_name):  # first: the package's episodes ask this most
            return None
        if hasattr(obj, "__wrapped__"):  # a decorated function: the one it wraps
            obj = inspect.unwrap(obj)  # type: ignore[arg-type]
            module_name = getattr(obj, "__module__", None) or type(obj).__module__
        qualname = getattr(obj, "__qualname__", None) or type(obj).__qualname__
        module = sys.modules.get(module_name)
    cache = (module_name, qualname + extra.decode())
    if cache not in _DIGESTS:
        file = getattr(module, "__file__", None)
        try:
            source = (Path(file).read_bytes() if file
                      else inspect.getsource(obj).encode())  # type: ignore[arg-type]
        except (OSError, TypeError):
            raise ValueError(f"{what}: its code ({module_name}:{qualname}) has no source to "
                             "digest for the episode key; register it with a revision "
                             "(revision=1, bumped when its episodes change)") from None
        # The qualified name, not the module's (a plugin loaded by path or by module
        # name is the same code), and the file's bytes.
        blob = qualname.encode() + b"\0" + extra + b"\0" + source
        _DIGESTS[cache] = "src:" + hashlib.sha256(blob).hexdigest()[:16]
    return _DIGESTS[cache]
