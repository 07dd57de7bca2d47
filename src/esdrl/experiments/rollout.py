"""Watch a controller: one seeded episode of an experiment cell, rendered to a GIF or MP4.

>>> from esdrl.experiments.rollout import rollout                       # doctest: +SKIP
>>> rollout("E1", ["rl", "es-drl"], "e1.gif", seed=0, every=4)          # doctest: +SKIP

Each controller runs the same episode as ``esdrl reproduce`` runs for that cell and seed
(same env, horizon, ES setting and policy, and the same loop,
:func:`esdrl.experiments.episode.run_episode`, whose step hook renders it without touching
the physics), and the controllers' frames are put side by side. Every panel shows the arm,
the block and the goal marker (the red sphere, moved with the goal), and an overlay with
the controller, the mode of the action just applied (RL when beta_t = 1, ES when 0; eq.
hybrid_action), d2 = ||p_block - p_goal|| and an OFF TABLE flag once the block has fallen.

Rendering is offscreen through MuJoCo; on Linux without a display ``import esdrl`` sets
``MUJOCO_GL=egl`` if unset. GIFs are written with Pillow (a matplotlib dependency); MP4 needs
``pip install 'esdrl[video]'`` (imageio + imageio-ffmpeg, which ships its own ffmpeg).
This module writes exactly one file, the one named, and never replaces an existing file
unless ``force`` is set. The video is encoded into a temporary file beside it, reopened
and its frames counted (Pillow for a GIF, ffmpeg for an MP4) before it takes its name
(:func:`esdrl.storage.atomic.write_file`): a full disk, or an encoder that wrote a broken file
without saying so, leaves the old file as it was and is one error naming the file.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from esdrl import check_mujoco_gl
from esdrl.experiments.specs import Variant, experiment_variants
from esdrl.rl.seeding import check_seed
from esdrl.storage import atomic

if TYPE_CHECKING:
    from esdrl.control.base import Controller

__all__ = [
    "CAMERA",
    "MAX_FPS",
    "MAX_SIDE",
    "RolloutResult",
    "describe_targets",
    "resolve_target",
    "rollout",
    "rollout_frames",
    "rollout_targets",
]

#: Side view along +y, looking down at 45 degrees; ``lookat`` is set per episode (below).
CAMERA: Mapping[str, Any] = {"distance": 1.2, "azimuth": 270.0, "elevation": -45.0}
LOOKAT_Z = 0.45  # m: just above the table top (0.40), where block and goal are
ENV_DT = 0.04  # s per env step (20 substeps of 2 ms): real time is 25 frames/s
_MODE_RGB = {"RL": (40, 110, 220), "ES": (235, 140, 20)}
#: Largest panel side (pixels): MuJoCo's offscreen framebuffer is bounded by the GL
#: implementation's renderbuffer size (commonly 8192-16384 on EGL/OSMesa), and every frame
#: of every panel is held in memory before the video is encoded.
MAX_SIDE = 4096
MIN_SIDE = 16
#: Largest frame rate: far above real time (25 frames/s); GIFs cap at 50 (20 ms delays).
MAX_FPS = 240.0


def _check_int(name: str, v: object, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or not lo <= v <= hi:
        raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {v!r}")
    return int(v)


def check_frame(width: object, height: object, fps: object = None) -> None:
    """Panel size and frame rate, before anything is rendered (each named in the error)."""
    _check_int("width", width, MIN_SIDE, MAX_SIDE)
    _check_int("height", height, MIN_SIDE, MAX_SIDE)
    if fps is not None and (isinstance(fps, bool) or not isinstance(fps, int | float)
                            or not (math.isfinite(fps) and 0 < fps <= MAX_FPS)):
        raise ValueError(f"fps must be a finite number in (0, {MAX_FPS:g}], got {fps!r}")


def rollout_targets(*, quick: bool = False) -> dict[str, Variant]:
    """Rollout names -> experiment cells.

    A single-cell experiment is named by its id (``E1``, ``E2``, ``E3``); the others by
    ``E0/push``, ``E4/pnp-mass-x3``, ..., and a sensitivity variant beside an experiment's
    cell by ``E3/inset``. Each scenario's name (``push-friction-patches``, ...) and the
    nominal task names (``push``, ``pick-and-place``) are aliases.
    """
    variants = experiment_variants(quick=quick)
    per_exp: dict[str, int] = {}
    for v in variants:
        if v.sensitivity_of is None:
            per_exp[v.experiment] = per_exp.get(v.experiment, 0) + 1
    out: dict[str, Variant] = {}
    for v in variants:
        own = v.sensitivity_of is None and per_exp[v.experiment] == 1
        out[v.experiment if own else f"{v.experiment}/{v.variant}"] = v
    for v in variants:  # aliases: scenario names and the nominal tasks (E0)
        if v.sensitivity_of is None and per_exp[v.experiment] == 1:
            out.setdefault(v.env.name, v)
        elif v.experiment == "E0":
            out.setdefault(v.task, v)
    return out


def describe_targets() -> str:
    """What ``esdrl rollout`` can render: the cells, their aliases and the esdrl ids."""
    from esdrl.envs.registry import esdrl_ids

    targets = rollout_targets()
    cells = [n for n, v in targets.items() if n.startswith(v.experiment)]
    aliases = [n for n in targets if n not in cells]
    return "\n".join([
        "experiment cells: " + ", ".join(cells),
        "aliases (scenario and task names): " + ", ".join(aliases),
        "Gymnasium ids (any registered id with --task): " + ", ".join(esdrl_ids()),
    ])


def resolve_target(name: str, *, quick: bool = False,
                   env_kwargs: Mapping[str, Any] | None = None,
                   task: str | None = None) -> Variant:
    """The cell ``name`` names: an experiment cell, a scenario or task alias, or any
    registered Gymnasium id (a scenario's id is that scenario; another id needs ``task``
    unless it is one of the two tasks). ``env_kwargs`` are added to the env's ``gym.make``
    keywords. An unknown name lists the known ones."""
    import gymnasium as gym

    from esdrl.envs.registry import (
        SCENARIOS,
        check_env_kwargs,
        env_task,
        esdrl_ids,
        is_registered,
        resolve_scenario,
    )
    from esdrl.experiments.episode import EnvSpec
    from esdrl.experiments.settings import ES_SETTINGS

    targets = rollout_targets(quick=quick)
    by_env = {v.env.name: n for n, v in targets.items() if not v.env.wrappers}
    scen = next((s for s in SCENARIOS.values() if name in (s.name, s.env_id)), None)
    key = name if name in targets else by_env.get(scen.name if scen else name)
    if key is not None:
        v = targets[key]
    elif scen is not None or is_registered(name):
        env_id = resolve_scenario(name).env_id if scen else name
        t = env_task(env_id, task)  # the one place that knows an id's task
        spec = gym.registry[env_id]
        steps = spec.max_episode_steps or 50
        settings_key = scen.name if scen and scen.name in ES_SETTINGS else t
        v = Variant(name, name, t, EnvSpec(scen.name if scen else name, horizon=steps),
                    settings_key, f"{name} (registered id)")
    else:
        raise ValueError(f"unknown rollout scenario {name!r}; known: {list(targets)}, or a "
                         f"registered Gymnasium id: {', '.join(esdrl_ids())}")
    if task is not None and task != v.task:
        raise ValueError(f"--task {task!r}: {name!r} is a {v.task!r} cell")
    if env_kwargs:
        check_env_kwargs(resolve_scenario(v.env.name).env_id
                         if v.env.name not in gym.registry else v.env.name,
                         {**v.env.kwargs, **env_kwargs}, f"env_kwargs {dict(env_kwargs)}")
        v = Variant(v.experiment, v.variant, v.task,
                    EnvSpec(v.env.name, {**v.env.kwargs, **env_kwargs}, v.env.wrappers,
                            v.env.horizon), v.settings_key, v.description)
    return v


@dataclass
class RolloutResult:
    """What each controller did in the rendered episode."""

    path: Path
    frames: int
    summary: dict[str, dict[str, Any]]


def _font(size: int) -> Any:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType: fixed-size bitmap font
        return ImageFont.load_default()


def _overlay(frame: NDArray[np.uint8], lines: Sequence[str], mode: str,
             off_table: bool) -> NDArray[np.uint8]:
    """Text box at the top left and a bar in the mode's colour along the top edge."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    h = img.height
    size = max(10, h // 18)
    font = _font(size)
    draw.rectangle((0, 0, img.width, max(3, h // 60)), fill=_MODE_RGB[mode])
    y = max(4, h // 40)
    for line in [*lines, "OFF TABLE"] if off_table else lines:
        box = draw.textbbox((6, y), line, font=font)
        draw.rectangle((box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2),
                       fill=(200, 0, 0) if line == "OFF TABLE" else (0, 0, 0))
        draw.text((6, y), line, fill=(255, 255, 255), font=font)
        y = int(box[3]) + 5
    return np.asarray(img)


def _render_untouched(env: Any) -> NDArray[np.uint8]:
    """A frame of ``env`` that leaves its episode as it was: Gymnasium-Robotics' render
    moves the goal site and calls ``mj_forward``, which refreshes the body and site
    positions that the next observation reads (after ``mj_step`` they lag one substep).
    On pick-and-place, whose step does no forward pass of its own, that changed the
    policy's inputs, and E3's RL-only episode of seed 0 ended at d2 0.006 m rendered
    against 0.202 m unrendered. So the MjData and the site positions are copied before
    the render and put back after it."""
    import mujoco

    u = env.unwrapped
    saved = mujoco.MjData(u.model)
    mujoco.mj_copyData(saved, u.model, u.data)
    site_pos = u.model.site_pos.copy()
    try:
        return np.asarray(env.render(), dtype=np.uint8)
    finally:
        mujoco.mj_copyData(u.data, u.model, saved)
        u.model.site_pos[:] = site_pos


def _episode_panels(name: str, env: Any, ctrl: Controller, *, seed: int, horizon: int,
                    every: int, signal_key: str, has_switch: bool, needs: tuple[str, ...],
                    ) -> tuple[list[NDArray[np.uint8]], dict[str, Any]]:
    """Controller ``name``'s episode (:func:`esdrl.experiments.episode.run_episode`, which
    renders it through its step hook): its panels at step 0, every ``every``-th step and
    the last (one that ended early holds its final state), and its summary."""
    from esdrl.experiments.episode import off_table, run_episode

    panels: list[NDArray[np.uint8]] = []
    off = False

    def panel(t: int, d2: float) -> NDArray[np.uint8]:
        mode = "RL" if ctrl.beta == 1 else "ES"
        return _overlay(_render_untouched(env), [name, f"{mode}  d2 {d2:.3f} m",
                                                 f"t {t * ENV_DT:5.2f} s"], mode, off)

    def render(t: int, obs: Mapping[str, Any], info: Mapping[str, Any]) -> None:
        nonlocal off
        if t == 0:  # one fixed camera per episode, centred on the gripper, block and goal
            xy = np.mean([obs["observation"][:2], obs["achieved_goal"][:2],
                          obs["desired_goal"][:2]], axis=0)
            env.unwrapped.mujoco_renderer.default_cam_config = {
                **CAMERA, "lookat": [float(xy[0]), float(xy[1]), LOOKAT_Z]}
        off = off or off_table(obs, info)
        if t % every == 0 or t == horizon:
            panels.append(panel(t, float(info["d2"])))

    traj = run_episode(env, ctrl, seed=seed, horizon=horizon, signal_key=signal_key,
                       has_switch=has_switch, on_step=render, needs=needs).trajectory
    steps = len(traj.beta)
    panels += [panel(t, float(traj.d2[-1])) for t in range(steps + 1, horizon + 1)
               if t % every == 0 or t == horizon]
    es = np.flatnonzero(traj.beta == 0)
    return panels, {"final_d2": float(traj.d2[-1]), "off_table": bool(traj.off_table),
                    "first_es_step": int(es[0]) if es.size else None, "steps": steps,
                    "signal_seen": bool(traj.signal[-1])}


def rollout_frames(
    variant: Variant,
    controllers: Sequence[str],
    *,
    seed: int = 0,
    policy: str | None = None,
    settings: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
    steps: int | None = None,
    every: int = 1,
    width: int = 320,
    height: int = 240,
    summary: dict[str, dict[str, Any]] | None = None,
) -> Iterator[NDArray[np.uint8]]:
    """Frames (H, W * len(controllers), 3) of one episode per controller, side by side.

    ``every`` keeps every n-th step's frame (the first and the last are always kept);
    ``steps`` cuts the horizon. ``summary``, if given, is filled per controller with the
    final d2, whether the block left the table, the first ES step and the step count.
    """
    from esdrl.control import (
        controller_names,
        controller_spec,
        info_needs,
        make_controller,
        switch_signal,
    )
    from esdrl.experiments.episode import EnvSpec, make_env
    from esdrl.experiments.settings import es_params
    from esdrl.rl.loaders import load_policy_arg
    from esdrl.rl.pretrained import pretrained_policy

    if not controllers:
        raise ValueError("controllers: give at least one")
    bad = [c for c in controllers if c not in controller_names()]
    if bad:
        raise ValueError(f"unknown controller(s) {bad}; known: {list(controller_names())}")
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every!r}")
    if steps is not None and steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps!r}")
    check_frame(width, height)
    check_seed("seed", seed)
    horizon = variant.env.horizon if steps is None else min(steps, variant.env.horizon)
    pi = None
    if any(controller_spec(c).needs_policy for c in controllers):
        pi = (load_policy_arg(policy, task=variant.task) if policy
              else pretrained_policy(variant.task))
    spec = EnvSpec(variant.env.name,
                   kwargs={**variant.env.kwargs, "render_mode": "rgb_array",
                           "width": width, "height": height},
                   wrappers=variant.env.wrappers, horizon=horizon, guard=variant.env.guard)
    ctrls = [make_controller(c, task=variant.task, policy=pi,
                             params=es_params(variant.settings_key, c, settings))
             for c in controllers]
    summary = {} if summary is None else summary
    panels = []
    for c, ctrl in zip(controllers, ctrls, strict=True):
        with make_env(spec) as env:
            shown, summary[c] = _episode_panels(
                c, env, ctrl, seed=seed, horizon=horizon, every=every,
                signal_key=switch_signal(variant.task), has_switch=controller_spec(c).has_switch,
                needs=info_needs(c, variant.task))
        panels.append(shown)
    for row in zip(*panels, strict=True):
        yield np.concatenate(row, axis=1)


def _write_gif(frames: Iterator[NDArray[np.uint8]], path: Path, fps: float) -> int:
    from PIL import Image

    imgs = [Image.fromarray(f).convert("P", palette=Image.Palette.ADAPTIVE, colors=128)
            for f in frames]
    duration = max(20, round(1000.0 / fps / 10.0) * 10)  # GIF delays are centiseconds
    imgs[0].save(path, format="GIF", save_all=True, append_images=imgs[1:], duration=duration,
                 loop=0, optimize=True, comment=b"written by esdrl rollout")
    return len(imgs)


def _write_mp4(frames: Iterator[NDArray[np.uint8]], path: Path, fps: float) -> int:
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the ffmpeg binary imageio drives)
    except ImportError:
        raise ValueError("writing .mp4 needs the video extra: pip install 'esdrl[video]'"
                         ) from None
    n = 0
    writer = imageio.get_writer(str(path), format="FFMPEG", mode="I", fps=fps,
                                codec="libx264", macro_block_size=8,
                                ffmpeg_log_level="error")
    try:
        for f in frames:
            writer.append_data(f)
            n += 1
    finally:
        writer.close()
    return n


def rollout(
    name: str,
    controllers: Sequence[str],
    out: str | Path,
    *,
    seed: int = 0,
    policy: str | None = None,
    settings: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
    quick: bool = False,
    steps: int | None = None,
    every: int = 1,
    fps: float | None = None,
    width: int = 320,
    height: int = 240,
    force: bool = False,
    env_kwargs: Mapping[str, Any] | None = None,
    task: str | None = None,
) -> RolloutResult:
    """Render one seeded episode of cell ``name`` for each controller into ``out``.

    ``name`` is a cell, a scenario or any registered Gymnasium id (:func:`resolve_target`;
    ``env_kwargs`` and ``task`` go there). ``out`` ends in ``.gif`` or ``.mp4``; its folder
    must exist; an existing file is an error unless ``force``. ``fps`` defaults to real
    time (25 / ``every``).
    """
    path = Path(out)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"video {str(out)!r}: name must end in .gif or .mp4")
    if not path.parent.is_dir():
        raise ValueError(f"video {str(out)!r}: folder {str(path.parent)!r} does not exist")
    if path.exists() and not force:
        raise ValueError(f"video {str(out)!r} exists; pass --force to replace it")
    check_frame(width, height, fps)
    check_seed("seed", seed)
    _check_int("every", every, 1, 1 << 20)
    check_mujoco_gl(render=True)  # glx without a display: an AttributeError in MuJoCo's viewer
    variant = resolve_target(name, quick=quick, env_kwargs=env_kwargs, task=task)
    rate = fps if fps is not None else 1.0 / (ENV_DT * every)
    summary: dict[str, dict[str, Any]] = {}
    frames = rollout_frames(variant, controllers, seed=seed, policy=policy, settings=settings,
                            steps=steps, every=every, width=width, height=height,
                            summary=summary)
    written = {"frames": 0}

    def encode(tmp: Path) -> None:
        written["frames"] = (_write_gif if suffix == ".gif" else _write_mp4)(frames, tmp, rate)

    # The user named this one file (and --force to replace it): no output folder's guard.
    atomic.write_file(path, encode, guarded=False,
                      check=lambda p: atomic.check_video(p, frames=written["frames"]))
    return RolloutResult(path=path, frames=written["frames"], summary=summary)
