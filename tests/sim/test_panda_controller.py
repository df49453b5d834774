"""The Panda against Franka's DH kinematics (float64 numpy), and the 20 Hz EE-delta controller in MJX."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from pointmap_jax import geometry as geo
from pointmap_jax.sim import panda
from pointmap_jax.sim.controller import (
    RESET_QPOS,
    ArmIndices,
    ControllerConfig,
    control_step,
    ee_pose_in_base,
    solve_ik,
)


def _dh_fk(q: np.ndarray) -> np.ndarray:
    """Franka's modified DH chain: prod RotX(alpha) TransX(a) RotZ(q) TransZ(d), then flange, hand and TCP."""

    def link(a, d, alpha, theta):
        ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
        return np.array(
            [[ct, -st, 0, a], [st * ca, ct * ca, -sa, -d * sa], [st * sa, ct * sa, ca, d * ca], [0, 0, 0, 1]]
        )

    t = np.eye(4)
    for (a, d, alpha), theta in zip(panda.DH, q, strict=True):
        t = t @ link(a, d, alpha, theta)
    return t @ link(0.0, panda.FLANGE_D + panda.TCP_OFFSET, 0.0, -math.pi / 4)


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_string(panda.panda_scene_xml())


def test_forward_kinematics_match_franka_dh(model):
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    lo, hi = np.array(panda.JOINT_LIMITS).T
    for q in [np.array(panda.HOME_QPOS), *rng.uniform(lo, hi, (5, 7))]:
        data.qpos[:7] = q
        mujoco.mj_kinematics(model, data)
        expect = _dh_fk(q)
        np.testing.assert_allclose(data.site("panda_ee").xpos, expect[:3, 3], atol=1e-6)
        np.testing.assert_allclose(data.site("panda_ee").xmat.reshape(3, 3), expect[:3, :3], atol=1e-6)
    data.qpos[:7] = panda.HOME_QPOS
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.site("panda_ee").xpos, [0.3070, 0.0, 0.4869], atol=1e-4)  # Franka's home TCP
    assert model.jnt_range[0, 1] == pytest.approx(2.8973)  # radians, not degrees


def test_controller_tracks_in_range_deltas_within_5mm(model):
    data = mujoco.MjData(model)
    data.qpos[:7] = data.ctrl[:7] = panda.HOME_QPOS
    mujoco.mj_forward(model, data)
    arm, cfg = ArmIndices.from_model(model), ControllerConfig()
    mx = mjx.put_model(model)
    dx = mjx.put_data(model, data)
    step = jax.jit(lambda d, a: control_step(mx, d, a, arm, cfg))
    actions = [
        [0.4, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0],
        [0.0, -0.5, 0.3, 0.0, 0.0, 0.0, -1.0],
        [-0.3, 0.3, -0.4, 0.0, 0.0, 0.0, 1.0],
        [0.0, 0.0, 0.0, 0.3, 0.0, 0.2, 1.0],
        [0.2, 0.2, 0.0, -0.2, 0.3, 0.0, -1.0],
    ]
    for a in actions:
        a = np.asarray(a, np.float32)
        pos0, rot0 = (np.asarray(x, np.float64) for x in ee_pose_in_base(dx, arm))
        dx = step(dx, jnp.asarray(a))
        pos1, rot1 = (np.asarray(x, np.float64) for x in ee_pose_in_base(dx, arm))
        pos_err = np.linalg.norm(pos1 - (pos0 + cfg.pos_scale * a[:3]))
        rot_target = np.asarray(geo.axis_angle_to_mat(jnp.asarray(cfg.rot_scale * a[3:6]))) @ rot0
        rot_err = np.linalg.norm(np.asarray(geo.mat_to_axis_angle(jnp.asarray(rot_target @ rot1.T, jnp.float32))))
        assert pos_err < 5e-3, (a, pos_err)
        assert rot_err < np.deg2rad(2.0), (a, np.rad2deg(rot_err))
    assert np.isfinite(np.asarray(dx.qpos)).all()


def test_posture_term_untwists_the_redundant_joints_in_place(model):
    """Joints 1 and 3 turned against each other (a twist the 6-D task barely sees) are pulled back towards the
    reset pose by the null-space posture term while the hand holds its pose (MuJoCo's float64 kinematics); without
    the term they stay twisted. (The self-motion through the twisted pose does not pass through the reset pose
    itself: the twist shrinks to about 0.73 of itself in 25 control steps, not to zero.)"""
    arm = ArmIndices.from_model(model)
    twisted = np.asarray(RESET_QPOS) + np.asarray([0.6, 0.0, -0.6, 0.0, 0.0, 0.0, 0.0])
    data = mujoco.MjData(model)
    data.qpos[:7] = twisted
    mujoco.mj_kinematics(model, data)
    target_pos, target_rot = data.site("panda_ee").xpos.copy(), data.site("panda_ee").xmat.reshape(3, 3).copy()
    mx = mjx.put_model(model)

    @jax.jit
    def settle(dx, posture_gain):
        """25 IK solves, each from the kinematics of the last one's joints, in one program (the gain traced)."""
        cfg = dataclasses.replace(ControllerConfig(), posture_gain=posture_gain)

        def step(_, dx):
            dx = mjx.kinematics(mx, dx)
            q = solve_ik(mx, dx, arm, jnp.asarray(target_pos), jnp.asarray(target_rot), cfg)
            return dx.replace(qpos=dx.qpos.at[:7].set(q))

        return jax.lax.fori_loop(0, 25, step, dx).qpos[:7]

    twist = lambda q: np.linalg.norm(q - np.asarray(RESET_QPOS))
    for gain in (ControllerConfig().posture_gain, 0.0):
        q = np.asarray(settle(mjx.put_data(model, data), jnp.float32(gain)), np.float64)
        check = mujoco.MjData(model)
        check.qpos[:7] = q
        mujoco.mj_kinematics(model, check)
        assert np.linalg.norm(check.site("panda_ee").xpos - target_pos) < 2e-3
        rot_err = np.linalg.norm(np.asarray(geo.mat_to_axis_angle(
            jnp.asarray(target_rot @ check.site("panda_ee").xmat.reshape(3, 3).T, jnp.float32))))  # fmt: skip
        assert rot_err < np.deg2rad(1.0)
        if gain:
            assert twist(q) < 0.8 * twist(twisted), (twist(q), twist(twisted))
        else:
            assert twist(q) > 0.95 * twist(twisted), (twist(q), twist(twisted))
