"""The batched kitchen environment (contract): `make_env(tasks, camera_jitter=...)` -> KitchenEnv with pure,
jit- and vmap-able `reset(key)`, `step(state, action)`, `observe(state)`, `success(state)`.

All tasks of a kitchen family share one compiled model, so a batch may mix them; `jax.vmap(env.reset)(keys)`
makes a batch. Per episode the env state carries what varies through model fields: the kitchen layout
(`layouts`: the one default, or RoboCasa-like varied layouts of `sim.layouts`, with held-out ones for
evaluation), the arm mount's world position (the robot stands in front of the task's fixture, optionally off its
anchor by RoboCasa365's spawn deviation, `spawn_deviation_m`) and the colour palette. Observations: per camera
`images` uint8 [H, W, 3], `depth` float32 metres [H, W] (0 = no surface within cameras.MAX_DEPTH_M),
`intrinsics` [3, 3], `cam_to_base`
[4, 4] (OpenCV camera -> robot base; the wrist camera's changes every step); `ee_pos` [3] and `ee_quat` [4]
(wxyz) in the base frame; `joint_pos` [7]; `gripper` [1] (finger opening, metres); `task` (index into
`env.tasks`) and `variant` (`env.instruction(task, variant)` gives the text).
"""

import dataclasses
import functools
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from pointmap_jax import geometry as geo
from pointmap_jax.sim import cameras as rig
from pointmap_jax.sim import layouts as kitchen_layouts
from pointmap_jax.sim.controller import RESET_QPOS, ArmIndices, ControllerConfig, control_step, ee_pose_in_base
from pointmap_jax.sim.handles import Handles, resolve_handles
from pointmap_jax.sim.kitchen import (
    ARM_COUNTER_REACH_M,
    SEEN_PALETTES,
    UNSEEN_PALETTES,
    KitchenLayout,
    KitchenSpec,
    build_kitchen,
    palette_rgba,
)
from pointmap_jax.sim.mjwarp_renderer import WarpCameras, render_model
from pointmap_jax.sim.renderer import RenderScene, render
from pointmap_jax.sim.tasks import FLAGS, TASKS, update_flags
from pointmap_jax.sim.tasks.placement import target_geom

# RoboCasa's PandaOmron arm reset (rad), with robosuite's N(0, 0.02) init noise per joint.
INIT_NOISE = 0.02
STYLES = {"seen": SEEN_PALETTES, "unseen": UNSEEN_PALETTES}
RENDERERS = ("jax", "mjwarp")  # `make_env(renderer=...)`: the project's JAX ray caster, MuJoCo Warp's
# RoboCasa365's base spawn deviation, uniform +-(0.15 m along the counter, 0.05 m towards / away from it) around
# the placement pose (its counter frame's x and y; here world y and x).
ROBOCASA365_SPAWN_DEVIATION_M = (0.15, 0.05)


@struct.dataclass
class EnvState:
    data: mjx.Data
    task: jax.Array  # int32 index into env.tasks
    variant: jax.Array  # int32 index into the task's instructions / anchors
    flags: jax.Array  # bool [NUM_FLAGS] latched fixture states (tasks.FLAGS)
    steps: jax.Array  # control steps taken
    mount_pos: jax.Array  # [3] world position of the arm mount this episode (model field body_pos[robot_mount])
    layout: jax.Array  # int32 index into env.layout_specs (the kitchen's layout this episode)
    palette: jax.Array  # int32 index into kitchen.PALETTES
    camera_poses: jax.Array  # [2, 4, 4] mount_from_camera (MuJoCo convention) of the third-person cameras
    key: jax.Array


def _layout_leaves(models: list[mujoco.MjModel]) -> tuple[tuple[int, np.ndarray], ...]:
    """The leaves of the MJX model that differ between the layouts' models, as (leaf index, [K, ...] stack). The
    models must have one structure (the same bodies, joints, geoms and sites in the same order): each layout is
    then the first model with these leaves swapped in."""
    first = models[0]
    for name in dir(first):
        value = getattr(first, name)
        if isinstance(value, np.ndarray) and value.dtype.kind in "iu":
            for i, other in enumerate(models[1:], 1):
                if not np.array_equal(value, getattr(other, name)):
                    raise ValueError(f"layout {i} differs from layout 0 in the structure field {name!r}: layouts must "
                                     "build the same fixtures in the same order (sim.layouts).")  # fmt: skip
    leaves = [jax.tree.leaves(mjx.put_model(m)) for m in models]
    varying = []
    for index, values in enumerate(zip(*leaves, strict=True)):
        arrays = [np.asarray(v) for v in values]
        if any(not np.array_equal(arrays[0], a) for a in arrays[1:]):
            varying.append((index, np.stack(arrays)))
    return tuple(varying)


@dataclasses.dataclass(frozen=True, eq=False)
class KitchenEnv:
    tasks: tuple[str, ...]
    camera_jitter: str
    image_size: int
    style: str
    spec: KitchenSpec
    mj_model: mujoco.MjModel
    mjx_model: mjx.Model
    arm: ArmIndices
    controller: ControllerConfig
    scene: RenderScene
    handles: Handles
    palettes: np.ndarray  # [n_palettes, ngeom, 4]
    anchors: np.ndarray  # [n_layouts, n_tasks, max_variants, 3] arm-mount world position per (layout, task, variant)
    # [n_layouts, n_tasks, max_variants] m: how far the spawn deviation may move the mount along the counter there
    # (`KitchenLayout.along_reach`: inf but where the fixed-base arm would lose the task's fixture)
    along_reach: np.ndarray
    contact_dims: np.ndarray  # [ncon] int32 condim of each MJX contact slot (grouped by condim, as MJX orders them)
    render_options: tuple = ()  # (name, value) keyword pairs for `renderer.render` (tiling, culling)
    layouts: str = "fixed"  # which layouts episodes draw from: "fixed", "seen" or "unseen" (`sim.layouts`)
    layout_specs: tuple = ()  # KitchenSpec per layout index (one for "fixed"; every varied layout otherwise)
    layout_draw: tuple[int, ...] = (0,)  # the layout indices this env's episodes draw from
    layout_leaves: tuple = ()  # (MJX model leaf index, [n_layouts, ...] values): what differs between layouts
    # what differs between the layouts' handles, stacked [n_layouts, ...]: site_rest, geom_size, layout values
    layout_handles: dict = dataclasses.field(default_factory=dict)
    spawn_deviation_m: tuple[float, float] = (0.0, 0.0)  # +- (along the counter, towards it) around the anchor
    renderer: str = "jax"  # what draws the frames: "jax" (`renderer.render`) or "mjwarp" (MuJoCo Warp)
    warp: WarpCameras | None = None  # the MuJoCo Warp cameras when renderer == "mjwarp"

    cameras = rig.CAMERAS

    def instruction(self, task_index: int, variant: int = 0) -> str:
        return TASKS[self.tasks[int(task_index)]].instructions[int(variant)]

    @property
    def horizons(self) -> jax.Array:
        return jnp.asarray([TASKS[t].horizon for t in self.tasks], jnp.int32)

    @property
    def has_objects(self) -> bool:
        return len(self.handles.proxy_geoms) > 0

    def spread(self, devices=None) -> tuple["KitchenEnv", jax.sharding.NamedSharding]:
        """This env with its MJX model (its one device-placed constant) on every one of `devices` (default: the
        local ones), and the sharding that splits a batch's leading axis across them. Vmapped programs fed
        batch-major inputs placed with it run each device's share of the batch in parallel: the GPUs of a host,
        or a CPU's cores as `JAX_NUM_CPU_DEVICES` devices (XLA's CPU programs use about one core each). The
        batch must be a multiple of len(devices)."""
        mesh = jax.sharding.Mesh(
            np.asarray(devices or jax.local_devices()), ("batch",), axis_types=(jax.sharding.AxisType.Auto,)
        )
        replicated = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
        env = dataclasses.replace(self, mjx_model=jax.device_put(self.mjx_model, replicated))
        return env, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))

    @property
    def layout_set(self) -> str:
        """ "fixed" (the one default layout) or "varied" (`sim.layouts.varied_layouts`): what a layout index names."""
        return "fixed" if self.layouts == "fixed" else "varied"

    def with_renderer(self, renderer: str) -> "KitchenEnv":
        """This env drawing its frames with `renderer` (`RENDERERS`); the physics, and so every state, stays the
        same: a state of one renders in the other (e.g. one rollout program, observed by either)."""
        return _with_renderer(self, renderer)

    def handles_for(self, layout: jax.Array) -> Handles:
        """The handles of layout index `layout` (int32 [], may be traced): its fixture sites at rest, geom sizes
        and `KitchenLayout` values, the rest as `handles`."""
        if not self.layout_leaves:
            return self.handles
        stacked = self.layout_handles
        values = {f: jnp.asarray(v)[layout] for f, v in stacked["layout"].items()}
        return dataclasses.replace(
            self.handles, site_rest=jnp.asarray(stacked["site_rest"])[layout],
            geom_size=jnp.asarray(stacked["geom_size"])[layout],
            layout=dataclasses.replace(self.handles.layout, **values),
        )  # fmt: skip

    def model(self, state: EnvState) -> mjx.Model:
        """This episode's model: the compiled one with the episode's layout (its positions and sizes), the arm
        mount moved to the episode's placement and, in the objects kitchen, the target proxy at its category's
        size."""
        model = self.mjx_model
        if self.layout_leaves:
            leaves, treedef = jax.tree.flatten(model)
            for index, values in self.layout_leaves:
                leaves[index] = jnp.asarray(values)[state.layout]
            model = jax.tree.unflatten(treedef, leaves)
        body_pos = model.body_pos.at[self.handles.mount_body].set(state.mount_pos)
        model = model.replace(body_pos=body_pos)
        if self.has_objects:
            geom = target_geom(self.handles, state.variant)
            size = jnp.asarray(self.handles.category_sizes)[state.variant]
            model = model.replace(geom_size=model.geom_size.at[geom].set(size))
        return model

    def episode_rgba(self, state: EnvState) -> jax.Array:
        """[ngeom, 4] colours of this episode: its palette, and the target object's category colour."""
        rgba = jnp.asarray(self.palettes)[state.palette]
        if self.has_objects:
            geom = target_geom(self.handles, state.variant)
            rgba = rgba.at[geom, :3].set(jnp.asarray(self.handles.category_rgb)[state.variant])
        return rgba

    def reset(
        self, key: jax.Array, task: jax.Array | None = None, camera_jitter: str | tuple | None = None
    ) -> EnvState:
        """A new episode: the task (uniform over env.tasks unless `task` gives its index), the layout (uniform
        over the env's `layouts`), the task's variant and fixture state, the robot at the task's anchor (plus
        the spawn deviation, uniform within +-`spawn_deviation_m`, moved along the counter where it would put the
        task's objects beyond the arm's reach: `Task.reach`) with RoboCasa's arm reset pose and init
        noise, a palette of the env's style, and this episode's third-person camera poses, drawn at
        `camera_jitter` (default: the env's; a level name or its (pos std m, rot std deg) pair, which may be
        traced). The jitter changes only the poses: one env (and its compiled step and observe) serves every
        level."""
        k_task, k_init, k_noise, k_cam, k_palette, k_next = jax.random.split(key, 6)
        if task is None:
            task = jax.random.randint(k_task, (), 0, len(self.tasks))
        task = jnp.asarray(task, jnp.int32)
        # the layout and spawn draws fold the key (a wider split would change every fixed-layout episode)
        draw = jnp.asarray(self.layout_draw, jnp.int32)
        layout = draw[jax.random.randint(jax.random.fold_in(key, 101), (), 0, len(draw))] if len(draw) > 1 else draw[0]
        h = self.handles_for(layout)
        qpos = jnp.asarray(self.mj_model.qpos0, jnp.float32)
        arm_q = jnp.asarray(RESET_QPOS) + INIT_NOISE * jax.random.normal(k_noise, (7,))
        qpos = qpos.at[jnp.asarray(self.arm.qpos)].set(arm_q)
        inits = [lambda q, t=t: TASKS[t].init(k_init, h, q) for t in self.tasks]
        qpos, variant, flags = jax.lax.switch(task, inits, qpos)
        variant = jnp.asarray(variant, jnp.int32)
        styles = jnp.asarray(STYLES[self.style])
        palette = styles[jax.random.randint(k_palette, (), 0, len(styles))]
        mount_pos = jnp.asarray(self.anchors)[layout, task, variant]
        along, towards = self.spawn_deviation_m
        if along or towards:
            u = jax.random.uniform(jax.random.fold_in(key, 102), (2,), minval=-1.0, maxval=1.0)
            along = jnp.minimum(along, jnp.asarray(self.along_reach)[layout, task, variant])
            anchor_y = mount_pos[1]
            mount_pos = mount_pos + jnp.stack([towards * u[0], along * u[1], 0.0])
            # the draw, moved no further than needed towards where the task's objects stay in reach, and never
            # outside the deviation's range (an anchor with an object beyond reach keeps as near as it may)
            lo, hi = self._reach_range(task, h, qpos, variant, mount_pos[0])
            y = jnp.clip(jnp.clip(mount_pos[1], lo, hi), anchor_y - along, anchor_y + along)
            mount_pos = mount_pos.at[1].set(y)
        state = EnvState(
            data=None, task=task, variant=variant, flags=flags, steps=jnp.zeros((), jnp.int32),
            mount_pos=mount_pos, layout=layout, palette=palette, camera_poses=None, key=k_next,
        )  # fmt: skip
        model = self.model(state)
        data = mjx.make_data(model).replace(qpos=qpos)
        ctrl = (
            data.ctrl.at[jnp.asarray(self.arm.actuators)]
            .set(arm_q)
            .at[self.arm.gripper_actuator]
            .set(self.arm.gripper_open)
        )
        jitter = self.camera_jitter if camera_jitter is None else camera_jitter
        if isinstance(jitter, str) and jitter not in rig.JITTER:
            raise ValueError(f"camera_jitter must be one of {sorted(rig.JITTER)}, got {jitter!r}.")
        poses = rig.sample_third_person_poses(k_cam, jitter)
        state = state.replace(data=data.replace(ctrl=ctrl),
                              camera_poses=jnp.stack([poses[name] for name in rig.THIRD_PERSON]))  # fmt: skip
        # Poses only, not mjx.forward: the experts, the controller and the observation read kinematics, and the
        # first step's mjx.step runs the full forward itself (trajectories are bitwise the same), while a forward
        # here compiled for almost as long as the step (13 of 17 s for the fixture kitchen's step on 2 CPU cores).
        return self.pose_from_qpos(state)

    def _reach_range(self, task, h: Handles, qpos, variant, mount_x) -> tuple[jax.Array, jax.Array]:
        """(lo, hi) world y (m) of the arm mount, standing at world x `mount_x`, with every `Task.reach` point
        of the episode's initial state within ARM_COUNTER_REACH_M (horizontally); (-inf, inf) for tasks that
        declare none. A point farther than the reach in x alone pins the mount to its y."""
        unbounded = (jnp.float32(-jnp.inf), jnp.float32(jnp.inf))
        if not any(TASKS[t].reach for t in self.tasks):
            return unbounded

        def bounds(t):
            if TASKS[t].reach is None:
                return lambda: unbounded

            def within():
                points = TASKS[t].reach(h, qpos, variant)  # [k, 2] world xy
                half = jnp.sqrt(jnp.maximum(ARM_COUNTER_REACH_M**2 - (points[:, 0] - mount_x) ** 2, 0.0))
                return jnp.max(points[:, 1] - half), jnp.min(points[:, 1] + half)

            return within

        return jax.lax.switch(task, [bounds(t) for t in self.tasks])

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        data = control_step(self.model(state), state.data, action, self.arm, self.controller)
        flags = update_flags(self.handles_for(state.layout), data, state.flags)
        return state.replace(data=data, flags=flags, steps=state.steps + 1)

    def contact_headroom(self, state: EnvState) -> jax.Array:
        """How many more contacts could penetrate before the kitchen's contact limit (`MAX_CONTACT_POINTS`, per
        condim group) might drop one, at the last substep of `state` (int32 []; an untruncated group counts
        as unlimited). At 0 every kept contact of some group penetrates: the physics may have lost one."""
        limit = int(self.mj_model.numeric("max_contact_points").data[0])
        dist = state.data._impl.contact.dist  # MJX keeps the contact list in its JAX implementation's data
        room = jnp.iinfo(jnp.int32).max
        for dim in np.unique(self.contact_dims):
            slots = np.flatnonzero(self.contact_dims == dim)
            if slots.size == limit:  # truncated (a group of exactly `limit` contacts is treated as truncated too)
                room = jnp.minimum(room, limit - jnp.sum(dist[..., slots] < 0, -1))
        return jnp.asarray(room, jnp.int32)

    def success(self, state: EnvState) -> jax.Array:
        h = self.handles_for(state.layout)
        checks = [lambda d, v, f, t=t: jnp.asarray(TASKS[t].success(h, d, v, f), bool) for t in self.tasks]
        return jax.lax.switch(state.task, checks, state.data, state.variant, state.flags)

    def done(self, state: EnvState) -> jax.Array:
        return self.success(state) | (state.steps >= self.horizons[state.task])

    def camera_world_poses(self, state: EnvState) -> tuple[jax.Array, jax.Array, jax.Array]:
        """World (pos [3, 3], MuJoCo rot [3, 3, 3]) of agentview_left, agentview_right, wrist; base_from_world."""
        d = state.data
        base = geo.make_pose(d.xmat[self.arm.base_body].reshape(3, 3), d.xpos[self.arm.base_body])
        third = geo.compose(base[None], state.camera_poses)
        wrist = self.handles.wrist_camera
        pos = jnp.concatenate([third[:, :3, 3], d.cam_xpos[wrist][None]], axis=0)
        rot = jnp.concatenate([third[:, :3, :3], d.cam_xmat[wrist].reshape(1, 3, 3)], axis=0)
        return pos, rot, geo.pose_inverse(base)

    def pose_from_qpos(self, state: EnvState) -> EnvState:
        """state with body, geom, site and camera poses recomputed from `state.data.qpos`. After `step` the
        poses in `data` lag qpos by one physics substep (MuJoCo integrates after computing them); observing from
        qpos makes an observation a pure function of (qpos, episode parameters, camera poses), so a stored
        state re-renders exactly."""
        model = self.model(state)
        data = mjx.camlight(model, mjx.com_pos(model, mjx.kinematics(model, state.data)))
        return state.replace(data=data)

    def state_from_record(self, task, variant, mount_pos, palette, camera_poses, qpos, qvel=None, layout=0) -> EnvState:
        """An (unbatched) state rebuilt from a stored step: the episode's scene parameters (task and variant
        indices into this env, arm mount position [3], palette index, third-person camera poses [2, 4, 4]
        mount_from_camera in MuJoCo axes, layout index into `layout_specs`) and the simulator state qpos [nq]
        (qvel [nv]). Feed it to `observe` to re-render the step, with other camera poses to render a new
        viewpoint."""
        state = EnvState(
            data=None, task=jnp.asarray(task, jnp.int32), variant=jnp.asarray(variant, jnp.int32),
            flags=jnp.zeros(len(FLAGS), bool), steps=jnp.zeros((), jnp.int32),
            mount_pos=jnp.asarray(mount_pos, jnp.float32), layout=jnp.asarray(layout, jnp.int32),
            palette=jnp.asarray(palette, jnp.int32),
            camera_poses=jnp.asarray(camera_poses, jnp.float32), key=jax.random.key(0),
        )  # fmt: skip
        data = mjx.make_data(self.model(state)).replace(qpos=jnp.asarray(qpos, jnp.float32))
        if qvel is not None:
            data = data.replace(qvel=jnp.asarray(qvel, jnp.float32))
        return state.replace(data=data)

    def observe(self, state: EnvState, cameras: tuple[str, ...] | None = None, segmentation: bool = False) -> dict:
        """Observation of `state`, rendered from its qpos (see `pose_from_qpos`); `cameras`: the ones to render
        (default all of `self.cameras`); `segmentation`: also each camera's geom ids int32 [H, W] (-1: no geom)
        under "segmentation"."""
        cameras = self.cameras if cameras is None else tuple(cameras)
        unknown = sorted(set(cameras) - set(self.cameras))
        if unknown:
            raise ValueError(f"cameras {unknown} are not in this env's {self.cameras}.")
        state = self.pose_from_qpos(state)
        d, size = state.data, self.image_size
        pos, rot, base_from_world = self.camera_world_poses(state)
        world_from_cam = geo.make_pose(geo.opencv_from_mujoco_rotation(rot), pos)
        cam_to_base = geo.compose(base_from_world[None], world_from_cam)
        # (all cameras: no gather, the program that rendered the stored demos)
        chosen = None if cameras == self.cameras else np.asarray([self.cameras.index(c) for c in cameras])
        if chosen is not None:
            cam_to_base = cam_to_base[chosen]
        rgba, geom_size = self.episode_rgba(state), self.model(state).geom_size
        if self.warp is not None:  # every camera in one MuJoCo Warp launch, then the requested ones
            rgb, depth, geom_ids = self.warp.render(d.geom_xpos, d.geom_xmat, pos, rot, rgba, geom_size)
            if chosen is not None:
                rgb, depth, geom_ids = rgb[chosen], depth[chosen], geom_ids[chosen]
        else:
            if chosen is not None:
                pos, rot = pos[chosen], rot[chosen]
            fovy = jnp.asarray([rig.FOVY_DEG[c] for c in cameras])
            rgb, depth, geom_ids = jax.vmap(
                lambda p, r, f: render(
                    self.scene,
                    d.geom_xpos,
                    d.geom_xmat,
                    p,
                    r,
                    f,
                    size,
                    size,
                    rgba=rgba,
                    geom_size=geom_size,
                    **dict(self.render_options),
                )
            )(pos, rot, fovy)
        in_range = depth <= rig.MAX_DEPTH_M  # what a depth sensor reports; the rest is invalid (0, no geom)
        depth, geom_ids = jnp.where(in_range, depth, 0.0), jnp.where(in_range, geom_ids, -1)
        ee_pos, ee_rot = ee_pose_in_base(d, self.arm)
        extra = {"segmentation": {c: geom_ids[i] for i, c in enumerate(cameras)}} if segmentation else {}
        return extra | {
            "images": {c: rgb[i] for i, c in enumerate(cameras)},
            "depth": {c: depth[i] for i, c in enumerate(cameras)},
            "intrinsics": {c: jnp.asarray(geo.intrinsics_from_fovy(rig.FOVY_DEG[c], size, size)) for c in cameras},
            "cam_to_base": {c: cam_to_base[i] for i, c in enumerate(cameras)},
            "ee_pos": ee_pos,
            "ee_quat": geo.mat_to_quat(ee_rot),
            "joint_pos": d.qpos[jnp.asarray(self.arm.qpos)],
            "gripper": d.qpos[self.handles.finger_qpos][None],
            "task": state.task,
            "variant": state.variant,
        }

    def to_mujoco(self, state: EnvState) -> tuple[mujoco.MjModel, mujoco.MjData]:
        """One (unbatched) state as a MuJoCo model copy (this episode's mount and palette) and data, e.g. to
        render it with `mujoco.Renderer`."""
        model = mujoco.MjModel.from_xml_string(self.layout_specs[int(state.layout)].xml)
        model.body_pos[self.handles.mount_body] = np.asarray(state.mount_pos)
        model.geom_size[:] = np.asarray(self.model(state).geom_size)
        model.geom_rgba[:] = np.asarray(self.episode_rgba(state))
        data = mujoco.MjData(model)
        data.qpos[:], data.qvel[:], data.ctrl[:] = (
            np.asarray(x) for x in (state.data.qpos, state.data.qvel, state.data.ctrl)
        )
        mujoco.mj_forward(model, data)
        return model, data


@functools.lru_cache(maxsize=16)
def _with_renderer(env: KitchenEnv, renderer: str) -> KitchenEnv:
    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be one of {RENDERERS}, got {renderer!r}.")
    if renderer == env.renderer:
        return env
    if renderer == "jax":
        return dataclasses.replace(env, renderer="jax", warp=None)
    visible = np.zeros(env.mj_model.ngeom, bool)  # the geoms the JAX renderer draws, and so MuJoCo Warp too
    for _, ids, _ in env.scene.groups:
        visible[ids] = True
    warp = WarpCameras(render_model(env.spec.xml, visible, env.cameras), env.image_size, env.cameras)
    return dataclasses.replace(env, renderer="mjwarp", warp=warp, render_options=())  # (the JAX renderer's tuning)


def make_env(
    tasks: str | list[str] | tuple[str, ...],
    *,
    camera_jitter: str = "none",
    image_size: int = 128,
    style: str = "seen",
    instances: str = "A",
    layout: KitchenLayout | None = None,
    controller: ControllerConfig | None = None,
    panda: str = "primitive",
    render_options: dict | None = None,
    layouts: str = "fixed",
    spawn_deviation_m: tuple[float, float] = (0.0, 0.0),
    renderer: str = "jax",
) -> KitchenEnv:
    """A kitchen env for one task name or a list (a batch may mix them; they must share a kitchen family).
    `style`: "seen" palettes (training) or the two held-out "unseen" ones; `instances`: object instance split
    "A" (training sizes) or "B" (held-out sizes); `panda`: "primitive" (default, no asset files) or
    "menagerie" (Menagerie's `mjx_panda.xml` through the `mujoco-menagerie` package; set MENAGERIE_ROOT to a
    local copy), rendered as convex hulls of its visual meshes. `render_options`: keywords of
    `renderer.render` (`tile_px`, `tiles_per_step`, `chunk`, `cull`): speed; geom ids and depth stay the same,
    with `cull` a few edge pixels' shading can differ by rounding. `layouts`: "fixed" (the default layout, or
    `layout`), or RoboCasa-like varied layouts (`sim.layouts`), "seen" for training or the held-out "unseen";
    `spawn_deviation_m`: (along the counter, towards it) half-ranges of a uniform offset of the robot from its
    anchor per episode (RoboCasa365's: `ROBOCASA365_SPAWN_DEVIATION_M`), the along range narrowed where the arm
    would lose the task's fixture (`KitchenLayout.along_reach`) and each draw kept where the task's objects stay
    within the arm's reach (`Task.reach`, `kitchen.ARM_COUNTER_REACH_M`). `renderer`: "jax" (the project's ray caster,
    `sim.renderer`, any JAX device) or "mjwarp" (MuJoCo Warp's BVH ray tracer, `sim.mjwarp_renderer`; needs
    warp-lang, the `mjwarp` extra): the same cameras and observation contract, frames shaded differently."""
    controller = controller or ControllerConfig()
    names = (tasks,) if isinstance(tasks, str) else tuple(tasks)
    unknown = [t for t in names if t not in TASKS]
    if unknown:
        raise ValueError(f"Unknown tasks {unknown}; registered: {sorted(TASKS)}.")
    families = {TASKS[t].family for t in names}
    if len(families) != 1:
        raise ValueError(f"A batch mixes kitchen families {sorted(families)}; use one env per family.")
    if camera_jitter not in rig.JITTER:
        raise ValueError(f"camera_jitter must be one of {sorted(rig.JITTER)}, got {camera_jitter!r}.")
    if style not in STYLES:
        raise ValueError(f"style must be one of {sorted(STYLES)}, got {style!r}.")
    if layout is not None and layouts != "fixed":
        raise ValueError(f"layout= sets the one fixed layout; it cannot be combined with layouts={layouts!r}.")
    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be one of {RENDERERS}, got {renderer!r}.")
    if renderer == "mjwarp" and render_options:
        raise ValueError("render_options tune the JAX renderer (tiling, culling); renderer='mjwarp' takes none.")
    deviation = tuple(float(x) for x in spawn_deviation_m)
    if len(deviation) != 2 or min(deviation) < 0:
        raise ValueError(f"spawn_deviation_m is (along, towards) >= 0 in metres, got {spawn_deviation_m!r}.")
    os.environ.setdefault("MUJOCO_GL", "egl")
    (family,) = families
    every_layout, draw = kitchen_layouts.layout_set(layouts)
    if layout is not None:
        every_layout = (layout,)
    specs = [build_kitchen(lay, objects=family == "kitchen_objects", panda_model=panda) for lay in every_layout]
    spec = specs[0]
    models = [mujoco.MjModel.from_xml_string(s.xml) for s in specs]
    model = models[0]
    width = max(len(TASKS[t].instructions) for t in names)
    anchors = np.zeros((len(specs), len(names), width, 3), np.float32)
    along_reach = np.zeros((len(specs), len(names), width), np.float32)
    for k, layout_spec in enumerate(specs):
        for i, name in enumerate(names):
            for v in range(width):
                fixture = TASKS[name].anchor(min(v, len(TASKS[name].instructions) - 1))
                anchors[k, i, v] = (*layout_spec.layout.anchor(fixture), rig.MOUNT_HEIGHT_M)
                along_reach[k, i, v] = layout_spec.layout.along_reach(fixture)
    layout_leaves, layout_handles = (), {}
    if len(specs) > 1:
        layout_leaves = _layout_leaves(models)
        per_layout = [resolve_handles(m, s, instances) for m, s in zip(models, specs, strict=True)]
        layout_handles = {
            "site_rest": np.stack([h.site_rest for h in per_layout]),
            "geom_size": np.stack([h.geom_size for h in per_layout]),
            "layout": {f.name: np.asarray([getattr(s.layout, f.name) for s in specs], np.float32)
                       for f in dataclasses.fields(KitchenLayout)},
        }  # fmt: skip
    return KitchenEnv(
        tasks=names, camera_jitter=camera_jitter, image_size=image_size, style=style, spec=spec, mj_model=model,
        mjx_model=mjx.put_model(model), arm=ArmIndices.from_model(model), controller=controller,
        scene=RenderScene.from_model(model), handles=resolve_handles(model, spec, instances),
        palettes=palette_rgba(model, spec),
        anchors=anchors, along_reach=along_reach, render_options=tuple(sorted((render_options or {}).items())),
        contact_dims=np.asarray(mjx.make_data(model)._impl.contact.dim, np.int32),
        layouts=layouts, layout_specs=tuple(specs), layout_draw=draw, layout_leaves=layout_leaves,
        layout_handles=layout_handles, spawn_deviation_m=deviation,
    ).with_renderer(renderer)  # fmt: skip
