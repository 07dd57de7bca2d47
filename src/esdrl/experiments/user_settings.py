"""A user's own ES settings for ``esdrl reproduce --settings FILE`` (and ``rollout``).

The file is JSON with the structure of :data:`esdrl.experiments.settings.ES_SETTINGS`::

    {"push-friction-patches": {"es-drl": {"alpha": 0.3, "k": 30, "dt": 0.18,
                                          "reading": "direct"},
                               "es": {"alpha": 3.0, "k": 100, "dt": 0.36}}}

Scenario keys and controller kinds that the file leaves out keep the shipped setting; every
entry given is validated by :class:`~esdrl.control.es_action.ESParams` and an error names
the key path and the value. The merged table's content hash becomes part of the settings
version, so ``reproduce`` never mixes episodes of two different files in one folder.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from esdrl.control.es_action import ESParams
from esdrl.experiments.settings import ES_SETTINGS, ES_SETTINGS_VERSION

__all__ = ["KINDS", "load_settings_file", "merge_settings", "settings_version"]

#: Controller kinds of one settings entry ("es-drl" serves both ES-DRL controllers).
KINDS = ("es-drl", "es")

Settings = Mapping[str, Mapping[str, Mapping[str, Any]]]


def merge_settings(user: Any, *, source: str = "settings") -> dict[str, dict[str, dict[str, Any]]]:
    """The shipped table with ``user``'s entries in place of the shipped ones, validated."""
    if not isinstance(user, Mapping):
        raise ValueError(f"{source}: expected a JSON object of scenario keys, got "
                         f"{type(user).__name__}")
    merged = {k: {kind: dict(p) for kind, p in v.items()} for k, v in ES_SETTINGS.items()}
    for key, kinds in user.items():
        if key not in ES_SETTINGS:
            raise ValueError(f"{source}: unknown scenario key {key!r}; known: "
                             f"{sorted(ES_SETTINGS)}")
        if not isinstance(kinds, Mapping):
            raise ValueError(f"{source}: {key!r} must map {list(KINDS)} to parameters, got "
                             f"{kinds!r}")
        for kind, params in kinds.items():
            where = f"{source}: {key}.{kind}"
            if kind not in KINDS:
                raise ValueError(f"{where}: unknown controller kind {kind!r}; known: "
                                 f"{list(KINDS)}")
            if not isinstance(params, Mapping):
                raise ValueError(f"{where}: expected an object of ES parameters, got {params!r}")
            entry = {**merged[key][kind], **params}
            try:
                ESParams.from_dict(entry)
            except (ValueError, TypeError) as err:
                raise ValueError(f"{where}: {err}") from None
            merged[key][kind] = entry
    return merged


def settings_version(merged: Settings) -> str:
    """``ES_SETTINGS_VERSION`` for the shipped table, else ``<version>+<sha12 of table>``."""
    plain = {k: {kind: dict(p) for kind, p in v.items()} for k, v in merged.items()}
    shipped = {k: {kind: dict(p) for kind, p in v.items()} for k, v in ES_SETTINGS.items()}
    if plain == shipped:
        return ES_SETTINGS_VERSION
    blob = json.dumps(plain, sort_keys=True, separators=(",", ":"))
    return f"{ES_SETTINGS_VERSION}+{hashlib.sha256(blob.encode()).hexdigest()[:12]}"


def load_settings_file(path: str | Path) -> tuple[dict[str, dict[str, dict[str, Any]]], str]:
    """Read, validate and merge a settings file; returns the table and its version."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"--settings {str(path)!r}: file not found")
    try:
        user = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"--settings {p.name}: not valid JSON ({err})") from None
    merged = merge_settings(user, source=p.name)
    return merged, settings_version(merged)
