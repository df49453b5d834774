"""Rotation / pose helpers against float64 numpy constructions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pointmap_jax import geometry as geo
from tests.geometry import reference as ref


def _random_rotations(n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return q


def _np_quat_to_mat(q):
    w, x, y, z = q

    # rotation of v by q: v' = q v q*, built from the Hamilton product (independent of the closed form)
    def mul(a, b):
        aw, ax, ay, az = a
        bw, bx, by, bz = b
        return np.array(
            [
                aw * bw - ax * bx - ay * by - az * bz,
                aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw,
            ]
        )

    conj = np.array([w, -x, -y, -z])
    cols = [mul(mul(q, np.r_[0.0, e]), conj)[1:] for e in np.eye(3)]
    return np.stack(cols, axis=1)


def test_quat_to_mat_matches_hamilton_product():
    qs = _random_rotations(20)
    got = np.asarray(geo.quat_to_mat(jnp.asarray(qs, jnp.float32)))
    np.testing.assert_allclose(got, np.stack([_np_quat_to_mat(q) for q in qs]), atol=2e-6)


def test_quat_round_trip_and_sign_convention():
    qs = _random_rotations(50, seed=1)
    qs[:5] = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0.7071068, 0.7071068, 0]]
    back = np.asarray(geo.mat_to_quat(geo.quat_to_mat(jnp.asarray(qs, jnp.float32))))
    qs = np.where(qs[:, :1] < 0, -qs, qs)
    np.testing.assert_allclose(np.abs(np.sum(back * qs, -1)), 1.0, atol=1e-6)
    assert (back[:, 0] >= 0).all()


def test_quat_mul_composes_rotations():
    a, b = _random_rotations(10, 2), _random_rotations(10, 3)
    ab = geo.quat_to_mat(geo.quat_mul(jnp.asarray(a), jnp.asarray(b)))
    np.testing.assert_allclose(
        np.asarray(ab),
        np.stack([_np_quat_to_mat(x) @ _np_quat_to_mat(y) for x, y in zip(a, b, strict=True)]),
        atol=1e-5,
    )


def test_axis_angle_round_trip_and_rodrigues():
    rng = np.random.default_rng(4)
    axes = rng.normal(size=(30, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    angles = rng.uniform(0, np.pi - 1e-3, 30)
    angles[:3] = [0.0, 1e-6, 0.3]
    rotvec = axes * angles[:, None]
    mats = np.asarray(geo.axis_angle_to_mat(jnp.asarray(rotvec, jnp.float32)), np.float64)
    # reference: exp of the skew matrix via the axis-angle formula on a fixed axis (float64)
    for r, mat in zip(rotvec, mats, strict=True):
        th = np.linalg.norm(r)
        kx = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]]) / max(th, 1e-300)
        expect = np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx
        np.testing.assert_allclose(mat, expect, atol=2e-6)
    back = np.asarray(geo.mat_to_axis_angle(jnp.asarray(mats, jnp.float32)))
    np.testing.assert_allclose(back, rotvec, atol=2e-5)


def test_euler_xyz_is_extrinsic_xyz():
    rng = np.random.default_rng(5)
    angles = rng.uniform(-1.2, 1.2, (20, 3))
    got = np.asarray(geo.euler_xyz_to_mat(jnp.asarray(angles, jnp.float32)))
    expect = np.stack([ref.rot_z(c) @ ref.rot_y(b) @ ref.rot_x(a) for a, b, c in angles])
    np.testing.assert_allclose(got, expect, atol=2e-6)
    np.testing.assert_allclose(np.asarray(geo.mat_to_euler_xyz(jnp.asarray(got))), angles, atol=2e-5)


def test_pose_inverse_compose_transform():
    rng = np.random.default_rng(6)
    rots = np.stack([_np_quat_to_mat(q) for q in _random_rotations(5, 7)])
    trans = rng.normal(size=(5, 3))
    poses = np.stack([ref.pose(r, t) for r, t in zip(rots, trans, strict=True)])
    t = geo.make_pose(jnp.asarray(rots, jnp.float32), jnp.asarray(trans, jnp.float32))
    np.testing.assert_allclose(np.asarray(t), poses, atol=1e-6)
    np.testing.assert_allclose(np.asarray(geo.pose_inverse(t)), np.linalg.inv(poses), atol=1e-5)
    np.testing.assert_allclose(
        np.asarray(geo.compose(t, geo.pose_inverse(t))), np.broadcast_to(np.eye(4), (5, 4, 4)), atol=1e-5
    )
    pts = rng.normal(size=(5, 7, 3))
    got = geo.transform_points(t[:, None], jnp.asarray(pts, jnp.float32))
    np.testing.assert_allclose(np.asarray(got), np.einsum("bij,bnj->bni", rots, pts) + trans[:, None], atol=1e-5)


def test_jitter_pose_statistics():
    base = ref.look_at([-0.5, 0.35, 1.05], [0.3, 0.0, 0.92])
    poses = jnp.broadcast_to(jnp.asarray(base, jnp.float32), (4000, 4, 4))
    out = np.asarray(geo.jitter_pose(jax.random.key(0), poses, 0.05, 3.0), np.float64)
    d_pos = out[:, :3, 3] - base[:3, 3]
    np.testing.assert_allclose(d_pos.std(0), 0.05, rtol=0.06)
    np.testing.assert_allclose(d_pos.mean(0), 0.0, atol=0.005)
    d_euler = np.asarray(geo.mat_to_euler_xyz(jnp.asarray(out[:, :3, :3], jnp.float32))) - np.asarray(
        geo.mat_to_euler_xyz(jnp.asarray(base[:3, :3], jnp.float32))
    )
    np.testing.assert_allclose(np.rad2deg(d_euler.std(0)), 3.0, rtol=0.06)
    # rotations stay rotations, and every leading index draws its own sample
    r = out[:, :3, :3]
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-5)
    assert np.unique(d_pos, axis=0).shape[0] == 4000
    same = np.asarray(geo.jitter_pose(jax.random.key(0), poses[:2], 0.0, 0.0))
    np.testing.assert_allclose(same, np.broadcast_to(base, (2, 4, 4)), atol=1e-6)


def test_shape_errors_name_the_argument():
    with pytest.raises(ValueError, match="quat"):
        geo.quat_to_mat(jnp.ones((3,)))
    with pytest.raises(ValueError, match="pose"):
        geo.pose_inverse(jnp.eye(3))
