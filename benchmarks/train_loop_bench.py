"""`train.py`'s loop on a small config, this tree against another checkout of the project (e.g. the commit
before a loop change), in alternating rounds: steps/s of each and their ratio per round.

    python -m benchmarks.train_loop_bench --baseline-tree /tmp/base [--config debug] [--steps 60] [--rounds 3]
        [--log-interval 10]

Each run is a fresh process (`train.py <config> --num-train-steps N`, logging every `--log-interval` steps, no
checkpoints) with the persistent compilation cache warm after the first round; its time per step is the median
of the logged seconds-per-step (each the mean over its interval) after the first 5 steps (compilation and
warm-up); a loop that reads the device only when it logs is measured with an interval above 1. A CPU's speed
drifts over minutes, so the trees alternate and the ratio is taken per round; the record holds every round and
the median ratio.
"""

import argparse
import json
import pathlib
import statistics
import subprocess
import sys
import tempfile

from benchmarks.record import write_record

ROOT = pathlib.Path(__file__).resolve().parent.parent


def run(tree: pathlib.Path, config: str, steps: int, log_interval: int) -> float:
    """Median seconds per step of `train.py` run from `tree`."""
    with tempfile.TemporaryDirectory() as tmp:
        argv = [sys.executable, "train.py", config, "--exp-name", "loop_bench", "--overwrite",
                f"--num-train-steps={steps}", f"--logging.log-interval={log_interval}", "--checkpoint.no-enabled",
                "--logging.no-save-camera-views", f"--checkpoint.base-dir={tmp}"]  # fmt: skip
        subprocess.run(argv, cwd=tree, check=True, capture_output=True, text=True)
        rows = [json.loads(line) for line in (pathlib.Path(tmp) / config / "loop_bench" / "metrics.jsonl").open()]
    return statistics.median(r["seconds_per_step"] for r in rows if r["step"] - log_interval >= 5)


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--baseline-tree", type=pathlib.Path, required=True, help="another checkout (git worktree)")
    parser.add_argument("--config", default="debug")
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--log-interval", type=int, default=10)
    args = parser.parse_args()
    rounds = []
    for _ in range(args.rounds):
        base = run(args.baseline_tree, args.config, args.steps, args.log_interval)
        this = run(ROOT, args.config, args.steps, args.log_interval)
        rounds.append({"baseline_s_per_step": base, "this_s_per_step": this, "speedup": base / this})
        print(rounds[-1], flush=True)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=args.baseline_tree, capture_output=True,
                          text=True).stdout.strip()  # fmt: skip
    record = {"config": args.config, "steps": args.steps, "log_interval": args.log_interval,
              "baseline_commit": head or None, "rounds": rounds,
              "speedup": statistics.median(r["speedup"] for r in rounds)}  # fmt: skip
    print(f"median speedup {record['speedup']:.3f}x; wrote {write_record('train_loop_bench', record)}")


if __name__ == "__main__":
    main()
