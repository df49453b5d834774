"""The camera rig against RoboCasa's documented geometry and jitter statistics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pointmap_jax import geometry as geo
from pointmap_jax.sim import cameras

COUNTER_ABOVE_MOUNT = 0.92 - cameras.MOUNT_HEIGHT_M


def _optical_axis(name):
    return np.asarray(cameras.opencv_cam_to_base(jnp.asarray(cameras.reference_pose(name))))[:3, 2]


@pytest.mark.parametrize(("name", "side"), [("agentview_left", 1), ("agentview_right", -1)])
def test_reference_poses_match_robocasa_geometry(name, side):
    """RoboCasa spec: pitched 32.5 deg down, yawed 12 deg towards the centreline, the optical axis meets the
    0.92 m counter plane ~0.78 m in front of the mount, the camera ~1.75 m above the floor."""
    axis = _optical_axis(name)
    pitch = np.rad2deg(np.arcsin(-axis[2]))
    yaw = np.rad2deg(np.arctan2(axis[1], axis[0]))
    assert pitch == pytest.approx(32.5, abs=0.6)
    assert -side * yaw == pytest.approx(12.0, abs=1.0)  # turned towards y = 0
    pos = cameras.reference_pose(name)[:3, 3]
    assert pos[2] + cameras.MOUNT_HEIGHT_M == pytest.approx(1.75, abs=1e-6)
    t = (COUNTER_ABOVE_MOUNT - pos[2]) / axis[2]
    hit = pos + t * axis
    assert hit[0] == pytest.approx(0.78, abs=0.05)


def test_jitter_levels_match_robocasa_statistics():
    for level, (pos_std, rot_std) in cameras.JITTER.items():
        poses = cameras.sample_third_person_poses(jax.random.key(1), level, batch=3000)
        for name, pose in poses.items():
            ref = cameras.reference_pose(name)
            d_pos = np.asarray(pose[:, :3, 3]) - ref[:3, 3]
            d_euler = np.asarray(geo.mat_to_euler_xyz(pose[:, :3, :3])) - np.asarray(
                geo.mat_to_euler_xyz(jnp.asarray(ref[:3, :3]))
            )
            if level == "none":
                assert np.abs(d_pos).max() < 1e-6
                continue
            np.testing.assert_allclose(d_pos.std(0), pos_std, rtol=0.08)
            np.testing.assert_allclose(np.rad2deg(d_euler.std(0)), rot_std, rtol=0.08)
    with pytest.raises(ValueError, match="jitter"):
        cameras.sample_third_person_poses(jax.random.key(0), "medium")


def test_unseen_placement_is_outside_the_training_distribution():
    ref, unseen = cameras.reference_pose("agentview_left"), cameras.unseen_pose("agentview_left")
    pos_std, _ = cameras.JITTER["high"]
    assert np.linalg.norm(unseen[:3, 3] - ref[:3, 3]) > 3 * pos_std
    unseen_axis = np.asarray(cameras.opencv_cam_to_base(jnp.asarray(unseen)))[:3, 2]
    angle = np.degrees(np.arccos(np.clip(np.dot(_optical_axis("agentview_left"), unseen_axis), -1, 1)))
    assert angle > 10.0
    np.testing.assert_array_equal(cameras.unseen_pose("agentview_right"), cameras.reference_pose("agentview_right"))
