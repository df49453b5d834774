"""On-device geometry: cameras, rigid transforms, pointmaps, Plücker rays, point clouds, resizing.

Pure jax.numpy, float32, jit- and vmap-able, shape-polymorphic over leading batch/camera axes.
Frames, units and pixel conventions are documented in `camera.py` and the README.
"""

from pointmap_jax.geometry.camera import (
    MUJOCO_TO_OPENCV,
    intrinsics_from_fovy,
    mujoco_cam_to_base,
    opencv_from_mujoco_rotation,
    pixel_grid,
    project,
    unproject,
    validate_calibration,
)
from pointmap_jax.geometry.pointmap import (
    POINTMAP_CLIP,
    POINTMAP_SCALE_M,
    normalize_pointmap,
    plucker_rays,
    pointmap,
    sample_point_cloud,
    valid_depth,
)
from pointmap_jax.geometry.resize import Pad, resize_depth_with_pad, resize_with_pad
from pointmap_jax.geometry.transforms import (
    axis_angle_to_mat,
    compose,
    euler_xyz_to_mat,
    jitter_pose,
    make_pose,
    mat_to_axis_angle,
    mat_to_euler_xyz,
    mat_to_quat,
    pose_inverse,
    quat_mul,
    quat_to_mat,
    transform_points,
)

__all__ = [
    "MUJOCO_TO_OPENCV",
    "POINTMAP_CLIP",
    "POINTMAP_SCALE_M",
    "Pad",
    "axis_angle_to_mat",
    "compose",
    "euler_xyz_to_mat",
    "intrinsics_from_fovy",
    "jitter_pose",
    "make_pose",
    "mat_to_axis_angle",
    "mat_to_euler_xyz",
    "mat_to_quat",
    "mujoco_cam_to_base",
    "normalize_pointmap",
    "opencv_from_mujoco_rotation",
    "pixel_grid",
    "plucker_rays",
    "pointmap",
    "pose_inverse",
    "project",
    "quat_mul",
    "quat_to_mat",
    "resize_depth_with_pad",
    "resize_with_pad",
    "sample_point_cloud",
    "transform_points",
    "unproject",
    "valid_depth",
    "validate_calibration",
]
