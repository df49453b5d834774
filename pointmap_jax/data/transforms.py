"""Action-space transforms shared by training, evaluation and serving.

Kitchen actions are 7-D: delta EE position (metres, scaled), delta EE rotation as axis-angle (scaled), both in
the robot base frame, and the gripper command.
"""

import jax
import jax.numpy as jnp

from pointmap_jax.geometry._checks import check_trailing


def _rotate(actions: jax.Array, rot: jax.Array) -> jax.Array:
    check_trailing("actions", actions, (None,))
    if actions.shape[-1] < 6:
        raise ValueError(f"`actions` needs >= 6 dims (delta position, delta axis-angle), got {actions.shape[-1]}.")
    check_trailing("rot", rot, (3, 3))
    pos = jnp.einsum("...ij,...tj->...ti", rot, actions[..., 0:3])
    ang = jnp.einsum("...ij,...tj->...ti", rot, actions[..., 3:6])
    return jnp.concatenate([pos, ang, actions[..., 6:]], axis=-1)


def actions_to_camera_frame(actions: jax.Array, cam_to_base: jax.Array) -> jax.Array:
    """OC-VLA baseline: express delta actions [B, H, D] in a camera's frame (rotation only, no translation).

    The delta position and the axis-angle vector are both rotated by R^T (base -> camera), R = cam_to_base[:3, :3]
    [B, 4, 4]; remaining dims (gripper, padding) pass through.
    """
    check_trailing("cam_to_base", cam_to_base, (4, 4))
    return _rotate(actions, jnp.swapaxes(cam_to_base[..., :3, :3], -1, -2))


def actions_from_camera_frame(actions: jax.Array, cam_to_base: jax.Array) -> jax.Array:
    """Inverse of `actions_to_camera_frame` (used at inference to return base-frame actions)."""
    check_trailing("cam_to_base", cam_to_base, (4, 4))
    return _rotate(actions, cam_to_base[..., :3, :3])
