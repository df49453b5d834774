"""`make_env(..., panda="menagerie")`: Menagerie's MJX Panda in the kitchen, rendered as convex hulls of its
visual meshes, driven by the same 20 Hz controller."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from pointmap_jax.sim import make_env
from pointmap_jax.sim.renderer import render
from tests.sim.mujoco_reference import depth_and_geom_ids

SIZE = 32
VIEW = 96


@pytest.fixture(scope="module")
def env(menagerie_root):
    return make_env("OpenDrawer", panda="menagerie", image_size=SIZE)


def _robot_geoms(model: mujoco.MjModel) -> np.ndarray:
    """bool [ngeom]: the geom belongs to the arm (a body under panda_link0)."""
    base = model.body("panda_link0").id
    robot = np.zeros(model.nbody, bool)
    for b in range(model.nbody):
        robot[b] = b == base or (b > 0 and robot[model.body_parentid[b]])
    return robot[model.geom_bodyid]


def test_menagerie_kitchen_uses_menagerie_meshes(env):
    """The arm is Menagerie's: its 56 visual meshes are rendered, the contract's element names resolve, and
    only the fingertip pads take part in contacts."""
    model = env.mj_model
    meshes = dict((name, ids) for name, ids, _ in env.scene.groups)["mesh"]
    assert len(meshes) == int(((model.geom_type == mujoco.mjtGeom.mjGEOM_MESH) & (model.geom_group == 2)).sum())
    assert len(meshes) >= 56 and _robot_geoms(model)[meshes].all()
    assert model.actuator("panda_gripper").ctrlrange.tolist() == [0.0, 0.04]  # Menagerie's finger actuator
    robot = _robot_geoms(model)
    assert not (model.geom_contype[robot] | model.geom_conaffinity[robot]).any()
    pair_geoms = set(model.pair_geom1) | set(model.pair_geom2)
    fingertips = {model.geom("panda_left_fingertip").id, model.geom("panda_right_fingertip").id}
    assert {g for g in pair_geoms if robot[g]} == fingertips


def test_menagerie_silhouette_against_mujoco_renderer(env):
    """A view of the arm from the side against MuJoCo's renderer of the true meshes: the hulls cover every
    arm pixel MuJoCo draws (a hull contains its mesh), overlap it with IoU >= 0.75 (24 planes per mesh), and the
    kitchen around the arm agrees pixel for pixel. Culling the 56 hulls per tile changes no pixel."""
    state = jax.jit(env.reset)(jax.random.key(0))
    model, data = env.to_mujoco(state)
    # Re-aim the wrist camera (a hand-mounted MJCF camera both renderers place) to look at the arm from 1.2 m.
    cam = model.camera("panda_wrist").id
    hand = model.cam_bodyid[cam]
    target = data.xpos[model.body("panda_link4").id]
    eye = data.xpos[model.body("panda_link0").id] + np.array([0.1, 1.1, 0.5])
    z = (eye - target) / np.linalg.norm(eye - target)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    hand_rot = data.xmat[hand].reshape(3, 3)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, (hand_rot.T @ np.stack([x, np.cross(z, x), z], 1)).ravel())
    model.cam_pos[cam], model.cam_quat[cam], model.cam_fovy[cam] = hand_rot.T @ (eye - data.xpos[hand]), quat, 60
    mujoco.mj_forward(model, data)
    _, ref = depth_and_geom_ids(model, data, cam, VIEW, VIEW)
    view = (env.scene, data.geom_xpos, data.geom_xmat, data.cam_xpos[cam], data.cam_xmat[cam].reshape(3, 3), 60.0)
    _, _, ids = render(*view, VIEW, VIEW)
    ids = np.asarray(ids)
    # the hulls culled per pixel tile like the primitives: the same ids as testing every mesh
    np.testing.assert_array_equal(ids, np.asarray(render(*view, VIEW, VIEW, cull=True)[2]))
    robot = _robot_geoms(model)
    ref_arm, arm = (ref >= 0) & robot[np.maximum(ref, 0)], (ids >= 0) & robot[np.maximum(ids, 0)]
    assert ref_arm.sum() > 300  # the arm fills a good part of the view
    assert (ref_arm & arm).sum() / ref_arm.sum() >= 0.99
    assert (ref_arm & arm).sum() / (ref_arm | arm).sum() >= 0.75
    assert (ids == ref)[~(ref_arm | arm)].mean() >= 0.99


def test_menagerie_arm_follows_commands(env):
    """Closed loop through the 20 Hz controller: repeated +x, +y and -z commands move the EE along them, without
    NaN. Menagerie's softer servos (kp 1000, joint damping 40) lag: of a 2.5 cm command the EE moves about
    14 mm per step along x, 12 along y and 5 down (measured), so this checks direction and progress, not the
    primitive Panda's 5 mm one-step tracking."""
    reset, step, observe = jax.jit(env.reset), jax.jit(env.step), jax.jit(env.observe)
    state = reset(jax.random.key(1))
    for axis, sign in ((0, 1.0), (1, 1.0), (2, -1.0)):
        start = np.asarray(observe(state)["ee_pos"])
        action = jnp.zeros(7).at[axis].set(0.5 * sign).at[6].set(-1.0)
        for _ in range(6):
            state = step(state, action)
        moved = np.asarray(observe(state)["ee_pos"]) - start
        assert np.isfinite(np.asarray(state.data.qpos)).all()
        assert sign * moved[axis] > 0.02  # of the 0.15 m commanded over six steps
        assert sign * moved[axis] > 0.7 * np.linalg.norm(moved)  # mostly along the commanded axis
    obs = observe(state)
    assert obs["images"]["wrist"].shape == (SIZE, SIZE, 3) and obs["depth"]["agentview_left"].shape == (SIZE, SIZE)
