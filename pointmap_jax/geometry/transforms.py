"""Rotations and rigid poses: quaternions (wxyz, MuJoCo order), axis-angle, XYZ Euler, 4x4 poses.

All functions are pure `jax.numpy`, float32-friendly, and broadcast over leading axes.
A pose `T` is a homogeneous 4x4 matrix mapping points of its child frame into its parent frame
(e.g. `cam_to_base`: camera-frame point -> base-frame point).
"""

import jax
import jax.numpy as jnp

from pointmap_jax.geometry._checks import check_trailing

_EPS = 1e-12


def quat_to_mat(quat: jax.Array) -> jax.Array:
    """Unit quaternion [..., 4] (w, x, y, z) -> rotation matrix [..., 3, 3]. Normalises first."""
    check_trailing("quat", quat, (4,))
    q = quat / jnp.maximum(jnp.linalg.norm(quat, axis=-1, keepdims=True), _EPS)
    w, x, y, z = jnp.moveaxis(q, -1, 0)
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def mat_to_quat(mat: jax.Array) -> jax.Array:
    """Rotation matrix [..., 3, 3] -> unit quaternion [..., 4] (w, x, y, z) with w >= 0.

    Uses the branch on the largest of (trace, diagonal) for numerical stability (Shepperd's method).
    """
    check_trailing("mat", mat, (3, 3))
    m = mat
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    cands = jnp.stack(
        [
            jnp.stack(
                [
                    1 + trace,
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                ],
                -1,
            ),
            jnp.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + m00 - m11 - m22,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            jnp.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 - m00 + m11 - m22,
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            jnp.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 - m00 - m11 + m22,
                ],
                -1,
            ),
        ],
        -2,
    )
    diag = jnp.stack([trace, m00, m11, m22], -1)
    best = jnp.argmax(diag, axis=-1)
    q = jnp.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = q / jnp.maximum(jnp.linalg.norm(q, axis=-1, keepdims=True), _EPS)
    return jnp.where(q[..., :1] < 0, -q, q)


def quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product a * b of wxyz quaternions [..., 4] (rotation b first, then a)."""
    check_trailing("a", a, (4,))
    check_trailing("b", b, (4,))
    aw, ax, ay, az = jnp.moveaxis(a, -1, 0)
    bw, bx, by, bz = jnp.moveaxis(b, -1, 0)
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )


def _skew(v: jax.Array) -> jax.Array:
    x, y, z = jnp.moveaxis(v, -1, 0)
    zero = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([zero, -z, y], -1), jnp.stack([z, zero, -x], -1), jnp.stack([-y, x, zero], -1)], -2)


def axis_angle_to_mat(rotvec: jax.Array) -> jax.Array:
    """Rotation vector [..., 3] (axis * angle, radians) -> rotation matrix [..., 3, 3] (Rodrigues)."""
    check_trailing("rotvec", rotvec, (3,))
    theta2 = jnp.sum(rotvec * rotvec, axis=-1)[..., None, None]
    theta = jnp.sqrt(theta2)
    small = theta2 < 1e-8
    safe = jnp.where(small, 1.0, theta)
    # Taylor expansions near zero keep the function smooth and finite.
    a = jnp.where(small, 1.0 - theta2 / 6.0, jnp.sin(safe) / safe)
    b = jnp.where(small, 0.5 - theta2 / 24.0, (1.0 - jnp.cos(safe)) / (safe * safe))
    k = _skew(rotvec)
    eye = jnp.eye(3, dtype=rotvec.dtype)
    return eye + a * k + b * (k @ k)


def mat_to_axis_angle(mat: jax.Array) -> jax.Array:
    """Rotation matrix [..., 3, 3] -> rotation vector [..., 3] with angle in [0, pi] (via the quaternion)."""
    q = mat_to_quat(mat)
    w = jnp.clip(q[..., 0], -1.0, 1.0)
    v = q[..., 1:]
    sin_half = jnp.linalg.norm(v, axis=-1)
    angle = 2.0 * jnp.arctan2(sin_half, w)
    small = sin_half < 1e-7
    scale = jnp.where(small, 2.0 / jnp.maximum(w, _EPS), angle / jnp.where(small, 1.0, sin_half))
    return v * scale[..., None]


def euler_xyz_to_mat(angles: jax.Array) -> jax.Array:
    """Extrinsic XYZ Euler angles [..., 3] (radians; SciPy's lowercase 'xyz') -> R = Rz(c) Ry(b) Rx(a)."""
    check_trailing("angles", angles, (3,))
    a, b, c = jnp.moveaxis(angles, -1, 0)
    ca, sa, cb, sb, cc, sc = jnp.cos(a), jnp.sin(a), jnp.cos(b), jnp.sin(b), jnp.cos(c), jnp.sin(c)
    return jnp.stack(
        [
            jnp.stack([cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa], -1),
            jnp.stack([sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa], -1),
            jnp.stack([-sb, cb * sa, cb * ca], -1),
        ],
        -2,
    )


def mat_to_euler_xyz(mat: jax.Array) -> jax.Array:
    """Rotation matrix [..., 3, 3] -> extrinsic XYZ Euler angles [..., 3] (inverse of `euler_xyz_to_mat`)."""
    check_trailing("mat", mat, (3, 3))
    b = jnp.arcsin(jnp.clip(-mat[..., 2, 0], -1.0, 1.0))
    a = jnp.arctan2(mat[..., 2, 1], mat[..., 2, 2])
    c = jnp.arctan2(mat[..., 1, 0], mat[..., 0, 0])
    return jnp.stack([a, b, c], -1)


def make_pose(rot: jax.Array, trans: jax.Array) -> jax.Array:
    """Rotation [..., 3, 3] and translation [..., 3] -> homogeneous pose [..., 4, 4]."""
    check_trailing("rot", rot, (3, 3))
    check_trailing("trans", trans, (3,))
    batch = jnp.broadcast_shapes(rot.shape[:-2], trans.shape[:-1])
    rot = jnp.broadcast_to(rot, (*batch, 3, 3))
    trans = jnp.broadcast_to(trans, (*batch, 3))
    top = jnp.concatenate([rot, trans[..., None]], axis=-1)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], dtype=top.dtype), (*batch, 1, 4))
    return jnp.concatenate([top, bottom], axis=-2)


def pose_inverse(pose: jax.Array) -> jax.Array:
    """Inverse of a rigid pose [..., 4, 4]: (R, t) -> (R^T, -R^T t)."""
    check_trailing("pose", pose, (4, 4))
    rot_t = jnp.swapaxes(pose[..., :3, :3], -1, -2)
    return make_pose(rot_t, -jnp.einsum("...ij,...j->...i", rot_t, pose[..., :3, 3]))


def compose(a_from_b: jax.Array, b_from_c: jax.Array) -> jax.Array:
    """Pose composition [..., 4, 4]: returns a_from_c = a_from_b @ b_from_c."""
    check_trailing("a_from_b", a_from_b, (4, 4))
    check_trailing("b_from_c", b_from_c, (4, 4))
    return a_from_b @ b_from_c


def transform_points(pose: jax.Array, points: jax.Array) -> jax.Array:
    """Applies pose [..., 4, 4] to points [..., 3]; the pose's batch axes broadcast against the points'."""
    check_trailing("pose", pose, (4, 4))
    check_trailing("points", points, (3,))
    return jnp.einsum("...ij,...j->...i", pose[..., :3, :3], points) + pose[..., :3, 3]


def jitter_pose(key: jax.Array, pose: jax.Array, pos_std_m: float, rot_std_deg: float) -> jax.Array:
    """RoboCasa-style camera jitter of pose [..., 4, 4] (one independent draw per leading index).

    Position: i.i.d. N(0, pos_std_m) per axis, added in the pose's parent frame.
    Orientation: i.i.d. N(0, rot_std_deg) added to each of the three extrinsic XYZ Euler angles.
    """
    check_trailing("pose", pose, (4, 4))
    k_pos, k_rot = jax.random.split(key)
    batch = pose.shape[:-2]
    d_pos = pos_std_m * jax.random.normal(k_pos, (*batch, 3), dtype=pose.dtype)
    d_rot = jnp.deg2rad(rot_std_deg) * jax.random.normal(k_rot, (*batch, 3), dtype=pose.dtype)
    angles = mat_to_euler_xyz(pose[..., :3, :3]) + d_rot
    return make_pose(euler_xyz_to_mat(angles), pose[..., :3, 3] + d_pos)
