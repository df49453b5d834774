"""The kitchen's camera rig: RoboCasa's third-person poses relative to the arm mount, the wrist camera,
per-episode jitter levels and named evaluation placements.

Poses are (pos [3] m, MuJoCo camera quaternion wxyz) in the robot's mount frame (RoboCasa's
`mobilebase0_support`, here the arm's base body, 0.70 m above the floor as at torso height 0), MuJoCo
camera convention (looks along -z, +y up). Jitter (RoboCasa `_randomize_cameras`): once per episode, i.i.d.
N(0, pos_std) per axis on the position in the mount frame and N(0, rot_std) on each extrinsic XYZ Euler
angle; only the two third-person cameras; the wrist camera never moves relative to the hand.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from pointmap_jax import geometry as geo

MOUNT_HEIGHT_M = 0.70  # arm mount above the floor (RoboCasa, torso at 0)
THIRD_PERSON = ("agentview_left", "agentview_right")
CAMERAS = (*THIRD_PERSON, "wrist")
# Depth beyond this range is invalid (0), as a RealSense-class sensor reports it: rays along the counter run
# otherwise meet the infinite floor plane kilometres away, past what uint16 millimetres can store.
MAX_DEPTH_M = 10.0
FOVY_DEG = {"agentview_left": 60.0, "agentview_right": 60.0, "wrist": 75.0}
REFERENCE_POSES = {
    "agentview_left": ((-0.50, 0.35, 1.05), (0.5562, 0.2994, -0.3768, -0.6775)),
    "agentview_right": ((-0.50, -0.35, 1.05), (0.6775, 0.3768, -0.2994, -0.5562)),
}
# (pos std m, rot std deg) per axis: RoboCasa's `low` (the paper's randomized cameras) and its multiples, the
# steps of the camera-shift sweep
JITTER = {"none": (0.0, 0.0), "low": (0.05, 3.0), "high": (0.10, 6.0), "extreme": (0.15, 9.0)}
# A held-out placement outside the training jitter (about 3 sigma of `high` in position and yaw): the left
# camera moved forward, outward and up and turned back towards the workspace.
UNSEEN_OFFSETS = {"agentview_left": ((0.25, 0.25, 0.20), (0.0, 10.0, -20.0))}


def reference_pose(name: str) -> np.ndarray:
    """mount_from_camera [4, 4] float32 (MuJoCo camera axes) of a third-person camera (host-side constant)."""
    pos, quat = REFERENCE_POSES[name]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(quat, np.float64) / np.linalg.norm(quat))
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rot.reshape(3, 3), pos
    return pose.astype(np.float32)


def unseen_pose(name: str) -> np.ndarray:
    """The named held-out evaluation placement (cameras without an offset keep their reference pose)."""
    pose = reference_pose(name)
    if name not in UNSEEN_OFFSETS:
        return pose
    d_pos, d_euler_deg = UNSEEN_OFFSETS[name]
    euler = geo.mat_to_euler_xyz(jnp.asarray(pose[:3, :3])) + jnp.deg2rad(jnp.asarray(d_euler_deg, jnp.float32))
    return np.asarray(geo.make_pose(geo.euler_xyz_to_mat(euler), jnp.asarray(pose[:3, 3] + np.asarray(d_pos))))


def sample_third_person_poses(key: jax.Array, level: str | tuple, batch: int | None = None) -> dict[str, jax.Array]:
    """Per-episode jittered mount_from_camera poses [(batch,) 4, 4] of the third-person cameras. `level`: a
    JITTER name, or its (pos std m, rot std deg) pair itself (arrays may be traced: one compiled program then
    draws at every level, with the same values as the named level's)."""
    if isinstance(level, str):
        if level not in JITTER:
            raise ValueError(f"camera jitter must be one of {sorted(JITTER)}, got {level!r}.")
        level = JITTER[level]
    pos_std, rot_std = level
    out = {}
    for i, name in enumerate(THIRD_PERSON):
        pose = jnp.asarray(reference_pose(name))
        if batch is not None:
            pose = jnp.broadcast_to(pose, (batch, 4, 4))
        out[name] = geo.jitter_pose(jax.random.fold_in(key, i), pose, pos_std, rot_std)
    return out


def opencv_cam_to_base(mount_from_camera_mj: jax.Array, base_from_mount: jax.Array | None = None) -> jax.Array:
    """cam_to_base [..., 4, 4] (OpenCV camera) from a MuJoCo-convention camera pose in the mount frame."""
    pose = geo.make_pose(
        geo.opencv_from_mujoco_rotation(mount_from_camera_mj[..., :3, :3]), mount_from_camera_mj[..., :3, 3]
    )
    return pose if base_from_mount is None else geo.compose(base_from_mount, pose)
