"""Offscreen picture of the cell (set MUJOCO_GL=egl on a headless machine)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = ["render_image", "save_png"]


def render_image(
    model: mujoco.MjModel, data: mujoco.MjData, camera: str = "overview", width: int = 1200, height: int = 900
) -> NDArray[np.uint8]:
    """RGB image (height, width, 3) of `data` seen from the named camera."""
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
        raise KeyError(f"camera {camera!r} does not exist; available cameras: {names}")
    with mujoco.Renderer(model, height=height, width=width) as renderer:
        renderer.update_scene(data, camera=camera)
        return renderer.render().copy()


def save_png(image: NDArray[np.uint8], path: str | Path) -> None:
    """Write an RGB image as PNG (matplotlib's writer; no extra dependency)."""
    import matplotlib.image

    matplotlib.image.imsave(str(path), image, format="png")
