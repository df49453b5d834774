"""Demonstration collection: scripted experts in batched kitchens -> a calibrated RGB-D dataset.

    python -m pointmap_jax.sim.collect --tasks all --episodes-per-task 50 --camera-jitter low --out data/kitchen_h50

For each kitchen family, batches of episodes (mixed tasks) run their experts on device; only the simulator
state (qpos, qvel), the actions and success are recorded per step. Successful episodes (cut at their first
successful step) are then rendered from the stored states with the episode's cameras — the same
`env.observe` that viewpoint re-rendering uses — validated and staged. Failed attempts are retried with new
seeds up to `--max-attempts` x N per task; attempt keys come from the collection stream of `sim.seeds`, so no
evaluation episode (`eval.py`, any seed) starts from a demo's scene. Re-running the same command resumes an
interrupted collection (staged episodes are kept; attempts continue from the last seed). `--rerender-views K`
adds K copies of every demo seen from freshly jittered third-person cameras (viewpoint augmentation at
collection time). `--layouts seen` draws each episode's kitchen from the varied training layouts (`sim.layouts`)
and `--spawn-deviation` moves the robot off its anchor by RoboCasa365's deviation; each episode's scene records
its layout index and mount position, so it re-renders exactly; `--renderer mjwarp` draws the frames with MuJoCo
Warp (the scene records which renderer did). Training-distribution settings: "seen" palettes and object instance
split "A". Writes `collection.json` (per-task attempts, successes and the expert success rate, wall time summed
over resumed runs) next to the dataset.
"""

import argparse
import functools
import json
import logging
import os
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from pointmap_jax.data.dataset import DatasetWriter
from pointmap_jax.progress import bar as progress_bar
from pointmap_jax.sim import cameras as rig
from pointmap_jax.sim import seeds
from pointmap_jax.sim.env import RENDERERS, KitchenEnv, make_env
from pointmap_jax.sim.rerender import jittered_poses, render_episode, scene_env
from pointmap_jax.sim.rollout import POLICY_KINDS, batched_reset, chunk_program, initial_experts
from pointmap_jax.sim.tasks import TASKS

log = logging.getLogger(__name__)
# control steps per device call (the host stops a batch once every env has succeeded); the evaluator's default
# execute_steps, so that the two share one compiled rollout program
CHUNK_STEPS = 25
MAX_WORKERS = 16  # encoding processes (a few ms of CPU per 3-camera step at 128²)


@functools.lru_cache(maxsize=4)
def _env(
    tasks: tuple[str, ...], jitter: str, image_size: int, layouts: str = "fixed",
    spawn_deviation_m: tuple[float, float] = (0.0, 0.0),
) -> KitchenEnv:  # fmt: skip
    return make_env(tasks, camera_jitter=jitter, image_size=image_size, style="seen", instances="A", layouts=layouts,
                    spawn_deviation_m=spawn_deviation_m)  # fmt: skip


def _scene(env: KitchenEnv, state, i: int, renderer: str) -> dict:
    """The stored scene of env i: what rebuilds its model and renders it again (`rerender.scene_env`), with the
    renderer that draws its frames (the physics env itself renders nothing)."""
    task_index = int(state.task[i])
    return {
        "task": env.tasks[task_index], "variant": int(state.variant[i]),
        "mount_pos": np.asarray(state.mount_pos[i]).tolist(), "palette": int(state.palette[i]),
        "family": TASKS[env.tasks[task_index]].family, "style": env.style, "instances": "A",
        "image_size": env.image_size, "layout_set": env.layout_set, "layout": int(state.layout[i]),
        "layouts": env.layouts, "spawn_deviation_m": list(env.spawn_deviation_m), "renderer": renderer,
    }  # fmt: skip


def _stage(writer, env, scene, qpos, qvel, actions, camera_poses, meta) -> None:
    episode = {
        # rendered by the program that re-renders stored episodes (`rerender.family_env`'s), so a stored frame
        # and its re-render are the same computation, bit for bit
        "observation": render_episode(
            scene_env(scene),
            scene,
            qpos,
            qvel,
            camera_poses,
        ),
        "action": actions.astype(np.float32),
        "language_instruction": env.instruction(env.tasks.index(scene["task"]), scene["variant"]),
        "sim": {"qpos": qpos.astype(np.float32), "qvel": qvel.astype(np.float32)},
    }
    # exact float32 values (JSON floats are float64): re-rendering needs the poses bit for bit
    poses = {name: np.asarray(camera_poses[j], np.float32).tolist() for j, name in enumerate(rig.THIRD_PERSON)}
    writer.add_episode(episode, {**meta, "scene": scene, "camera": {**meta["camera"], "poses_mount_mujoco": poses}})


def collect(
    tasks: list[str], episodes_per_task: int, camera_jitter: str, out: str | pathlib.Path, *, image_size: int = 128,
    batch: int = 32, seed: int = 0, max_attempts: int = 3, rerender_views: int = 0, progress: bool = True,
    workers: int | None = None, deadline: float | None = None, layouts: str = "fixed",
    spawn_deviation_m: tuple[float, float] = (0.0, 0.0), renderer: str = "jax",
) -> dict:  # fmt: skip
    """Collects `episodes_per_task` successful expert demos of every task into the dataset at `out`; returns
    the collection summary (also written to OUT/collection.json). `workers`: processes encoding the episodes
    (PNG, zlib) while the device simulates and renders the next ones (default: one per spare CPU core).
    `deadline` (a `time.monotonic()` time): no batch starts that would end past it (judged by the last batch's
    wall time); the episodes staged so far are kept and `OutOfTime` is raised (the same call resumes the
    collection). `renderer`: what draws the frames ("jax" or "mjwarp", `sim.env.make_env`), recorded in every
    episode's scene so that it re-renders exactly."""
    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be one of {RENDERERS}, got {renderer!r}.")
    if not tasks:
        raise ValueError("tasks is empty: name at least one task (sim.tasks.TASKS).")
    if camera_jitter not in rig.JITTER:
        raise ValueError(f"--camera-jitter must be one of {sorted(rig.JITTER)}, got {camera_jitter!r}")
    out = pathlib.Path(out)
    if workers is None:
        workers = min(max((os.cpu_count() or 1) - 1, 1), MAX_WORKERS)
    with DatasetWriter(out, image_size=(image_size, image_size), workers=workers) as writer:
        # leaving early (an error, Ctrl-C) still commits every episode encoded so far: a re-run resumes there
        return _collect(writer, tasks, episodes_per_task, camera_jitter, out, image_size, batch, seed, max_attempts,
                        rerender_views, progress, deadline, layouts, tuple(spawn_deviation_m), renderer)  # fmt: skip


class OutOfTime(RuntimeError):
    """The collection stopped at its deadline; what it staged is kept and a re-run resumes it."""


def _collect(writer, tasks, episodes_per_task, camera_jitter, out, image_size, batch, seed, max_attempts,
             rerender_views, progress, deadline, layouts, spawn_deviation_m, renderer) -> dict:  # fmt: skip
    # progress of earlier, interrupted runs: attempts per task and the wall time of their completed batches
    progress_path = out / "_staging" / "progress.json"
    earlier = json.loads(progress_path.read_text()) if progress_path.exists() else {"attempts": {}, "wall_s": 0.0}
    attempts, earlier_wall_s = earlier["attempts"], earlier["wall_s"]
    successes: dict[str, int] = {t: 0 for t in tasks}
    for meta in writer.staged():
        if meta["scene"]["task"] in successes and meta.get("view", 0) == 0:
            successes[meta["scene"]["task"]] += 1
    start = time.perf_counter()
    families: dict[str, list[str]] = {}
    for t in tasks:
        families.setdefault(TASKS[t].family, []).append(t)
    bar = progress_bar(total=len(tasks) * episodes_per_task, enabled=progress, desc="collect")
    bar.update(sum(min(n, episodes_per_task) for n in successes.values()))
    last_batch_s = 0.0
    for family_tasks in families.values():
        env = _env(tuple(family_tasks), camera_jitter, image_size, layouts, spawn_deviation_m)
        reset, advance = batched_reset(env), chunk_program(env, CHUNK_STEPS)
        jitter = jnp.asarray(rig.JITTER[camera_jitter], jnp.float32)
        family_batch = min(batch, sum(episodes_per_task - successes[t] for t in family_tasks))  # one compiled shape
        while True:
            queue = []
            for t in family_tasks:
                need = episodes_per_task - successes[t]
                budget = max_attempts * episodes_per_task - attempts.get(t, 0)
                queue += [t] * max(0, min(need, budget))
            if not queue:
                break
            # stop when the next batch would end past the deadline (it takes about as long as the last one)
            if deadline is not None and time.monotonic() + last_batch_s > deadline:
                bar.close()
                raise OutOfTime(
                    f"collection stopped at its deadline with {sum(successes.values())} of "
                    f"{len(tasks) * episodes_per_task} demos staged in {out}; run it again to resume"
                )
            batch_began = time.monotonic()
            queue = queue[:family_batch]
            queue += [queue[-1]] * (family_batch - len(queue))  # one compiled batch shape; extra copies are discarded
            episode_seeds, used = [], {}
            for t in queue:
                k = attempts.get(t, 0) + used.get(t, 0)
                used[t] = used.get(t, 0) + 1
                episode_seeds.append((t, k))
            keys = jnp.stack([seeds.episode_key("collect", seed, t, k) for t, k in episode_seeds])
            state = reset(keys, jnp.asarray([env.tasks.index(t) for t in queue], jnp.int32), jitter)
            # the evaluator's rollout program with the experts acting: each env stops at its first success or
            # its task's horizon, and every step's starting state and action are recorded
            ex, succeeded = initial_experts(family_batch), jnp.zeros(family_batch, bool)
            taken = jnp.zeros(family_batch, jnp.int32)
            horizons = jnp.asarray([TASKS[t].horizon for t in queue], jnp.int32)
            no_chunk, expert = jnp.zeros((family_batch, CHUNK_STEPS, 7)), jnp.int32(POLICY_KINDS.index("expert"))
            records, initial = [], state
            for c in range(-(-max(TASKS[t].horizon for t in queue) // CHUNK_STEPS)):
                # committed inputs on every call: fresh (uncommitted) ones on the first would compile it twice
                args = (state, ex, succeeded, taken, horizons, no_chunk, jax.random.key(c), expert)
                state, ex, succeeded, taken, trace, _ = advance(*jax.device_put(args, jax.devices()[0]))
                records.append(jax.device_get(trace))
                if bool(jnp.all(succeeded | (taken >= horizons))):
                    break
            qpos, qvel, actions, success = (np.concatenate([r[k] for r in records])
                                            for k in ("qpos", "qvel", "action", "succeeded"))  # fmt: skip
            counted: dict[str, int] = {}
            for i, t in enumerate(queue):
                counted[t] = counted.get(t, 0) + 1
                if counted[t] > used[t]:
                    continue  # padding copy
                won = np.flatnonzero(success[: TASKS[t].horizon, i])
                if won.size == 0 or successes[t] >= episodes_per_task:
                    continue
                n = int(won[0]) + 1
                scene = _scene(env, initial, i, renderer)
                poses = np.asarray(initial.camera_poses[i])
                meta = {
                    "seed": seeds.episode_seed("collect", seed, *episode_seeds[i]),
                    "success": True,
                    "view": 0,
                    "camera": {"jitter": camera_jitter},
                }
                _stage(writer, env, scene, qpos[:n, i], qvel[:n, i], actions[:n, i], poses, meta)
                for view in range(1, rerender_views + 1):
                    key = jax.random.fold_in(keys[i], 1000 + view)
                    fresh = jittered_poses(key, camera_jitter if camera_jitter != "none" else "low")
                    rerender_meta = {**meta, "view": view, "camera": {"jitter": camera_jitter, "rerendered": True}}
                    _stage(writer, env, scene, qpos[:n, i], qvel[:n, i], actions[:n, i], fresh, rerender_meta)
                successes[t] += 1
                bar.update(1)
            for t, k in used.items():
                attempts[t] = attempts.get(t, 0) + k
            last_batch_s = time.monotonic() - batch_began
            wall_s = earlier_wall_s + time.perf_counter() - start
            progress_path.write_text(json.dumps({"attempts": attempts, "wall_s": wall_s}))
            log.info("%s: %d demos of %d, %.0f s", "/".join(family_tasks), sum(successes.values()),
                     len(tasks) * episodes_per_task, wall_s)  # fmt: skip
            bar.set_postfix(expert_success=f"{sum(successes.values()) / max(sum(attempts.values()), 1):.2f}")
    bar.close()
    short = {t: successes[t] for t in tasks if successes[t] < episodes_per_task}
    version_dir = writer.finalize()
    per_task = {
        t: {"attempts": attempts.get(t, 0), "successes": successes[t],
            "success_rate": successes[t] / max(attempts.get(t, 0), 1)}
        for t in tasks
    }  # fmt: skip
    summary = {
        "tasks": per_task, "episodes_per_task": episodes_per_task, "camera_jitter": camera_jitter,
        "image_size": image_size, "layouts": layouts, "spawn_deviation_m": list(spawn_deviation_m),
        "renderer": renderer, "rerender_views": rerender_views, "seed": seed,
        "wall_s": earlier_wall_s + time.perf_counter() - start, "resumed_wall_s": earlier_wall_s,
        "dataset": str(version_dir), "bytes": sum(p.stat().st_size for p in version_dir.iterdir()),
        "short": short, "num_episodes": None, "num_steps": None,
        "backend": jax.default_backend(), "device": jax.devices()[0].device_kind,
    }  # fmt: skip
    episodes = json.loads((version_dir / "metadata.json").read_text())["episodes"]
    summary["num_episodes"], summary["num_steps"] = len(episodes), sum(e["num_steps"] for e in episodes)
    (out / "collection.json").write_text(json.dumps(summary, indent=1))
    if short:
        log.warning("fewer than %d demos for %s (expert too weak; see collection.json)", episodes_per_task, short)
    return summary


def main(argv=None) -> dict:
    from pointmap_jax.eval.tables import resolve_tasks

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", default="all", help="all | a category (doors, drawers, ...) | comma-separated names")
    parser.add_argument("--episodes-per-task", type=int, default=50)
    parser.add_argument("--camera-jitter", default="low", choices=sorted(rig.JITTER))
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--batch", type=int, default=32, help="environments stepped together")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-attempts", type=int, default=3, help="attempts per task, as a multiple of N")
    parser.add_argument("--rerender-views", type=int, default=0, help="extra jittered viewpoints per demo")
    parser.add_argument("--workers", type=int, default=None, help="encoding processes (default: spare CPU cores)")
    parser.add_argument("--layouts", default="fixed", choices=("fixed", "seen"), help="kitchen layouts (sim.layouts)")
    parser.add_argument("--spawn-deviation", type=float, nargs=2, default=(0.0, 0.0), metavar=("ALONG_M", "TOWARDS_M"),
                        help="robot placement deviation half-ranges; RoboCasa365's: 0.15 0.05")  # fmt: skip
    parser.add_argument("--renderer", default="jax", choices=RENDERERS, help="what draws the frames (sim.env)")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    summary = collect(
        resolve_tasks(args.tasks), args.episodes_per_task, args.camera_jitter, args.out, image_size=args.image_size,
        batch=args.batch, seed=args.seed, max_attempts=args.max_attempts, rerender_views=args.rerender_views,
        workers=args.workers, layouts=args.layouts, spawn_deviation_m=tuple(args.spawn_deviation),
        renderer=args.renderer,
    )  # fmt: skip
    print(json.dumps({k: v for k, v in summary.items() if k != "tasks"}, indent=1))
    return summary


if __name__ == "__main__":
    from pointmap_jax import runtime

    runtime.setup()
    main()
