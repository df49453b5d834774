"""The batched kitchen environment (contract): `make_env(tasks, camera_jitter=...)` -> KitchenEnv with pure,
jit- and vmap-able `reset(key)`, `step(state, action)`, `observe(state)`, `success(state)`.

A batch may mix tasks of the same kitchen family (one compiled model); `jax.vmap(env.reset)(keys)` makes a
batch. Observations: per camera `images` uint8 [H, W, 3], `depth` float32 metres [H, W] (0 = no surface),
`intrinsics` [3, 3], `cam_to_base` [4, 4] (OpenCV camera -> robot base; the wrist camera's changes every
step); `ee_pos` [3] and `ee_quat` [4] (wxyz) in the base frame; `joint_pos` [7]; `gripper` [1] (finger
opening, metres); `task` (index into `env.tasks`; `env.instruction(i)` gives the text).
"""

import dataclasses
import os

import jax
import jax.numpy as jnp
import mujoco
from flax import struct
from mujoco import mjx

from pointmap_jax import geometry as geo
from pointmap_jax.sim import cameras as rig
from pointmap_jax.sim.controller import ArmIndices, ControllerConfig, control_step, ee_pose_in_base
from pointmap_jax.sim.kitchen import DrawerKitchen, drawer_kitchen_xml
from pointmap_jax.sim.renderer import RenderScene, render
from pointmap_jax.sim.tasks import TASKS

# RoboCasa's PandaOmron arm reset (rad), with robosuite's N(0, 0.02) init noise per joint.
INIT_QPOS = (-0.0161, -1.0345, -0.0240, -2.2755, 0.0393, 1.5164, 0.6962)
INIT_NOISE = 0.02


@struct.dataclass
class EnvState:
    data: mjx.Data
    task: jax.Array  # int32 index into env.tasks
    steps: jax.Array  # control steps taken
    camera_poses: jax.Array  # [2, 4, 4] mount_from_camera (MuJoCo convention) of the third-person cameras
    key: jax.Array


@dataclasses.dataclass(frozen=True, eq=False)
class KitchenEnv:
    tasks: tuple[str, ...]
    camera_jitter: str
    image_size: int
    layout: DrawerKitchen
    mj_model: mujoco.MjModel
    mjx_model: mjx.Model
    arm: ArmIndices
    controller: ControllerConfig
    scene: RenderScene
    handles: dict

    cameras = rig.CAMERAS

    def instruction(self, task_index: int) -> str:
        return TASKS[self.tasks[task_index]].instruction.format(side=self.layout.side_name)

    @property
    def horizons(self) -> jax.Array:
        return jnp.asarray([TASKS[t].horizon for t in self.tasks], jnp.int32)

    def reset(self, key: jax.Array, task: jax.Array | None = None) -> EnvState:
        """A new episode: the task (uniform over env.tasks unless `task` gives its index), the arm at RoboCasa's
        reset pose with init noise, the task's fixture state, and this episode's third-person camera poses."""
        k_task, k_init, k_noise, k_cam, k_next = jax.random.split(key, 5)
        if task is None:
            task = jax.random.randint(k_task, (), 0, len(self.tasks))
        task = jnp.asarray(task, jnp.int32)
        qpos = jnp.asarray(self.mj_model.qpos0, jnp.float32)
        arm_q = jnp.asarray(INIT_QPOS) + INIT_NOISE * jax.random.normal(k_noise, (7,))
        qpos = qpos.at[jnp.asarray(self.arm.qpos)].set(arm_q)
        qpos = jax.lax.switch(task, [lambda q, t=t: TASKS[t].init(k_init, self.handles, q) for t in self.tasks], qpos)
        data = mjx.make_data(self.mjx_model).replace(qpos=qpos)
        ctrl = (
            data.ctrl.at[jnp.asarray(self.arm.actuators)]
            .set(arm_q)
            .at[self.arm.gripper_actuator]
            .set(self.arm.gripper_open)
        )
        data = mjx.forward(self.mjx_model, data.replace(ctrl=ctrl))
        poses = rig.sample_third_person_poses(k_cam, self.camera_jitter)
        camera_poses = jnp.stack([poses[name] for name in rig.THIRD_PERSON])
        return EnvState(data=data, task=task, steps=jnp.zeros((), jnp.int32), camera_poses=camera_poses, key=k_next)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        data = control_step(self.mjx_model, state.data, action, self.arm, self.controller)
        return state.replace(data=data, steps=state.steps + 1)

    def success(self, state: EnvState) -> jax.Array:
        checks = [lambda d, t=t: jnp.asarray(TASKS[t].success(self.handles, d), bool) for t in self.tasks]
        return jax.lax.switch(state.task, checks, state.data)

    def done(self, state: EnvState) -> jax.Array:
        return self.success(state) | (state.steps >= self.horizons[state.task])

    def _camera_world_poses(self, state: EnvState) -> tuple[jax.Array, jax.Array, jax.Array]:
        """World (pos [3, 3], MuJoCo rot [3, 3, 3]) of agentview_left, agentview_right, wrist; base_from_world."""
        d = state.data
        base = geo.make_pose(d.xmat[self.arm.base_body].reshape(3, 3), d.xpos[self.arm.base_body])
        third = geo.compose(base[None], state.camera_poses)
        wrist = self.handles["wrist_camera"]
        pos = jnp.concatenate([third[:, :3, 3], d.cam_xpos[wrist][None]], axis=0)
        rot = jnp.concatenate([third[:, :3, :3], d.cam_xmat[wrist].reshape(1, 3, 3)], axis=0)
        return pos, rot, geo.pose_inverse(base)

    def observe(self, state: EnvState) -> dict:
        d, size = state.data, self.image_size
        pos, rot, base_from_world = self._camera_world_poses(state)
        fovy = jnp.asarray([rig.FOVY_DEG[c] for c in self.cameras])
        rgb, depth, _ = jax.vmap(
            lambda p, r, f: render(self.scene, d.geom_xpos, d.geom_xmat, p, r, f, size, size, tile=2048)
        )(pos, rot, fovy)
        world_from_cam = geo.make_pose(geo.opencv_from_mujoco_rotation(rot), pos)
        cam_to_base = geo.compose(base_from_world[None], world_from_cam)
        ee_pos, ee_rot = ee_pose_in_base(d, self.arm)
        return {
            "images": {c: rgb[i] for i, c in enumerate(self.cameras)},
            "depth": {c: depth[i] for i, c in enumerate(self.cameras)},
            "intrinsics": {c: jnp.asarray(geo.intrinsics_from_fovy(rig.FOVY_DEG[c], size, size)) for c in self.cameras},
            "cam_to_base": {c: cam_to_base[i] for i, c in enumerate(self.cameras)},
            "ee_pos": ee_pos,
            "ee_quat": geo.mat_to_quat(ee_rot),
            "joint_pos": d.qpos[jnp.asarray(self.arm.qpos)],
            "gripper": d.qpos[self.handles["finger_qpos"]][None],
            "task": state.task,
        }


def make_env(
    tasks: str | list[str] | tuple[str, ...],
    *,
    camera_jitter: str = "none",
    image_size: int = 128,
    layout: DrawerKitchen | None = None,
    controller: ControllerConfig | None = None,
) -> KitchenEnv:
    """A kitchen env for one task name or a list (a batch may mix them; they must share a kitchen family)."""
    layout = layout or DrawerKitchen()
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
    os.environ.setdefault("MUJOCO_GL", "egl")
    model = mujoco.MjModel.from_xml_string(drawer_kitchen_xml(layout))
    handles = {
        "drawer_qpos": int(model.jnt_qposadr[model.joint("drawer_slide").id]),
        "finger_qpos": int(model.jnt_qposadr[model.joint("panda_finger_left").id]),
        "wrist_camera": model.camera("panda_wrist").id,
    }
    return KitchenEnv(
        tasks=names, camera_jitter=camera_jitter, image_size=image_size, layout=layout, mj_model=model,
        mjx_model=mjx.put_model(model), arm=ArmIndices.from_model(model), controller=controller,
        scene=RenderScene.from_model(model), handles=handles,
    )  # fmt: skip
