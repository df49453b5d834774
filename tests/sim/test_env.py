"""Every registered task (Playground style): jit reset / step, no NaN, declared shapes, success semantics;
and the observation's calibration against the scene's known geometry."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pointmap_jax import geometry as geo
from pointmap_jax.sim import cameras as rig
from pointmap_jax.sim.env import make_env
from pointmap_jax.sim.kitchen import COUNTER_FRONT_X, COUNTER_TOP_M, DRAWER_OPEN_STROKE_M
from pointmap_jax.sim.renderer import render
from pointmap_jax.sim.tasks import TASKS

SIZE = 48
# the state each task counts as solved (RoboCasa thresholds: openness >= 0.95 / <= 0.05)
SUCCESS_STATE = {"OpenDrawer": 0.97, "CloseDrawer": 0.02}


@pytest.fixture(scope="module")
def env():
    return make_env(sorted(TASKS), camera_jitter="low", image_size=SIZE)


@pytest.fixture(scope="module")
def fns(env):
    return jax.jit(env.reset), jax.jit(env.step), jax.jit(env.observe), jax.jit(env.success)


@pytest.mark.parametrize("task", sorted(TASKS))
def test_task_resets_steps_and_succeeds(env, fns, task):
    reset, step, observe, success = fns
    index = env.tasks.index(task)
    state = reset(jax.random.key(index), index)
    assert int(state.task) == index and not bool(success(state))
    state = step(state, jnp.asarray([0.2, 0.0, -0.1, 0.0, 0.0, 0.1, -1.0]))
    assert np.isfinite(np.asarray(state.data.qpos)).all() and int(state.steps) == 1
    obs = observe(state)
    for cam in rig.CAMERAS:
        assert obs["images"][cam].shape == (SIZE, SIZE, 3) and obs["images"][cam].dtype == jnp.uint8
        assert obs["depth"][cam].shape == (SIZE, SIZE) and obs["cam_to_base"][cam].shape == (4, 4)
        assert obs["intrinsics"][cam].shape == (3, 3)
        geo.validate_calibration(np.asarray(obs["intrinsics"][cam]), np.asarray(obs["cam_to_base"][cam]))
    assert obs["ee_pos"].shape == (3,) and obs["ee_quat"].shape == (4,) and obs["joint_pos"].shape == (7,)
    assert all(np.isfinite(np.asarray(v)).all() for v in jax.tree.leaves(obs))
    solved = state.data.qpos.at[env.handles["drawer_qpos"]].set(SUCCESS_STATE[task] * DRAWER_OPEN_STROKE_M)
    assert bool(success(state.replace(data=state.data.replace(qpos=solved))))
    assert env.instruction(index).endswith("right drawer")


def test_observed_depth_unprojects_onto_the_counter_top(env, fns):
    reset, _, observe, _ = fns
    state = reset(jax.random.key(7), 0)
    obs = observe(state)
    top_in_base = COUNTER_TOP_M - rig.MOUNT_HEIGHT_M
    counter_id = env.mj_model.geom("counter_top").id

    for cam in ("agentview_left", "agentview_right"):
        points, valid = geo.pointmap(obs["depth"][cam], obs["intrinsics"][cam], obs["cam_to_base"][cam], frame="base")
        pos, rot, _ = env._camera_world_poses(state)
        i = rig.CAMERAS.index(cam)
        _, _, ids = render(env.scene, state.data.geom_xpos, state.data.geom_xmat, pos[i], rot[i], rig.FOVY_DEG[cam],
                           SIZE, SIZE)  # fmt: skip
        top = (np.asarray(ids) == counter_id) & np.asarray(valid)
        top &= np.asarray(points)[..., 0] > COUNTER_FRONT_X + 0.005  # the top face, not the slab's front face
        assert top.sum() > 20
        assert np.abs(np.asarray(points)[top][:, 2] - top_in_base).max() < 2e-3


def test_unknown_task_and_jitter_are_named():
    with pytest.raises(ValueError, match="OpenDraw"):
        make_env("OpenDraw")
    with pytest.raises(ValueError, match="camera_jitter"):
        make_env("OpenDrawer", camera_jitter="medium")
