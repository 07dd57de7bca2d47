"""Which machine and which libraries computed a result: a JSON-safe record for ``run.json``.

>>> from esdrl.experiments.machine import provenance
>>> info = provenance()
>>> sorted(info)
['cpu', 'dispatch_env', 'numpy', 'os', 'policy_forward', 'torch', 'versions']

An episode's numbers can depend on more than its seed and config. Measured on E1 seed 0
under RL-only with the float32 policy forward esdrl used before
:class:`esdrl.rl.policy.FixedOrderMLP`: OpenBLAS's SkylakeX kernels gave final d2 0.03637 m
and its Haswell kernels 0.03707 m, so the CPU (and the kernel the BLAS picks for it) belongs
in the record. Recorded here: the CPU's model, vendor and the ISA flags that select
kernels (``avx2``, ``fma``, ``avx512f``); the kernel level torch dispatches to and its
BLAS/MKL/oneDNN build; numpy's BLAS and the core its OpenBLAS chose at load time; the
environment variables that override any of these; the library versions; the OS and libc
(MuJoCo's step calls libm, whose FMA and non-FMA variants differ in the last bit).

Not recorded: absolute paths, the host name, the user. One call costs a few ms once torch
and numpy are imported (the static parts are cached per process); no subprocess runs.
"""

from __future__ import annotations

import ctypes
import functools
import importlib
import os
import platform
import re
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["DISPATCH_ENV", "cpu_info", "numpy_blas", "provenance", "torch_config"]

#: Environment variables that change which kernels numpy, torch or glibc run.
DISPATCH_ENV = (
    "ATEN_CPU_CAPABILITY", "DNNL_MAX_CPU_ISA", "GLIBC_TUNABLES", "MKL_CBWR",
    "MKL_ENABLE_INSTRUCTIONS", "MKL_NUM_THREADS", "NPY_DISABLE_CPU_FEATURES",
    "NPY_ENABLE_CPU_FEATURES", "NUMBA_CPU_FEATURES", "NUMBA_CPU_NAME", "OMP_NUM_THREADS",
    "OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS",
)
#: Versions recorded: distribution name -> import name.
_PACKAGES = {"esdrl": "esdrl", "torch": "torch", "numpy": "numpy", "mujoco": "mujoco",
             "gymnasium": "gymnasium", "gymnasium-robotics": "gymnasium_robotics",
             "scipy": "scipy", "safetensors": "safetensors"}
_FLAGS = ("avx", "avx2", "fma", "avx512f")
# numpy's names for the same features, for machines without /proc/cpuinfo.
_NUMPY_FLAGS = {"avx": "AVX", "avx2": "AVX2", "fma": "FMA3", "avx512f": "AVX512F"}


def _cpuinfo() -> dict[str, str]:
    """The first processor's entries of /proc/cpuinfo (empty where there is none)."""
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return {}
    out: dict[str, str] = {}
    for line in text.split("\n\n", 1)[0].splitlines():
        key, sep, value = line.partition(":")
        if sep:
            out.setdefault(key.strip(), value.strip())
    return out


def _numpy_cpu_features() -> dict[str, bool]:
    """numpy's own runtime CPU detection (what its SIMD dispatch uses)."""
    for name in ("numpy._core._multiarray_umath", "numpy.core._multiarray_umath"):
        try:
            feats = getattr(importlib.import_module(name), "__cpu_features__", None)
        except ImportError:
            continue
        if isinstance(feats, dict):
            return {str(k): bool(v) for k, v in feats.items()}
    return {}


@functools.lru_cache(maxsize=1)
def cpu_info() -> dict[str, Any]:
    """CPU model, vendor, logical CPUs and the ISA flags that select kernels."""
    info = _cpuinfo()
    flags = set(info.get("flags", "").split())
    if flags:
        isa = {f: f in flags for f in _FLAGS}
    else:
        feats = _numpy_cpu_features()
        isa = {f: feats.get(n, False) for f, n in _NUMPY_FLAGS.items()}
    return {
        "model": info.get("model name") or platform.processor() or None,
        "vendor": info.get("vendor_id") or None,
        "family_model_stepping": (
            "-".join(info.get(k, "?") for k in ("cpu family", "model", "stepping"))
            if info else None),
        "logical_cpus": os.cpu_count(),
        "machine": platform.machine(),
        "flags": isa,
        "hypervisor": "hypervisor" in flags if flags else None,
    }


def _openblas_core(lib_dirs: list[Path]) -> str | None:
    """The core OpenBLAS picked at load time (e.g. SkylakeX, Haswell), from the library
    numpy loaded; None if numpy's BLAS is not an OpenBLAS found there."""
    names: list[Path] = []
    for d in lib_dirs:
        if d.is_dir():
            names += sorted(p for p in d.iterdir() if "openblas" in p.name.lower())
    for path in names:
        try:
            lib = ctypes.CDLL(str(path))  # already loaded by numpy: this returns its handle
        except OSError:
            continue
        for sym in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename",
                    "openblas_get_corename64_", "openblas_get_corename"):
            fn = getattr(lib, sym, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                core = fn()
                return core.decode(errors="replace") if core else None
    return None


@functools.lru_cache(maxsize=1)
def numpy_blas() -> dict[str, Any]:
    """numpy's BLAS: name and version from its build config, the OpenBLAS core chosen at
    run time, and the SIMD extensions numpy dispatches to."""
    import numpy as np

    try:
        cfg: dict[str, Any] = dict(np.show_config(mode="dicts") or {})
    except TypeError:  # numpy < 1.26 has no dicts mode
        cfg = {}
    blas = dict(cfg.get("Build Dependencies", {}).get("blas", {}))
    build = str(blas.get("openblas configuration", "")) or None
    if build:  # the build machine's core name is not this machine's: keep the options only
        build = re.sub(r"\s+", " ", build).strip()
    pkg = Path(np.__file__).resolve().parent
    simd = cfg.get("SIMD Extensions", {})
    return {
        "name": blas.get("name"),
        "version": blas.get("version"),
        "build_config": build,
        "openblas_core": _openblas_core([pkg.parent / "numpy.libs", pkg / ".dylibs",
                                         pkg.parent / "numpy.libs" / ".dylibs"]),
        "simd_baseline": list(simd.get("baseline", [])),
        "simd_found": list(simd.get("found", [])),
    }


def _config_line(text: str, pattern: str) -> str | None:
    m = re.search(pattern, text)
    return m.group(1).strip() if m else None


@functools.lru_cache(maxsize=1)
def torch_config() -> dict[str, Any]:
    """torch's CPU kernel level and its BLAS/MKL/oneDNN build (from ``torch.__config__``,
    without its compiler paths)."""
    import torch

    show = torch.__config__.show()
    settings = dict(re.findall(r"(\w+)=([^,\n]*)", show.split("Build settings:", 1)[-1]))
    return {
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "blas": settings.get("BLAS_INFO"),
        "lapack": settings.get("LAPACK_INFO"),
        "mkl": _config_line(show, r"Math Kernel Library Version ([^\n]*?) for "),
        "mkldnn": _config_line(show, r"MKL-DNN (v[\d.]+)"),
        "openmp": _config_line(show, r"OpenMP (\d+)"),
        "use_mkl": settings.get("USE_MKL"),
        "use_mkldnn": settings.get("USE_MKLDNN"),
        "mkldnn_enabled": bool(torch.backends.mkldnn.enabled),
        "cuda": torch.version.cuda,
    }


def _version(dist: str, module: str) -> str | None:
    """The version of an imported module (the code that runs), else of the installed
    distribution; importing a module just to ask costs more than the metadata lookup."""
    version = getattr(sys.modules.get(module), "__version__", None)
    if isinstance(version, str):
        return version
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


@functools.lru_cache(maxsize=1)
def _static() -> dict[str, Any]:
    from esdrl.rl.policy import POLICY_FORWARD

    versions = {dist: _version(dist, module) for dist, module in _PACKAGES.items()}
    versions["python"] = platform.python_version()
    libc, libc_version = platform.libc_ver()
    os_info = {
        "system": platform.system(),
        "release": platform.release(),
        "libc": f"{libc} {libc_version}".strip() or None,
        "distro": _os_release(),
    }
    return {"cpu": cpu_info(), "numpy": numpy_blas(), "torch": torch_config(),
            "versions": versions, "os": os_info, "policy_forward": POLICY_FORWARD}


def _os_release() -> str | None:
    try:
        text = Path("/etc/os-release").read_text()
    except OSError:
        return None
    m = re.search(r'^PRETTY_NAME="?([^"\n]*)"?', text, re.M)
    return m.group(1) if m else None


def provenance() -> dict[str, Any]:
    """The machine and library record for ``run.json`` (JSON-safe: str, int, bool, None,
    lists and dicts; no paths, no host name).

    Keys: ``cpu`` (model, vendor, ISA flags), ``numpy`` (its BLAS and the OpenBLAS core in
    use), ``torch`` (kernel level, BLAS/MKL/oneDNN, ``num_threads`` of this process),
    ``versions`` (esdrl, torch, numpy, mujoco, gymnasium, gymnasium-robotics, scipy,
    safetensors, python), ``os`` (system, kernel release, libc, distribution),
    ``policy_forward`` (which forward pass computed the policies' actions) and
    ``dispatch_env`` (those of :data:`DISPATCH_ENV` that are set).
    """
    import torch

    static = _static()
    out: dict[str, Any] = {k: (dict(v) if isinstance(v, dict) else v) for k, v in static.items()}
    out["cpu"] = {**static["cpu"], "flags": dict(static["cpu"]["flags"])}
    out["numpy"] = {**static["numpy"], "simd_baseline": list(static["numpy"]["simd_baseline"]),
                    "simd_found": list(static["numpy"]["simd_found"])}
    out["torch"] = {**static["torch"], "num_threads": torch.get_num_threads()}
    out["dispatch_env"] = {k: os.environ[k] for k in DISPATCH_ENV if k in os.environ}
    return out


if __name__ == "__main__":  # pragma: no cover - `python -m esdrl.experiments.machine`
    import json

    json.dump(provenance(), sys.stdout, indent=1)
    print()
