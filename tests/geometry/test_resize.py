"""resize_with_pad (openpi behaviour) and resize_depth_with_pad (nearest depth + matching K)."""

import jax
import jax.numpy as jnp
import numpy as np

from pointmap_jax import geometry as geo
from tests.geometry import reference as ref


def test_resize_with_pad_shapes_padding_and_dtypes():
    img = jnp.full((2, 120, 160, 3), 200, jnp.uint8)
    out = geo.resize_with_pad(img, 224, 224)
    assert out.shape == (2, 224, 224, 3) and out.dtype == jnp.uint8
    # 160 -> 224 wide, 120 -> 168 high, 28 rows of zero padding above and below
    out = np.asarray(out)
    assert (out[:, :28] == 0).all() and (out[:, -28:] == 0).all() and (out[:, 28:-28] == 200).all()
    f = geo.resize_with_pad(jnp.full((100, 50, 3), 0.5, jnp.float32), 64, 64)
    f = np.asarray(f)
    assert f.shape == (64, 64, 3) and (f[:, :16] == -1).all() and np.allclose(f[:, 16:48], 0.5)
    same = jnp.zeros((224, 224, 3), jnp.uint8)
    assert geo.resize_with_pad(same, 224, 224) is same


def test_resize_with_pad_matches_numpy_bilinear():
    """Independent reference: half-pixel bilinear interpolation (antialias-free upscale) in float64."""
    rng = np.random.default_rng(0)
    img = rng.uniform(-1, 1, (20, 30, 3))
    out = np.asarray(geo.resize_with_pad(jnp.asarray(img, jnp.float32), 45, 45))
    rh, rw = 30, 45

    def interp(n_in, n_out):
        x = (np.arange(n_out) + 0.5) * n_in / n_out - 0.5
        x = np.clip(x, 0, n_in - 1)
        lo = np.floor(x).astype(int)
        hi = np.minimum(lo + 1, n_in - 1)
        return lo, hi, x - lo

    r0, r1, fr = interp(20, rh)
    c0, c1, fc = interp(30, rw)
    top = img[r0][:, c0] * (1 - fc)[None, :, None] + img[r0][:, c1] * fc[None, :, None]
    bot = img[r1][:, c0] * (1 - fc)[None, :, None] + img[r1][:, c1] * fc[None, :, None]
    expect = top * (1 - fr)[:, None, None] + bot * fr[:, None, None]
    np.testing.assert_allclose(out[7:37], expect, atol=1e-5)


def test_depth_resize_k_tracks_projected_points():
    """A bright blob rendered at a 3D point's projection: after the RGB resize, the blob's centroid sits
    where the new K projects the point; the resized depth keeps source depth values only (nearest)."""
    h, w = 96, 128
    k = ref.intrinsics(90.0, (w - 1) / 2 + 3.0, (h - 1) / 2 - 2.0)
    p = np.array([0.11, -0.07, 1.3])
    uv = (k @ (p / p[2]))[:2]
    v, u = np.mgrid[0:h, 0:w]
    blob = np.exp(-((u - uv[0]) ** 2 + (v - uv[1]) ** 2) / (2 * 3.0**2))
    img = (blob * 2 - 1)[..., None].repeat(3, -1)
    depth = np.where(u < 60, 1.0, 2.5) + 0.001 * v  # a step edge plus a ramp
    out_img = np.asarray(geo.resize_with_pad(jnp.asarray(img, jnp.float32), 64, 64))[..., 0]
    new_depth, new_k = geo.resize_depth_with_pad(jnp.asarray(depth, jnp.float32), jnp.asarray(k, jnp.float32), (64, 64))
    new_depth, new_k = np.asarray(new_depth), np.asarray(new_k, np.float64)
    weights = (out_img + 1) / 2
    weights = np.where(weights > 0.05, weights, 0)
    vv, uu = np.mgrid[0:64, 0:64]
    centroid = np.array([(weights * uu).sum(), (weights * vv).sum()]) / weights.sum()
    expect = (new_k @ (p / p[2]))[:2]
    np.testing.assert_allclose(centroid, expect, atol=0.05)
    # pad rows are invalid depth; every other value is one of the source values (no blending across edges)
    assert (new_depth[:8] == 0).all() and (new_depth[-8:] == 0).all()
    src_values = np.unique(depth.astype(np.float32))
    assert np.isin(new_depth[8:-8], src_values).all()


def test_resized_depth_pointmap_stays_on_the_plane():
    h, w = 120, 160
    k = ref.intrinsics(100.0, (w - 1) / 2, (h - 1) / 2)
    cam = ref.look_at([0.0, 0.0, 1.5], [0.8, 0.0, 0.92])
    depth = ref.render_depth(k, cam, h, w, 0.92, np.array([9.0, 9.0, 9.0]), 0.01)
    d2, k2 = jax.jit(geo.resize_depth_with_pad, static_argnums=2)(
        jnp.asarray(depth, jnp.float32), jnp.asarray(k, jnp.float32), (224, 224)
    )
    pts, valid = geo.pointmap(d2, k2, jnp.asarray(cam, jnp.float32), frame="base")
    pts, valid = np.asarray(pts), np.asarray(valid)
    assert valid.sum() > 0.6 * 224 * 224
    # nearest sampling moves a sample by at most half a source pixel along the plane: tiny height error
    pix_m = depth.max() / k[0, 0]
    assert np.abs(pts[valid][:, 2] - 0.92).max() < pix_m
