"""Viewpoint re-rendering: a stored demonstration step seen again, from its own or from new camera poses.

A step's observation is a pure function of the simulator state (qpos), the episode's scene parameters (task,
variant, arm mount position, palette, layout) and the third-person camera poses (`KitchenEnv.observe` renders from
qpos), so the collector renders demos with `render_episode`, and viewpoint augmentation re-renders them with
freshly jittered cameras: whole episodes at collection time (`rerender_episode`, `--rerender-views`) or the
sampled steps of every training batch (`OnlineRerender`, `data.rerender_online`). The wrist camera moves with
the hand and is unchanged.
"""

import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from pointmap_jax.data import schema
from pointmap_jax.sim import cameras as rig
from pointmap_jax.sim.env import KitchenEnv, make_env
from pointmap_jax.sim.tasks import TASKS

RENDER_BATCH = 64  # steps rendered per device call (one compiled shape; the last block is padded)


@functools.lru_cache(maxsize=8)
def _render_program(env: KitchenEnv, cameras: tuple[str, ...] | None = None):
    """jit(vmap): (task, variant, mount_pos, palette, camera_poses, qpos, qvel, layout) -> `env.observe` of
    `cameras`."""

    def render_one(task, variant, mount_pos, palette, camera_poses, qpos, qvel, layout):
        state = env.state_from_record(task, variant, mount_pos, palette, camera_poses, qpos, qvel, layout)
        return env.observe(state, cameras=cameras)

    return jax.jit(jax.vmap(render_one))


@functools.lru_cache(maxsize=4)
def family_env(
    family: str, image_size: int, style: str = "seen", instances: str = "A", layout_set: str = "fixed",
    renderer: str = "jax",
) -> KitchenEnv:  # fmt: skip
    """An env holding every task of a kitchen family (rendering needs only the scene, not the task's logic) and
    every layout of `layout_set` ("fixed" or "varied", `KitchenEnv.layout_set`), drawn by `renderer`."""
    if layout_set not in ("fixed", "varied"):
        raise ValueError(f"a scene's layout_set is 'fixed' or 'varied', got {layout_set!r}.")
    return make_env(sorted(t for t in TASKS if TASKS[t].family == family), image_size=image_size, style=style,
                    instances=instances, layouts="fixed" if layout_set == "fixed" else "seen",
                    renderer=renderer)  # fmt: skip


def scene_env(scene: dict) -> KitchenEnv:
    """The rendering env of a stored episode's `scene`: its renderer re-renders it exactly (datasets written
    before layouts varied: the fixed layout; before the renderer was recorded: the JAX renderer)."""
    return family_env(scene["family"], scene["image_size"], scene["style"], scene["instances"],
                      scene.get("layout_set", "fixed"), scene.get("renderer", "jax"))  # fmt: skip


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
            rep(camera_poses), q, v, rep(scene.get("layout", 0)),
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
    env = scene_env(scene)
    if camera_poses is None:
        poses = meta["camera"]["poses_mount_mujoco"]
        camera_poses = np.stack([np.asarray(poses[name], np.float32) for name in rig.THIRD_PERSON])
    first, n = meta["first_record"], meta["num_steps"]
    records = [dataset.record(i) for i in range(first, first + n)]
    qpos = np.stack([r["sim"]["qpos"] for r in records])
    qvel = np.stack([r["sim"]["qvel"] for r in records])
    return render_episode(env, scene, qpos, qvel, camera_poses)


@functools.partial(jax.jit, static_argnames="level")
def _draw(seed: jax.Array, step: jax.Array, slots: jax.Array, level: str) -> tuple[jax.Array, jax.Array]:
    """Per slot of a global batch: a uniform [S] deciding re-rendering, and fresh camera poses [S, 2, 4, 4]."""

    def one(slot):
        key = jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), step), slot)
        poses = rig.sample_third_person_poses(jax.random.fold_in(key, 1), level)
        return jax.random.uniform(jax.random.fold_in(key, 0)), jnp.stack([poses[n] for n in rig.THIRD_PERSON])

    return jax.vmap(one)(slots)


class OnlineRerender:
    """Viewpoint augmentation while training (`data.rerender_online`): each sample of a batch is, with
    probability `probability`, rendered again from its stored simulator state (`sim/qpos`) with third-person
    camera poses freshly drawn at jitter level `jitter`; its `cameras` entries for agentview_left / right (RGB,
    depth in metres quantised to the stored millimetres, intrinsics, cam_to_base) are replaced, the wrist camera
    is kept. The draws are a pure function of (seed, batch step, slot in the global batch), so a resumed run sees
    the same views. Chosen samples are rendered per kitchen family in blocks of `chunk` (one compiled shape).

    `episodes`: the dataset's episode metadata (`DemoDataset.episodes`); every one must come from the kitchen
    simulator (have `scene`). Called on a batch's samples, each carrying `episode_id`, `step`, `sim`,
    `batch_step` and `batch_slot` (as `DemoDataset` and `Loader` provide them)."""

    def __init__(
        self, episodes: Sequence[dict], *, probability: float, jitter: str, seed: int, chunk: int = 16
    ) -> None:  # fmt: skip
        if not 0.0 <= probability <= 1.0:
            raise ValueError(f"data.rerender_online is a probability in [0, 1], got {probability}.")
        if jitter not in rig.JITTER:
            raise ValueError(f"data.rerender_jitter must be one of {sorted(rig.JITTER)}, got {jitter!r}.")
        no_scene = [e["episode_id"] for e in episodes if "scene" not in e]
        if no_scene:
            raise ValueError(
                f"episodes {no_scene[:5]} have no simulator scene (imported real-robot data?): online re-rendering "
                "needs demos collected in the kitchen simulator; set data.rerender_online=0 for this dataset."
            )
        self.episodes = {e["episode_id"]: e for e in episodes}
        self.probability, self.jitter, self.seed, self.chunk = probability, jitter, seed, chunk

    def draw(self, step: int, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(re-render? [S] bool, camera poses [S, 2, 4, 4] mount_from_camera, MuJoCo axes) for global-batch
        `slots` of batch `step`."""
        u, poses = jax.device_get(_draw(self.seed, step, jnp.asarray(slots, jnp.int32), self.jitter))
        return u < self.probability, poses

    def __call__(self, samples: Sequence[dict]) -> list[dict]:
        out = list(samples)
        if not samples or self.probability == 0.0:
            return out
        steps = {s["batch_step"] for s in samples}
        if len(steps) != 1:
            raise ValueError(f"samples of one batch come from batch steps {sorted(steps)}.")
        chosen, poses = self.draw(steps.pop(), np.asarray([s["batch_slot"] for s in samples]))
        groups: dict[tuple, list[int]] = {}
        for i in np.flatnonzero(chosen):
            scene = self.episodes[samples[i]["episode_id"]]["scene"]
            key = (scene["family"], scene["image_size"], scene["style"], scene["instances"],
                   scene.get("layout_set", "fixed"))  # fmt: skip
            groups.setdefault(key, []).append(int(i))
        for key, members in groups.items():
            env = family_env(*key)
            program = _render_program(env, rig.THIRD_PERSON)
            for start in range(0, len(members), self.chunk):
                block = members[start : start + self.chunk]
                rows = block + [block[-1]] * (self.chunk - len(block))  # pad to the compiled block size
                scenes = [self.episodes[samples[i]["episode_id"]]["scene"] for i in rows]
                obs = jax.device_get(program(
                    np.asarray([env.tasks.index(sc["task"]) for sc in scenes], np.int32),
                    np.asarray([sc["variant"] for sc in scenes], np.int32),
                    np.asarray([sc["mount_pos"] for sc in scenes], np.float32),
                    np.asarray([sc["palette"] for sc in scenes], np.int32),
                    poses[rows], np.stack([np.asarray(samples[i]["sim"]["qpos"], np.float32) for i in rows]),
                    np.stack([np.asarray(samples[i]["sim"]["qvel"], np.float32) for i in rows]),
                    np.asarray([sc.get("layout", 0) for sc in scenes], np.int32),
                ))  # fmt: skip
                for k, i in enumerate(block):
                    cameras = dict(samples[i]["cameras"])
                    for cam in rig.THIRD_PERSON:
                        where = f"episode {samples[i]['episode_id']} step {samples[i]['step']} camera {cam} (re-render)"
                        schema.check_depth_m(obs["depth"][cam][k], where=where)
                        cameras[cam] = {
                            "rgb": obs["images"][cam][k].astype(np.uint8),
                            "depth": schema.depth_to_m(schema.depth_to_mm(obs["depth"][cam][k])),
                            "intrinsics": obs["intrinsics"][cam][k].astype(np.float32),
                            "cam_to_base": obs["cam_to_base"][cam][k].astype(np.float32),
                        }  # fmt: skip
                    out[i] = {**samples[i], "cameras": cameras}
        return out
