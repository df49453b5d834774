"""The model-side observation: one definition used by training, evaluation and serving.

Images are float32 in [-1, 1], [B, H, W, 3], keyed by the model's image slots (openpi order
`base_0_rgb`, `left_wrist_0_rgb`, `right_wrist_0_rgb`); a missing camera is present with mask False.
Geometry inputs (per slot depth, intrinsics, cam_to_base; ee_pos) are optional and used by geometry-aware
configs; they are raw calibration, never precomputed pointmaps.
"""

import jax
import jax.numpy as jnp
from flax import struct

IMAGE_KEYS = ("base_0_rgb", "left_wrist_0_rgb", "right_wrist_0_rgb")
IMAGE_RESOLUTION = (224, 224)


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
