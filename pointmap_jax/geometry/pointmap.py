"""Robot-centric pointmaps, Plücker ray maps and point clouds from depth + calibration (paper §2).

Everything here is pure jax.numpy (jit/vmap-able), float32, and broadcasts over leading batch/camera axes.
"""

from typing import Literal

import jax
import jax.numpy as jnp

from pointmap_jax.geometry._checks import broadcast_batch, check_floating, check_trailing
from pointmap_jax.geometry.camera import unproject

# Fixed pointmap normalisation (stored with checkpoints' assets; see `normalize_pointmap`).
POINTMAP_SCALE_M = 1.0
POINTMAP_CLIP = 1.0


def valid_depth(depth: jax.Array) -> jax.Array:
    """Validity mask [..., H, W]: False where depth is 0, negative, NaN or inf."""
    return jnp.isfinite(depth) & (depth > 0)


def _finite_calibration(intrinsics: jax.Array, cam_to_base: jax.Array) -> jax.Array:
    """[...] True where every entry of K and cam_to_base is finite (broken calibration -> all invalid)."""
    return jnp.all(jnp.isfinite(intrinsics), axis=(-2, -1)) & jnp.all(jnp.isfinite(cam_to_base), axis=(-2, -1))


def pointmap(
    depth: jax.Array,
    intrinsics: jax.Array,
    cam_to_base: jax.Array,
    ee_pos: jax.Array | None = None,
    *,
    frame: Literal["ee", "base"] = "ee",
) -> tuple[jax.Array, jax.Array]:
    """Per-pixel 3D points in the robot frame.

    depth [..., H, W] metres; intrinsics [..., 3, 3]; cam_to_base [..., 4, 4]; ee_pos [..., 3] (base frame).
    frame="base": P_R = R P_cam + t (paper Eq. 2). frame="ee": P_EE = P_R - ee_pos (Eq. 3; translation only).
    Returns (points [..., H, W, 3] metres, valid [..., H, W]). Where `valid` is False (depth 0, negative,
    NaN or inf, or non-finite calibration) `points` is exactly 0; no NaN/inf ever leaves this function.
    """
    check_trailing("depth", depth, (None, None))
    check_floating("depth", depth)
    check_trailing("intrinsics", intrinsics, (3, 3))
    check_trailing("cam_to_base", cam_to_base, (4, 4))
    if frame not in ("ee", "base"):
        raise ValueError(f"`frame` must be 'ee' or 'base', got {frame!r}.")
    names, shapes = (
        ["depth", "intrinsics", "cam_to_base"],
        [depth.shape[:-2], intrinsics.shape[:-2], cam_to_base.shape[:-2]],
    )
    if frame == "ee":
        if ee_pos is None:
            raise ValueError("`ee_pos` [..., 3] (base frame) is required for frame='ee'.")
        check_trailing("ee_pos", ee_pos, (3,))
        names.append("ee_pos")
        shapes.append(ee_pos.shape[:-1])
    broadcast_batch(names, shapes)

    dtype = depth.dtype
    intrinsics = intrinsics.astype(dtype)
    cam_to_base = cam_to_base.astype(dtype)
    calib_ok = _finite_calibration(intrinsics, cam_to_base)
    # Sanitise inputs before the arithmetic so NaN cannot leak into valid pixels or gradients.
    safe_k = jnp.where(calib_ok[..., None, None], intrinsics, jnp.eye(3, dtype=dtype))
    safe_t = jnp.where(calib_ok[..., None, None], cam_to_base, jnp.eye(4, dtype=dtype))
    valid = valid_depth(depth) & calib_ok[..., None, None]
    points = unproject(jnp.where(valid, depth, 0.0), safe_k)
    rot, trans = safe_t[..., None, None, :3, :3], safe_t[..., None, None, :3, 3]
    points = jnp.einsum("...ij,...j->...i", rot, points) + trans
    if frame == "ee":
        ee = ee_pos.astype(dtype)
        points = points - jnp.where(jnp.isfinite(ee), ee, 0.0)[..., None, None, :]
        valid = valid & jnp.all(jnp.isfinite(ee), axis=-1)[..., None, None]
    valid = jnp.broadcast_to(valid, points.shape[:-1])
    return jnp.where(valid[..., None], points, 0.0), valid


def normalize_pointmap(
    points: jax.Array, valid: jax.Array, *, scale: float = POINTMAP_SCALE_M, clip: float = POINTMAP_CLIP
) -> jax.Array:
    """Maps metric points [..., H, W, 3] to the model's input range: clip(points / scale, -clip, clip).

    With the defaults (1 m, 1) each channel is the coordinate in metres, clipped to +-1 m around the origin of
    the frame (the end effector for frame="ee"), i.e. exactly the [-1, 1] range SigLIP's RGB input uses.
    Invalid pixels are 0 (the "no geometry" value, also the EE position itself).
    """
    check_trailing("points", points, (None, None, 3))
    if scale <= 0 or clip <= 0:
        raise ValueError(f"`scale` and `clip` must be positive, got scale={scale}, clip={clip}.")
    normed = jnp.clip(points / scale, -clip, clip)
    return jnp.where(valid[..., None], normed, 0.0)


def plucker_rays(intrinsics: jax.Array, cam_to_base: jax.Array, height: int, width: int) -> jax.Array:
    """Plücker ray map [..., H, W, 6] in the base frame: unit direction d and moment m = o x d.

    o is the camera centre (cam_to_base translation). Every point p on the pixel's ray satisfies p x d = m.
    """
    check_trailing("intrinsics", intrinsics, (3, 3))
    check_floating("intrinsics", intrinsics)
    check_trailing("cam_to_base", cam_to_base, (4, 4))
    broadcast_batch(("intrinsics", "cam_to_base"), (intrinsics.shape[:-2], cam_to_base.shape[:-2]))
    dtype = jnp.result_type(intrinsics.dtype, jnp.float32)
    ones = jnp.ones((*intrinsics.shape[:-2], height, width), dtype)
    dirs_cam = unproject(ones, intrinsics.astype(dtype))
    rot = cam_to_base[..., None, None, :3, :3].astype(dtype)
    origin = cam_to_base[..., None, None, :3, 3].astype(dtype)
    d = jnp.einsum("...ij,...j->...i", rot, dirs_cam)
    d = d / jnp.linalg.norm(d, axis=-1, keepdims=True)
    m = jnp.cross(jnp.broadcast_to(origin, d.shape), d)
    return jnp.concatenate([d, m], axis=-1)


def sample_point_cloud(
    points: jax.Array, valid: jax.Array, num_points: int, key: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Uniformly samples `num_points` valid pixels of each map, without replacement.

    points [..., H, W, 3], valid [..., H, W] -> (pts [..., N, 3], mask [..., N]). Each leading index draws
    its own subset (top-N of i.i.d. uniform keys over valid pixels). Where fewer than N pixels are valid,
    the extra slots have mask False and points 0.
    """
    check_trailing("points", points, (None, None, 3))
    check_trailing("valid", valid, tuple(points.shape[-3:-1]))
    num_pixels = points.shape[-3] * points.shape[-2]
    if not 0 < num_points <= num_pixels:
        raise ValueError(f"`num_points` must be in [1, H*W = {num_pixels}], got {num_points}.")
    batch = jnp.broadcast_shapes(points.shape[:-3], valid.shape[:-2])
    flat_pts = jnp.broadcast_to(points, (*batch, *points.shape[-3:])).reshape(*batch, num_pixels, 3)
    flat_valid = jnp.broadcast_to(valid, (*batch, *valid.shape[-2:])).reshape(*batch, num_pixels)
    scores = jnp.where(flat_valid, jax.random.uniform(key, flat_valid.shape), -1.0)
    _, idx = jax.lax.top_k(scores, num_points)
    mask = jnp.take_along_axis(flat_valid, idx, axis=-1)
    pts = jnp.take_along_axis(flat_pts, idx[..., None], axis=-2)
    return jnp.where(mask[..., None], pts, 0.0), mask


__all__ = [
    "POINTMAP_CLIP",
    "POINTMAP_SCALE_M",
    "normalize_pointmap",
    "plucker_rays",
    "pointmap",
    "sample_point_cloud",
    "valid_depth",
]
