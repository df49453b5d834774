"""OC-VLA camera-frame actions against a float64 numpy rotation."""

import jax.numpy as jnp
import numpy as np

from pointmap_jax.data.transforms import actions_from_camera_frame, actions_to_camera_frame
from tests.geometry import reference as ref


def test_camera_frame_actions_rotate_only_and_round_trip():
    rng = np.random.default_rng(0)
    cams = np.stack([ref.look_at([-0.5, 0.35, 1.05], [0.3, 0.0, 0.92]), ref.look_at([0.2, -0.4, 1.3], [0.5, 0, 0.9])])
    actions = rng.uniform(-1, 1, (2, 5, 8))
    got = np.asarray(actions_to_camera_frame(jnp.asarray(actions, jnp.float32), jnp.asarray(cams, jnp.float32)))
    for b in range(2):
        rot_t = cams[b, :3, :3].T  # base -> camera; the camera's translation plays no role
        np.testing.assert_allclose(got[b, :, :3], actions[b, :, :3] @ rot_t.T, atol=1e-6)
        np.testing.assert_allclose(got[b, :, 3:6], actions[b, :, 3:6] @ rot_t.T, atol=1e-6)
    np.testing.assert_array_equal(got[..., 6:], actions[..., 6:].astype(np.float32))
    back = actions_from_camera_frame(jnp.asarray(got), jnp.asarray(cams, jnp.float32))
    np.testing.assert_allclose(np.asarray(back), actions, atol=1e-6)
    # a base-frame "forward" step is the camera's view of that direction
    forward = np.zeros((1, 1, 7))
    forward[0, 0, 0] = 1.0
    cam_forward = np.asarray(actions_to_camera_frame(jnp.asarray(forward), jnp.asarray(cams[:1])))[0, 0, :3]
    np.testing.assert_allclose(cams[0, :3, :3] @ cam_forward, [1, 0, 0], atol=1e-6)
