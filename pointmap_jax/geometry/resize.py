"""Aspect-preserving resize + pad of RGB (openpi's behaviour) and of depth with the matching intrinsics.

Both use the same geometry: scale by 1 / ratio with ratio = max(W / w_out, H / h_out), resized size
(int(H / ratio), int(W / ratio)), then padding: centred (`pad="centre"`, openpi; the extra pixel of an odd pad
goes to the bottom/right) or all of it on the top and left (`pad="top_left"`, LeRobot's SmolVLA). Resampling
follows jax.image.resize's half-pixel convention, so under the project's
pixel-centre convention a point at (u, v) moves to (u' = (u + 0.5) * s - 0.5 + pad_left, same for v).
"""

from typing import Literal

import jax
import jax.numpy as jnp

from pointmap_jax.geometry._checks import check_floating, check_trailing

Pad = Literal["centre", "top_left"]


def _resize_geometry(height: int, width: int, out_h: int, out_w: int, pad: Pad) -> tuple[int, int, int, int]:
    """(resized_h, resized_w, pad_top, pad_left)."""
    if pad not in ("centre", "top_left"):
        raise ValueError(f"pad must be 'centre' or 'top_left', got {pad!r}.")
    ratio = max(width / out_w, height / out_h)
    resized_h, resized_w = int(height / ratio), int(width / ratio)
    if pad == "top_left":
        return resized_h, resized_w, out_h - resized_h, out_w - resized_w
    return resized_h, resized_w, (out_h - resized_h) // 2, (out_w - resized_w) // 2


def resize_with_pad(
    images: jax.Array, height: int, width: int, pad: Pad = "centre", antialias: bool = True
) -> jax.Array:
    """Resizes images [..., H, W, C] to [..., height, width, C] keeping the aspect ratio (bilinear), padding.

    Matches openpi's JAX `image_tools.resize_with_pad`: uint8 images are rounded and clipped to [0, 255] and
    padded with 0; float images (in [-1, 1]) are clipped to [-1, 1] and padded with -1. A no-op at the
    target size. `pad="top_left", antialias=False` is LeRobot's `resize_with_pad` (torch's bilinear
    interpolate without antialiasing, zero padding of the [0, 1] image, i.e. -1 here).
    """
    check_trailing("images", images, (None, None, None))
    in_h, in_w, channels = images.shape[-3:]
    if (in_h, in_w) == (height, width):
        return images
    resized_h, resized_w, pad_top, pad_left = _resize_geometry(in_h, in_w, height, width, pad)
    batch = images.shape[:-3]
    resized = jax.image.resize(
        images.astype(jnp.float32), (*batch, resized_h, resized_w, channels), method="bilinear", antialias=antialias
    )
    if images.dtype == jnp.uint8:
        resized = jnp.round(resized).clip(0, 255).astype(jnp.uint8)
        pad_value = 0
    else:
        resized = resized.clip(-1.0, 1.0).astype(images.dtype)
        pad_value = -1.0
    pads = [(0, 0)] * len(batch) + [
        (pad_top, height - resized_h - pad_top),
        (pad_left, width - resized_w - pad_left),
        (0, 0),
    ]
    return jnp.pad(resized, pads, constant_values=pad_value)


def resize_depth_with_pad(
    depth: jax.Array, intrinsics: jax.Array, hw: tuple[int, int], pad: Pad = "centre"
) -> tuple[jax.Array, jax.Array]:
    """Resizes z-depth [..., H, W] like `resize_with_pad` does RGB (same `pad`), and returns the matching K [..., 3, 3].

    Depth is resampled by nearest neighbour (never interpolated across depth edges); padding is 0 (invalid).
    K' = [[fx s, skew s, (cx + 0.5) s - 0.5 + pad_left], [0, fy s, (cy + 0.5) s - 0.5 + pad_top], [0, 0, 1]]
    with s the per-axis scale, so a 3D point projects with K' to where its pixel moved.
    """
    check_trailing("depth", depth, (None, None))
    check_floating("depth", depth)
    check_trailing("intrinsics", intrinsics, (3, 3))
    out_h, out_w = hw
    in_h, in_w = depth.shape[-2:]
    if (in_h, in_w) == (out_h, out_w):
        return depth, intrinsics
    resized_h, resized_w, pad_top, pad_left = _resize_geometry(in_h, in_w, out_h, out_w, pad)
    sy, sx = resized_h / in_h, resized_w / in_w
    # Nearest source pixel of each output pixel centre under the half-pixel convention.
    rows = jnp.clip(jnp.floor((jnp.arange(resized_h) + 0.5) / sy), 0, in_h - 1).astype(jnp.int32)
    cols = jnp.clip(jnp.floor((jnp.arange(resized_w) + 0.5) / sx), 0, in_w - 1).astype(jnp.int32)
    resized = jnp.take(jnp.take(depth, rows, axis=-2), cols, axis=-1)
    pads = [(0, 0)] * (depth.ndim - 2) + [
        (pad_top, out_h - resized_h - pad_top),
        (pad_left, out_w - resized_w - pad_left),
    ]
    new_depth = jnp.pad(resized, pads, constant_values=0.0)
    scale = jnp.array([[sx, sx, sx], [0.0, sy, sy], [0.0, 0.0, 1.0]], intrinsics.dtype)
    offset = jnp.array(
        [[0.0, 0.0, 0.5 * sx - 0.5 + pad_left], [0.0, 0.0, 0.5 * sy - 0.5 + pad_top], [0.0, 0.0, 0.0]],
        intrinsics.dtype,
    )
    return new_depth, intrinsics * scale + offset
