"""Full-size pi0.5 (or pi0, SmolVLA) on one accelerator: sample_actions latency and training-step time / MFU.

    python -m benchmarks.model_bench [--batch 32] [--latency-batch 1] [--num-steps 10] [--repeats 10]
        [--config pi05|pi0|smolvla] [--geometry none pointmap plucker ...] [--peak-tflops 989] [--breakdown]

Randomly initialised weights (timing does not depend on their values), 3 cameras at 224 x 224, bf16
compute with float32 master weights, AdamW, remat `nothing_saveable`. Inference uses bf16 weights, as
openpi's policy loader does. MFU = analytic model FLOPs (`models/flops.py`, unit-tested against XLA's cost
analysis) / step time / peak dense bf16 FLOP/s of the device (H100 SXM datasheet: 989 TFLOP/s). SmolVLA
(smolvla_base's dimensions, images resized with padding to its 512 px tower) has no analytic count yet, so its
rows carry no FLOPs or MFU (XLA's cost analysis counts a scanned layer once: it is no substitute; the records of
2026-12-17 that carry `flops_source: xla_cost_analysis` undercount for that reason).
Each `--geometry` kind (RGB-only `none`, the pointmap tower, the baselines) is measured in the same run.
Geometry inputs are computed inside the jitted call from depth, K and cam_to_base, as in training.
`--breakdown` (pi0 / pi0.5) also times the prefix alone (both towers and the LLM pass that fills the KV cache) and a
1-step sample; one denoising step is the N-step and 1-step programs' difference over N - 1.
"""

import argparse
import dataclasses
import gc

import jax
import jax.numpy as jnp
from flax import nnx

from benchmarks.record import time_fn, write_record
from pointmap_jax import geometry as geo
from pointmap_jax.models import flops, policies
from pointmap_jax.models.attention import ATTENTION
from pointmap_jax.models.geometry_encoders import GeometryConfig
from pointmap_jax.models.observation import Observation, preprocess_observation
from pointmap_jax.models.pi0 import Pi0Config
from pointmap_jax.models.smolvla import SmolVLAConfig
from pointmap_jax.training.optimizer import OptimizerConfig, ScheduleConfig, make_optimizer
from pointmap_jax.training.train_step import init_train_state, make_train_step


def fake_batch(config: policies.ModelConfig, batch: int, key: jax.Array) -> tuple[Observation, jax.Array]:
    keys = jax.random.split(key, 5)
    slots = config.image_keys
    images = {k: jax.random.uniform(keys[0], (batch, 224, 224, 3), minval=-1, maxval=1) for k in slots}
    intrinsics = jnp.broadcast_to(jnp.asarray(geo.intrinsics_from_fovy(60.0, 224, 224)), (batch, 3, 3))
    cam_to_base = jnp.broadcast_to(jnp.eye(4).at[:3, 3].set(jnp.array([-0.5, 0.3, 1.0])), (batch, 4, 4))
    obs = Observation(
        images=images,
        image_masks={k: jnp.ones(batch, bool) for k in slots},
        depth={k: jax.random.uniform(keys[4], (batch, 224, 224), minval=0.3, maxval=2.5) for k in slots},
        intrinsics=dict.fromkeys(slots, intrinsics),
        cam_to_base=dict.fromkeys(slots, cam_to_base),
        ee_pos=jnp.zeros((batch, 3)).at[:, 2].set(1.0),
        state=jax.random.normal(keys[1], (batch, config.action_dim)),
        tokenized_prompt=jax.random.randint(keys[2], (batch, config.max_token_len), 0, 1000),
        tokenized_prompt_mask=jnp.arange(config.max_token_len)[None].repeat(batch, 0) < 40,
    )
    return obs, jax.random.normal(keys[3], (batch, config.action_horizon, config.action_dim))


def _analytic(config: policies.ModelConfig) -> bool:
    return policies.family(config).train_step_flops is not None


def bench_latency(
    config: policies.ModelConfig, batch: int, num_steps: int, repeats: int, breakdown: bool = False
) -> dict:
    model = policies.make_model(config, rngs=nnx.Rngs(0))
    graphdef, params = nnx.split(model, nnx.Param)
    params = jax.tree.map(lambda x: x.astype(jnp.bfloat16), params)
    obs, _ = fake_batch(config, batch, jax.random.key(1))

    @jax.jit
    def sample(params, obs, rng):
        return nnx.merge(graphdef, params).sample_actions(rng, obs, num_steps=num_steps)

    timing = time_fn(sample, params, obs, jax.random.key(2), warmup=3, repeats=repeats)
    count = flops.sample_flops(config, batch, num_steps) if _analytic(config) else None
    row = {"batch": batch, "num_steps": num_steps, **timing, "flops": count}
    if breakdown and _analytic(config):
        parts = _latency_breakdown(config, graphdef, params, obs, repeats)
        if num_steps > 1:
            parts["denoise_step_s"] = (timing["median_s"] - parts["one_step_sample_median_s"]) / (num_steps - 1)
        row["breakdown"] = parts
    del params, model
    return row


def _latency_breakdown(config, graphdef, params, obs, repeats: int) -> dict:
    """Where one sample_actions call goes: the prefix alone (preprocessing, both towers, the LLM pass that fills
    the KV cache) and a 1-step sample; bench_latency takes one denoising step from the 1-step and N-step programs'
    difference."""

    @jax.jit
    def prefix(params, obs, rng):
        model = nnx.merge(graphdef, params)
        obs = preprocess_observation(obs, config.image_keys, config.image_resolution)
        return model.prefill(obs, rng)

    @jax.jit
    def one_step(params, obs, rng):
        return nnx.merge(graphdef, params).sample_actions(rng, obs, num_steps=1)

    prefix_s = time_fn(prefix, params, obs, jax.random.key(2), warmup=3, repeats=repeats)["median_s"]
    one_step_s = time_fn(one_step, params, obs, jax.random.key(2), warmup=3, repeats=repeats)["median_s"]
    return {"prefix_median_s": prefix_s, "one_step_sample_median_s": one_step_s}


def _failure(batch: int, err: Exception, **extra) -> dict:
    """A train step that could not be measured at `batch`, as the record's row (an OOM is a result, not a crash)."""
    return {"batch": batch, "error": f"{type(err).__name__}: {str(err)[:500]}", **extra}


def bench_train_step(config: policies.ModelConfig, batch: int, repeats: int, peak_flops: float) -> dict:
    model = policies.make_model(config, rngs=nnx.Rngs(0))
    graphdef, params = nnx.split(model, nnx.Param)
    del model
    tx = make_optimizer(OptimizerConfig(), ScheduleConfig())
    state = init_train_state(params, tx, ema=False)
    obs, actions = fake_batch(config, batch, jax.random.key(1))
    rng = jax.random.key(3)
    # Compiled ahead of time so the step's own memory need (this kind, this batch) is read off XLA's buffer
    # assignment; the allocator's peak below is the process's, over every kind measured so far.
    step = jax.jit(make_train_step(graphdef, tx), donate_argnums=0).lower(state, obs, actions, rng).compile()
    analysis = step.memory_analysis()
    step_bytes = None
    if analysis is not None:
        step_bytes = (
            analysis.argument_size_in_bytes + analysis.output_size_in_bytes + analysis.temp_size_in_bytes
            - analysis.alias_size_in_bytes
        )  # fmt: skip

    holder = {"state": state}

    def run():
        holder["state"], metrics = step(holder["state"], obs, actions, rng)
        return metrics["loss"]

    try:
        timing = time_fn(run, warmup=2, repeats=repeats)
    except Exception as err:  # out of memory while running: the row keeps what XLA planned for the step
        limit = (jax.devices()[0].memory_stats() or {}).get("bytes_limit")
        return _failure(batch, err, step_memory_bytes=step_bytes, device_memory_bytes=limit)
    model_flops = flops.train_step_flops(config, batch) if _analytic(config) else None
    achieved = None if model_flops is None else model_flops / timing["median_s"]
    memory = jax.devices()[0].memory_stats() or {}
    return {
        "batch": batch,
        **timing,
        "samples_per_s": batch / timing["median_s"],
        "model_flops_per_step": model_flops,
        "tflops_per_s": None if achieved is None else achieved / 1e12,
        "mfu": None if achieved is None else achieved / peak_flops,
        "step_memory_bytes": step_bytes,
        "process_peak_memory_bytes": memory.get("peak_bytes_in_use"),
        "device_memory_bytes": memory.get("bytes_limit"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="pi05", choices=("pi05", "pi0", "smolvla"))
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--latency-batch", type=int, default=1)
    parser.add_argument("--num-steps", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--peak-tflops", type=float, default=989.0, help="device peak dense bf16 TFLOP/s")
    parser.add_argument(
        "--geometry",
        nargs="+",
        default=["none", "pointmap"],
        choices=("none", "pointmap", "plucker", "plucker_depth", "depth", "pointcloud"),
    )
    parser.add_argument("--attention", default="einsum", choices=ATTENTION, help="attention kernel (Pi0Config)")
    parser.add_argument("--skip-train", action="store_true")
    parser.add_argument("--breakdown", action="store_true", help="also time the prefix alone and a 1-step sample")
    parser.add_argument("--tiny", action="store_true", help="tiny dummy variants: a CPU smoke run of this script")
    args = parser.parse_args()

    if args.config == "smolvla":
        import configs

        base = configs.TINY_SMOLVLA if args.tiny else SmolVLAConfig(dtype="bfloat16", remat_policy="nothing_saveable")
    else:
        base = Pi0Config(pi05=args.config == "pi05", attention=args.attention)
        if args.tiny:
            base = Pi0Config.from_variants(
                paligemma_variant="dummy", action_expert_variant="dummy", siglip_variant="dummy/14", pi05=base.pi05,
                vocab_size=1024, attention=args.attention,
            )  # fmt: skip
    record = {"config": args.config, "attention": args.attention if args.config != "smolvla" else "einsum",
              "batch": args.batch, "latency_batch": args.latency_batch, "kinds": {}}  # fmt: skip
    path = None
    for kind in args.geometry:
        geometry = GeometryConfig(kind, fusion="concat" if kind == "pointcloud" else "add")
        config = dataclasses.replace(base, geometry=geometry)
        row = {"geometry": dataclasses.asdict(geometry)}
        row["latency"] = bench_latency(config, args.latency_batch, args.num_steps, args.repeats, args.breakdown)
        print(f"[{kind}] sample_actions batch {args.latency_batch}, {args.num_steps} steps: "
              f"{row['latency']['median_s'] * 1e3:.1f} ms (median of {args.repeats})", flush=True)  # fmt: skip
        if "breakdown" in row["latency"]:
            print(f"[{kind}] breakdown (s): {row['latency']['breakdown']}", flush=True)
        record["kinds"][kind] = row
        path = write_record("model_bench", record, path)  # rewritten after each result: partial runs keep them
        if not args.skip_train:
            try:
                row["train_step"] = bench_train_step(config, args.batch, args.repeats, args.peak_tflops * 1e12)
            except Exception as err:  # it failed to compile at this batch
                row["train_step"] = _failure(args.batch, err)
            t = row["train_step"]
            if "error" in t:
                planned = (
                    ""
                    if t.get("step_memory_bytes") is None
                    else f" (step planned {t['step_memory_bytes'] / 2**30:.1f} GiB)"
                )
                print(f"[{kind}] train step failed{planned}: {t['error']}", flush=True)
                gc.collect()  # the failed attempt's buffers go with its traceback
            else:
                mfu = "" if t["mfu"] is None else f", {t['tflops_per_s']:.0f} TFLOP/s, MFU {100 * t['mfu']:.1f}%"
                print(f"[{kind}] train step batch {args.batch}: {t['median_s'] * 1e3:.1f} ms, "
                      f"{t['samples_per_s']:.1f} samples/s{mfu}, step memory "
                      f"{(t['step_memory_bytes'] or 0) / 2**30:.1f} GiB", flush=True)  # fmt: skip
        path = write_record("model_bench", record, path)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
