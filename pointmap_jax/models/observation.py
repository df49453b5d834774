"""The model-side observation: one definition used by training, evaluation and serving.

Images are float32 in [-1, 1], [B, H, W, 3], keyed by the model's image slots (openpi order
`base_0_rgb`, `left_wrist_0_rgb`, `right_wrist_0_rgb`); a missing camera is present with mask False.
Geometry inputs (per slot depth, intrinsics, cam_to_base; ee_pos) are optional and used by geometry-aware
configs; they are raw calibration, never precomputed pointmaps.
"""

import dataclasses
from collections.abc import Mapping

import jax
import jax.numpy as jnp
from flax import struct

from pointmap_jax.geometry import Pad, resize_with_pad

IMAGE_KEYS = ("base_0_rgb", "left_wrist_0_rgb", "right_wrist_0_rgb")


@struct.dataclass
class Observation:
    """Batched model inputs. Shapes: images[k] [B, H, W, 3] float32 in [-1, 1]; image_masks[k] [B] bool;
    state [B, S] float32; tokenized_prompt [B, L] int32 and tokenized_prompt_mask [B, L] bool;
    depth[k] [B, H, W] metres; intrinsics[k] [B, 3, 3]; cam_to_base[k] [B, 4, 4]; ee_pos [B, 3] (base frame).
    """

    images: dict[str, jax.Array]
    image_masks: dict[str, jax.Array]
    state: jax.Array
    tokenized_prompt: jax.Array | None = None
    tokenized_prompt_mask: jax.Array | None = None
    depth: dict[str, jax.Array] | None = None
    intrinsics: dict[str, jax.Array] | None = None
    cam_to_base: dict[str, jax.Array] | None = None
    ee_pos: jax.Array | None = None

    @property
    def batch_size(self) -> int:
        return self.state.shape[0]

    @classmethod
    def from_dict(cls, data: dict) -> "Observation":
        """From openpi's flat dict form ('image/<slot>', 'image_mask/<slot>', 'state', 'tokenized_prompt',
        'tokenized_prompt_mask'), or the nested form ('image': {...}). uint8 images are mapped to [-1, 1]."""
        nested: dict = {}
        for key, value in data.items():
            head, _, tail = key.partition("/")
            if tail:
                nested.setdefault(head, {})[tail] = value
            else:
                nested[key] = value
        images = {
            k: (jnp.asarray(v, jnp.float32) / 255.0 * 2.0 - 1.0)
            if jnp.asarray(v).dtype == jnp.uint8
            else jnp.asarray(v)
            for k, v in nested["image"].items()
        }
        masks = {k: jnp.asarray(v, bool) for k, v in nested.get("image_mask", {}).items()}
        return cls(
            images=images,
            image_masks=masks,
            state=jnp.asarray(nested["state"]),
            tokenized_prompt=None if "tokenized_prompt" not in nested else jnp.asarray(nested["tokenized_prompt"]),
            tokenized_prompt_mask=(
                None if "tokenized_prompt_mask" not in nested else jnp.asarray(nested["tokenized_prompt_mask"], bool)
            ),
            depth=nested.get("depth"),
            intrinsics=nested.get("intrinsics"),
            cam_to_base=nested.get("cam_to_base"),
            ee_pos=None if "ee_pos" not in nested else jnp.asarray(nested["ee_pos"]),
        )


def observation_from_cameras(
    cameras: Mapping[str, Mapping[str, jax.Array]],
    slots: Mapping[str, str | None],
    *,
    state: jax.Array,
    tokenized_prompt: jax.Array | None = None,
    tokenized_prompt_mask: jax.Array | None = None,
    ee_pos: jax.Array | None = None,
) -> Observation:
    """Builds an Observation from named cameras, mapping camera names to the model's image slots.

    cameras: {camera name: {"rgb": [B, H, W, 3] uint8 or float in [-1, 1], "depth": [B, H, W] metres,
    "intrinsics": [B, 3, 3], "cam_to_base": [B, 4, 4], optional "mask": [B] bool}}.
    slots: {slot: camera name or None}, e.g. {"base_0_rgb": "agentview_left", "left_wrist_0_rgb": "wrist",
    "right_wrist_0_rgb": "agentview_right"}. A slot whose camera is None or absent gets a black image, zero
    (invalid) depth, identity calibration and mask False; a camera that no slot names is an error.
    """
    named = {name for name in slots.values() if name is not None}
    unknown = sorted(set(cameras) - named)
    if unknown:
        raise ValueError(
            f"Cameras {unknown} are not mapped to any image slot (slots: {dict(slots)}); add them to the config's "
            "camera-to-slot mapping or drop them from the observation."
        )
    if not cameras:
        raise ValueError("observation_from_cameras needs at least one camera.")
    first = next(iter(cameras.values()))
    batch, height, width = first["rgb"].shape[:3]
    images, masks, depth, intrinsics, extrinsics = {}, {}, {}, {}, {}
    for slot, name in slots.items():
        cam = cameras.get(name) if name is not None else None
        if cam is None:
            images[slot] = -jnp.ones((batch, height, width, 3), jnp.float32)
            masks[slot] = jnp.zeros(batch, bool)
            depth[slot] = jnp.zeros((batch, height, width), jnp.float32)
            intrinsics[slot] = jnp.broadcast_to(jnp.eye(3), (batch, 3, 3))
            extrinsics[slot] = jnp.broadcast_to(jnp.eye(4), (batch, 4, 4))
            continue
        rgb = jnp.asarray(cam["rgb"])
        images[slot] = rgb.astype(jnp.float32) / 255.0 * 2.0 - 1.0 if rgb.dtype == jnp.uint8 else rgb
        masks[slot] = jnp.asarray(cam.get("mask", jnp.ones(batch, bool)), bool)
        for out, field in ((depth, "depth"), (intrinsics, "intrinsics"), (extrinsics, "cam_to_base")):
            if field in cam:
                out[slot] = jnp.asarray(cam[field], jnp.float32)
    has_geometry = all(slot in depth for slot in slots)
    return Observation(
        images=images,
        image_masks=masks,
        state=jnp.asarray(state),
        tokenized_prompt=tokenized_prompt,
        tokenized_prompt_mask=tokenized_prompt_mask,
        depth=depth if has_geometry else None,
        intrinsics=intrinsics if has_geometry else None,
        cam_to_base=extrinsics if has_geometry else None,
        ee_pos=ee_pos,
    )


def preprocess_observation(
    obs: Observation,
    image_keys: tuple[str, ...],
    resolution: tuple[int, int] = (224, 224),
    pad: Pad = "centre",
    antialias: bool = True,
) -> Observation:
    """Checks the image slots, resizes images to `resolution` (openpi's resize_with_pad, 224 x 224 for openpi
    models; `pad="top_left", antialias=False` for LeRobot's SmolVLA) and fills masks.

    Unknown image keys are an error (openpi silently drops them); a missing slot must be given with mask False.
    """
    unknown = sorted(set(obs.images) - set(image_keys))
    missing = [k for k in image_keys if k not in obs.images]
    if unknown or missing:
        raise ValueError(
            f"Observation images must have exactly the slots {list(image_keys)}; unknown: {unknown}, "
            f"missing: {missing}. Map camera names to slots in the config; give a missing camera mask False."
        )
    images, masks = {}, {}
    for key in image_keys:
        img = obs.images[key]
        if img.shape[-3:-1] != resolution:
            img = resize_with_pad(img, *resolution, pad, antialias)
        images[key] = img
        masks[key] = obs.image_masks.get(key, jnp.ones(img.shape[0], bool))
    return dataclasses.replace(obs, images=images, image_masks=masks)
