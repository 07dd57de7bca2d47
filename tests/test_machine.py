"""esdrl.experiments.machine: the machine and library record for run.json, checked against each
library's own report of itself, and free of paths and host names."""

from __future__ import annotations

import json
import os
import platform
import re
import socket
import subprocess
import sys
from collections.abc import Iterator
from importlib import metadata
from typing import Any

import gymnasium
import mujoco
import numpy as np
import pytest
import scipy
import torch

import esdrl
from esdrl.experiments.machine import DISPATCH_ENV, numpy_blas, provenance


def _strings(x: Any) -> Iterator[str]:
    if isinstance(x, dict):
        for k, v in x.items():
            yield str(k)
            yield from _strings(v)
    elif isinstance(x, list):
        for v in x:
            yield from _strings(v)
    elif isinstance(x, str):
        yield x


def _leaves_are_json_scalars(x: Any) -> bool:
    if isinstance(x, dict):
        return all(isinstance(k, str) and _leaves_are_json_scalars(v) for k, v in x.items())
    if isinstance(x, list):
        return all(_leaves_are_json_scalars(v) for v in x)
    return x is None or isinstance(x, str | int | float | bool)


def test_record_is_json_safe_and_survives_a_round_trip() -> None:
    p = provenance()
    assert _leaves_are_json_scalars(p)
    assert json.loads(json.dumps(p)) == p
    p["cpu"]["flags"]["avx2"] = "edited"  # a caller's edit does not reach the next record
    assert provenance()["cpu"]["flags"]["avx2"] != "edited"


def test_record_names_no_absolute_path_and_no_host_name() -> None:
    strings = list(_strings(provenance()))
    paths = [s for s in strings if re.search(r"(^|[\s=:;,(])(/|~/|[A-Za-z]:\\)\w", s)]
    assert not paths
    for host in {socket.gethostname(), platform.node()} - {""}:
        tokens = {t for s in strings for t in re.split(r"[^\w.-]+", s)}
        assert host not in tokens and host.split(".")[0] not in tokens


def test_versions_are_those_of_the_imported_packages() -> None:
    v = provenance()["versions"]
    assert v == {
        "esdrl": esdrl.__version__, "torch": torch.__version__, "numpy": np.__version__,
        "mujoco": mujoco.__version__, "gymnasium": gymnasium.__version__,
        "gymnasium-robotics": metadata.version("gymnasium-robotics"),
        "scipy": scipy.__version__, "safetensors": metadata.version("safetensors"),
        "python": platform.python_version(),
    }


def test_cpu_flags_agree_with_numpys_own_cpu_detection() -> None:
    """/proc/cpuinfo (what provenance reads on Linux) against numpy's cpuid-based features."""
    from numpy._core._multiarray_umath import __cpu_features__ as feats

    if platform.machine().lower() not in ("x86_64", "amd64"):
        pytest.skip("x86 flags")
    if any(k.startswith("NPY_") and "CPU_FEATURES" in k for k in os.environ):
        pytest.skip("numpy's features are overridden in this environment")
    flags = provenance()["cpu"]["flags"]
    assert flags == {"avx": feats["AVX"], "avx2": feats["AVX2"], "fma": feats["FMA3"],
                     "avx512f": feats["AVX512F"]}


def test_torch_kernel_level_and_libraries_are_what_torch_reports() -> None:
    t = provenance()["torch"]
    show = torch.__config__.show()
    assert t["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert f"BLAS_INFO={t['blas']}," in show and f"USE_MKLDNN={t['use_mkldnn']}," in show
    for key in ("mkl", "mkldnn"):
        assert t[key] is None or t[key] in show
    assert t["num_threads"] == torch.get_num_threads()


def test_dispatch_overrides_in_the_environment_are_recorded(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    for k in DISPATCH_ENV:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Haswell")
    monkeypatch.setenv("HOME_GROWN_VARIABLE", "x")
    assert provenance()["dispatch_env"] == {"OPENBLAS_CORETYPE": "Haswell"}


def test_openblas_core_is_the_one_the_library_chose_at_load_time() -> None:
    """In a subprocess, OPENBLAS_CORETYPE forces OpenBLAS's kernel choice; the record says
    which core is in use, not the build machine's."""
    if numpy_blas()["openblas_core"] is None:
        pytest.skip("numpy's BLAS is not an OpenBLAS that reports its core")
    if platform.machine().lower() not in ("x86_64", "amd64"):
        pytest.skip("the forced cores are x86's")
    code = "from esdrl.experiments.machine import numpy_blas; print(numpy_blas()['openblas_core'])"
    flags = provenance()["cpu"]["flags"]
    # Only cores this CPU can run: Nehalem needs SSE4.2 (numpy's own x86 baseline).
    for core in ("Haswell", "Nehalem") if flags["avx2"] and flags["fma"] else ("Nehalem",):
        env = {**os.environ, "OPENBLAS_CORETYPE": core}
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                           text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        assert r.stdout.strip().splitlines()[-1] == core
