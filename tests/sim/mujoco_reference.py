"""MuJoCo's own OpenGL renderer as the reference for the project's ray caster."""

import mujoco
import numpy as np


def depth_and_geom_ids(model, data, camera, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's z-depth [height, width] (m) and geom ids (-1: no geom) of `data` seen from `camera` (name or id),
    rendered through MUJOCO_GL (EGL in the tests)."""
    renderer = mujoco.Renderer(model, height, width)
    renderer.enable_depth_rendering()
    renderer.update_scene(data, camera)
    depth = renderer.render().copy()
    renderer.disable_depth_rendering()
    renderer.enable_segmentation_rendering()
    renderer.update_scene(data, camera)
    seg = renderer.render().copy()
    renderer.close()
    return depth, np.where(seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM, seg[..., 0], -1)
