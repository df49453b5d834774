"""Viewpoint re-rendering: a stored demonstration step seen again, from its own or from new camera poses.

A step's observation is a pure function of the simulator state (qpos), the episode's scene parameters (task,
variant, arm mount position, palette) and the third-person camera poses (`KitchenEnv.observe` renders from
qpos), so the collector renders demos with `render_episode` and training-data augmentation re-renders them
with freshly jittered cameras (`rerender_episode`). The wrist camera moves with the hand and is unchanged.
"""

import functools

import jax
import numpy as np

from pointmap_jax.data import schema
from pointmap_jax.sim import cameras as rig
from pointmap_jax.sim.env import KitchenEnv, make_env
from pointmap_jax.sim.tasks import TASKS

RENDER_BATCH = 64  # steps rendered per device call (one compiled shape; the last block is padded)


@functools.lru_cache(maxsize=4)
def _render_program(env: KitchenEnv):
    def render_one(task, variant, mount_pos, palette, camera_poses, qpos, qvel):
        return env.observe(env.state_from_record(task, variant, mount_pos, palette, camera_poses, qpos, qvel))

    return jax.jit(jax.vmap(render_one))


@functools.lru_cache(maxsize=4)
def family_env(family: str, image_size: int, style: str = "seen", instances: str = "A") -> KitchenEnv:
    """An env holding every task of a kitchen family (rendering needs only the scene, not the task's logic)."""
    return make_env(sorted(t for t in TASKS if TASKS[t].family == family), image_size=image_size, style=style,
                    instances=instances)  # fmt: skip


def render_episode(env: KitchenEnv, scene: dict, qpos: np.ndarray, qvel: np.ndarray, camera_poses: np.ndarray) -> dict:
    """Observations of a stored episode: qpos [T, nq], qvel [T, nv] rendered with third-person camera poses
    [2, 4, 4] (mount_from_camera, MuJoCo axes) -> the record layout (stacked over T; depth uint16 mm)."""
    render = _render_program(env)
    steps, task_index = qpos.shape[0], env.tasks.index(scene["task"])
    outs = []
    for start in range(0, steps, RENDER_BATCH):
        q, v = qpos[start : start + RENDER_BATCH], qvel[start : start + RENDER_BATCH]
        n = q.shape[0]
        pad = RENDER_BATCH - n  # one compiled shape: pad the last block
        q, v = np.concatenate([q, np.repeat(q[-1:], pad, 0)]), np.concatenate([v, np.repeat(v[-1:], pad, 0)])
        rep = lambda x: np.broadcast_to(np.asarray(x), (RENDER_BATCH, *np.shape(x)))
        obs = jax.device_get(render(
            rep(task_index), rep(scene["variant"]), rep(scene["mount_pos"]), rep(scene["palette"]),
            rep(camera_poses), q, v,
        ))  # fmt: skip
        outs.append(jax.tree.map(lambda x, n=n: x[:n], obs))
    obs = jax.tree.map(lambda *xs: np.concatenate(xs), *outs)
    observation = {}
    for cam in env.cameras:
        where = f"task {scene['task']} camera {cam}"
        schema.check_depth_m(obs["depth"][cam], where=where)
        observation[cam] = {
            "rgb": obs["images"][cam].astype(np.uint8), "depth": schema.depth_to_mm(obs["depth"][cam]),
            "intrinsics": obs["intrinsics"][cam].astype(np.float32),
            "cam_to_base": obs["cam_to_base"][cam].astype(np.float32),
        }  # fmt: skip
    for key in ("ee_pos", "ee_quat", "joint_pos", "gripper"):
        observation[key] = obs[key].astype(np.float32)
    return observation


def jittered_poses(key: jax.Array, level: str) -> np.ndarray:
    """[2, 4, 4] third-person camera poses (mount frame, MuJoCo axes) drawn from a jitter level."""
    poses = rig.sample_third_person_poses(key, level)
    return np.stack([np.asarray(poses[name]) for name in rig.THIRD_PERSON])


def rerender_episode(dataset, episode_id: int, camera_poses: np.ndarray | None = None) -> dict:
    """The observations of a stored episode (`data.dataset.DemoDataset`) rendered again from its stored state,
    with its own camera poses (None) or new ones [2, 4, 4]; the record layout, stacked over the steps."""
    meta = dataset.episodes[episode_id]
    scene = meta["scene"]
    env = family_env(scene["family"], scene["image_size"], scene["style"], scene["instances"])
    if camera_poses is None:
        poses = meta["camera"]["poses_mount_mujoco"]
        camera_poses = np.stack([np.asarray(poses[name], np.float32) for name in rig.THIRD_PERSON])
    first, n = meta["first_record"], meta["num_steps"]
    records = [dataset.record(i) for i in range(first, first + n)]
    qpos = np.stack([r["sim"]["qpos"] for r in records])
    qvel = np.stack([r["sim"]["qvel"] for r in records])
    return render_episode(env, scene, qpos, qvel, camera_poses)
