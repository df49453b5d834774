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


def world_camera_view(env, state, cam_pos, cam_rot, fovy: float, size: int) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's OpenGL depth and geom ids [size, size] of a kitchen state (`env.to_mujoco`: the episode's layout,
    mount, sizes and colours) from a world camera at cam_pos [3], cam_rot [3, 3] (MuJoCo axes in the world,
    columns) with vertical field of view `fovy` (deg): the episode's model with one more camera, which shifts no
    geom id."""
    ref_model, ref_data = env.to_mujoco(state)
    xml = env.layout_specs[int(state.layout)].xml
    model = mujoco.MjModel.from_xml_string(xml.replace("<worldbody>", '<worldbody><camera name="probe"/>', 1))
    for field in ("body_pos", "geom_size", "geom_rgba"):
        getattr(model, field)[:] = getattr(ref_model, field)
    cam = model.camera("probe").id
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(cam_rot, np.float64).reshape(9))
    model.cam_pos[cam], model.cam_quat[cam], model.cam_fovy[cam] = cam_pos, quat, fovy
    data = mujoco.MjData(model)
    data.qpos[:] = ref_data.qpos
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.cam_xmat[cam].reshape(3, 3), cam_rot, atol=1e-6)  # placed as asked
    return depth_and_geom_ids(model, data, "probe", size, size)
