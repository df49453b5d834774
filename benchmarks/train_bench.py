"""`train.py`'s own loop on a full-size config for N steps: step time, samples/s, MFU, peak memory.

    python -m benchmarks.train_bench --config pi05_kitchen_pointmap --steps 20 --batch 64 32 16

Randomly initialised weights (no openpi checkpoint is at hand on the benchmark machine), the synthetic
calibrated RGB-D source (128 x 128 cameras, geometry computed in the step), no checkpoint writes. Reports the
median of the logged seconds-per-step after the first (compiling) step. `--batch` lists candidate batch sizes,
largest first: the first that fits the device is run, and each that ran out of memory is recorded as such.
"""

import argparse
import dataclasses
import gc
import statistics
import tempfile

import jax

import configs
from benchmarks.record import write_record
from pointmap_jax.training.config import CheckpointConfig, DataConfig, LoggingConfig, WeightsConfig
from pointmap_jax.training.train_loop import train


def _is_out_of_memory(err: Exception) -> bool:
    text = str(err)
    return "RESOURCE_EXHAUSTED" in text or "Out of memory" in text or "out of memory" in text


def run(config_name: str, batch: int, steps: int) -> dict:
    base = configs.get_config(config_name)
    config = dataclasses.replace(
        base,
        exp_name="bench",
        batch_size=batch,
        num_train_steps=steps,
        data=DataConfig(kind="synthetic", image_size=128, num_examples=4 * batch),
        weights=WeightsConfig("none"),
        checkpoint=CheckpointConfig(enabled=False, base_dir=tempfile.mkdtemp()),
        logging=LoggingConfig(log_interval=1, save_camera_views=False),
        overwrite=True,
    )
    records = train(config)
    timed = records[1:]
    step_s = statistics.median(r["seconds_per_step"] for r in timed)
    memory = jax.devices()[0].memory_stats() or {}
    return {
        "batch": batch,
        "steps": steps,
        "median_step_s": step_s,
        "samples_per_s": batch / step_s,
        "mfu": statistics.median(r["mfu"] for r in timed),
        "tflops_per_device": statistics.median(r["tflops_per_device"] for r in timed),
        "peak_memory_bytes": memory.get("peak_bytes_in_use"),
        "device_memory_bytes": memory.get("bytes_limit"),
        "losses": [r["loss"] for r in records],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="pi05_kitchen_pointmap")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--batch", type=int, nargs="+", default=[32], help="candidates, largest first")
    args = parser.parse_args()
    out_of_memory = []
    result = None
    for batch in sorted(args.batch, reverse=True):
        try:
            result = run(args.config, batch, args.steps)
            break
        except Exception as err:
            if not _is_out_of_memory(err):
                raise
            print(f"batch {batch}: out of device memory ({str(err).splitlines()[0][:200]})", flush=True)
            out_of_memory.append(batch)
        gc.collect()  # the failed attempt's arrays go with its traceback
    if result is None:
        raise SystemExit(f"no batch size in {args.batch} fits the device")
    result = {"config": args.config, **result, "out_of_memory_batches": out_of_memory}
    print({k: v for k, v in result.items() if k != "losses"})
    print(f"wrote {write_record('train_bench', result)}")


if __name__ == "__main__":
    main()
