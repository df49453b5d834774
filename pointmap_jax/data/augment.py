"""Training-time augmentation on device, inside the jitted step: openpi's RGB recipe with geometry kept
consistent.

openpi (pi0 / pi0.5 training) augments third-person images with a random 95% crop resized back, a rotation in
[-5, 5] degrees and colour jitter (brightness 0.3, contrast 0.4, saturation 0.5); wrist images get only the
colour jitter. Here the crop and rotation are one warp of the image plane that is also applied to the depth
map (nearest neighbour, so holes stay holes and depths are never blended across edges) and folded into the
calibration: the crop into the intrinsics (K' = crop-and-scale of K) and the rotation, a roll of the camera
about its optical axis, into cam_to_base. Z-depth is invariant under that roll, so the augmented (depth, K',
cam_to_base') lifts every valid pixel to the same base-frame point as the original pixel it came from.
Slots whose name contains "wrist" are left geometrically untouched (openpi's rule).
"""

import dataclasses

import jax
import jax.numpy as jnp
from jax.scipy.ndimage import map_coordinates

from pointmap_jax import geometry as geo


@dataclasses.dataclass(frozen=True)
class AugmentConfig:
    crop_scale: float = 0.95  # side of the crop relative to the image
    max_rotation_deg: float = 5.0
    brightness: float = 0.3  # factors drawn from [1 - b, 1 + b]
    contrast: float = 0.4
    saturation: float = 0.5


def _roll(angle: jax.Array) -> jax.Array:
    """Rz(angle) [3, 3]: camera_old_from_camera_new for a camera rolled by `angle` about its optical axis."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    zero, one = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, -s, zero]), jnp.stack([s, c, zero]), jnp.stack([zero, zero, one])])


def warp_camera(key, rgb, depth, intrinsics, cam_to_base, config: AugmentConfig = AugmentConfig()):
    """One camera's random crop + roll. rgb uint8 [H, W, 3], depth [H, W] m (0 = invalid), intrinsics [3, 3],
    cam_to_base [4, 4] -> the same four, warped consistently (pixels that fall outside the source: black, depth 0)."""
    h, w = depth.shape
    k_off_x, k_off_y, k_rot = jax.random.split(key, 3)
    s = config.crop_scale
    off_x = jax.random.uniform(k_off_x, (), minval=0.0, maxval=(1 - s) * w)
    off_y = jax.random.uniform(k_off_y, (), minval=0.0, maxval=(1 - s) * h)
    angle = jnp.deg2rad(jax.random.uniform(k_rot, (), minval=-1.0, maxval=1.0) * config.max_rotation_deg)
    k = intrinsics.astype(jnp.float32)
    # Crop then resize back to H x W: source pixel = s * output pixel + offset, so K' maps the same rays there.
    k_new = jnp.stack([
        jnp.stack([k[0, 0] / s, k[0, 1] / s, (k[0, 2] - off_x) / s]),
        jnp.stack([k[1, 0], k[1, 1] / s, (k[1, 2] - off_y) / s]),
        k[2],
    ])  # fmt: skip
    rot = _roll(angle)
    # Output pixel -> ray of the new camera -> ray of the old camera (same z) -> pixel of the cropped image.
    rays = geo.unproject(jnp.ones((h, w), jnp.float32), k_new) @ rot.T
    uv_crop, _ = geo.project(rays, k_new)
    src_u, src_v = s * uv_crop[..., 0] + off_x, s * uv_crop[..., 1] + off_y
    inside = (src_u > -0.5) & (src_u < w - 0.5) & (src_v > -0.5) & (src_v < h - 0.5)
    coords = [src_v, src_u]
    rgb_f = rgb.astype(jnp.float32)
    rgb_new = jnp.stack([map_coordinates(rgb_f[..., c], coords, order=1, mode="nearest") for c in range(3)], -1)
    rgb_new = jnp.where(inside[..., None], rgb_new, 0.0)
    depth_new = jnp.where(inside, map_coordinates(depth, coords, order=0, mode="nearest"), 0.0)
    pose = jnp.asarray(cam_to_base).at[:3, :3].set(cam_to_base[:3, :3] @ rot)
    return jnp.clip(jnp.round(rgb_new), 0, 255).astype(jnp.uint8), depth_new.astype(depth.dtype), k_new, pose


def color_jitter(key, rgb, config: AugmentConfig = AugmentConfig()):
    """Brightness, contrast and saturation jitter of one uint8 image [H, W, 3] (torchvision semantics)."""
    kb, kc, ks = jax.random.split(key, 3)
    draw = lambda k, r: jax.random.uniform(k, (), minval=1 - r, maxval=1 + r)
    x = rgb.astype(jnp.float32) / 255.0
    x = jnp.clip(x * draw(kb, config.brightness), 0, 1)
    gray = x @ jnp.asarray([0.299, 0.587, 0.114])
    x = jnp.clip((x - gray.mean()) * draw(kc, config.contrast) + gray.mean(), 0, 1)
    gray = (x @ jnp.asarray([0.299, 0.587, 0.114]))[..., None]
    x = jnp.clip((x - gray) * draw(ks, config.saturation) + gray, 0, 1)
    return jnp.round(x * 255).astype(jnp.uint8)


def augment_batch(key: jax.Array, batch: dict, config: AugmentConfig = AugmentConfig()) -> dict:
    """Augments the flat training batch (`image/<slot>` uint8 [B, H, W, 3] and, where present, `depth/<slot>`,
    `intrinsics/<slot>`, `cam_to_base/<slot>`) per example and slot; other keys pass through."""
    out = dict(batch)
    slots = sorted(k.split("/", 1)[1] for k in batch if k.startswith("image/"))
    for i, slot in enumerate(slots):
        images = batch[f"image/{slot}"]
        n = images.shape[0]
        keys = jax.random.split(jax.random.fold_in(key, i), 2 * n).reshape(n, 2)
        if "wrist" not in slot:
            depth = batch.get(f"depth/{slot}")
            has_geometry = depth is not None
            if not has_geometry:
                depth = jnp.zeros(images.shape[:3], jnp.float32)
                k = jnp.broadcast_to(jnp.asarray(geo.intrinsics_from_fovy(60.0, *images.shape[1:3])), (n, 3, 3))
                pose = jnp.broadcast_to(jnp.eye(4), (n, 4, 4))
            else:
                k, pose = batch[f"intrinsics/{slot}"], batch[f"cam_to_base/{slot}"]
            images, depth, k, pose = jax.vmap(lambda kk, r, d, kk2, p: warp_camera(kk, r, d, kk2, p, config))(
                keys[:, 0], images, depth, k, pose
            )
            if has_geometry:
                out[f"depth/{slot}"], out[f"intrinsics/{slot}"], out[f"cam_to_base/{slot}"] = depth, k, pose
        out[f"image/{slot}"] = jax.vmap(lambda kk, r: color_jitter(kk, r, config))(keys[:, 1], images)
    return out
