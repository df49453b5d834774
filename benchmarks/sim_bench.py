"""Batched kitchen simulation throughput: env-steps/s (one 20 Hz control step = 25 MJX substeps) and
camera-frames/s (3 cameras, RGB-D) for several batch sizes.

    python -m benchmarks.sim_bench [--batch 1 8 64] [--image-size 128] [--steps 5] [--renderer jax mjwarp]

Steps and renders are timed separately (each jitted and vmapped over the batch, median of repeated runs
after warm-up, block_until_ready). With `--cull` the renderer culls geoms per pixel tile, and the unculled
render of the same states is timed in the same run for the ratio. With several `--renderer`s every one renders
the same states in the same run: its frames/s, env-steps/s with rendering, compile time (the first call) and the
device's peak memory after it (JAX's allocator, a running peak over the process, so a later renderer's includes
an earlier one's; MuJoCo Warp's own buffers are not in it), and each renderer's
agreement with the first one (geom ids and depth on the same pixels). Tasks: every task of one kitchen family
(`--family`), mixed in the batch.
"""

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp

from benchmarks.record import time_fn, write_record
from pointmap_jax.sim.env import RENDERERS, make_env
from pointmap_jax.sim.tasks import TASKS


def frames(obs: dict) -> tuple[dict, dict]:
    """What a rendered observation delivers: every camera's RGB and depth."""
    return obs["images"], obs["depth"]


def agreement(reference: dict, other: dict) -> dict:
    """How two renderers' frames of the same states agree, over every camera: the fraction of pixels with the same
    geom id, and the depth error (m) where both see the same geom (median, p99)."""
    same, errors = [], []
    for cam in reference["segmentation"]:
        ids_a, ids_b = reference["segmentation"][cam], other["segmentation"][cam]
        same.append(jnp.mean(ids_a == ids_b))
        both = (ids_a >= 0) & (ids_a == ids_b)
        errors.append(jnp.where(both, jnp.abs(reference["depth"][cam] - other["depth"][cam]), jnp.nan).ravel())
    errors = jnp.concatenate(errors)
    return {"geom_id_agreement": float(jnp.mean(jnp.stack(same))),
            "depth_error_median_m": float(jnp.nanmedian(errors)),
            "depth_error_p99_m": float(jnp.nanpercentile(errors, 99))}  # fmt: skip


def peak_bytes() -> int | None:
    stats = jax.devices()[0].memory_stats() or {}
    return stats.get("peak_bytes_in_use")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 8, 64])
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--steps", type=int, default=5, help="control steps per timed call (lax.scan)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--family", default="kitchen", choices=("kitchen", "kitchen_objects"))
    parser.add_argument("--tile-px", type=int, default=None, help="renderer tile side (default: the renderer's)")
    parser.add_argument("--tiles-per-step", type=int, default=None)
    parser.add_argument("--chunk", type=int, default=None, help="culled geoms tested at once")
    parser.add_argument("--cull", action="store_true", help="cull geoms per pixel tile (renderer.render's cull)")
    parser.add_argument("--renderer", nargs="+", default=["jax"], choices=RENDERERS,
                        help="renderers timed on the same states (the first: the agreement's reference)")  # fmt: skip
    args = parser.parse_args()
    tasks = [t for t in sorted(TASKS) if TASKS[t].family == args.family]
    options = {"tile_px": args.tile_px, "tiles_per_step": args.tiles_per_step, "chunk": args.chunk}
    options = {k: v for k, v in options.items() if v is not None} | ({"cull": True} if args.cull else {})
    env = make_env(tasks, camera_jitter="low", image_size=args.image_size, render_options=options)
    reset = jax.jit(jax.vmap(env.reset))

    @jax.jit
    def rollout(state, actions):
        def body(s, a):
            return jax.vmap(env.step)(s, a), None

        return jax.lax.scan(body, state, actions)[0].data.qpos

    # RGB and depth both returned: XLA drops whatever a program does not return (the shading, with depth alone)
    views = {name: env.with_renderer(name) for name in args.renderer}
    observes = {name: jax.jit(lambda s, v=view: frames(jax.vmap(v.observe)(s))) for name, view in views.items()}
    segmented = {
        name: jax.jit(jax.vmap(lambda s, v=view: v.observe(s, segmentation=True))) for name, view in views.items()
    }
    # with --cull, the unculled render of the same states is timed too: the renderer's gain from one run
    unculled = dataclasses.replace(env, render_options=tuple((k, v) for k, v in env.render_options if k != "cull"))
    observe_unculled = jax.jit(lambda s: frames(jax.vmap(unculled.observe)(s)))
    rows = []
    for batch in args.batch:
        state = reset(jax.random.split(jax.random.key(0), batch))
        actions = 0.3 * jax.random.normal(jax.random.key(1), (args.steps, batch, 7))
        step_t = time_fn(rollout, state, actions, warmup=1, repeats=args.repeats)
        renderers = {}
        for name, observe in observes.items():
            start = time.perf_counter()
            jax.block_until_ready(observe(state))
            compile_s = time.perf_counter() - start  # the first call: tracing, compilation (and MuJoCo Warp's context)
            render_t = time_fn(observe, state, warmup=1, repeats=args.repeats)
            renderers[name] = {
                "render_median_s": render_t["median_s"],
                "first_call_s": compile_s,
                "peak_bytes_in_use": peak_bytes(),
                "camera_frames_per_s": batch * len(env.cameras) / render_t["median_s"],
                "env_steps_per_s_with_rendering": batch / (step_t["median_s"] / args.steps + render_t["median_s"]),
            }
        if len(views) > 1:
            first, *others = args.renderer
            reference = segmented[first](state)
            for name in others:
                renderers[name]["agreement_with_" + first] = agreement(reference, segmented[name](state))
        main_r = renderers[args.renderer[0]]
        row = {
            "batch": batch,
            "image_size": args.image_size,
            "cameras": len(env.cameras),
            "step_median_s": step_t["median_s"],
            "render_median_s": main_r["render_median_s"],
            "env_steps_per_s": batch * args.steps / step_t["median_s"],
            "camera_frames_per_s": main_r["camera_frames_per_s"],
            "env_steps_per_s_with_rendering": main_r["env_steps_per_s_with_rendering"],
            "renderers": renderers,
        }
        rows.append(row)
        for name, r in renderers.items():
            agree = r.get("agreement_with_" + args.renderer[0], "")
            print(
                f"batch {batch:5d} {name:6s}: {row['env_steps_per_s']:9.1f} env-steps/s, "
                f"{r['camera_frames_per_s']:9.1f} frames/s, {r['env_steps_per_s_with_rendering']:9.1f} env-steps/s "
                f"with rendering (first call {r['first_call_s']:.1f} s) {agree}",
                flush=True,
            )
        # Written after every batch size (each a new record holding the rows so far): compilation grows with
        # the batch, and a run cut off by a time limit keeps what it measured.
        payload = {"family": args.family, "rows": rows, "steps_per_call": args.steps, "render_options": options,
                   "renderers": list(args.renderer)}  # fmt: skip
        path = write_record("sim_bench", payload)
        if args.cull:  # then the same record rewritten with the comparison (it compiles a second renderer)
            unculled_s = time_fn(observe_unculled, state, warmup=1, repeats=args.repeats)["median_s"]
            jax_s = renderers["jax"]["render_median_s"] if "jax" in renderers else row["render_median_s"]
            row |= {"render_median_s_unculled": unculled_s, "cull_speedup": unculled_s / jax_s}
            print(f"batch {batch:5d}: culling renders {row['cull_speedup']:.2f}x faster", flush=True)
            write_record("sim_bench", payload, path)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
