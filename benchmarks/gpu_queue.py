"""The GPU run book's queue: the project's accelerator work in priority order, as resumable stages under one
time budget. `scripts/gpu_run.sh` installs the carried wheels and calls this; send the same command again (to
the same warm machine) and it continues where the last call stopped.

    python -m benchmarks.gpu_queue [--budget-s 540] [--state DIR] [--out DIR] [--dry] [--only STAGE ...]

Each stage is one benchmark or study command, run as a subprocess under the time left in the budget. Its
benchmark records go to `STATE/records/` (`BENCH_RESULTS_DIR`), its log to `STATE/logs/`, and its outcome to
`STATE/queue.json`; a stage that finished is never run again, a study stage that stopped inside its budget
(exit 75) continues in the next call, and any other stage that failed or ran out of time is tried once more
before the queue moves past it. A stage is started only when the budget left covers its `min_s` (what it has
been seen to need), so a short lease is not spent on a stage that cannot finish; it is left for the next call.
At the end, and after every stage, `OUT/gpu_records.tar.gz` packs the records, the logs, the queue state and
the study's report (everything small; no data or checkpoints) and `OUT/queue.json` says what ran.

Order, and why: the speed records first (sim, model, train loop: about 8 minutes together, and they settle
two issues' goals; the two renderers side by side once warp-lang is staged), then the expert tables under fixed
cameras, in varied kitchens and under randomized cameras (about 5-7 minutes each; the objects family is too slow
for the CPU), then the CPU study's drawers on the GPU with longer training (`gpu_drawers_varied`, the smaller and
more decisive question: does the RGB arm learn to look given the steps?) and its arms from a second training
seed (their spread), then the door and drawer GPU study
(about 40 minutes in resumable calls), then the unseen-camera expert table and the rest (the H50 collection, the
full-size closed-loop evaluation, plucker_depth's training step).
`--dry` runs the same queue with tiny sizes on any machine (the CPU included): the check that every command
in it still parses and runs.
"""

import argparse
import dataclasses
import importlib.util
import json
import os
import pathlib
import subprocess
import sys
import tarfile
import time

EX_TEMPFAIL = 75  # a study stopped inside its budget: run again
_MAX_ATTEMPTS = 2  # a non-resumable stage that failed or timed out is tried this often, then skipped
_RESERVE_S = 15.0  # kept back from the budget for packing the records


@dataclasses.dataclass(frozen=True)
class Stage:
    """One command of the queue. `argv` is run as `python -m <argv...>`; `min_s` is the least budget it is
    started with; `resumable` stages (the study) get the budget left as `--budget-s` and may exit 75; a stage
    that `requires` a module (warp, carried in parts) is passed over, still pending, until it imports."""

    name: str
    argv: tuple[str, ...]
    min_s: float
    resumable: bool = False
    requires: str | None = None  # a module that must import (else the stage waits for a later call)


def stages(state: pathlib.Path, dry: bool) -> list[Stage]:
    """The queue in order. `dry` gives every command tiny sizes (a CPU smoke run of the whole queue)."""
    study_out, drawers_out = str(state / "study"), str(state / "study_drawers")
    drawers_seed_out = str(state / "study_drawers_seed43")
    drawers_seed44_out = str(state / "study_drawers_seed44")
    drawers_seed45_out = str(state / "study_drawers_seed45")
    if dry:
        return [
            Stage("sim", ("benchmarks.sim_bench", "--batch", "2", "--steps", "1", "--repeats", "1",
                          "--image-size", "16", "--cull"), 30),
            Stage("sim_renderers", ("benchmarks.sim_bench", "--batch", "2", "--steps", "1", "--repeats", "1",
                                    "--image-size", "16", "--renderer", "jax", "mjwarp"), 30, requires="warp"),
            Stage("model", ("benchmarks.model_bench", "--tiny", "--geometry", "none", "pointmap", "--breakdown",
                            "--batch", "2", "--repeats", "1", "--num-steps", "2"), 30),
            Stage("train_loop", ("benchmarks.train_bench", "--config", "debug_pointmap", "--steps", "3",
                                 "--batch", "2"), 30),
            Stage("experts_fixed", ("benchmarks.eval_bench", "--episodes", "1", "--tasks", "CloseDrawer",
                                    "--cameras", "fixed", "--image-size", "16"), 30),
            Stage("study_drawers", ("pointmap_jax.tools.study", "gpu_drawers_varied", "--dry", "--out", drawers_out),
                  30, resumable=True),
            Stage("study_drawers_seed43", ("pointmap_jax.tools.study", "gpu_drawers_varied_seed43", "--dry", "--out",
                                           drawers_seed_out), 30, resumable=True),
            Stage("study_drawers_seed44", ("pointmap_jax.tools.study", "gpu_drawers_varied_seed44", "--dry", "--out",
                                           drawers_seed44_out), 30, resumable=True),
            Stage("study_drawers_seed45", ("pointmap_jax.tools.study", "gpu_drawers_varied_seed45", "--dry", "--out",
                                           drawers_seed45_out), 30, resumable=True),
            Stage("study", ("pointmap_jax.tools.study", "gpu_doors_drawers", "--dry", "--out", study_out), 30,
                  resumable=True),
        ]  # fmt: skip
    experts = [
        Stage(f"experts_{cameras}", ("benchmarks.eval_bench", "--episodes", "50", "--cameras", cameras), 300)
        for cameras in ("fixed", "randomized", "unseen")
    ]
    # The same table in kitchens that vary (issue R): the 10 training layouts and RoboCasa365's spawn deviation;
    # against experts_fixed it says whether the experts keep their success when the kitchen moves.
    varied = ("--layouts", "seen", "--spawn-deviation", "0.15", "0.05")
    experts_varied = Stage(
        "experts_varied", ("benchmarks.eval_bench", "--episodes", "50", "--cameras", "fixed", *varied), 300
    )
    return [
        Stage("sim", ("benchmarks.sim_bench", "--batch", "256", "2048", "--steps", "5", "--repeats", "3", "--cull"),
              150),
        # issue T: the JAX ray caster and MuJoCo Warp on the same states (once warp-lang's parts are staged)
        Stage("sim_renderers", ("benchmarks.sim_bench", "--batch", "256", "2048", "--steps", "5", "--repeats", "3",
                                "--renderer", "jax", "mjwarp"), 200, requires="warp"),
        Stage("model", ("benchmarks.model_bench", "--geometry", "none", "--breakdown", "--attention", "cudnn",
                        "--repeats", "5"), 150),
        # the pointmap kind in a process of its own: XLA plans 63.4 GiB for its train step at batch 32 (H200), under
        # the H100's 75.6 GiB, but run after the `none` kind in one process it found no 20.5 GiB block free
        Stage("model_pointmap", ("benchmarks.model_bench", "--geometry", "pointmap", "--breakdown", "--attention",
                                 "cudnn", "--repeats", "5"), 150),
        # the batch-1 latency with the default (einsum) attention, to set beside the cuDNN stage's from the same machine
        Stage("model_einsum", ("benchmarks.model_bench", "--geometry", "none", "pointmap", "--breakdown",
                               "--skip-train", "--repeats", "5"), 120),
        Stage("train_loop", ("benchmarks.train_bench", "--config", "pi05_kitchen_pointmap", "--batch", "32", "16", "8",
                             "--steps", "20"), 150),
        experts[0], experts_varied, experts[1],
        # issue R: the CPU study's micro RGB arm trained longer: does it learn to look given the steps?
        Stage("study_drawers", ("pointmap_jax.tools.study", "gpu_drawers_varied", "--out", drawers_out), 90,
              resumable=True),
        # the same arms from a second training seed: their spread between seeds
        Stage("study_drawers_seed43", ("pointmap_jax.tools.study", "gpu_drawers_varied_seed43", "--out",
                                       drawers_seed_out), 90, resumable=True),
        # and a third seed, so that the spread is measured from three runs rather than two
        Stage("study_drawers_seed44", ("pointmap_jax.tools.study", "gpu_drawers_varied_seed44", "--out",
                                       drawers_seed44_out), 90, resumable=True),
        # a fourth seed: the pooled camera-shift comparison over four training runs per arm
        Stage("study_drawers_seed45", ("pointmap_jax.tools.study", "gpu_drawers_varied_seed45", "--out",
                                       drawers_seed45_out), 90, resumable=True),
        Stage("study", ("pointmap_jax.tools.study", "gpu_doors_drawers", "--out", study_out), 90, resumable=True),
        experts[2],
        Stage("collect_h50", ("benchmarks.collect_bench", "--episodes-per-task", "50", "--out",
                              str(state / "collect_h50")), 300),
        Stage("eval_model", ("benchmarks.eval_model_bench", "--episodes", "50"), 300),
        Stage("train_plucker_depth", ("benchmarks.train_bench", "--config", "pi05_kitchen_plucker_depth",
                                      "--batch", "32", "16", "8", "--steps", "20"), 150),
    ]  # fmt: skip


class Queue:
    """The outcome of every stage, kept in STATE/queue.json between calls."""

    def __init__(self, state: pathlib.Path):
        self.path = state / "queue.json"
        self.entries: dict[str, dict] = json.loads(self.path.read_text()) if self.path.exists() else {}

    def get(self, name: str) -> dict:
        return self.entries.setdefault(name, {"status": "pending", "attempts": 0, "wall_s": 0.0})

    def save(self) -> None:
        self.path.write_text(json.dumps(self.entries, indent=1) + "\n")


def run_stage(stage: Stage, entry: dict, left_s: float, state: pathlib.Path, python: str) -> None:
    """Runs one stage under `left_s` seconds and updates its `entry` (status, attempts, wall time, exit code)."""
    argv = [python, "-m", *stage.argv]
    if stage.resumable:
        argv += ["--budget-s", f"{left_s - 30:.0f}"]  # its start-up and the stop's last writes inside left_s
    env = os.environ | {"BENCH_RESULTS_DIR": str(state / "records"), "PYTHONUNBUFFERED": "1"}
    log_path = state / "logs" / f"{stage.name}.log"
    print(f"[gpu_queue] {stage.name}: {' '.join(stage.argv)} (budget {left_s:.0f} s)", flush=True)
    start = time.monotonic()
    with log_path.open("a") as log:
        log.write(f"\n=== {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())} {' '.join(argv)}\n")
        log.flush()
        # The study gets its budget itself and stops cleanly; the hard limit only catches a stuck process.
        limit = left_s + (60.0 if stage.resumable else 0.0)
        try:
            code = subprocess.run(argv, stdout=log, stderr=subprocess.STDOUT, env=env, timeout=limit).returncode
        except subprocess.TimeoutExpired:
            code = "timeout"
    wall = time.monotonic() - start
    entry["wall_s"] += wall
    entry["exit"] = code
    if code == 0:
        entry["status"] = "done"
    elif stage.resumable and code == EX_TEMPFAIL:
        entry["status"] = "resume"
    else:
        entry["attempts"] += 1
        entry["status"] = "failed" if entry["attempts"] >= _MAX_ATTEMPTS else "retry"
    tail = log_path.read_text().splitlines()[-6:]
    print(f"[gpu_queue] {stage.name}: {entry['status']} (exit {code}, {wall:.0f} s)", *tail, sep="\n  ", flush=True)


def pack(state: pathlib.Path, out: pathlib.Path) -> pathlib.Path:
    """OUT/gpu_records.tar.gz: records, logs, queue state and the studies' small outputs (no data, no checkpoints)."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "gpu_records.tar.gz"
    with tarfile.open(path, "w:gz") as tar:
        for name in ("records", "logs", "queue.json"):
            if (state / name).exists():
                tar.add(state / name, arcname=name)
        for study in sorted(d for d in state.glob("study*") if d.is_dir()):
            for item in sorted(study.iterdir()):
                if item.name not in ("data", "checkpoints"):
                    tar.add(item, arcname=f"{study.name}/{item.name}")
    (out / "queue.json").write_text((state / "queue.json").read_text())
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--budget-s", type=float, default=540.0, help="this call's wall-time budget")
    parser.add_argument("--state", default=None, help="where stages keep their state (default /tmp/pointmap_gpu)")
    parser.add_argument("--out", default=None, help="where the packed records go (default $OUT, else STATE/out)")
    parser.add_argument("--dry", action="store_true", help="tiny sizes: a smoke run of the whole queue")
    parser.add_argument("--only", nargs="+", default=None, help="run only these stages (in queue order)")
    args = parser.parse_args(argv)
    start = time.monotonic()
    state = pathlib.Path(args.state or ("/tmp/pointmap_gpu_dry" if args.dry else "/tmp/pointmap_gpu"))
    out = pathlib.Path(args.out or os.environ.get("OUT") or state / "out")
    for sub in ("records", "logs"):
        (state / sub).mkdir(parents=True, exist_ok=True)
    queue_stages = stages(state, args.dry)
    known = [s.name for s in queue_stages]
    if args.only and set(args.only) - set(known):
        parser.error(f"--only: unknown stage(s) {sorted(set(args.only) - set(known))}; the queue: {known}")
    queue = Queue(state)
    complete = True
    for stage in queue_stages:
        if args.only and stage.name not in args.only:
            continue
        entry = queue.get(stage.name)
        if entry["status"] in ("done", "failed"):
            print(f"[gpu_queue] {stage.name}: {entry['status']} earlier, skipped", flush=True)
            continue
        if stage.requires and importlib.util.find_spec(stage.requires) is None:
            print(f"[gpu_queue] {stage.name}: needs {stage.requires}, not installed (stage its wheel): later call",
                  flush=True)  # fmt: skip
            complete = False
            continue
        left = args.budget_s - (time.monotonic() - start) - _RESERVE_S
        if left < stage.min_s:
            print(f"[gpu_queue] {stage.name}: {left:.0f} s left < {stage.min_s:.0f} s it needs: next call", flush=True)
            complete = False
            break
        run_stage(stage, entry, left, state, sys.executable)
        queue.save()
        pack(state, out)
        if entry["status"] != "done" and entry["status"] != "failed":
            complete = False
            if entry["status"] == "resume":  # the study used the budget: nothing after it fits this call
                break
    queue.save()
    path = pack(state, out)
    summary = {name: queue.get(name)["status"] for name in known if not args.only or name in args.only}
    print(f"[gpu_queue] {json.dumps(summary)}; packed {path} ({path.stat().st_size / 1e6:.2f} MB)", flush=True)
    return 0 if complete else EX_TEMPFAIL


if __name__ == "__main__":
    sys.exit(main())
