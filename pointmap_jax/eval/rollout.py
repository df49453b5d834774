"""Batched closed-loop evaluation: many environments (mixed tasks of one kitchen family) advance together.

Every `execute_steps` control steps the policy gives each live environment an action chunk; the env steps of
a chunk run on device in one `lax.scan`, environments freeze once they succeed (RoboCasa's any-time success
with early termination) or reach their task's horizon. Policies:

* `expert`: the scripted experts (`sim.experts`), acting every step inside the scan (no host round trip);
* `random`: uniform actions in [-1, 1] with a random gripper; `zero`: no motion, gripper open;
* a trained checkpoint (`serving.Policy`): once per chunk, one `infer_batch` call for the whole batch through
  exactly the serving transforms (normalisation from the checkpoint's assets, geometry on device inside
  `sample_actions`); an object with only `infer(obs)` is called per live env.

Camera protocols: `fixed` (RoboCasa's reference poses), `randomized` (per-episode `low` jitter, the paper's
randomised evaluation), `randomized_high` and `randomized_extreme` (twice and three times its spread: the
camera-shift sweep's larger steps), `unseen` (the named held-out placement `cameras.unseen_pose`).
`ablate="images"` is the blind control: the policy gets constant all-zero RGB and depth from every camera (the
calibration and the robot state as usual) while the scene runs as usual; a policy that does no better than its
blind self is not using its cameras. `layouts` and `spawn_deviation_m` vary the kitchens as `sim.env.make_env`
does; each episode records its layout index and mount position. Episode keys come from
the evaluation stream of `sim.seeds` (disjoint from the demo collector's), and every episode records its seed
[stream, seed, task index, episode index], camera poses and step count.
"""

import dataclasses
import functools
import logging
import math
import pathlib
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from pointmap_jax.data.schema import kitchen_state
from pointmap_jax.progress import bar as progress_bar
from pointmap_jax.sim import cameras as rig
from pointmap_jax.sim import seeds
from pointmap_jax.sim.env import RENDERERS, KitchenEnv, make_env
from pointmap_jax.sim.rollout import POLICY_KINDS, batched_reset, chunk_program, initial_experts
from pointmap_jax.sim.tasks import TASKS

CAMERA_PROTOCOLS = {"fixed": "none", "randomized": "low", "randomized_high": "high", "randomized_extreme": "extreme",
                    "unseen": "none"}  # fmt: skip
ABLATIONS = ("none", "images")
BUILTIN_POLICIES = ("expert", "random", "zero")
log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    tasks: tuple[str, ...]
    episodes: int = 50
    cameras: str = "fixed"
    execute_steps: int = 25
    seed: int = 0
    image_size: int = 128
    max_steps: int | None = None  # cap on every task's horizon (smoke runs); None = RoboCasa's horizons
    style: str = "unseen"  # the held-out palettes, as RoboCasa evaluates on its two held-out styles
    instances: str = "B"  # held-out object instances
    videos: int = 0  # episodes per task recorded as mp4 (the first ones)
    ablate: str = "none"  # "images": the blind control (constant zero RGB and depth to the policy)
    layouts: str = "fixed"  # kitchen layouts (`sim.layouts`): "fixed", or the held-out "unseen" / training "seen"
    spawn_deviation_m: tuple[float, float] = (0.0, 0.0)  # robot placement deviation (env.make_env)
    renderer: str = "jax"  # what draws the policy's frames: "jax" or "mjwarp" (MuJoCo Warp; env.make_env)

    def __post_init__(self):
        if self.cameras not in CAMERA_PROTOCOLS:
            raise ValueError(f"cameras must be one of {sorted(CAMERA_PROTOCOLS)}, got {self.cameras!r}")
        if self.ablate not in ABLATIONS:
            raise ValueError(f"ablate must be one of {ABLATIONS}, got {self.ablate!r}")
        if self.renderer not in RENDERERS:
            raise ValueError(f"renderer must be one of {RENDERERS}, got {self.renderer!r}")
        if self.episodes < 1 or self.execute_steps < 1:
            raise ValueError("episodes and execute_steps must be >= 1")


def _reset_batch(env: KitchenEnv, config: EvalConfig, family_tasks: list[str]):
    """-> (states, horizon [B] int32, per-episode records) for config.episodes episodes of every task."""
    keys, task_ids, meta = [], [], []
    for name in family_tasks:
        index = env.tasks.index(name)
        keys.append(seeds.episode_keys("eval", config.seed, name, range(config.episodes)))
        task_ids += [index] * config.episodes
        meta += [
            {"task": name, "seed": seeds.episode_seed("eval", config.seed, name, i)} for i in range(config.episodes)
        ]
    keys = jnp.concatenate(keys)
    jitter = jnp.asarray(rig.JITTER[CAMERA_PROTOCOLS[config.cameras]], jnp.float32)
    state = batched_reset(env)(keys, jnp.asarray(task_ids, jnp.int32), jitter)
    if config.cameras == "unseen":
        unseen = jnp.stack([jnp.asarray(rig.unseen_pose(name)) for name in rig.THIRD_PERSON])
        state = state.replace(camera_poses=jnp.broadcast_to(unseen, state.camera_poses.shape))
    horizon = env.horizons[state.task]
    if config.max_steps is not None:
        horizon = jnp.minimum(horizon, config.max_steps)
    return state, horizon, meta


@functools.lru_cache(maxsize=8)
def _batched_observe(env: KitchenEnv):
    return jax.jit(jax.vmap(env.observe))


def model_observation(env: KitchenEnv, obs: dict, i: int, ablate: str = "none") -> dict:
    """Env observation (batched, on host) of env i -> the policy server's observation dict. `ablate="images"`:
    every camera's RGB and depth replaced by zeros (the blind control; the calibration stays)."""
    blind = ablate == "images"
    cameras = {
        c: {
            "rgb": np.zeros_like(obs["images"][c][i]) if blind else np.asarray(obs["images"][c][i]),
            "depth": np.zeros(obs["depth"][c][i].shape, np.float32)
            if blind
            else np.asarray(obs["depth"][c][i], np.float32),
            "intrinsics": np.asarray(obs["intrinsics"][c][i]),
            "cam_to_base": np.asarray(obs["cam_to_base"][c][i]),
        }
        for c in env.cameras
    }
    ee_pos = np.asarray(obs["ee_pos"][i], np.float32)
    if "state" in obs:  # the whole batch's, computed at once (one call instead of one per env)
        state = np.asarray(obs["state"][i])
    else:
        state = kitchen_state(ee_pos, np.asarray(obs["ee_quat"][i]), np.asarray(obs["gripper"][i]))
    return {"cameras": cameras, "state": state, "ee_pos": ee_pos}


def evaluate(config: EvalConfig, policy: str | object = "expert", *, progress: bool = True,
             prompt_fn: Callable[[str], dict] | None = None, video_dir: str | None = None) -> list[dict]:  # fmt: skip
    """Runs config.episodes episodes of every task; returns one record per episode. `policy` is a builtin name
    or an object with `infer(obs) -> {"actions": [H, 7]}` (e.g. `serving.Policy`); `prompt_fn(instruction)`
    gives the prompt keys of its observation (default: a `prompt` string). With config.videos = K, the first K
    episodes of every task are written to `video_dir` as mp4 (their record's `video`)."""
    if config.videos and video_dir is None:
        raise ValueError("config.videos > 0 needs a video_dir")
    if isinstance(policy, str) and policy not in BUILTIN_POLICIES:
        raise ValueError(f"policy must be one of {BUILTIN_POLICIES} or a Policy object, got {policy!r}")
    families: dict[str, list[str]] = {}
    for name in config.tasks:
        families.setdefault(TASKS[name].family, []).append(name)
    records: list[dict] = []
    for family_tasks in families.values():
        env = _env(tuple(family_tasks), config.image_size, config.style, config.instances, config.layouts,
                   tuple(config.spawn_deviation_m))  # fmt: skip
        records += _evaluate_family(env, config, policy, family_tasks, progress, prompt_fn, video_dir)
    return records


@functools.lru_cache(maxsize=8)
def _env(tasks: tuple[str, ...], image_size: int, style: str, instances: str, layouts: str = "fixed",
         spawn_deviation_m: tuple[float, float] = (0.0, 0.0)) -> KitchenEnv:  # fmt: skip
    """One env (and so one set of compiled programs) per configuration and process: evaluating several camera
    protocols (only the reset differs: it draws the poses) or policies in a row compiles once."""
    return make_env(tasks, image_size=image_size, style=style, instances=instances, layouts=layouts,
                    spawn_deviation_m=spawn_deviation_m)  # fmt: skip


def _evaluate_family(env, config, policy, family_tasks, progress, prompt_fn, video_dir):
    # the physics runs in `env`'s programs whatever draws the frames: `view` observes its states
    view = env.with_renderer(config.renderer)
    device = jax.devices()[0]
    # Committed to one device from the start, like the chunks' (advance's) outputs: the `unseen` protocol's camera
    # poses are made in `_reset_batch`, uncommitted, and would compile the observation a second time.
    state, horizon, meta = _reset_batch(env, config, family_tasks)
    state = jax.device_put(state, device)
    recorded = [i for i, m in enumerate(meta) if m["seed"][3] < config.videos]
    trajectories = [np.asarray(state.data.qpos)[recorded]]  # [chunk steps, recorded envs, nq] blocks
    kind = policy if isinstance(policy, str) else "model"
    batched = kind == "model" and hasattr(policy, "infer_batch")
    advance = chunk_program(env, config.execute_steps)
    kind_index = jnp.int32(POLICY_KINDS.index(kind))
    observe = _batched_observe(view)
    n = state.task.shape[0]
    ex = initial_experts(n)
    succeeded, steps = jnp.zeros(n, bool), jnp.zeros(n, jnp.int32)
    headroom = np.full(n, np.iinfo(np.int32).max)  # least contact headroom over each episode's states
    chunks = math.ceil(int(jnp.max(horizon)) / config.execute_steps)
    key = jax.random.key(config.seed)
    prompts = [
        env.instruction(int(t), int(v)) for t, v in zip(np.asarray(state.task), np.asarray(state.variant), strict=True)
    ]
    bar = progress_bar(range(chunks), enabled=progress, desc=f"eval {config.cameras}")
    for c in bar:
        live = np.asarray(~succeeded & (steps < horizon))
        if not live.any():
            break
        chunk = jnp.zeros((n, config.execute_steps, 7))
        if kind == "model":
            obs = jax.device_get(observe(state))
            obs["state"] = kitchen_state(obs["ee_pos"], obs["ee_quat"], obs["gripper"])
            actions = np.zeros((n, config.execute_steps, 7), np.float32)
            requests = []
            for i in range(n) if batched else np.flatnonzero(live):
                request = model_observation(env, obs, i, config.ablate)
                request.update(prompt_fn(prompts[i]) if prompt_fn else {"prompt": prompts[i]})
                requests.append(request)
            if batched:  # one model call for the whole batch (a fixed shape: finished envs ride along)
                out = policy.infer_batch(requests)[:, : config.execute_steps, :7]
                actions[:, : out.shape[1]] = out
            else:
                for i, request in zip(np.flatnonzero(live), requests, strict=True):
                    out = np.asarray(policy.infer(request)["actions"])[: config.execute_steps, :7]
                    actions[i, : len(out)] = out
            chunk = jnp.asarray(actions)
        # Every argument committed to one device: the first chunk's fresh arrays are otherwise uncommitted and
        # the later chunks' (advance's outputs) committed, and jit compiles the whole rollout program twice.
        args = jax.device_put((state, ex, succeeded, steps, horizon, chunk, jax.random.fold_in(key, c), kind_index),
                              device)  # fmt: skip
        state, ex, succeeded, steps, trace, room = advance(*args)
        headroom = np.minimum(headroom, np.asarray(room))
        if recorded:  # the qpos after each step: the next step's starting qpos, and the chunk's last state
            after = jnp.concatenate([trace["qpos"][1:], state.data.qpos[None]])
            trajectories.append(np.asarray(after[:, np.asarray(recorded)]))
        bar.set_postfix(success=f"{float(jnp.mean(succeeded)):.2f}", live=int(live.sum()))
        if progress and not bar.interactive:  # a log file: one plain line per chunk
            log.info("eval %s %s: chunk %d/%d, %d envs live, success %.2f", config.cameras, "/".join(family_tasks),
                     c + 1, chunks, int(live.sum()), float(jnp.mean(succeeded)))  # fmt: skip
    camera_poses = np.asarray(state.camera_poses)
    at_limit = [f"{m['task']} #{m['seed'][3]}" for m, room in zip(meta, headroom, strict=True) if room <= 0]
    if at_limit:
        log.warning("%d episodes reached the kitchen's contact limit, so their physics may have dropped a "
                    "penetrating contact (raise kitchen.MAX_CONTACT_POINTS): %s", len(at_limit),
                    ", ".join(at_limit[:10]))  # fmt: skip
    if recorded:
        from pointmap_jax.eval.videos import episode_frames, write_mp4

        qpos = np.concatenate([trajectories[0][None], *trajectories[1:]])  # [1 + steps, recorded, nq]
        for j, i in enumerate(recorded):
            scene = {"task": meta[i]["task"], "variant": int(state.variant[i]), "palette": int(state.palette[i]),
                     "mount_pos": np.asarray(state.mount_pos[i]), "layout": int(state.layout[i])}  # fmt: skip
            frames = episode_frames(view, scene, qpos[: int(steps[i]) + 1, j], camera_poses[i])
            name = f"{meta[i]['task']}_{meta[i]['seed'][3]:03d}_{'success' if succeeded[i] else 'fail'}.mp4"
            meta[i]["video"] = str(write_mp4(pathlib.Path(video_dir) / name, frames))
    for i, m in enumerate(meta):
        m.update(
            success=bool(succeeded[i]), steps=int(steps[i]), instruction=prompts[i], cameras=config.cameras,
            contact_headroom=None if headroom[i] == np.iinfo(np.int32).max else int(headroom[i]), ablate=config.ablate,
            renderer=view.renderer,
            layout_set=env.layout_set, layout=int(state.layout[i]), mount_pos=np.asarray(state.mount_pos[i]).tolist(),
            palette=int(state.palette[i]), variant=int(state.variant[i]),
            camera_poses={name: camera_poses[i, j].round(5).tolist() for j, name in enumerate(rig.THIRD_PERSON)},
        )  # fmt: skip
    return meta
