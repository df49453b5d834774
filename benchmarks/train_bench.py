"""`train.py`'s own loop on a full-size config for N steps: step time, samples/s, MFU, peak memory.

    python -m benchmarks.train_bench --config pi05_kitchen_pointmap --steps 20 --batch 32

Randomly initialised weights (no openpi checkpoint is at hand on the benchmark machine), the synthetic
calibrated RGB-D source (128 x 128 cameras, geometry computed in the step), no checkpoint writes. Reports the
median of the logged seconds-per-step after the first (compiling) step.
"""

import argparse
import dataclasses
import statistics
import tempfile

import jax

import configs
from benchmarks.record import write_record
from pointmap_jax.training.config import CheckpointConfig, DataConfig, LoggingConfig, WeightsConfig
from pointmap_jax.training.train_loop import train


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="pi05_kitchen_pointmap")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--batch", type=int, default=32)
    args = parser.parse_args()
    base = configs.get_config(args.config)
    config = dataclasses.replace(
        base,
        exp_name="bench",
        batch_size=args.batch,
        num_train_steps=args.steps,
        data=DataConfig(kind="synthetic", image_size=128, num_examples=4 * args.batch),
        weights=WeightsConfig("none"),
        checkpoint=CheckpointConfig(enabled=False, base_dir=tempfile.mkdtemp()),
        logging=LoggingConfig(log_interval=1, save_camera_views=False),
        overwrite=True,
    )
    records = train(config)
    timed = records[1:]
    step_s = statistics.median(r["seconds_per_step"] for r in timed)
    memory = jax.devices()[0].memory_stats() or {}
    result = {
        "config": args.config,
        "batch": args.batch,
        "steps": args.steps,
        "median_step_s": step_s,
        "samples_per_s": args.batch / step_s,
        "mfu": statistics.median(r["mfu"] for r in timed),
        "tflops_per_device": statistics.median(r["tflops_per_device"] for r in timed),
        "peak_memory_bytes": memory.get("peak_bytes_in_use"),
        "losses": [r["loss"] for r in records],
    }
    print({k: v for k, v in result.items() if k != "losses"})
    print(f"wrote {write_record('train_bench', result)}")


if __name__ == "__main__":
    main()
