"""The built wheel, installed into a fresh venv, works from an unrelated folder: shipped
policies by name, scenario maps, a one-seed reproduce whose report has the sweep section.
Its metadata asks for ranges, inside each of which ``constraints.txt`` pins the version
``make`` installs.

Speed-up (documented, deliberate): the venv is made with ``--without-pip`` and sees this
interpreter's site-packages through a ``.pth`` file (torch, mujoco, ... are not reinstalled),
and the wheel is installed with ``--no-deps --no-index``. A plain path line in a ``.pth``
adds the folder but does not run *its* ``.pth`` files, so an editable esdrl installed there
is not importable: the test checks that ``esdrl`` is imported from the new venv.
"""

from __future__ import annotations

import os
import pathlib
import re
import shutil
import site
import subprocess
import sys
from typing import Any

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]

# In the default suite (CI proves the installed package): a wheel build, two evals and a
# one-seed quick reproduce cut to 10-step episodes.


def _run(cmd: list[str], cwd: pathlib.Path, env: dict[str, str],
         timeout: float = 900) -> subprocess.CompletedProcess[str]:
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{cmd}: rc {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
    return r


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("install")
    src = root / "src-copy"  # build from a copy: a build writes build/ and egg-info
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(REPO / name, src / name)
    shutil.copytree(REPO / "src", src / "src", symlinks=True,
                    ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env.setdefault("MUJOCO_GL", "egl")
    env["OMP_NUM_THREADS"] = "1"
    wheels = root / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
          "-w", str(wheels), str(src)], root, env)
    (wheel,) = wheels.glob("esdrl-*.whl")
    venv = root / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], root, env)
    py = venv / "bin" / "python"
    purelib = _run([str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                   root, env).stdout.strip()
    deps = [p for p in site.getsitepackages() if pathlib.Path(p).is_dir()]
    (pathlib.Path(purelib) / "_esdrl_test_deps.pth").write_text("\n".join(deps) + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps",
          "--no-index", str(wheel)], root, env)
    work = root / "elsewhere"
    work.mkdir()
    return {"venv": venv, "py": py, "bin": venv / "bin", "work": work, "env": env,
            "root": root}


def _esdrl(inst: dict[str, Any], *args: str) -> subprocess.CompletedProcess[str]:
    return _run([str(inst["bin"] / "esdrl"), *args], inst["work"], inst["env"])


def test_the_installed_package_is_the_wheel_not_the_source_tree(
    installed: dict[str, Any],
) -> None:
    r = _run([str(installed["py"]), "-c", "import esdrl; print(esdrl.__file__)"],
             installed["work"], installed["env"])
    assert pathlib.Path(r.stdout.strip()).is_relative_to(installed["venv"])
    assert _esdrl(installed, "--version").stdout.strip() == "esdrl 0.1.0"


def test_shipped_policies_evaluate_by_name_from_any_folder(installed: dict[str, Any]) -> None:
    import json

    # The three commands run in one interpreter of the venv (``esdrl.cli.main``, what the
    # console script calls; the script itself: the test above), which pays torch's import
    # once instead of three times.
    maps = installed["work"] / "maps"
    script = (
        "from esdrl.cli import main\n"
        "for args in (['eval', 'push', '--episodes', '2', '--json'],\n"
        "             ['eval', 'pick-and-place', '--episodes', '2', '--json'],\n"
        f"             ['scenarios', '--out', {str(maps)!r}]):\n"
        "    code = main(args)\n"
        "    assert code == 0, (args, code)\n"
    )
    out = _run([str(installed["py"]), "-c", script], installed["work"],
               installed["env"]).stdout
    results = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert [(r["env_id"], r["episodes"]) for r in results] == [
        ("esdrl/FetchPush-v0", 2), ("esdrl/FetchPickAndPlace-v0", 2)]
    assert "push-friction-patches" in out and len(list(maps.glob("*.png"))) >= 3


@pytest.fixture(scope="module")
def report(installed: dict[str, Any]) -> str:
    # Two experiments, every controller, one seed, episodes cut to 10 steps: the report's
    # sweep section and its paths come from the installed package's files, not from how
    # many cells or steps ran (tests/test_reproduce.py runs every experiment in-tree, and
    # with worker processes). One process (--jobs 1): no worker imports torch again.
    _esdrl(installed, "reproduce", "--quick", "--seeds", "1", "--max-horizon", "10",
           "--experiments", "E0,E1", "--jobs", "1", "--no-progress", "--out", "results")
    return (installed["work"] / "results" / "report.md").read_text()


def test_a_one_seed_reproduce_report_has_the_sweep_section(report: str) -> None:
    assert "No sweep results file found" not in report
    assert re.search(r"From `optuna_sweep\.json`: \d+ sweep seeds", report)


def test_the_report_names_no_absolute_path(report: str, installed: dict[str, Any]) -> None:
    # Any absolute path: the temp folders of this run, the repo, the venv, the home.
    roots = {str(installed["root"]), str(REPO), sys.prefix, str(pathlib.Path.home())}
    leaked = sorted(r for r in roots if r in report)
    assert not leaked, f"report.md names {leaked}"
    assert not re.search(r"(?<![\w.])/(?:tmp|work|home|root|usr)/", report)


def test_the_metadata_asks_for_ranges_and_constraints_pin_one_version_in_each() -> None:
    """``pyproject.toml`` asks for ranges (esdrl installs beside other versions of torch,
    MuJoCo, Gymnasium), and ``constraints.txt``, the exact set ``make`` installs, pins a
    version inside every range, extras included, so that the README's commands reproduce
    what the ranges allow. The tested bounds: README, "Install"."""
    import tomllib

    from packaging.requirements import Requirement
    from packaging.specifiers import SpecifierSet
    from packaging.utils import canonicalize_name
    from packaging.version import Version

    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    pins: dict[str, Version] = {}
    for line in (REPO / "constraints.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, version = line.partition("==")
            assert version, f"constraints.txt: {line!r} is not an exact pin"
            pins[canonicalize_name(name)] = Version(version)
    for extra, reqs in [("", project["dependencies"]),
                        *project["optional-dependencies"].items()]:
        for req in map(Requirement, reqs):
            name = canonicalize_name(req.name)
            if not extra:
                assert all(s.operator != "==" for s in req.specifier), f"{req}: an exact pin"
            assert name in pins, f"{req} ({extra or 'core'}): not in constraints.txt"
            assert req.specifier.contains(pins[name]), (
                f"constraints.txt {name}=={pins[name]} is outside {req} ({extra or 'core'})")
    python = SpecifierSet(project["requires-python"])
    assert all(v in python for v in ("3.11", "3.12", "3.13")), python
