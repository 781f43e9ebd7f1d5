"""Rollouts in plain MuJoCo: a short video really renders the arm; bad input is one line and exit code 2."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import imageio_ffmpeg
import mujoco
import numpy as np
import pytest

from kuka_mjx.deploy import render, rollout
from kuka_mjx.envs.mujoco_reach import MujocoReach

SIZE = (320, 240)
TEXT_BOX = (slice(0, 70), slice(0, 240))  # rows, cols of the overlay at SIZE


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "kuka_mjx.rollout", *args],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, **(env or {})},
    )


def _read_video(path: Path, width: int, height: int) -> np.ndarray:
    """Decoded RGB frames, straight from ffmpeg (mediapy.read_video passes -vsync, gone in ffmpeg 8)."""
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"]
    raw = subprocess.run(cmd, capture_output=True, check=True, timeout=60).stdout
    return np.frombuffer(raw, np.uint8).reshape(-1, height, width, 3)


def _empty_scene(sim: MujocoReach) -> np.ndarray:
    """The same view with every geom of the arm made invisible."""
    model = sim.model
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base")
    arm = model.body_rootid[model.geom_bodyid] == base
    saved = model.geom_rgba.copy()
    model.geom_rgba[arm, 3] = 0.0
    model.site_rgba[:, 3] = 0.0
    renderer = render.make_renderer(model, SIZE[1], SIZE[0])
    try:
        return render.render_frame(renderer, sim, render.camera("orbit"))
    finally:
        renderer.close()
        model.geom_rgba[:] = saved


def test_short_video_renders_the_arm(exported_run, tmp_path):
    video = tmp_path / "out.mp4"
    proc = _cli(
        str(exported_run.path), "--episodes", "1", "--max-steps", "40", "--video", str(video),
        "--size", f"{SIZE[0]}x{SIZE[1]}",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    # default scenario and robot: the run's (OF1 on 2 robots), its last robot, the perturbed one
    assert "episode 1  robot 1 (OF 0.005)" in proc.stdout and "length 40" in proc.stdout
    assert video.stat().st_size > 5_000
    frames = _read_video(video, *SIZE)
    assert frames.shape == (6, SIZE[1], SIZE[0], 3)  # steps 0, 8, ..., 40
    assert frames.reshape(len(frames), -1).std(axis=1).min() > 20, "blank frames"
    # The arm is there: the first frame (the home pose) differs from the scene without it.
    sim = MujocoReach(scenario="OF1", robots=2, robot=1)
    sim.reset(np.random.default_rng([0, 0]))
    empty = _empty_scene(sim).astype(float)
    diff = np.abs(frames[0].astype(float) - empty).max(axis=-1)
    diff[TEXT_BOX] = 0.0
    assert (diff > 60).mean() > 0.02, "the arm is not visible"
    # ... and the rest of the scene is the one rendered: tray, table and block in place
    assert np.median(diff) < 10
    assert np.abs(frames[-1].astype(float) - frames[0]).max(axis=-1).mean() > 1, "the arm never moved"


def test_grid_shows_clean_and_perturbed_robots(exported_run, tmp_path, capsys):
    video = tmp_path / "grid.mp4"
    args = [str(exported_run.path), "--episodes", "1", "--max-steps", "16", "--grid", "--size", "160x120"]
    assert rollout.main([*args, "--video", str(video), "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "robot 0 (clean)" in out and "robot 1 (OF 0.005)" in out
    frames = _read_video(video, 320, 120)
    assert frames.shape == (3, 120, 320, 3)
    left, right = frames[-1, :, :160].astype(float), frames[-1, :, 160:].astype(float)
    assert np.abs(left - right).mean() > 1, "the output perturbation should move the robots apart"


def _corrupt(run: Path) -> None:
    (run / "policy" / "weights.npz").write_bytes(b"not a zip file")


def _obs_10(run: Path) -> None:
    w = dict(np.load(run / "policy" / "weights.npz"))
    w["obs_mean"], w["obs_std"] = np.append(w["obs_mean"], 0.0), np.append(w["obs_std"], 1.0)
    w["hidden_0_kernel"] = np.vstack([w["hidden_0_kernel"], np.zeros((1, w["hidden_0_kernel"].shape[1]))])
    np.savez(run / "policy" / "weights.npz", **w)
    meta = json.loads((run / "policy" / "policy.json").read_text())
    (run / "policy" / "policy.json").write_text(json.dumps({**meta, "observation_size": 10}))


def _xy_descend(run: Path) -> None:
    meta = json.loads((run / "policy" / "policy.json").read_text())
    meta["env"]["action_mode"] = "xy-descend"
    (run / "policy" / "policy.json").write_text(json.dumps(meta))


def _magnitudes_list(run: Path) -> None:  # a config.json value of the wrong type (fuzz, issue 14)
    doc = json.loads((run / "config.json").read_text())
    doc["config"]["magnitudes"] = [1, "a"]
    (run / "config.json").write_text(json.dumps(doc))


def _no_policy(run: Path) -> None:
    shutil.rmtree(run / "policy")


BAD_INPUTS = {
    "missing policy": (_no_policy, [], {}, "no exported policy"),
    "corrupt policy": (_corrupt, [], {}, "corrupt policy"),
    "corrupt config.json": (_magnitudes_list, [], {}, "config.json is corrupt (magnitudes must be a string"),
    "observation size": (_obs_10, [], {}, "takes 10 observations"),
    "action size": (_xy_descend, [], {}, "takes 2"),
    "unwritable video": (None, ["--video", "/nonexistent/dir/out.mp4"], {}, "does not exist"),
    "no OpenGL": (None, ["--video", "{tmp}/v.mp4"], {"MUJOCO_GL": "glfw", "DISPLAY": ""}, "no OpenGL backend"),
    "broken MUJOCO_GL": (None, ["--video", "{tmp}/v.mp4"], {"MUJOCO_GL": "nonsense"}, "cannot load OpenGL"),
    "robot out of range": (None, ["--robot", "2"], {}, "out of range"),
    "unknown scenario": (None, ["--scenario", "XY3"], {}, "unknown scenario"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_is_one_line_and_exit_2(exported_run, tmp_path, capsys, case):
    """In-process through main(argv), except the GL cases: MuJoCo binds its GL backend at its
    first import, so a different MUJOCO_GL needs a fresh interpreter."""
    damage, extra, env, expected = BAD_INPUTS[case]
    run = tmp_path / "run"
    shutil.copytree(exported_run.path, run)
    if damage is not None:
        damage(run)
    argv = [str(run), "--episodes", "1", "--max-steps", "2", *[a.format(tmp=tmp_path) for a in extra]]
    if env:
        proc = _cli(*argv, env=env)
        code, err = proc.returncode, proc.stderr
    else:
        code, err = rollout.main(argv), capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("python -m kuka_mjx.rollout: error: ") and expected in lines[0]
