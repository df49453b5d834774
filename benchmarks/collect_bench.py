"""Demo collection on this machine: the kitchen H50 set (50 expert demos per task, `low` camera jitter) or a
part of it, with wall time, dataset size and per-task expert success during collection.

    python -m benchmarks.collect_bench [--tasks all] [--episodes-per-task 50] [--batch 256] --out /tmp/kitchen_h50

The dataset itself is written to --out (not into the record); the record keeps `collection.json`'s summary.
Re-running the command on the same --out resumes an interrupted collection; `wall_s` then sums the completed
batches of every run (`resumed_wall_s`: the part before the last resume).
"""

import argparse
import logging

from benchmarks.record import write_record
from pointmap_jax.eval.tables import resolve_tasks
from pointmap_jax.sim.collect import collect


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="all")
    parser.add_argument("--episodes-per-task", type=int, default=50)
    parser.add_argument("--camera-jitter", default="low")
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    summary = collect(resolve_tasks(args.tasks), args.episodes_per_task, args.camera_jitter, args.out,
                      image_size=args.image_size, batch=args.batch, progress=False)  # fmt: skip
    path = write_record("collect_bench", {"batch": args.batch, **summary})
    print(f"wall {summary['wall_s']:.1f} s, {summary['bytes'] / 2**30:.2f} GiB, {summary['num_episodes']} episodes; "
          f"wrote {path}")  # fmt: skip


if __name__ == "__main__":
    main()
