"""Roll out an exported policy in plain MuJoCo: per-episode scores, and optionally an mp4.

  python -m kuka_mjx.rollout RUN_DIR --episodes 3 --video out.mp4 [--scenario IV25 --robot 29] [--grid]

Loads RUN_DIR/policy with kuka_mjx.deploy.policy.load (numpy only: no training code, no orbax)
and runs it deterministically in `kuka_mjx.envs.mujoco_reach.MujocoReach`. The task settings are
the policy's own (policy.json "env"); the scenario, robot count and magnitude default to
the run's config.json (else `base`), the robot to the last one — a perturbed one if the
scenario has any. `--grid` shows clean robot 0 and the chosen robot side by side on the
same block poses. Frames are rendered offscreen every `--every` steps (8 at 240 Hz gives
real-time 30 fps): EGL where an NVIDIA GPU is present, OSMesa otherwise (set MUJOCO_GL to
override), and written with mediapy through the imageio-ffmpeg binary.

Bad input (missing or corrupt policy/, sizes that do not fit the task, an unwritable video
path, no OpenGL backend, an unknown scenario, a robot out of range) ends with a one-line
error naming the fix and exit code 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import errno
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from kuka_mjx import cli, stop, validate
from kuka_mjx import perturbations as pert
from kuka_mjx.deploy import policy as policy_io
from kuka_mjx.deploy.render import CAMERAS, RenderError, camera, import_simulator, make_renderer, render_frame
from kuka_mjx.runs.rundir import replace_atomic  # light: it imports nothing of MuJoCo

if TYPE_CHECKING:
    import mujoco

    from kuka_mjx.envs.mujoco_reach import MujocoReach
    from kuka_mjx.envs.reach import ReachConfig

DEFAULT_EVERY = 8  # 240 Hz control / 8 = 30 fps, real time


class RolloutError(Exception):
    """Input the rollout cannot use; the message names the fix."""


# -- inputs -----------------------------------------------------------------------


def read_run_config(run_dir: Path) -> dict[str, Any]:
    """The training config of RUN_DIR/config.json, or {} when there is none (a bare policy/)."""
    path = run_dir / "config.json"
    if not path.is_file():
        return {}
    try:
        doc = json.loads(path.read_text())
        config = doc.get("config") if isinstance(doc, dict) else None
        if not isinstance(config, dict):
            raise TypeError("its 'config' is not an object")
        # The settings a rollout takes from the run, checked as the options are (each kind's own
        # magnitude bound, and the set's name, are the scenario's checks in `run`).
        for key in ("scenario", "magnitudes", "offsets"):
            if key in config:
                validate.name(key, config[key])
        if "robots" in config:
            validate.whole("robots", config["robots"], 1, validate.MAX_ROBOTS)
        if config.get("magnitude") is not None:
            validate.real("magnitude", config["magnitude"], 0.0, pert.MAX_ANY_MAGNITUDE)
        return config
    except (OSError, ValueError, TypeError) as e:  # ValueError covers bad JSON and bad UTF-8
        raise RolloutError(f"{path} is corrupt ({e}); fix it or remove it to use the policy's own settings") from e


def task_config(policy: policy_io.Policy, run_config: dict[str, Any]) -> ReachConfig:
    """The task the policy was trained on (policy.json "env"), checked against the policy's sizes."""
    from kuka_mjx.envs.reach import ACTION_MODES, OBSERVATIONS, ReachConfig, check_fields

    # config.json nests the task's config under "env" (flat in files of round one)
    run_env = run_config.get("env") if isinstance(run_config.get("env"), dict) else run_config
    env = policy.meta.get("env") or {"action_mode": run_env.get("action_mode", "full")}
    if not isinstance(env, dict):
        raise RolloutError("policy.json 'env' is not a task config (not an object); re-export the policy")
    names = {f.name for f in dataclasses.fields(ReachConfig)}
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in env.items() if k in names}
    try:
        check_fields(fields)
        config = ReachConfig(**fields)
    except (TypeError, ValueError) as e:
        raise RolloutError(f"policy.json 'env' is not a task config ({e}); re-export the policy") from e
    if config.action_mode not in ACTION_MODES:
        raise RolloutError(f"policy.json has unknown action_mode {config.action_mode!r}; re-export the policy")
    if config.observation not in OBSERVATIONS:
        raise RolloutError(f"policy.json has unknown observation {config.observation!r}; re-export the policy")
    if policy.observation_size != config.observation_size:
        raise RolloutError(
            f"policy takes {policy.observation_size} observations but the reach task "
            f"({config.observation!r} observation) gives {config.observation_size}; "
            "export a policy trained on this task"
        )
    if policy.action_size != config.action_size:
        raise RolloutError(
            f"policy outputs {policy.action_size} actions but action_mode {config.action_mode!r} takes "
            f"{config.action_size}; export a policy trained with action_mode {config.action_mode!r}"
        )
    return config


def check_video_path(path: Path) -> None:
    """Fail before any simulation if the video cannot be written where asked."""
    if path.suffix.lower() != ".mp4":
        raise RolloutError(f"video path {path} must end in .mp4")
    if path.is_dir():
        raise RolloutError(f"video path {path} is a directory; pass a file name such as {path / 'rollout.mp4'}")
    if not path.parent.is_dir():
        raise RolloutError(f"directory {path.parent} does not exist; create it or pass another --video path")
    existed = path.exists()
    try:
        with open(path, "ab"):
            pass
    except OSError as e:
        raise RolloutError(f"cannot write video {path} ({e.strerror}); pass a writable --video path") from e
    if not existed:
        path.unlink()


# -- rollout ----------------------------------------------------------------------


@dataclasses.dataclass
class Episode:
    """One robot's episode: what is printed, and the frames it rendered."""

    robot: int
    label: str
    score: float = 0.0
    length: int = 0
    success: bool = False
    done: bool = False
    frames: list[np.ndarray] = dataclasses.field(default_factory=list)


def _label(env: MujocoReach) -> str:
    return f"robot {env.robot} ({env.label})"


def run_episode(
    envs: Sequence[MujocoReach],
    policy: policy_io.Policy,
    seed: Sequence[int],
    renderer: mujoco.Renderer | None = None,
    cam: Any = None,
    every: int = DEFAULT_EVERY,
) -> list[Episode]:
    """One deterministic episode per env, in lockstep, rendering every `every` steps.

    Each env is reset from the same seed, so side-by-side robots face the same block.
    A finished robot keeps its last frame until the others finish.
    """
    episodes, obs = [], []
    for env in envs:
        obs.append(env.reset(np.random.default_rng(list(seed))))
        episodes.append(Episode(env.robot, _label(env)))

    def frame(env: MujocoReach, ep: Episode) -> np.ndarray:
        assert renderer is not None
        lines = (ep.label, f"step {ep.length}  distance {env.distance:.3f} m", f"score {ep.score:.1f}")
        return render_frame(renderer, env, cam, lines + (("reached",) if ep.success else ()))

    finished = [False] * len(envs)  # final frame rendered

    def render_all() -> None:
        for i, (env, ep) in enumerate(zip(envs, episodes)):
            if renderer is not None and not finished[i]:
                ep.frames.append(frame(env, ep))
                finished[i] = ep.done

    render_all()
    t = 0
    while not all(ep.done for ep in episodes):
        t += 1
        for i, (env, ep) in enumerate(zip(envs, episodes)):
            if ep.done:
                continue
            obs[i], reward, ep.done, info = env.step(policy(obs[i]))
            ep.score += reward
            ep.length += 1
            ep.success = ep.success or info["success"]
        if t % every == 0 or all(ep.done for ep in episodes):
            render_all()
    return episodes


def _video_frames(episodes: list[Episode]) -> list[np.ndarray]:
    """Frames of several robots' episodes side by side (the last frame held when one is shorter)."""
    n = max(len(ep.frames) for ep in episodes)
    return [np.concatenate([ep.frames[min(i, len(ep.frames) - 1)] for ep in episodes], axis=1) for i in range(n)]


def frame_size(text: str) -> tuple[int, int]:
    """argparse type: WIDTHxHEIGHT in pixels, each in [1, MAX_FRAME] (0x0 is no frame at all)."""
    parts = text.lower().split("x")
    try:
        width, height = (cli.integer(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must look like 480x360, got {text!r}") from None
    if not (1 <= width <= validate.MAX_FRAME and 1 <= height <= validate.MAX_FRAME):
        raise argparse.ArgumentTypeError(f"width and height must be in [1, {validate.MAX_FRAME}] pixels, got {text!r}")
    return width, height


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = cli.Parser(prog="python -m kuka_mjx.rollout", description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path, help="a training run directory (or a policy/ directory)")
    p.add_argument("--episodes", type=cli.bounded(1, validate.MAX_EPISODES), default=3)
    p.add_argument("--video", type=Path, default=None, help="write an mp4 of the episodes here")
    p.add_argument("--scenario", default=None, help="default: the run's scenario, else base")
    p.add_argument(
        "--robots",
        type=cli.bounded(1, validate.MAX_ROBOTS),
        default=None,
        help="robots in the scenario (default: the run's, else 30)",
    )
    p.add_argument("--magnitude", type=cli.magnitude, default=None, help="perturbation magnitude (default: the run's)")
    p.add_argument(
        "--robot",
        type=cli.bounded(0, validate.MAX_ROBOTS - 1),
        default=None,
        help="robot index (default: the last, perturbed if any)",
    )
    p.add_argument("--grid", action="store_true", help="show clean robot 0 and the chosen robot side by side")
    p.add_argument(
        "--seed",
        type=cli.bounded(0, validate.MAX_SEED),
        default=0,
        help="block poses and noise of episode i come from (seed, i)",
    )
    p.add_argument(
        "--max-steps",
        type=cli.bounded(1, validate.MAX_EPISODE_STEPS),
        default=None,
        help="cap episode length (default: the task's limit)",
    )
    p.add_argument(
        "--every",
        type=cli.bounded(1, validate.MAX_EPISODE_STEPS),
        default=DEFAULT_EVERY,
        help="render every k-th step (8: real-time 30 fps)",
    )
    p.add_argument("--size", type=frame_size, default=(480, 360), help="frame WIDTHxHEIGHT per robot (default 480x360)")
    p.add_argument("--camera", default="orbit", choices=CAMERAS)
    args = p.parse_args(argv)
    args.width, args.height = args.size
    return args


def run(args: argparse.Namespace) -> list[list[Episode]]:
    """Validate everything cheap first, then simulate; RolloutError on bad input."""
    try:
        policy = policy_io.load(args.run_dir)
    except policy_io.PolicyError as e:
        raise RolloutError(str(e)) from e
    run_dir = args.run_dir.parent if args.run_dir.name == "policy" else args.run_dir
    run_config = read_run_config(run_dir)
    if args.video is not None:
        check_video_path(args.video)
    _, mujoco_reach = import_simulator()
    config = task_config(policy, run_config)
    if args.max_steps is not None:
        config = dataclasses.replace(config, max_episode_steps=args.max_steps)
    trained_on = policy.meta.get("trained_on") or {}
    scenario = args.scenario or run_config.get("scenario") or trained_on.get("scenario") or "base"
    robots = args.robots or run_config.get("robots") or pert.DEFAULT_ROBOTS
    magnitude = args.magnitude if args.magnitude is not None else run_config.get("magnitude")
    magnitudes = run_config.get("magnitudes") or pert.DEFAULT_MAGNITUDES  # "paper" before the field existed
    offsets = run_config.get("offsets") or pert.DEFAULT_OFFSETS  # "same" before the field existed
    robot = robots - 1 if args.robot is None else args.robot
    try:
        pert.scenario(scenario, robots, magnitude, magnitudes, offsets)
        chosen = [0, robot] if args.grid else [robot]
        envs = [
            mujoco_reach.MujocoReach(config, scenario, r, magnitude, robots, magnitudes=magnitudes, offsets=offsets)
            for r in chosen
        ]
    except (ValueError, TypeError) as e:
        raise RolloutError(f"{e}; pass --scenario, --robots or --robot to fix it") from e

    renderer = make_renderer(envs[0].model, args.height, args.width) if args.video is not None else None
    cam = camera(args.camera)
    results = []
    try:
        for i in range(args.episodes):
            episodes = run_episode(envs, policy, (args.seed, i), renderer, cam, args.every)
            for ep in episodes:
                print(
                    f"episode {i + 1}  {ep.label:<22} score {ep.score:9.1f}  "
                    f"success {'yes' if ep.success else 'no ':<3}  length {ep.length}"
                )
            results.append(episodes)
    finally:
        if renderer is not None:
            renderer.close()
    for j, env in enumerate(envs):
        scores = [eps[j].score for eps in results]
        successes = [eps[j].success for eps in results]
        print(f"{_label(env)}: mean score {np.mean(scores):.1f}, success {np.mean(successes):.0%} of {len(results)}")
    if args.video is not None:
        fps = 1.0 / (envs[0].model.opt.timestep * config.action_repeat * args.every)  # real time
        write_video(args.video, [f for eps in results for f in _video_frames(eps)], fps)
    return results


def write_video(path: Path, frames: list[np.ndarray], fps: float) -> None:
    """An H.264 mp4 through the ffmpeg binary imageio-ffmpeg ships."""
    import imageio_ffmpeg
    import mediapy

    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    try:  # encoded next to `path`, then renamed over it: a full disk leaves no 0-byte video
        replace_atomic(path, lambda tmp: mediapy.write_video(tmp, frames, fps=fps))
    except (OSError, RuntimeError) as e:  # mediapy: ffmpeg's exit status as a RuntimeError
        reason = e.strerror if isinstance(e, OSError) and e.strerror else " ".join(str(e).split())[:200]
        if os.strerror(errno.ENOSPC) in str(e):  # ffmpeg's log names the temporary file, not --video
            reason = os.strerror(errno.ENOSPC)
        raise RolloutError(f"cannot write --video {path} ({reason})") from None
    print(f"wrote {path}: {len(frames)} frames at {fps:g} fps")


def main(argv: Sequence[str] | None = None) -> int:
    """python -m kuka_mjx.rollout; Ctrl-C or SIGTERM: exit 130 and one line on stderr (kuka_mjx.stop)."""
    return stop.command("python -m kuka_mjx.rollout", lambda: _main(argv))


def _main(argv: Sequence[str] | None) -> int:
    args = parse_args(argv)
    try:
        run(args)
    except (RolloutError, RenderError) as e:
        print(f"python -m kuka_mjx.rollout: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
