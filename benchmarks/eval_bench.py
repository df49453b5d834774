"""Batched closed-loop evaluation of the scripted experts: every task x N episodes under each camera
protocol, with wall times; the expert success table of issue F/G.

    python -m benchmarks.eval_bench [--episodes 50] [--tasks all] [--cameras fixed randomized unseen]
        [--layouts fixed|seen|unseen] [--spawn-deviation ALONG_M TOWARDS_M]

Each protocol is one `pointmap_jax.eval.rollout.evaluate` call (all tasks of a kitchen family batched together).
The first call of each env configuration includes compilation; `compile_included` says so, and the protocol
is then run a second time when `--repeat` is given to report the warm wall time. Also runs under the
training distribution (seen palettes, instance split A) with `--train-dist`; in varied kitchens (RoboCasa-like
layouts, `sim.layouts`) with `--layouts`, and with the robot off its anchor by `--spawn-deviation` (RoboCasa365's:
0.15 0.05).
The persistent compilation cache is on (`pointmap_jax.runtime`): a protocol run after another, or a second call
on the same machine, loads the compiled rollout programs instead of compiling them again (`cache_dir` in the
record).
"""

import argparse
import time

import jax

from benchmarks.record import write_record
from pointmap_jax import runtime
from pointmap_jax.eval import rollout, tables


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="all")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--cameras", nargs="+", default=["fixed", "randomized", "unseen"])
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--repeat", action="store_true", help="run each protocol twice, report the warm time")
    parser.add_argument("--train-dist", action="store_true", help="seen palettes and instance split A (training)")
    parser.add_argument("--layouts", default="fixed", choices=("fixed", "seen", "unseen"))
    parser.add_argument("--spawn-deviation", type=float, nargs=2, default=(0.0, 0.0), metavar=("ALONG_M", "TOWARDS_M"))
    args = parser.parse_args()
    runtime.setup()
    tasks = tables.resolve_tasks(args.tasks)
    runs = []
    for cameras in args.cameras:
        config = rollout.EvalConfig(tasks=tasks, episodes=args.episodes, cameras=cameras, image_size=args.image_size,
                                    layouts=args.layouts, spawn_deviation_m=tuple(args.spawn_deviation),
                                    **({"style": "seen", "instances": "A"} if args.train_dist else {}))  # fmt: skip
        timings = []
        for _ in range(2 if args.repeat else 1):
            start = time.perf_counter()
            episodes = rollout.evaluate(config, "expert", progress=False)
            timings.append(time.perf_counter() - start)
        summary = tables.summarize(episodes)
        runs.append({
            "cameras": cameras, "episodes_per_task": args.episodes, "tasks": len(tasks),
            "wall_s": timings, "compile_included": [True] + [False] * (len(timings) - 1),
            "summary": summary, "table": tables.markdown_table(summary, f"Scripted experts, cameras {cameras}"),
            "env_steps": sum(e["steps"] for e in episodes),
            # per task, the least contact headroom over its episodes (None: no contact group was truncated)
            "contact_headroom": {
                t: min(
                    (e["contact_headroom"] for e in episodes
                     if e["task"] == t and e["contact_headroom"] is not None),
                    default=None,
                )
                for t in tasks
            },
        })  # fmt: skip
        print(runs[-1]["table"], f"\nwall {timings} s", flush=True)
        # One record per protocol, written as soon as it finishes, so a run cut off by a time limit keeps
        # the protocols it completed.
        path = write_record("eval_bench", {"policy": "expert", "style": config.style, "instances": config.instances,
                                           "layouts": config.layouts,
                                           "spawn_deviation_m": list(config.spawn_deviation_m),
                                           "cache_dir": jax.config.jax_compilation_cache_dir,
                                           "runs": runs[-1:]})  # fmt: skip
        print(f"wrote {path}", flush=True)


if __name__ == "__main__":
    main()
