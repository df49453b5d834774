"""Kitchens that vary (`sim.layouts`, `make_env(layouts=..., spawn_deviation_m=...)`): the varied layouts keep
RoboCasa's fixture order without overlaps; an episode's MJX model is exactly the model its layout compiles to on
its own; the spawn deviation stays in its range; a varied-layout state renders as MuJoCo's own renderer draws the
layout's kitchen when rendered from its stored scene record, which rebuilds exactly its model."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from pointmap_jax.sim import fixtures as fx
from pointmap_jax.sim import kitchen, layouts, make_env, rerender
from pointmap_jax.sim.env import ROBOCASA365_SPAWN_DEVIATION_M
from pointmap_jax.sim.objects import PROXIES
from pointmap_jax.sim.rerender import render_episode, scene_env
from tests.sim.mujoco_reference import depth_and_geom_ids

SIZE = 32
TASKS = ("CloseDrawer", "OpenDrawer", "CloseDoubleDoor")


@pytest.fixture(scope="module")
def env():
    return make_env(TASKS, image_size=SIZE, layouts="seen", spawn_deviation_m=ROBOCASA365_SPAWN_DEVIATION_M)


def _draws(env, keys, tasks):
    """The episodes' initial scene parameters (EnvState without `data`) and qpos [B, nq], through one jitted,
    batched reset. Dropping the reset's kinematics lets XLA compile them away: these tests read the draws, and
    the render test recomputes the poses from qpos."""

    def draw(key, task):
        state = env.reset(key, task)
        return state.replace(data=None), state.data.qpos

    return jax.jit(jax.vmap(draw))(keys, tasks)


@pytest.fixture(scope="module")
def drawn(env):
    """48 episodes, 16 per task: (states without `data`, qpos)."""
    return _draws(env, jax.random.split(jax.random.key(7), 48), jnp.arange(48, dtype=jnp.int32) % len(TASKS))


@pytest.fixture(scope="module")
def states(drawn):
    return drawn[0]


def _episode(states, i):
    return jax.tree.map(lambda x: x[i], states)


def test_layouts_keep_the_fixture_order_without_overlaps():
    every = layouts.varied_layouts()
    assert len(every) == layouts.NUM_LAYOUTS and every == layouts.varied_layouts()  # the same set every time
    assert set(layouts.SEEN_LAYOUTS).isdisjoint(layouts.UNSEEN_LAYOUTS)
    assert len({lay.drawer_width for lay in every}) >= 3 and len({lay.sink_y for lay in every}) >= 3
    for lay in every:
        assert lay.drawer_width in layouts.DRAWER_WIDTHS_M
        assert lay.y_min < lay.drawer_y - lay.drawer_width / 2
        assert lay.drawer_y + lay.drawer_width / 2 + 0.02 < lay.sink_y - fx.SINK_HALF_Y - 0.02  # a module between
        assert lay.sink_y + fx.SINK_HALF_Y < lay.cooktop_y - fx.COOKTOP_HALF_Y
        assert lay.cooktop_y + fx.MICROWAVE["width"] / 2 <= lay.single_cabinet_y - lay.single_cabinet_width / 2
        assert (
            lay.single_cabinet_y + lay.single_cabinet_width / 2 <= lay.double_cabinet_y - lay.double_cabinet_width / 2
        )
        assert lay.double_cabinet_y + lay.double_cabinet_width / 2 < 2.05  # the objects' parking zone stays free
        assert 0.45 <= lay.single_cabinet_width <= 0.55 and 0.8 <= lay.double_cabinet_width <= 1.0
    with pytest.raises(ValueError, match="layouts must be one of"):
        layouts.layout_set("random")
    with pytest.raises(ValueError, match="cannot be combined"):
        make_env("CloseDrawer", layouts="seen", layout=every[0])


def test_an_episodes_model_is_its_layouts_own_model(env, states):
    """Every leaf of `env.model(state)` equals the MJX model compiled from the episode's layout alone, with the arm
    mount moved to the episode's (deviated) placement."""
    drawn = set()
    for i in range(16):
        state = _episode(states, i)
        k = int(state.layout)
        drawn.add(k)
        assert k in layouts.SEEN_LAYOUTS
        own = mujoco.MjModel.from_xml_string(env.layout_specs[k].xml)
        own.body_pos[env.handles.mount_body] = np.asarray(state.mount_pos)
        for a, b in zip(jax.tree.leaves(env.model(state)), jax.tree.leaves(mjx.put_model(own)), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert env.layout_specs[k].layout == layouts.varied_layouts()[k]
    assert len(drawn) >= 4  # the episodes draw from many layouts


def test_spawn_deviation_stays_in_range_around_the_anchor(env, states):
    anchors = env.anchors[np.asarray(states.layout), np.asarray(states.task), np.asarray(states.variant)]
    offset = np.asarray(states.mount_pos) - anchors
    along, towards = ROBOCASA365_SPAWN_DEVIATION_M
    assert np.all(np.abs(offset[:, 1]) <= along + 1e-6) and np.all(np.abs(offset[:, 0]) <= towards + 1e-6)
    assert np.abs(offset[:, 1]).max() > along / 2 and np.abs(offset[:, 0]).max() > towards / 2  # it does vary
    np.testing.assert_array_equal(offset[:, 2], 0.0)
    fixed = make_env("CloseDrawer", image_size=SIZE)
    assert fixed.spawn_deviation_m == (0.0, 0.0) and fixed.layout_set == "fixed" and len(fixed.layout_specs) == 1
    with pytest.raises(ValueError, match="spawn_deviation_m"):
        make_env("CloseDrawer", spawn_deviation_m=(-0.1, 0.0))


def test_spawn_deviation_keeps_the_double_cabinets_hinges_within_the_arms_reach(env, states):
    """Along the counter the deviation is RoboCasa365's, except for the double-door cabinet: both its hinges stay
    within ARM_DOOR_REACH_M of the mount (the expert closes each door from its outer side)."""
    doors = np.asarray(states.task) == TASKS.index("CloseDoubleDoor")
    states = jax.tree.map(lambda x: x[doors], states)
    mount_y = np.asarray(states.mount_pos)[:, 1]
    specs = [env.layout_specs[int(k)].layout for k in np.asarray(states.layout)]
    centre = np.asarray([lay.double_cabinet_y for lay in specs])
    half = np.asarray([lay.double_cabinet_width / 2 for lay in specs])
    far_hinge = np.maximum(np.abs(centre - half - mount_y), np.abs(centre + half - mount_y))
    assert np.all(far_hinge <= kitchen.ARM_DOOR_REACH_M + 1e-5), far_hinge.max()
    # the bound binds: RoboCasa365's full range would take a hinge of these cabinets past the reach
    assert (half + ROBOCASA365_SPAWN_DEVIATION_M[0] > kitchen.ARM_DOOR_REACH_M + 0.05).any()
    along = np.abs(mount_y - centre)
    assert np.all(along <= ROBOCASA365_SPAWN_DEVIATION_M[0] + 1e-6) and along.max() > 0.02  # bounded, still varies
    assert kitchen.KitchenLayout().along_reach("sink") == np.inf  # elsewhere RoboCasa365's range applies


def _from_record(env, episode, qpos, posed: bool):
    """jit: an episode's state rebuilt from its draws and qpos (`state_from_record`), posed from qpos if `posed`,
    and its MJX model. (Op by op, the record's data and the episode's model fields cost hundreds of small
    compiles; unposed, XLA drops the data and keeps the model's fields.)"""

    def rebuild(s, q):
        state = env.state_from_record(s.task, s.variant, s.mount_pos, s.palette, s.camera_poses, q, layout=s.layout)
        state = env.pose_from_qpos(state) if posed else state.replace(data=None)
        return state, env.model(state)

    return jax.jit(rebuild)(episode, qpos)


def test_a_varied_layout_renders_as_mujoco_and_re_renders_from_its_record(env, drawn, monkeypatch):
    monkeypatch.setattr(rerender, "RENDER_BATCH", 2)  # one step to render: a small program compiles sooner
    states, initial_qpos = drawn
    # an OpenDrawer episode: the wrist camera looks down at the drawer, whose width and place the layout sets
    i = next(i for i in range(len(states.task)) if env.tasks[int(states.task[i])] == "OpenDrawer")
    state, episode_model = _from_record(env, _episode(states, i), initial_qpos[i], posed=True)
    model, data = env.to_mujoco(state)
    ref_depth, ref_ids = depth_and_geom_ids(model, data, "panda_wrist", SIZE, SIZE)
    scene = {
        "task": "OpenDrawer", "variant": int(state.variant), "mount_pos": np.asarray(state.mount_pos).tolist(),
        "palette": int(state.palette), "family": "kitchen", "style": env.style, "instances": "A",
        "image_size": SIZE, "layout_set": env.layout_set, "layout": int(state.layout),
    }  # fmt: skip
    qpos = np.asarray(state.data.qpos)[None]
    stored = render_episode(scene_env(scene), scene, qpos, np.zeros((1, env.mj_model.nv), np.float32),
                            np.asarray(state.camera_poses))  # fmt: skip
    depth = stored["wrist"]["depth"][0].astype(np.float32) / 1000.0
    both = (ref_ids >= 0) & (depth > 0)
    assert both.mean() > 0.9
    err = np.abs(depth - ref_depth)[both]
    assert np.median(err) < 2e-3 and (err < 0.01).mean() >= 0.95  # the stored depth is in whole millimetres
    # the record rebuilds the episode's own kitchen: its layout and placement, not the default layout's
    stored_env = scene_env(scene)
    record = state.replace(task=jnp.zeros((), jnp.int32), data=None)  # the scene's parameters, as stored
    _, rebuilt_model = _from_record(stored_env, record, qpos[0], posed=False)
    for a, b in zip(jax.tree.leaves(rebuilt_model), jax.tree.leaves(episode_model), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    _, default = _from_record(make_env("OpenDrawer", image_size=SIZE), record, qpos[0], posed=False)
    assert not np.array_equal(np.asarray(default.geom_pos), np.asarray(episode_model.geom_pos))


OBJECT_TASKS = ("PnPCounterToSink", "PnPStoveToCounter")


def test_spawn_deviation_keeps_the_objects_within_the_arms_reach():
    """Where RoboCasa365's deviation would carry the mount away from the object to grasp or the receptacle to place
    on (PnPCounterToSink's object beside the sink, PnPStoveToCounter's plate beside the cooktop), the mount stops
    where they are ARM_COUNTER_REACH_M away; it stays within the deviation's range, and still varies."""
    env = make_env(OBJECT_TASKS, image_size=SIZE, layouts="seen", spawn_deviation_m=ROBOCASA365_SPAWN_DEVIATION_M)
    keys = jax.random.split(jax.random.key(7), 64)
    states, qpos = _draws(env, keys, jnp.arange(64, dtype=jnp.int32) % len(OBJECT_TASKS))
    qpos, mount = np.asarray(qpos), np.asarray(states.mount_pos)
    h = env.handles

    def xy(i, body):
        adr = h.free_bodies[body].qpos
        return qpos[i, adr : adr + 2]

    farthest = []
    for i, task in enumerate(np.asarray(states.task)):
        proxy = PROXIES[int(np.asarray(h.category_proxy)[int(states.variant[i])])]
        points = [xy(i, f"obj_{proxy}")] + ([xy(i, "plate")] if env.tasks[int(task)] == "PnPStoveToCounter" else [])
        farthest.append(max(np.hypot(*(p - mount[i, :2])) for p in points))
    farthest = np.asarray(farthest)
    assert farthest.max() <= kitchen.ARM_COUNTER_REACH_M + 1e-5, farthest.max()
    assert (np.abs(farthest - kitchen.ARM_COUNTER_REACH_M) < 1e-4).sum() >= 2  # the bound binds in some episodes
    offset = mount - env.anchors[np.asarray(states.layout), np.asarray(states.task), np.asarray(states.variant)]
    along, towards = ROBOCASA365_SPAWN_DEVIATION_M
    assert np.all(np.abs(offset[:, 1]) <= along + 1e-6) and np.all(np.abs(offset[:, 0]) <= towards + 1e-6)
    assert np.abs(offset[:, 1]).max() > along / 2
