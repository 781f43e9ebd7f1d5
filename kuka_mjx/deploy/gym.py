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

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from kuka_mjx.deploy import render
from kuka_mjx.deploy.render import default_gl_backend

default_gl_backend()  # before mujoco's first import binds a GL backend: rgb_array renders headless

from kuka_mjx import perturbations as pert  # noqa: E402
from kuka_mjx.envs.mujoco_reach import MujocoReach  # noqa: E402
from kuka_mjx.envs.reach import ReachConfig  # noqa: E402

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
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not supported; use 'rgb_array' or None")
        self.sim = MujocoReach(config, scenario, robot, magnitude, robots, magnitudes=magnitudes)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.sim.observation_size,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.sim.action_size,), np.float32)
        self.render_mode = render_mode
        self._size = (width, height)
        self._renderer: Any = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """options may fix the block: {"block_pos": (x, y, z), "block_yaw": yaw}."""
        super().reset(seed=seed)
        options = options or {}
        obs = self.sim.reset(self.np_random, options.get("block_pos"), options.get("block_yaw"))
        return obs.astype(np.float32), {"distance": self.sim.distance}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, _, info = self.sim.step(action)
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


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="kuka_mjx.deploy.gym:KukaReachEnv")
