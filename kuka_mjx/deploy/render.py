"""Offscreen rendering of the C-MuJoCo reach env: GL backend choice, renderer, cameras, frames.

Shared by the rollout CLI (videos) and the Gymnasium wrapper (rgb_array), so neither imports
the other.
"""

from __future__ import annotations

import ctypes.util
import gc
import os
import sys
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import mujoco

    from kuka_mjx.envs.mujoco_reach import MujocoReach

CAMERAS = ("orbit", "side", "front")  # orbit: a free camera framing arm and tray; side/front: the MJCF's
_ORBIT = {"lookat": (0.3, 0.05, 0.25), "distance": 1.9, "azimuth": 130.0, "elevation": -18.0}


class RenderError(Exception):
    """No way to render offscreen (GL backend, frame size); the message names the fix."""


def default_gl_backend() -> None:
    """Pick MuJoCo's offscreen GL backend unless MUJOCO_GL is set; call before importing mujoco.

    Headless: EGL where an NVIDIA driver is present, else OSMesa (software) if libOSMesa
    is installed; with neither, MUJOCO_GL stays unset and the renderer's failure is
    reported instead. Under a display MuJoCo's default GLFW context works as it is.
    """
    if os.environ.get("MUJOCO_GL") or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return  # chosen already, or a desktop where MuJoCo's default (GLFW) works
    if os.path.exists("/dev/nvidiactl"):
        os.environ["MUJOCO_GL"] = "egl"
    elif ctypes.util.find_library("OSMesa"):
        os.environ["MUJOCO_GL"] = "osmesa"


_GL_FIX = "install OSMesa (apt-get install libosmesa6) and set MUJOCO_GL=osmesa, or MUJOCO_GL=egl on a GPU machine"


def import_simulator() -> Any:
    """Import MuJoCo only now: it binds its GL backend at import, and a broken one raises there."""
    default_gl_backend()
    try:
        import mujoco

        from kuka_mjx.envs import mujoco_reach
    except (ImportError, OSError, RuntimeError, AttributeError) as e:
        backend = os.environ.get("MUJOCO_GL", "")
        raise RenderError(f"MuJoCo cannot load OpenGL backend {backend!r} ({e}); {_GL_FIX}") from e
    return mujoco, mujoco_reach


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """An offscreen renderer, or a RenderError naming the fix when no GL context can be made."""
    import mujoco

    # The offscreen buffer is allocated with the context at the model's size (the MJCF's 640x480):
    # grown to the frame asked for (the callers bound it by validate.MAX_FRAME), not refused.
    vis = model.vis.global_
    vis.offwidth, vis.offheight = max(vis.offwidth, width), max(vis.offheight, height)
    hook, failure = sys.unraisablehook, ""
    # A failed Renderer.__init__ leaves a half-built object whose __del__ raises again,
    # and GLFW warns on stderr: keep both quiet so the error stays one line. The object
    # dies with the exception's traceback, so the error is raised only once both are gone.
    sys.unraisablehook = lambda _: None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            renderer = mujoco.Renderer(model, height, width)
    except Exception as e:  # each GL backend fails with its own exception type
        failure = str(e).splitlines()[0] if str(e) else type(e).__name__
    finally:
        gc.collect()
        sys.unraisablehook = hook
    if failure:
        backend = os.environ.get("MUJOCO_GL", "")
        raise RenderError(f"no OpenGL backend for offscreen rendering (MUJOCO_GL={backend!r}: {failure}); {_GL_FIX}")
    return renderer


def camera(name: str) -> Any:
    """A named MJCF camera, or the free 'orbit' camera."""
    import mujoco

    if name != "orbit":
        return name
    cam = mujoco.MjvCamera()
    cam.lookat[:] = _ORBIT["lookat"]
    cam.distance, cam.azimuth, cam.elevation = _ORBIT["distance"], _ORBIT["azimuth"], _ORBIT["elevation"]
    return cam


def render_frame(renderer: mujoco.Renderer, env: MujocoReach, cam: Any, lines: Sequence[str] = ()) -> np.ndarray:
    """Render the env's current state with `lines` of text in the top-left corner."""
    from PIL import Image, ImageDraw, ImageFont

    renderer.update_scene(env.data, camera=cam)
    image = Image.fromarray(renderer.render())
    if lines:
        draw = ImageDraw.Draw(image)
        try:
            font: Any = ImageFont.load_default(size=14)
        except TypeError:  # Pillow < 10.1 has one bitmap size
            font = ImageFont.load_default()
        text = "\n".join(lines)
        box = draw.multiline_textbbox((6, 6), text, font=font)
        draw.rectangle((box[0] - 4, box[1] - 4, box[2] + 4, box[3] + 4), fill=(0, 0, 0))
        draw.multiline_text((6, 6), text, font=font, fill=(255, 255, 255))
    return np.asarray(image)
