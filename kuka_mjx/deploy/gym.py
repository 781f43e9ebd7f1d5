"""The reach task as a Gymnasium env, on plain MuJoCo: `gymnasium.make("KukaReach-v0", scenario=..., robot=...)`.

One robot of `kuka_mjx.mujoco_reach.MujocoReach` with its scenario's perturbation, for
Stable-Baselines3 and similar libraries. Observations are float32 (9,); actions lie in
[-1, 1]^4 (action_mode "full") or [-1, 1]^2 ("xy-descend"). `terminated` is reaching the
block, `truncated` the task's time limit (max_episode_steps, handled by the env itself).
render_mode "rgb_array" renders offscreen; on a headless machine the backend is chosen as
`kuka_mjx.deploy.render.default_gl_backend` does (EGL with a GPU, else OSMesa) unless MUJOCO_GL
is set or mujoco was imported first.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from kuka_mjx.deploy import render
from kuka_mjx.deploy.render import default_gl_backend

default_gl_backend()  # before mujoco's first import binds a GL backend: rgb_array renders headless

from kuka_mjx import perturbations as pert  # noqa: E402
from kuka_mjx import validate  # noqa: E402
from kuka_mjx.envs.mujoco_reach import MujocoReach  # noqa: E402
from kuka_mjx.envs.reach import ReachConfig, check_fields  # noqa: E402

ENV_ID = "KukaReach-v0"


class KukaReachEnv(gymnasium.Env):
    """Robot `robot` of scenario `scenario` reaching for a block."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        scenario: str = "base",
        robot: int = 0,
        magnitude: float | None = None,
        config: ReachConfig | None = None,
        robots: int = pert.DEFAULT_ROBOTS,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 360,
        magnitudes: str = pert.DEFAULT_MAGNITUDES,
        offsets: str = pert.DEFAULT_OFFSETS,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not supported; use 'rgb_array' or None")
        if config is not None and not isinstance(config, ReachConfig):
            raise TypeError(f"config must be a ReachConfig, got {type(config).__name__}")
        if config is not None:
            check_fields(dataclasses.asdict(config))
        robots = validate.whole("robots", robots, 1, validate.MAX_ROBOTS)
        validate.whole("robot", robot, 0, robots - 1)
        width = validate.whole("width", width, 1, validate.MAX_FRAME)
        height = validate.whole("height", height, 1, validate.MAX_FRAME)
        self.sim = MujocoReach(config, scenario, robot, magnitude, robots, magnitudes=magnitudes, offsets=offsets)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.sim.observation_size,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.sim.action_size,), np.float32)
        self.render_mode = render_mode
        self._size = (width, height)
        self._renderer: Any = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """options may fix the block: {"block_pos": (x, y, z), "block_yaw": yaw}."""
        if seed is not None:
            validate.whole("seed", seed, 0, 2**128 - 1)  # NumPy's SeedSequence takes any non-negative int
        options = {} if options is None else options
        if not isinstance(options, dict):
            raise TypeError(f"options must be a dict, got {type(options).__name__}")
        unknown = sorted(map(str, set(options) - {"block_pos", "block_yaw"}))
        if unknown:
            raise ValueError(f"unknown reset options {', '.join(unknown)}; expected block_pos, block_yaw")
        block_pos, block_yaw = options.get("block_pos"), options.get("block_yaw")
        if block_pos is not None:
            block_pos = _finite("block_pos", block_pos, (3,))
        if block_yaw is not None:
            block_yaw = float(_finite("block_yaw", block_yaw, ()))
        super().reset(seed=seed)
        obs = self.sim.reset(self.np_random, block_pos, block_yaw)
        return obs.astype(np.float32), {"distance": self.sim.distance}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Actions outside [-1, 1] (inf included) are clipped, as the task does; NaN or a wrong
        shape is a ValueError (a NaN command would be NaN joint targets, and MuJoCo would log
        a warning to MUJOCO_LOG.TXT in the working directory)."""
        a = _array("action", action, (self.sim.action_size,))
        if np.isnan(a).any():
            raise ValueError(f"action must not be NaN, got {a.tolist()}")
        obs, reward, _, info = self.sim.step(np.clip(a, -1.0, 1.0))
        return obs.astype(np.float32), reward, info["success"], info["truncated"], info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = render.make_renderer(self.sim.model, self._size[1], self._size[0])
        return render.render_frame(self._renderer, self.sim, render.camera("orbit"))

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _array(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """`value` as float64 numbers of `shape`; a ValueError naming `name` otherwise."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers of shape {shape}, got {value!r:.80}") from None
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return a


def _finite(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    a = _array(name, value, shape)
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="kuka_mjx.deploy.gym:KukaReachEnv")
