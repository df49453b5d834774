"""Intrinsics, MuJoCo camera conversion, calibration validation."""

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from pointmap_jax import geometry as geo
from tests.geometry import reference as ref

_CAMERA_XML = """
<mujoco>
  <worldbody>
    <body name="base" pos="0.3 -0.2 0.5" quat="0.9238795 0 0 0.3826834">
      <camera name="cam" pos="-0.5 0.35 1.05" quat="0.5562 0.2994 -0.3768 -0.6775" fovy="60"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_intrinsics_from_fovy_closed_form():
    k = geo.intrinsics_from_fovy(60.0, 128, 128)
    np.testing.assert_allclose(k[0, 0], 110.851, atol=1e-3)  # RoboCasa's 110.85 px at 60 deg, 128 px
    np.testing.assert_allclose(k[:2, 2], [63.5, 63.5])
    k2 = geo.intrinsics_from_fovy(75.0, 96, 160)
    np.testing.assert_allclose(k2[1, 1], 48.0 / np.tan(np.deg2rad(37.5)), rtol=1e-6)
    np.testing.assert_allclose(k2[:2, 2], [79.5, 47.5])
    with pytest.raises(ValueError, match="fovy"):
        geo.intrinsics_from_fovy(0.0, 10, 10)


def test_mujoco_cam_to_base_against_mujoco():
    model = mujoco.MjModel.from_xml_string(_CAMERA_XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    base_id = model.body("base").id
    t = np.asarray(
        geo.mujoco_cam_to_base(
            jnp.asarray(data.cam_xpos[0]),
            jnp.asarray(data.cam_xmat[0]),
            jnp.asarray(data.xpos[base_id]),
            jnp.asarray(data.xmat[base_id]),
        )
    )
    # Relative to the base the camera sits at its MJCF pos, and its MuJoCo axes are the MJCF quat's.
    np.testing.assert_allclose(t[:3, 3], [-0.5, 0.35, 1.05], atol=1e-5)
    r_mj = np.zeros(9)
    mujoco.mju_quat2Mat(
        r_mj,
        np.array([0.5562, 0.2994, -0.3768, -0.6775]) / np.linalg.norm([0.5562, 0.2994, -0.3768, -0.6775]),
    )
    r_mj = r_mj.reshape(3, 3)
    # OpenCV +z (forward) is MuJoCo's -z; OpenCV +y (down) is MuJoCo's -y; +x is shared.
    np.testing.assert_allclose(t[:3, 2], -r_mj[:, 2], atol=1e-5)
    np.testing.assert_allclose(t[:3, 1], -r_mj[:, 1], atol=1e-5)
    np.testing.assert_allclose(t[:3, 0], r_mj[:, 0], atol=1e-5)
    assert abs(np.linalg.det(t[:3, :3]) - 1) < 1e-5
    # flattened xmat [9] is accepted as well
    t9 = geo.mujoco_cam_to_base(
        jnp.asarray(data.cam_xpos[0]),
        jnp.asarray(data.cam_xmat[0].reshape(9)),
        jnp.asarray(data.xpos[base_id]),
        jnp.asarray(data.xmat[base_id].reshape(9)),
    )
    np.testing.assert_allclose(np.asarray(t9), t, atol=1e-7)


def test_validate_calibration_accepts_good_and_names_bad_fields():
    k = ref.intrinsics(100.0, 63.5, 63.5)
    cam = ref.look_at([0, 0, 1], [1, 0, 0.9])
    geo.validate_calibration(k, cam)
    geo.validate_calibration(np.stack([k, k]), np.stack([cam, cam]))
    bad_k = k.copy()
    bad_k[2, 0] = 5.0
    with pytest.raises(ValueError, match="`intrinsics` is not a pinhole"):
        geo.validate_calibration(bad_k, cam)
    with pytest.raises(ValueError, match="`intrinsics` must have positive"):
        geo.validate_calibration(np.diag([-1.0, 1.0, 1.0]), cam)
    with pytest.raises(ValueError, match="`intrinsics` contains NaN"):
        geo.validate_calibration(np.full((3, 3), np.nan), cam)
    scaled = cam.copy()
    scaled[:3, :3] *= 1.01
    with pytest.raises(ValueError, match="`cam_to_base` rotation is not orthonormal"):
        geo.validate_calibration(k, scaled)
    reflected = cam.copy()
    reflected[:3, 1] *= -1
    with pytest.raises(ValueError, match="det"):
        geo.validate_calibration(k, reflected)
    with pytest.raises(ValueError, match=r"`cam_to_base` must have shape"):
        geo.validate_calibration(k, cam[:3])
    tiny = cam.copy()
    tiny[:3, :3] = ref.rot_z(0.1) @ (np.eye(3) + 2e-4)  # within 1e-3 of orthonormal: accepted
    geo.validate_calibration(k, tiny)
