"""Every registered task (Playground style): jit reset / step, no NaN, declared shapes, success semantics
against RoboCasa's thresholds; the fixture state machines; the observation's calibration against the scene's
known geometry; per-episode placement and palettes."""

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from pointmap_jax import geometry as geo
from pointmap_jax.sim import cameras as rig
from pointmap_jax.sim import fixtures as fx
from pointmap_jax.sim import make_env, objects
from pointmap_jax.sim.experts import ExpertState, expert_action, position_step
from pointmap_jax.sim.handles import Handles
from pointmap_jax.sim.kitchen import MAX_CONTACT_POINTS, SEEN_PALETTES, UNSEEN_PALETTES
from pointmap_jax.sim.renderer import render
from pointmap_jax.sim.tasks import FLAGS, TASKS, update_flags
from pointmap_jax.sim.tasks import placement as pl
from pointmap_jax.sim.tasks.carry import tilted_lowest
from pointmap_jax.sim.tasks.waypoints import MAX_WAYPOINTS
from tests.sim.mujoco_reference import depth_and_geom_ids, world_camera_view

SIZE = 48
HALF_PI = math.pi / 2
FIXTURE_TASKS = sorted(t for t in TASKS if TASKS[t].family == "kitchen")


def _solved(h: Handles, qpos: jax.Array, flags: jax.Array, variant: int, task: str):
    """A configuration each task counts as solved, written from RoboCasa's thresholds (docs/simulator.md,
    "RoboCasa facts"): doors at 0.95 / 0.02 of pi/2 (sign per hinge side), the drawer at 0.97 / 0.02 of 0.55 x
    depth, the lever at 0.45 / 0 rad, the spout 40 degrees to the requested side, a knob at 1.0 / 0 rad, latched
    flags set."""
    q, f = qpos, flags
    drawer = fx.DRAWER_OPEN_STROKE_M
    doors_single = ((h.single_door.qpos, 1.0), (h.microwave_door.qpos, -1.0))
    match task:
        case "OpenDrawer" | "CloseDrawer":
            q = q.at[h.drawer_qpos].set((0.97 if task == "OpenDrawer" else 0.02) * drawer)
        case "OpenSingleDoor" | "CloseSingleDoor":
            door, sign = doors_single[variant]
            q = q.at[door].set(sign * (0.95 if task.startswith("Open") else 0.02) * HALF_PI)
        case "OpenDoubleDoor" | "CloseDoubleDoor":
            value = (0.95 if task.startswith("Open") else 0.02) * HALF_PI
            q = q.at[h.double_door_r.qpos].set(value).at[h.double_door_l.qpos].set(-value)
        case "TurnOnSinkFaucet" | "TurnOffSinkFaucet":
            q = q.at[h.sink.lever_qpos].set(0.45 if task == "TurnOnSinkFaucet" else 0.0)
        case "TurnSinkSpout":
            q = q.at[h.sink.spout_qpos].set(math.radians(40) * (-1 if variant == 0 else 1))
        case "TurnOnStove" | "TurnOffStove":
            q = q.at[h.knobs[variant].qpos].set(1.0 if task == "TurnOnStove" else 0.0)
        case "TurnOnMicrowave" | "TurnOffMicrowave":
            f = f.at[FLAGS.index("microwave_on")].set(task == "TurnOnMicrowave")
        case _:
            raise AssertionError(f"no solved configuration written for {task}")
    return q, f


@pytest.fixture(scope="module")
def env():
    return make_env(FIXTURE_TASKS, camera_jitter="low", image_size=SIZE)


def _committed(fn):
    """jit(fn), called with every argument committed to the default device. jit compiles once per mix of committed
    arrays (outputs of jitted calls) and uncommitted ones (made here, e.g. an action or camera poses): a step fed an
    expert's action after one fed a literal compiled the 60 s objects-kitchen step twice."""
    jitted, device = jax.jit(fn), jax.devices()[0]
    return lambda *args: jitted(*jax.device_put(args, device))


@pytest.fixture(scope="module")
def fns(env):
    return _committed(env.reset), _committed(env.step), _committed(env.observe), _committed(env.success)


@pytest.mark.parametrize("task", FIXTURE_TASKS)
def test_task_resets_steps_and_succeeds(env, fns, task):
    reset, step, observe, success = fns
    index = env.tasks.index(task)
    state = reset(jax.random.key(index), index)
    assert int(state.task) == index and not bool(success(state))
    state = step(state, jnp.asarray([0.2, 0.0, -0.1, 0.0, 0.0, 0.1, -1.0]))
    assert np.isfinite(np.asarray(state.data.qpos)).all() and int(state.steps) == 1
    assert not bool(success(state))
    obs = observe(state)
    for cam in rig.CAMERAS:
        assert obs["images"][cam].shape == (SIZE, SIZE, 3) and obs["images"][cam].dtype == jnp.uint8
        assert obs["depth"][cam].shape == (SIZE, SIZE) and obs["cam_to_base"][cam].shape == (4, 4)
        assert obs["intrinsics"][cam].shape == (3, 3)
        geo.validate_calibration(np.asarray(obs["intrinsics"][cam]), np.asarray(obs["cam_to_base"][cam]))
    assert obs["ee_pos"].shape == (3,) and obs["ee_quat"].shape == (4,) and obs["joint_pos"].shape == (7,)
    assert all(np.isfinite(np.asarray(v)).all() for v in jax.tree.leaves(obs))
    variant = int(state.variant)
    qpos, flags = _solved(env.handles, state.data.qpos, state.flags, variant, task)
    solved = state.replace(data=state.data.replace(qpos=qpos), flags=flags)
    assert bool(success(solved)), f"{task} (variant {variant}) not solved by its success configuration"
    assert env.instruction(index, variant) in TASKS[task].instructions


def test_the_water_lever_holds_while_the_arm_holds_still(env, fns):
    """The lever is held by friction alone: MJX's friction loss is soft, and a gravity torque on the lever made it
    creep down 0.02 rad/s, so TurnOffSinkFaucet (the lever drawn at 0.40-0.50 rad) solved itself."""
    reset, step, _, success = fns
    index = env.tasks.index("TurnOffSinkFaucet")
    state = reset(jax.random.key(3), index)
    lever = env.handles.sink.lever_qpos
    start = float(state.data.qpos[lever])
    hold = jnp.asarray([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])
    for _ in range(20):  # one second
        state = step(state, hold)
        assert not bool(success(state))
    assert abs(float(state.data.qpos[lever]) - start) < 1e-3


def test_reset_places_the_robot_at_the_task_fixture(env, fns):
    """The arm mount stands 0.20 m in front of the counter, aligned with the task's fixture (drawer: beside); the
    reset's body, geom, site and camera poses are MuJoCo's forward kinematics of its qpos."""
    reset = fns[0]
    layout = env.spec.layout
    for task, fixture_y in (("TurnOnSinkFaucet", layout.sink_y), ("TurnOnMicrowave", layout.cooktop_y),
                            ("OpenDoubleDoor", layout.double_cabinet_y)):  # fmt: skip
        state = reset(jax.random.key(3), env.tasks.index(task))
        base = np.asarray(state.data.xpos[env.arm.base_body])
        np.testing.assert_allclose(base, [-0.20, fixture_y, rig.MOUNT_HEIGHT_M], atol=1e-5)
    state = reset(jax.random.key(3), env.tasks.index("OpenDrawer"))
    base = np.asarray(state.data.xpos[env.arm.base_body])
    assert base[1] - layout.drawer_y == pytest.approx(layout.drawer_width / 2 + 0.30, abs=1e-5)
    _, data = env.to_mujoco(state)  # MuJoCo's mj_forward of the episode's model and qpos
    for field in ("xpos", "xmat", "geom_xpos", "geom_xmat", "site_xpos", "cam_xpos", "cam_xmat"):
        want = getattr(data, field)
        np.testing.assert_allclose(np.asarray(getattr(state.data, field)).reshape(want.shape), want, atol=1e-5)


def test_microwave_and_coffee_state_machines(env, fns):
    """A fingertip on the start button turns the microwave on, on the stop button off; an open door forces off;
    the coffee machine latches on."""
    h = env.handles
    state = fns[0](jax.random.key(0), env.tasks.index("TurnOnMicrowave"))
    data = state.data

    def finger_at(geom):
        pos = data.geom_xpos.at[jnp.asarray(h.fingertips)].set(data.geom_xpos[geom])
        return data.replace(geom_xpos=pos)

    off = jnp.zeros(len(FLAGS), bool)
    on = update_flags(h, finger_at(h.buttons.microwave_start), off)
    assert bool(on[FLAGS.index("microwave_on")]) and not bool(on[FLAGS.index("coffee_on")])
    assert not bool(update_flags(h, data, off)[FLAGS.index("microwave_on")])  # nobody touches: stays off
    assert bool(update_flags(h, data, on)[FLAGS.index("microwave_on")])  # stays on
    assert not bool(update_flags(h, finger_at(h.buttons.microwave_stop), on)[FLAGS.index("microwave_on")])
    opened = data.replace(qpos=data.qpos.at[h.microwave_door.qpos].set(-0.3))
    assert not bool(update_flags(h, opened, on)[FLAGS.index("microwave_on")])
    coffee = update_flags(h, finger_at(h.buttons.coffee_start), off)  # the button exists in both kitchens
    assert bool(coffee[FLAGS.index("coffee_on")]) and bool(update_flags(h, data, coffee)[FLAGS.index("coffee_on")])


def test_observed_depth_unprojects_onto_the_counter_top(env, fns):
    reset, _, observe, _ = fns
    state = reset(jax.random.key(7), env.tasks.index("TurnOnSinkFaucet"))
    obs = observe(state)
    top_in_base = fx.COUNTER_TOP_M - rig.MOUNT_HEIGHT_M
    counter_ids = [env.mj_model.geom(g).id for g in ("counter_left", "counter_right", "counter_sink_front")]
    cams = ("agentview_left", "agentview_right")

    @jax.jit  # one program: op by op, the poses, pointmaps and renders cost hundreds of small compiles
    def views(state, obs):
        pos, rot, _ = env.camera_world_poses(state)
        out = {}
        for cam in cams:
            points, valid = geo.pointmap(obs["depth"][cam], obs["intrinsics"][cam], obs["cam_to_base"][cam],
                                         frame="base")  # fmt: skip
            i = rig.CAMERAS.index(cam)
            ids = render(env.scene, state.data.geom_xpos, state.data.geom_xmat, pos[i], rot[i], rig.FOVY_DEG[cam],
                         SIZE, SIZE)[2]  # fmt: skip
            out[cam] = points, valid, ids
        return out

    for points, valid, ids in views(state, obs).values():
        top = np.isin(np.asarray(ids), counter_ids) & np.asarray(valid)
        # the top face only: not the slab's front face (world x = 0) or its sides at the sink cut-out
        world = np.asarray(points) + np.asarray(state.mount_pos)  # the base frame is the mount's, unrotated
        top &= (world[..., 0] > 0.005) & (np.abs(world[..., 1] - env.spec.layout.sink_y) > fx.SINK_HALF_Y + 0.025)
        assert top.sum() > 20
        assert np.abs(np.asarray(points)[top][:, 2] - top_in_base).max() < 2e-3


def _palettes(env, keys):
    """The palettes `env.reset` draws for `keys`: jitted with only the palette kept, so XLA drops the physics
    (an un-jitted vmap of reset runs MJX's forward op by op: thousands of small compiles)."""
    return np.asarray(jax.jit(jax.vmap(lambda k: env.reset(k).palette))(keys))


def test_palettes_follow_the_style_and_match_mujoco_colours(env, fns):
    env_unseen = make_env("TurnOnSinkFaucet", style="unseen", image_size=SIZE)
    assert len(TASKS) == 24 and len(FIXTURE_TASKS) + len(OBJECT_TASKS) == 24
    keys = jax.random.split(jax.random.key(0), 16)
    assert set(_palettes(env_unseen, keys)) <= set(UNSEEN_PALETTES)
    env_seen, reset = env, fns[0]
    seen = _palettes(env_seen, keys)
    assert set(seen) <= set(SEEN_PALETTES) and len(set(seen)) > 1
    one = reset(keys[0], 0)  # the palette comes from the key alone; (key, task) is the program other tests compiled
    assert int(one.palette) == seen[0]
    model, data = env_seen.to_mujoco(one)
    counter = model.geom("counter_left").id
    np.testing.assert_allclose(model.geom_rgba[counter], env_seen.palettes[int(one.palette), counter])
    np.testing.assert_allclose(data.xpos[model.body("robot_mount").id], np.asarray(one.mount_pos), atol=1e-6)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "robot_mount") == env_seen.handles.mount_body


def test_unknown_task_jitter_and_style_are_named():
    with pytest.raises(ValueError, match="OpenDraw"):
        make_env("OpenDraw")
    with pytest.raises(ValueError, match="camera_jitter"):
        make_env("OpenDrawer", camera_jitter="medium")
    with pytest.raises(ValueError, match="style"):
        make_env("OpenDrawer", style="new")


def test_handles_are_the_models_ids_by_name(objects_env):
    """The typed handles against MuJoCo's own name lookup, and a table's unknown name named with what it holds."""
    h, m = objects_env.handles, objects_env.mj_model
    joint = lambda name: int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)])
    site = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
    assert h.drawer_qpos == joint("drawer_slide") and h.drawer_handle == site("drawer_handle_site")
    assert (h.double_door_l.qpos, h.double_door_l.sign) == (joint("double_cabinet_door_l_hinge"), -1.0)
    assert [k.qpos for k in h.knobs] == [joint(f"knob_{loc}_joint") for loc in fx.KNOBS]
    assert [k.burner_place for k in h.knobs] == [site(f"burner_{loc}_place") for loc in fx.KNOBS]
    assert h.buttons.coffee_start == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "coffee_start_button")
    assert h.free_bodies["mug"].body == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "mug")
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    np.testing.assert_allclose(h.site_rest[h.coffee_receptacle], data.site_xpos[site("coffee_receptacle")], atol=1e-6)
    with pytest.raises(KeyError, match=r"no support geom 'counter_middle' in this kitchen; it has .*'counter_left'"):
        h.supports["counter_middle"]


# -- the objects kitchen: pick-and-place and mug tasks ----------------------------------------------------------
OBJECT_TASKS = sorted(t for t in TASKS if TASKS[t].family == "kitchen_objects")


@pytest.fixture(scope="module")
def objects_env():
    return make_env(OBJECT_TASKS, image_size=SIZE)


@pytest.fixture(scope="module")
def objects_fns(objects_env):
    env = objects_env
    return (_committed(env.reset), _committed(env.step), _committed(env.success),
            _committed(lambda s, q: with_qpos(env, s, q)))  # fmt: skip


def with_qpos(env, state, qpos):
    """state posed at qpos (the success checks read world poses only: kinematics, ~half of mjx.forward's compile)."""
    return env.pose_from_qpos(state.replace(data=state.data.replace(qpos=qpos)))


def _free_pos(env, qpos, body, pos):
    adr = env.handles.free_bodies[body].qpos
    return (
        qpos.at[adr : adr + 3].set(jnp.asarray(pos, jnp.float32)).at[adr + 3 : adr + 7].set(jnp.asarray([1.0, 0, 0, 0]))
    )


def _object_solved(env, state, task):
    """World positions that satisfy each task, from RoboCasa's definitions: inside the cabinet / basin, resting
    on the counter, on the plate or in the pan; the mug at the dispenser's receptacle site."""
    h, q = env.handles, state.data.qpos
    variant = int(state.variant)
    proxy = objects.PROXIES[int(h.category_proxy[variant])]
    size = h.category_sizes[variant]
    rest = size[2] if proxy == "box" else size[0]
    target = f"obj_{proxy}"
    layout = env.spec.layout
    body = {b: np.asarray(state.data.xpos[fb.body]) for b, fb in h.free_bodies.items()}
    plate_top = body["plate"][2] + 0.006
    match task:
        case "PnPCounterToCabinet":
            q = _free_pos(env, q, target, (0.45, layout.single_cabinet_y, fx.UPPER_BOTTOM_M + 0.02 + rest + 0.001))
        case "PnPCabinetToCounter":
            q = _free_pos(env, q, target, (0.35, layout.single_cabinet_y + 0.1, fx.COUNTER_TOP_M + rest + 0.001))
        case "PnPCounterToSink":
            q = _free_pos(env, q, target, (0.30, layout.sink_y, fx.SINK_BOTTOM_Z + rest + 0.001))
        case "PnPSinkToCounter" | "PnPCounterToMicrowave" | "PnPMicrowaveToCounter" | "PnPStoveToCounter":
            q = _free_pos(env, q, target, (body["plate"][0] + 0.01, body["plate"][1], plate_top + rest + 0.001))
        case "PnPCounterToStove":
            q = _free_pos(
                env, q, target, (body["pan"][0], body["pan"][1] - 0.02, body["pan"][2] + 0.005 + rest + 0.001)
            )
        case "CoffeeSetupMug":
            site = h.site_rest[h.coffee_receptacle]
            q = _free_pos(env, q, "mug", (site[0] + 0.01, site[1], site[2] + 0.005))
        case "CoffeeServeMug":
            q = _free_pos(env, q, "mug", (0.25, layout.coffee_y + 0.3, fx.COUNTER_TOP_M + 0.0045))
        case "CoffeePressButton":
            return state.replace(flags=state.flags.at[FLAGS.index("coffee_on")].set(True)), q
        case _:
            raise AssertionError(f"no solved configuration written for {task}")
    return state, q


@pytest.mark.parametrize("task", OBJECT_TASKS)
def test_object_task_resets_settles_and_succeeds(objects_env, objects_fns, task):
    env = objects_env
    reset, step, success, forward = objects_fns
    index = env.tasks.index(task)
    state = reset(jax.random.key(index), index)
    assert not bool(success(state))
    before = np.asarray(state.data.xpos)
    for _ in range(3):
        state = step(state, jnp.zeros(7).at[6].set(-1.0))
    assert np.isfinite(np.asarray(state.data.qpos)).all() and not bool(success(state))
    for name, body in env.handles.free_bodies.items():  # objects rest where the task put them
        i = body.body
        assert np.linalg.norm(np.asarray(state.data.xpos[i]) - before[i]) < 0.01, f"{task}: {name} moved"
    solved, qpos = _object_solved(env, state, task)
    solved = forward(solved, qpos)
    assert bool(success(solved)), f"{task} (variant {int(state.variant)}) not solved by its success configuration"
    instruction = env.instruction(index, int(state.variant))
    if task.startswith("PnP"):
        assert objects.CATEGORIES[int(state.variant)].name in instruction


@pytest.mark.parametrize("task", ["OpenDrawer", "TurnOnStove"])
def test_kitchen_render_matches_mujoco_renderer(env, fns, task):
    """The observation of a kitchen state against MuJoCo's OpenGL renderer (EGL) of the same state
    (`env.to_mujoco`): the wrist camera, an MJCF camera both renderers place from the model, looking at the
    task's fixture."""
    reset, _, observe, _ = fns
    state = reset(jax.random.key(3), env.tasks.index(task))
    obs = observe(state)
    ref_depth, ref_ids = depth_and_geom_ids(*env.to_mujoco(state), "panda_wrist", SIZE, SIZE)
    ids = np.asarray(_wrist_geom_ids(env)(state))
    assert (ids == ref_ids).mean() >= 0.98 and len(np.unique(ids[ids >= 0])) >= 3
    depth = np.asarray(obs["depth"]["wrist"])
    both = (ids >= 0) & (ref_ids >= 0) & (ids == ref_ids)
    err = np.abs(depth - ref_depth)[both]
    assert np.median(err) < 1e-3 and (err < 0.01).mean() >= 0.98


@functools.lru_cache
def _wrist_geom_ids(env):
    """jit: the geom ids [SIZE, SIZE] the wrist camera sees in a state. (Run op by op, the camera poses and the
    episode's model fields cost hundreds of small compiles.)"""

    def ids(state):
        pos, rot, _ = env.camera_world_poses(env.pose_from_qpos(state))
        return render(env.scene, state.data.geom_xpos, state.data.geom_xmat, pos[2], rot[2], rig.FOVY_DEG["wrist"],
                      SIZE, SIZE, rgba=env.episode_rgba(state), geom_size=env.model(state).geom_size)[2]  # fmt: skip

    return jax.jit(ids)


@pytest.mark.parametrize("pose", ["high_jitter", "unseen"])
def test_third_person_render_is_culled_exactly_and_matches_mujoco(env, fns, pose):
    """agentview_left at a `high`-jitter draw and at the held-out `unseen` placement: the ray caster, which
    culls geoms per pixel tile, draws the same image as testing every ray against every geom (same geom ids,
    depth to 0.1 mm), and both match MuJoCo's OpenGL renderer from that camera."""
    reset = fns[0]
    state = reset(jax.random.key(5), env.tasks.index("OpenSingleDoor"))
    if pose == "unseen":
        mount_from_cam = np.asarray(rig.unseen_pose("agentview_left"), np.float64)
    else:
        mount_from_cam = np.asarray(rig.sample_third_person_poses(jax.random.key(7), "high")["agentview_left"])
    fovy = rig.FOVY_DEG["agentview_left"]
    _, data = env.to_mujoco(state)
    base = np.eye(4)
    base[:3, :3], base[:3, 3] = data.xmat[env.arm.base_body].reshape(3, 3), data.xpos[env.arm.base_body]
    world_from_cam = base @ mount_from_cam
    cam_pos, cam_rot = world_from_cam[:3, 3], world_from_cam[:3, :3]
    ref_depth, ref_ids = world_camera_view(env, state, cam_pos, cam_rot, fovy, SIZE)
    draw = jax.jit(render, static_argnums=(0, 6, 7), static_argnames="cull")
    args = (env.scene, data.geom_xpos, data.geom_xmat, cam_pos, cam_rot, fovy, SIZE, SIZE)
    _, depth, ids = (np.asarray(x) for x in draw(*args, geom_size=env.model(state).geom_size, cull=True))
    _, every_depth, every_ids = (np.asarray(x) for x in draw(*args, geom_size=env.model(state).geom_size, cull=False))
    np.testing.assert_array_equal(ids, every_ids)
    np.testing.assert_allclose(depth, every_depth, atol=1e-4)
    assert (ids == ref_ids).mean() >= 0.98 and len(np.unique(ids[ids >= 0])) >= 5
    both = (ids >= 0) & (ids == ref_ids)
    err = np.abs(depth - ref_depth)[both]
    assert np.median(err) < 1e-3 and (err < 0.01).mean() >= 0.98


@pytest.mark.parametrize("family", ["kitchen", "kitchen_objects"])
def test_every_expert_fits_the_waypoint_width(family, request):
    """Every task's expert, traced (not compiled) on its family's kitchen, fits MAX_WAYPOINTS: a longer list
    raises only when that task's kitchen first runs its expert (OpenDoubleDoor's 32 waypoints once did, in the
    evaluation of the fixture kitchen, which no other test runs)."""
    env = request.getfixturevalue("env" if family == "kitchen" else "objects_env")
    # The task index is traced, so the experts' switch traces every task's branch (and its length check).
    state = jax.eval_shape(lambda k, i: env.reset(k, i), jax.random.key(0), jnp.int32(0))
    action, nxt = jax.eval_shape(lambda s: expert_action(env, s, ExpertState.init()), state)
    assert action.shape == (7,) and nxt.frozen.pos.shape == (MAX_WAYPOINTS, 3)


def test_position_step_keeps_its_direction():
    """The expert's position action against float64: parallel to the error, the largest axis at the speed when
    the error is larger than one step, the error itself (over the action scale) when it is smaller; per-axis
    clipping would turn the first case off the line."""
    rng = np.random.default_rng(0)
    scale = 0.05
    for error, speed in [(rng.normal(0, 0.1, 3), 0.25) for _ in range(20)] + [(np.array([0.3, -0.02, 0.0]), 0.4)]:
        got = np.asarray(position_step(jnp.asarray(error, jnp.float32), scale, jnp.float32(speed)), np.float64)
        wanted = error / scale * min(1.0, speed / np.abs(error / scale).max())
        np.testing.assert_allclose(got, wanted, rtol=1e-5, atol=1e-7)
        assert np.linalg.norm(np.cross(got, error)) < 1e-5 * np.linalg.norm(got) * np.linalg.norm(error)
    small = np.array([0.001, -0.002, 0.0005])
    np.testing.assert_allclose(np.asarray(position_step(jnp.asarray(small), scale, 0.25)), small / scale, rtol=1e-6)


def test_tilted_lowest_point_matches_the_rotated_object(objects_env):
    """`tilted_lowest` (the clearance of an object carried into an enclosure) against the object itself in float64:
    a box's corners, a capsule's segment ends (less its radius) and a sphere, held with the long axis along the
    hand's x and turned with the hand about the closing axis (world y) by pitch x 90 deg; the lowest point's
    depth below the centre."""
    h = objects_env.handles
    for variant, category in enumerate(objects.CATEGORIES):
        size = np.asarray(h.category_sizes[variant], np.float64)
        if category.proxy == "box":
            points, radius = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * size, 0.0
        elif category.proxy == "capsule":
            points, radius = np.array([[-size[1], 0.0, 0.0], [size[1], 0.0, 0.0]]), size[0]
        else:
            points, radius = np.zeros((1, 3)), size[0]
        for pitch in (0.0, 0.5, 1.0):
            angle = 0.5 * math.pi * pitch
            about_y = np.array(
                [[math.cos(angle), 0, math.sin(angle)], [0, 1, 0], [-math.sin(angle), 0, math.cos(angle)]]
            )
            expected = -((points @ about_y.T)[:, 2].min() - radius)
            got = float(tilted_lowest(h, variant, pitch))
            assert got == pytest.approx(expected, abs=1e-6), f"{category.name} at pitch {pitch}"


@pytest.fixture(scope="module")
def lifted(objects_env, objects_fns):
    """Per proxy kind (tofu: box, orange: sphere, carrot: capsule), the first PnPCounterToSink episode of that
    category run with its expert to the end of the lift: (state, object start position, finger opening when
    the grasp closed)."""
    env = objects_env
    reset, step, _, _ = objects_fns
    h = env.handles
    index = env.tasks.index("PnPCounterToSink")
    act = jax.jit(lambda s, e: expert_action(env, s, e))
    states = (reset(jax.random.key(seed), index) for seed in range(1000))
    by_category = {}
    for state in states:  # the first episode of each wanted category (the init samples it from the key)
        name = objects.CATEGORIES[int(state.variant)].name
        if name in ("tofu", "orange", "carrot"):
            by_category.setdefault(name, state)
        if len(by_category) == 3:
            break
    out = {}
    for category, state in by_category.items():
        expert = ExpertState.init()
        start = np.asarray(_target(env, state))
        finger_at_close = None
        for _ in range(90):
            action, expert = act(state, expert)
            state = step(state, action)
            if int(expert.phase) == 3 and finger_at_close is None:  # the grasp closed, the lift begins
                finger_at_close = float(state.data.qpos[h.finger_qpos])
            if int(expert.phase) >= 4:
                break
        out[category] = (state, start, finger_at_close)
    return out


def test_expert_grasp_lifts_each_proxy_kind(objects_env, lifted):
    """The top-down grasp of the pick-and-place experts holds a box, a sphere and a capsule: closed on the object
    at rest, the fingers stop at its width (no deep pad penetration), and after the lift the object has risen
    with the hand and still sits between the pads. Guards the grasp physics: stiff pad contacts, the gripper's
    squeeze force and the controller's smooth joint-target ramp (a step change jerked objects out)."""
    env = objects_env
    h = env.handles
    for category, (state, start, finger_at_close) in lifted.items():
        variant = int(state.variant)
        size = h.category_sizes[variant]  # this env's instance split
        width = size[1] if objects.CATEGORIES[variant].proxy == "box" else size[0]
        assert finger_at_close == pytest.approx(width, abs=0.002), f"{category}: pads closed to {finger_at_close}"
        obj, ee = np.asarray(_target(env, state)), np.asarray(state.data.site_xpos[h.ee_site])
        assert obj[2] - start[2] > 0.08, f"{category} was not lifted ({start} -> {obj})"
        assert np.linalg.norm(obj - ee) < 0.025, f"{category} is not between the pads ({obj} vs TCP {ee})"


def test_the_contact_limit_keeps_every_penetrating_contact(objects_env, lifted):
    """The objects kitchen keeps only its MAX_CONTACT_POINTS most penetrating contacts per condim group; with an
    object held in the pads and the others resting on their supports (the most contacts the experts make), the
    kept set holds every penetrating contact that the model without the limit finds, with room to spare."""
    env = objects_env
    xml = env.spec.xml.replace('name="max_contact_points"', 'name="no_contact_limit"')
    model = mujoco.MjModel.from_xml_string(xml)
    envs = {"limited": env, "unlimited": dataclasses.replace(env, mj_model=model, mjx_model=mjx.put_model(model))}

    def contacts(name, state):
        model = envs[name].model(state)  # this episode's mount and object size
        data = mjx.make_data(model).replace(qpos=state.data.qpos)
        contact = mjx.collision(model, mjx.kinematics(model, data))._impl.contact
        return contact.dist, contact.geom

    collide = {name: jax.jit(functools.partial(contacts, name)) for name in envs}
    for category, (state, _, _) in lifted.items():
        assert int(env.contact_headroom(state)) >= MAX_CONTACT_POINTS[True] // 2, f"{category}: near the limit"
        found = {}
        for name, fn in collide.items():
            dist, geom = (np.asarray(x) for x in fn(state))
            found[name] = sorted((tuple(g), round(float(d), 7)) for d, g in zip(dist, geom, strict=True) if d < 0)
        assert found["unlimited"], f"{category}: no contact penetrates"
        assert found["limited"] == found["unlimited"], category


def test_a_dropped_object_lands_on_the_floor(objects_env, objects_fns):
    """Objects touch only their supports, and the floor: one that leaves them (knocked off, or squeezed through
    a counter slab by the fingers, as CPU traces showed) must come to rest on the floor, not fall forever."""
    env = objects_env
    reset, step, _, _ = objects_fns
    state = reset(jax.random.key(0), env.tasks.index("PnPCounterToCabinet"))
    variant = int(state.variant)
    proxy = objects.PROXIES[int(env.handles.category_proxy[variant])]
    size = env.handles.category_sizes[variant]
    rest = size[2] if proxy == "box" else size[0]
    qpos = _free_pos(env, state.data.qpos, f"obj_{proxy}", (0.30, env.spec.layout.sink_y - 0.5, 0.30))
    state = state.replace(data=state.data.replace(qpos=qpos))
    hold = jnp.asarray([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])
    for _ in range(20):  # one second: 0.3 m of free fall takes 0.25 s
        state = step(state, hold)
    z = float(_target(env, state)[2])
    assert rest - 0.005 < z < rest + 0.02, f"{proxy} at z {z:.3f}, resting height {rest:.3f}"


@pytest.mark.parametrize("proxy", ["sphere", "capsule"])
def test_a_rolled_object_on_the_plate_still_counts(objects_env, objects_fns, proxy):
    """A sphere or a capsule lying on the plate is on it however it has rolled: its rotated bounding box (a
    sphere's up to sqrt(3) r below its lowest point, a capsule's up to sqrt(2) r when rolled about its own axis)
    must not make the "in receptacle" check fail; the same capsule tilted up on end is not lying on the plate."""
    env = objects_env
    reset, _, success, forward = objects_fns
    index = env.tasks.index("PnPStoveToCounter")
    state = next(
        s
        for s in (reset(jax.random.key(seed), index) for seed in range(200))
        if objects.CATEGORIES[int(s.variant)].proxy == proxy
    )
    radius, half_length = (float(x) for x in env.handles.category_sizes[int(state.variant)][:2])
    plate = np.asarray(state.data.xpos[env.handles.free_bodies["plate"].body])
    qpos = _free_pos(env, state.data.qpos, f"obj_{proxy}", (plate[0], plate[1], plate[2] + 0.006 + radius + 0.001))
    adr = env.handles.free_bodies[f"obj_{proxy}"].qpos

    def posed(angle, axis):
        axis = np.asarray(axis) / np.linalg.norm(axis)
        quat = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
        return forward(state, qpos.at[adr + 3 : adr + 7].set(jnp.asarray(quat, jnp.float32)))

    # a sphere: upright, then rolled 46 degrees about an oblique axis; a capsule (its geom lies along the body's x)
    # lying along world x, then rolled 45 degrees about that axis
    lying = {
        "sphere": [posed(0.0, [1, 0, 0]), posed(0.8, [1, 1, 0])],
        "capsule": [posed(0.0, [1, 0, 0]), posed(np.pi / 4, [1, 0, 0])],
    }
    for i, solved in enumerate(lying[proxy]):
        assert bool(success(solved)), f"{proxy} pose {i} on the plate not counted"
    if proxy == "capsule":  # on end at the same centre height, its lowest point half_length into the plate: not lying
        assert half_length > 2 * 0.005 and not bool(success(posed(np.pi / 2, [0, 1, 0])))


def _target(env, state):
    return pl.target_pos(env.handles, state.data, state.variant)


def test_depth_beyond_sensor_range_is_invalid(env, fns):
    """A third-person camera looking level along the counter run sees the infinite floor plane far beyond a depth
    sensor's range: those pixels keep their colour but get depth 0 (invalid), never a value past MAX_DEPTH_M (the
    uint16-millimetre dataset could not store the 187 km a wrist camera once saw)."""
    reset, _, observe, _ = fns
    state = reset(jax.random.key(0), env.tasks.index("OpenDrawer"))
    # mount_from_camera (MuJoCo axes): 1.2 m up, looking along +y (the run) and 1 degree down, beside the counter
    tilt = np.deg2rad(1.0)
    look = np.array([0.0, np.cos(tilt), -np.sin(tilt)])
    up = np.array([0.0, np.sin(tilt), np.cos(tilt)])
    pose = np.eye(4)
    pose[:3, :3] = np.stack([np.cross(up, -look), up, -look], axis=1)
    pose[:3, 3] = (-0.3, 0.0, 0.5)
    poses = np.asarray(state.camera_poses).copy()
    poses[0] = pose
    obs = observe(state.replace(camera_poses=jnp.asarray(poses, jnp.float32)))
    depth, rgb = np.asarray(obs["depth"]["agentview_left"]), np.asarray(obs["images"]["agentview_left"])
    assert depth.max() <= rig.MAX_DEPTH_M
    far = (depth == 0) & (rgb.sum(-1) > 0)  # something was hit (it is drawn) beyond the sensor's range
    assert far[SIZE // 2 :].sum() >= SIZE  # rows just below the horizon meet the floor far away


def test_a_batch_spread_over_two_devices_matches_one_env_at_a_time(env, fns):
    """`env.spread`: the batch's leading axis split over 2 of the suite's 8 CPU devices (the MJX model, which
    reset reads, on both); a reset and an observation run there in one program and give, env by env, what the
    single-env programs give. (Observe, not step: a batched kitchen step costs a minute to compile here, and
    benchmarks.robosuite_bench runs the spread step and observation.)"""
    reset, _, observe, _ = fns
    spread, batch = env.spread(jax.devices()[:2])
    keys = jax.random.split(jax.random.key(7), 2)
    tasks = jnp.asarray([env.tasks.index("OpenDrawer"), env.tasks.index("TurnOnStove")], jnp.int32)

    @jax.jit
    def reset_observe(keys, tasks):
        state = jax.vmap(spread.reset)(keys, tasks)
        return state, jax.vmap(spread.observe)(state)

    state, obs = reset_observe(*jax.device_put((keys, tasks), batch))
    assert state.data.qpos.sharding.is_equivalent_to(batch, 2) and len(obs["depth"]["wrist"].devices()) == 2
    for i in range(2):
        alone = reset(keys[i], int(tasks[i]))  # a Python int, as every other test passes: the same compiled reset
        alone_obs = observe(alone)
        assert np.array_equal(state.data.qpos[i], alone.data.qpos)
        for cam in rig.CAMERAS:
            for field in ("images", "depth", "cam_to_base"):
                np.testing.assert_allclose(obs[field][cam][i], alone_obs[field][cam], atol=1e-5, err_msg=cam)
