"""Pointmaps, Plücker rays and point clouds against float64 numpy and analytic scenes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pointmap_jax import geometry as geo
from tests.geometry import reference as ref

H, W = 48, 64
PLANE_Z = 0.92  # counter-top height in the base frame (m)
SPHERE_C, SPHERE_R = np.array([0.6, 0.05, 1.0]), 0.08
K = ref.intrinsics(55.0, (W - 1) / 2, (H - 1) / 2)
CAM_A = ref.look_at([0.0, 0.5, 1.6], [0.6, 0.0, 0.92])
CAM_B = ref.look_at([0.1, -0.45, 1.5], [0.6, 0.05, 0.95])
EE = np.array([0.45, 0.02, 1.1])


def _scene_depth(k, cam):
    return ref.render_depth(k, cam, H, W, PLANE_Z, SPHERE_C, SPHERE_R)


def _on_surface_residual(p_base):
    """Distance of base-frame points [..., 3] to the nearest scene surface."""
    return np.minimum(np.abs(p_base[..., 2] - PLANE_Z), np.abs(np.linalg.norm(p_base - SPHERE_C, axis=-1) - SPHERE_R))


def test_unproject_matches_float64_reference():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.2, 3.0, (H, W))
    k = ref.intrinsics(61.0, 30.2, 25.7, skew=0.8)
    got = np.asarray(geo.unproject(jnp.asarray(depth, jnp.float32), jnp.asarray(k, jnp.float32)))
    np.testing.assert_allclose(got, ref.unproject(depth, k), rtol=2e-6, atol=2e-6)


def test_unproject_project_round_trip():
    rng = np.random.default_rng(1)
    depth = jnp.asarray(rng.uniform(0.3, 2.0, (2, H, W)), jnp.float32)
    k = jnp.asarray(ref.intrinsics(70.0, 31.0, 24.0, skew=0.3), jnp.float32)
    pts = geo.unproject(depth, k)
    uv, z = geo.project(pts, k)
    u, v = geo.pixel_grid(H, W)
    np.testing.assert_allclose(np.asarray(uv[..., 0]), np.broadcast_to(u, (2, H, W)), atol=5e-4)
    np.testing.assert_allclose(np.asarray(uv[..., 1]), np.broadcast_to(v, (2, H, W)), atol=5e-4)
    np.testing.assert_allclose(np.asarray(z), np.asarray(depth), rtol=1e-6)


@pytest.mark.parametrize("frame", ["base", "ee"])
def test_pointmap_matches_float64_reference(frame):
    depth = _scene_depth(K, CAM_A)
    points, valid = geo.pointmap(
        jnp.asarray(depth, jnp.float32),
        jnp.asarray(K, jnp.float32),
        jnp.asarray(CAM_A, jnp.float32),
        jnp.asarray(EE, jnp.float32),
        frame=frame,
    )
    expect = ref.unproject(depth, K) @ CAM_A[:3, :3].T + CAM_A[:3, 3]
    if frame == "ee":
        expect = expect - EE
    mask = depth > 0
    np.testing.assert_array_equal(np.asarray(valid), mask)
    np.testing.assert_allclose(np.asarray(points)[mask], expect[mask], atol=2e-6 * 4)
    # and the base-frame points lie on the analytic scene surfaces
    base = np.asarray(points, np.float64) + (EE if frame == "ee" else 0.0)
    assert _on_surface_residual(base[mask]).max() < 2e-5


@pytest.mark.parametrize("frame", ["base", "ee"])
def test_same_point_from_two_viewpoints_gets_same_coordinates(frame):
    """Pick scene points seen at pixels of camera A; give camera B a principal point that puts each of them
    exactly on a pixel centre of B; both pointmaps must agree there (plane and sphere points)."""
    depth_a = _scene_depth(K, CAM_A)
    p_a = ref.unproject(depth_a, K) @ CAM_A[:3, :3].T + CAM_A[:3, 3]
    picks = [(10, 12), (24, 32), (30, 50), (40, 8)]
    # include a sphere pixel: the pixel of A closest to the sphere centre's projection
    on_sphere = np.abs(np.linalg.norm(p_a - SPHERE_C, axis=-1) - SPHERE_R) < 1e-9
    assert on_sphere.any(), "scene must show the sphere"
    picks.append(tuple(np.argwhere(on_sphere)[len(np.argwhere(on_sphere)) // 2]))
    target_pixel = (20, 30)
    ks, points_a = [], []
    base_to_b = np.linalg.inv(CAM_B)
    for i, j in picks:
        p = p_a[i, j]
        pc = base_to_b[:3, :3] @ p + base_to_b[:3, 3]
        cx = target_pixel[1] - K[0, 0] * pc[0] / pc[2]
        cy = target_pixel[0] - K[1, 1] * pc[1] / pc[2]
        ks.append(ref.intrinsics(K[0, 0], cx, cy))
        points_a.append((i, j))
    ks = np.stack(ks)
    depth_b = np.stack([_scene_depth(k, CAM_B) for k in ks])

    f32 = lambda x: jnp.asarray(x, jnp.float32)
    pm_a, _ = geo.pointmap(f32(depth_a), f32(K), f32(CAM_A), f32(EE), frame=frame)
    pm_b, valid_b = geo.pointmap(f32(depth_b), f32(ks), f32(CAM_B), f32(EE), frame=frame)
    for n, (i, j) in enumerate(points_a):
        assert bool(valid_b[n, target_pixel[0], target_pixel[1]])
        np.testing.assert_allclose(
            np.asarray(pm_b[n, target_pixel[0], target_pixel[1]]), np.asarray(pm_a[i, j]), atol=1e-5
        )


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf, -np.inf])
def test_invalid_depth_is_masked_and_finite(bad):
    depth = np.full((H, W), 1.5, np.float32)
    depth[5:9, 10:20] = bad
    points, valid = geo.pointmap(
        jnp.asarray(depth),
        jnp.asarray(K, jnp.float32),
        jnp.asarray(CAM_A, jnp.float32),
        jnp.asarray(EE, jnp.float32),
        frame="ee",
    )
    points, valid = np.asarray(points), np.asarray(valid)
    assert np.isfinite(points).all()
    assert not valid[5:9, 10:20].any() and valid.sum() == H * W - 40
    assert (points[5:9, 10:20] == 0).all()


def test_broken_calibration_is_invalid_not_nan():
    depth = jnp.full((2, H, W), 1.0)
    cam = np.stack([CAM_A, CAM_A])
    cam[1, 0, 3] = np.nan
    k = np.stack([K, K])
    points, valid = geo.pointmap(depth, jnp.asarray(k, jnp.float32), jnp.asarray(cam, jnp.float32), frame="base")
    assert np.isfinite(np.asarray(points)).all()
    assert np.asarray(valid[0]).all() and not np.asarray(valid[1]).any()


def test_jit_and_vmap_match_eager():
    rng = np.random.default_rng(3)
    depth = jnp.asarray(rng.uniform(0.2, 3.0, (4, 3, H, W)).astype(np.float32))
    depth = depth.at[:, :, 0, 0].set(0.0)
    k = jnp.asarray(np.broadcast_to(K, (4, 3, 3, 3)), jnp.float32)
    cams = jnp.asarray(np.broadcast_to(CAM_A, (4, 3, 4, 4)), jnp.float32)
    ee = jnp.asarray(rng.normal(size=(4, 3)), jnp.float32)
    eager = geo.pointmap(depth, k, cams, ee[:, None], frame="ee")
    jitted = jax.jit(lambda *a: geo.pointmap(*a, frame="ee"))(depth, k, cams, ee[:, None])
    vmapped = jax.vmap(lambda d, kk, c, e: geo.pointmap(d, kk, c, e, frame="ee"))(depth, k, cams, ee[:, None])
    for other in (jitted, vmapped):
        np.testing.assert_allclose(np.asarray(other[0]), np.asarray(eager[0]), atol=1e-6)
        np.testing.assert_array_equal(np.asarray(other[1]), np.asarray(eager[1]))


def test_shape_errors_name_the_argument():
    depth = jnp.ones((H, W))
    with pytest.raises(ValueError, match="intrinsics"):
        geo.pointmap(depth, jnp.eye(4), jnp.eye(4), frame="base")
    with pytest.raises(ValueError, match="cam_to_base"):
        geo.pointmap(depth, jnp.eye(3), jnp.eye(3), frame="base")
    with pytest.raises(ValueError, match="ee_pos"):
        geo.pointmap(depth, jnp.eye(3), jnp.eye(4), frame="ee")
    with pytest.raises(ValueError, match="depth"):
        geo.pointmap(jnp.ones((H, W), jnp.int32), jnp.eye(3), jnp.eye(4), frame="base")
    with pytest.raises(ValueError, match="broadcast"):
        geo.pointmap(jnp.ones((2, H, W)), jnp.ones((3, 3, 3)), jnp.eye(4), frame="base")


def test_normalize_pointmap_is_fixed_clip_scale():
    pts = jnp.asarray([[[[0.5, -2.0, 0.25]]]])
    valid = jnp.asarray([[[True]]])
    np.testing.assert_allclose(np.asarray(geo.normalize_pointmap(pts, valid)), [[[[0.5, -1.0, 0.25]]]])
    np.testing.assert_allclose(
        np.asarray(geo.normalize_pointmap(pts, valid, scale=2.0, clip=0.5)), [[[[0.25, -0.5, 0.125]]]]
    )
    assert (np.asarray(geo.normalize_pointmap(pts, ~valid)) == 0).all()


def test_plucker_ray_properties():
    k = jnp.asarray(K, jnp.float32)
    cams = jnp.asarray(np.stack([CAM_A, CAM_B]), jnp.float32)
    rays = np.asarray(geo.plucker_rays(k, cams, H, W), np.float64)
    assert rays.shape == (2, H, W, 6)
    d, m = rays[..., :3], rays[..., 3:]
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.sum(d * m, axis=-1), 0.0, atol=1e-5)
    for c, cam in enumerate((CAM_A, CAM_B)):
        depth = _scene_depth(K, cam)
        p = ref.unproject(depth, K) @ cam[:3, :3].T + cam[:3, 3]  # points on each pixel's ray
        np.testing.assert_allclose(np.cross(p, d[c]), m[c], atol=5e-5)
        _, dirs, _ = ref.pixel_rays(K, cam, H, W)
        np.testing.assert_allclose(d[c], dirs, atol=1e-6)


def test_sample_point_cloud_uniform_without_replacement():
    points = jnp.asarray(np.random.default_rng(4).normal(size=(3, 8, 8, 3)), jnp.float32)
    valid = np.zeros((3, 8, 8), bool)
    valid[0] = True
    valid[1, :2] = True  # 16 valid pixels
    valid[2, 0, :5] = True  # 5 valid pixels < N
    pts, mask = geo.sample_point_cloud(points, jnp.asarray(valid), 10, jax.random.key(0))
    pts, mask = np.asarray(pts), np.asarray(mask)
    assert pts.shape == (3, 10, 3) and mask.tolist()[2] == [True] * 5 + [False] * 5
    assert mask[:2].all() and (pts[2, 5:] == 0).all()
    flat = np.asarray(points).reshape(3, 64, 3)
    for b in range(3):
        chosen = pts[b][mask[b]]
        # every sample is a distinct valid pixel of its own map
        idx = [int(np.argmin(np.abs(flat[b] - p).sum(-1))) for p in chosen]
        assert len(set(idx)) == len(idx)
        assert all(valid[b].reshape(-1)[i] for i in idx)
    # uniformity: each of 16 valid pixels is picked with probability 10/16
    counts = np.zeros(64)
    sample = jax.jit(lambda key: geo.sample_point_cloud(points[1], jnp.asarray(valid[1]), 10, key))
    for s in range(400):
        p, _ = sample(jax.random.key(s))
        for q in np.asarray(p):
            counts[int(np.argmin(np.abs(flat[1] - q).sum(-1)))] += 1
    freq = counts[valid[1].reshape(-1)] / 400
    assert counts[~valid[1].reshape(-1)].sum() == 0
    np.testing.assert_allclose(freq, 10 / 16, atol=0.09)
