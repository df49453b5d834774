"""Training-data throughput: the grain loader on a demonstration dataset, with and without online viewpoint
re-rendering, against what the training step consumes.

    python -m benchmarks.loader_bench [--data data/kitchen_debug] [--batch 64] [--steps 20] [--threads 8]
        [--rerender 0 0.5] [--demand-samples-per-s X]

Each setting iterates `Loader.iterate` (PNG / zlib decoding on grain's threads, normalisation, tokenisation,
and with `--rerender p` the re-rendering of a fraction p of the samples from their stored simulator state on
the default device) for one warm-up batch (the re-render programs compile there), then --repeats runs of --steps
batches each; the record keeps the median samples/s of the runs (batches are prefetched, so single intervals
mean little). The demand is the training
step's samples/s: --demand-samples-per-s, else the newest `train_bench` record of this device (none on CPU).
"""

import argparse
import json
import statistics
import time

import jax

from benchmarks.record import RESULTS, write_record
from pointmap_jax.data import normalize as norm
from pointmap_jax.data.dataset import DemoDataset
from pointmap_jax.data.loader import Loader
from pointmap_jax.models.tokenizer import WordHashTokenizer
from pointmap_jax.training.config import KITCHEN_CAMERA_SLOTS


def demand_samples_per_s() -> dict | None:
    """The newest train_bench record of this device: its config, batch and samples/s."""
    kind = jax.devices()[0].device_kind.replace(" ", "-").lower()
    records = sorted(RESULTS.glob(f"train_bench_{kind}_*.json"))
    if not records:
        return None
    record = json.loads(records[-1].read_text())
    return {"source": records[-1].name, "config": record["config"], "batch": record["batch"],
            "samples_per_s": record["samples_per_s"]}  # fmt: skip


def measure(dataset, *, batch: int, steps: int, repeats: int, threads: int, rerender: float, seed: int = 0) -> dict:
    augment = None
    if rerender:
        from pointmap_jax.sim.rerender import OnlineRerender

        augment = OnlineRerender(dataset.episodes, probability=rerender, jitter="high", seed=seed)
    index = dataset.index
    stats = {"state": norm.compute_stats(index["state"]), "actions": norm.compute_stats(index["action"])}
    loader = Loader(
        dataset, global_batch=batch, seed=seed, camera_slots=KITCHEN_CAMERA_SLOTS, stats=stats, quantile=True,
        action_dim=32, augment_samples=augment,
    )  # fmt: skip
    start = time.perf_counter()
    batches = loader.iterate(0, 1 + repeats * steps, num_threads=threads)
    next(batches)
    first_s = time.perf_counter() - start
    rates = []
    for _ in range(repeats):
        begin = time.perf_counter()
        for _ in range(steps):
            next(batches)
        rates.append(batch * steps / (time.perf_counter() - begin))
    return {"rerender_online": rerender, "first_batch_s": first_s, "samples_per_s": statistics.median(rates),
            "samples_per_s_runs": rates}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/kitchen_debug")
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=8)
    parser.add_argument("--rerender", type=float, nargs="+", default=[0.0, 0.5])
    parser.add_argument("--demand-samples-per-s", type=float, default=None)
    args = parser.parse_args()
    words = WordHashTokenizer(48)
    dataset = DemoDataset(args.data, horizon=50, tokenize=lambda prompt, state: words.tokenize(prompt))
    results = []
    for p in args.rerender:
        results.append(
            measure(dataset, batch=args.batch, steps=args.steps, repeats=args.repeats, threads=args.threads, rerender=p)
        )
        print(json.dumps(results[-1]), flush=True)
    demand = demand_samples_per_s()
    if args.demand_samples_per_s is not None:
        demand = {"source": "--demand-samples-per-s", "samples_per_s": args.demand_samples_per_s}
    path = write_record("loader_bench", {
        "data": args.data, "image_size": list(dataset.image_size), "num_steps": len(dataset), "batch": args.batch,
        "steps": args.steps, "repeats": args.repeats, "threads": args.threads, "results": results, "demand": demand,
    })  # fmt: skip
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
