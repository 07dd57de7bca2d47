"""``esdrl rollout``: it renders the very episode the experiments run, its overlay shows the
controller's actual mode, and it writes only the file it is given."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
from PIL import Image

from esdrl.cli import main
from esdrl.control import make_controller
from esdrl.experiments.episode import EnvSpec, make_env, run_episode
from esdrl.experiments.rollout import _MODE_RGB, rollout, rollout_frames, rollout_targets
from esdrl.experiments.settings import es_params
from esdrl.experiments.specs import experiment_variants
from esdrl.rl import pretrained_policy

W, H = 96, 72  # small panels: rendering cost is per pixel


def test_every_experiment_cell_has_a_rollout_name() -> None:
    targets = rollout_targets()
    cells = {(v.experiment, v.variant) for v in experiment_variants()}
    assert {(v.experiment, v.variant) for v in targets.values()} == cells
    assert targets["E1"].env.name == "push-friction-patches"
    assert targets["push-friction-patches-circle"] is targets["E2"]
    assert targets["E3"].task == "pick-and-place" and targets["E0/push"].task == "push"


def test_rollout_renders_the_episode_reproduce_runs(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "e1.gif"
    res = rollout("E1", ["rl", "es-drl"], out, seed=0, steps=12, every=4, width=W, height=H)
    v = rollout_targets()["E1"]
    env = make_env(EnvSpec(v.env.name, horizon=12))
    pi = pretrained_policy("push")
    for name in ("rl", "es-drl"):
        ctrl = make_controller(name, task="push", policy=pi,
                               params=es_params(v.settings_key, "es-drl"))
        tr = run_episode(env, ctrl, seed=0, horizon=12, signal_key="contact",
                         has_switch=name == "es-drl").trajectory
        assert res.summary[name]["final_d2"] == pytest.approx(float(tr.d2[-1]), abs=1e-12)
        first_es = np.flatnonzero(tr.beta == 0)
        assert res.summary[name]["first_es_step"] == (int(first_es[0]) if first_es.size
                                                       else None)
    with Image.open(out) as im:
        assert im.size == (2 * W, H) and im.n_frames == res.frames == 1 + 12 // 4


def test_the_overlay_bar_has_the_colour_of_the_mode_in_use() -> None:
    v = rollout_targets()["E1"]
    summary: dict[str, dict[str, object]] = {}
    frames = list(rollout_frames(v, ["rl", "es-drl", "es"], seed=0, steps=12, width=W,
                                 height=H, summary=summary))
    t_es = summary["es-drl"]["first_es_step"]
    assert isinstance(t_es, int) and t_es < 11  # ES-DRL hands over within the clip
    last = frames[-1]

    def bar(panel: int) -> tuple[int, ...]:
        return tuple(int(c) for c in last[0, panel * W + W // 2])

    assert bar(0) == _MODE_RGB["RL"] and bar(1) == _MODE_RGB["ES"]
    assert bar(2) == _MODE_RGB["ES"]
    before = frames[t_es]  # frame t shows the action applied at step t - 1: still RL
    assert tuple(int(c) for c in before[0, W + W // 2]) == _MODE_RGB["RL"]


def test_rollout_refuses_to_overwrite_and_bad_names(tmp_path: pathlib.Path) -> None:
    theirs = tmp_path / "theirs.gif"
    theirs.write_bytes(b"not ours")
    with pytest.raises(ValueError, match="exists; pass --force"):
        rollout("E1", ["rl"], theirs, steps=2, width=W, height=H)
    assert theirs.read_bytes() == b"not ours"
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        rollout("E1", ["rl"], tmp_path / "x.avi", steps=2)
    with pytest.raises(ValueError, match="does not exist"):
        rollout("E1", ["rl"], tmp_path / "no" / "x.gif", steps=2)
    with pytest.raises(ValueError, match=r"unknown rollout scenario 'E7'; known: \['E0/push'"):
        rollout("E7", ["rl"], tmp_path / "x.gif")
    with pytest.raises(ValueError, match="unknown controller"):
        rollout("E1", ["rl", "ddpg"], tmp_path / "x.gif", steps=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["theirs.gif"]  # no temp left
    res = rollout("E1", ["es"], theirs, steps=2, width=W, height=H, force=True)
    assert res.path == theirs and theirs.read_bytes()[:3] == b"GIF"


def test_cli_writes_an_mp4_side_by_side(tmp_path: pathlib.Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    iio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "e3.mp4"
    rc = main(["rollout", "E3", "--controller", "rl,es-drl", "--steps", "6", "--every", "2",
               "--width", str(W), "--height", str(H), "--video", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "rl: final d2" in text and "es-drl: final d2" in text
    reader = iio.get_reader(str(out))
    frames = [f for f in reader]
    assert len(frames) == 4 and frames[0].shape == (H, 2 * W, 3)
    assert main(["rollout", "E3", "--steps", "2", "--video", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


def test_a_rendered_pick_and_place_episode_is_the_unrendered_one(tmp_path: pathlib.Path) -> None:
    """Rendering must not touch the episode: Gymnasium-Robotics' render calls mj_forward,
    which refreshed the positions pick-and-place's next observation reads (E3 seed 0
    ended at 0.006 m rendered against 0.202 m unrendered before the fix)."""
    steps = 40
    res = rollout("E3", ["rl"], tmp_path / "e3.gif", seed=0, steps=steps, every=1, width=W,
                  height=H)
    v = rollout_targets()["E3"]
    env = make_env(EnvSpec(v.env.name, dict(v.env.kwargs), v.env.wrappers, horizon=steps))
    ctrl = make_controller("rl", task="pick-and-place",
                           policy=pretrained_policy("pick-and-place"), params=None)
    tr = run_episode(env, ctrl, seed=0, horizon=steps, signal_key="grasp",
                     has_switch=False).trajectory
    assert res.summary["rl"]["final_d2"] == pytest.approx(float(tr.d2[-1]), abs=1e-12)
    assert res.summary["rl"]["steps"] == len(tr.d2) - 1
