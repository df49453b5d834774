"""Pinhole cameras: intrinsics, (un)projection, MuJoCo -> OpenCV conversion, calibration checks.

Conventions (fixed project-wide):
- Camera frame is OpenCV: +x right, +y down, +z forward (optical axis).
- Pixel (row i, col j) has image coordinates (u, v) = (j, i); integer coordinates are pixel centres.
- Depth is metric z-depth along the optical axis, in metres.
- Intrinsics K is the 3x3 pinhole matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] for the stored image size.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np

from pointmap_jax.geometry._checks import broadcast_batch, check_floating, check_trailing
from pointmap_jax.geometry.transforms import compose, make_pose, pose_inverse

# MuJoCo cameras look along -z with +y up; OpenCV looks along +z with +y down.
MUJOCO_TO_OPENCV = np.diag([1.0, -1.0, -1.0]).astype(np.float32)


def intrinsics_from_fovy(fovy_deg: float, height: int, width: int) -> np.ndarray:
    """K [3, 3] float32 of a MuJoCo camera with vertical field of view `fovy_deg` rendering H x W.

    fx = fy = (H / 2) / tan(fovy / 2) (square pixels), cx = (W - 1) / 2, cy = (H - 1) / 2.
    """
    if not (0.0 < fovy_deg < 180.0):
        raise ValueError(f"`fovy_deg` must be in (0, 180) degrees, got {fovy_deg}.")
    if height <= 0 or width <= 0:
        raise ValueError(f"`height` and `width` must be positive, got {height} x {width}.")
    f = (height / 2.0) / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]], np.float32)


def opencv_from_mujoco_rotation(rot_mj: jax.Array) -> jax.Array:
    """Rotation [..., 3, 3] of a MuJoCo camera (parent_from_cam) -> the same for its OpenCV frame.

    The one place where the axis flip diag(1, -1, -1) is applied.
    """
    check_trailing("rot_mj", rot_mj, (3, 3))
    rot_mj = jnp.asarray(rot_mj)  # float64 numpy (mjData) becomes JAX's default float
    return rot_mj @ jnp.asarray(MUJOCO_TO_OPENCV, dtype=rot_mj.dtype)


def mujoco_cam_to_base(
    cam_xpos: jax.Array, cam_xmat: jax.Array, base_xpos: jax.Array, base_xmat: jax.Array
) -> jax.Array:
    """`cam_to_base` [..., 4, 4] (OpenCV camera) from MuJoCo world poses of a camera and the robot base.

    cam_xpos [..., 3], cam_xmat [..., 3, 3] or [..., 9] (mjData.cam_xpos / cam_xmat);
    base_xpos [..., 3], base_xmat [..., 3, 3] or [..., 9] (mjData.xpos / xmat of the base body).
    """
    cam_xmat = jnp.reshape(cam_xmat, (*jnp.shape(cam_xmat)[:-1], 3, 3)) if jnp.shape(cam_xmat)[-1] == 9 else cam_xmat
    base_xmat = (
        jnp.reshape(base_xmat, (*jnp.shape(base_xmat)[:-1], 3, 3)) if jnp.shape(base_xmat)[-1] == 9 else base_xmat
    )
    world_from_cam = make_pose(opencv_from_mujoco_rotation(cam_xmat), cam_xpos)
    world_from_base = make_pose(base_xmat, base_xpos)
    return compose(pose_inverse(world_from_base), world_from_cam)


def _check_intrinsics(intrinsics) -> None:
    check_trailing("intrinsics", intrinsics, (3, 3))
    check_floating("intrinsics", intrinsics)


def pixel_grid(height: int, width: int, dtype=jnp.float32) -> tuple[jax.Array, jax.Array]:
    """(u, v) image coordinates [H, W] of every pixel centre: u = column, v = row."""
    v, u = jnp.meshgrid(jnp.arange(height, dtype=dtype), jnp.arange(width, dtype=dtype), indexing="ij")
    return u, v


def unproject(depth: jax.Array, intrinsics: jax.Array) -> jax.Array:
    """Lifts z-depth [..., H, W] (metres) with K [..., 3, 3] to camera-frame points [..., H, W, 3].

    P_cam(u, v) = D(u, v) * K^-1 [u, v, 1]^T (paper Eq. 1). Leading axes of depth and K broadcast.
    Invalid depth is not masked here; `pointmap` does that.
    """
    check_trailing("depth", depth, (None, None))
    check_floating("depth", depth)
    _check_intrinsics(intrinsics)
    broadcast_batch(("depth", "intrinsics"), (depth.shape[:-2], intrinsics.shape[:-2]))
    height, width = depth.shape[-2:]
    u, v = pixel_grid(height, width, depth.dtype)
    k = intrinsics[..., None, None, :, :].astype(depth.dtype)
    fx, fy, s, cx, cy = k[..., 0, 0], k[..., 1, 1], k[..., 0, 1], k[..., 0, 2], k[..., 1, 2]
    # Closed-form K^-1 of an upper-triangular pinhole matrix: exact, no matrix inverse.
    y_n = (v - cy) / fy
    x_n = (u - cx - s * y_n) / fx
    x_n, y_n, z = jnp.broadcast_arrays(x_n, y_n, jnp.ones_like(x_n))
    return jnp.stack([x_n, y_n, z], axis=-1) * depth[..., None]


def project(points_cam: jax.Array, intrinsics: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Projects camera-frame points [..., 3] with K [..., 3, 3] (batch axes aligned with the points'
    leading axes) to pixel coordinates uv [..., 2] and their z-depth [...].
    """
    check_trailing("points_cam", points_cam, (3,))
    _check_intrinsics(intrinsics)
    z = points_cam[..., 2]
    safe_z = jnp.where(jnp.abs(z) > 1e-12, z, 1e-12)
    homog = jnp.einsum("...ij,...j->...i", intrinsics, points_cam / safe_z[..., None])
    return homog[..., :2], z


def validate_calibration(intrinsics, cam_to_base, *, atol: float = 1e-3) -> None:
    """Host-side check of concrete calibration arrays; raises ValueError naming the field.

    intrinsics [..., 3, 3] must be a finite pinhole matrix (fx, fy > 0, zero lower triangle, K[2,2] = 1);
    cam_to_base [..., 4, 4] must be finite with last row [0, 0, 0, 1] and an orthonormal rotation with
    det = +1 (within `atol`).
    """
    k = np.asarray(intrinsics, dtype=np.float64)
    t = np.asarray(cam_to_base, dtype=np.float64)
    if k.ndim < 2 or k.shape[-2:] != (3, 3):
        raise ValueError(f"`intrinsics` must have shape [..., 3, 3], got {k.shape}.")
    if t.ndim < 2 or t.shape[-2:] != (4, 4):
        raise ValueError(f"`cam_to_base` must have shape [..., 4, 4], got {t.shape}.")
    if not np.all(np.isfinite(k)):
        raise ValueError("`intrinsics` contains NaN or inf; re-run the camera calibration.")
    if not np.all(np.isfinite(t)):
        raise ValueError("`cam_to_base` contains NaN or inf; re-run the hand-eye calibration.")
    lower = np.stack([k[..., 1, 0], k[..., 2, 0], k[..., 2, 1]], -1)
    if np.any(np.abs(lower) > atol) or np.any(np.abs(k[..., 2, 2] - 1.0) > atol):
        raise ValueError(
            "`intrinsics` is not a pinhole matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] "
            "(was it transposed, or is it a projection matrix?)."
        )
    if np.any(k[..., 0, 0] <= 0) or np.any(k[..., 1, 1] <= 0):
        raise ValueError("`intrinsics` must have positive focal lengths fx = K[0, 0] and fy = K[1, 1].")
    if np.any(np.abs(t[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])) > atol):
        raise ValueError("`cam_to_base` last row must be [0, 0, 0, 1] (a homogeneous rigid transform).")
    rot = t[..., :3, :3]
    ortho_err = np.abs(rot @ np.swapaxes(rot, -1, -2) - np.eye(3)).max(initial=0.0)
    if ortho_err > atol:
        raise ValueError(
            f"`cam_to_base` rotation is not orthonormal (max |R R^T - I| = {ortho_err:.2e} > {atol}); "
            "check the units and that it is a rotation, not a scaled matrix."
        )
    det_err = np.abs(np.linalg.det(rot) - 1.0).max(initial=0.0)
    if det_err > atol:
        raise ValueError(
            f"`cam_to_base` rotation has det != +1 (max |det - 1| = {det_err:.2e}); a reflection "
            "usually means the MuJoCo/OpenGL -> OpenCV axis flip was applied twice or not at all."
        )
