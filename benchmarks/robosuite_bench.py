"""Our kitchen against robosuite, the user's alternative, on the same CPU in one run: rendered env-steps/s.

    python -m benchmarks.robosuite_bench [--batch 8 16] [--devices 1 2] [--rounds 3] [--processes 1 2]

robosuite (from PyPI, in its own virtual environment `.cache/robosuite/venv`, created with uv on first use:
robosuite 1.5.2 needs mujoco 3.3, this project 4.x) runs its Panda on Lift and Door with its default
controller at 20 Hz and three 128 x 128 RGB-D cameras (agentview, sideview, robot0_eye_in_hand; MuJoCo's
OpenGL renderer through EGL), random actions, one environment per process, timed with 1 and with one process
per core running side by side. Our kitchen: every fixture task of the full kitchen mixed in the batch, `low`
camera jitter, one control step (IK + 25 MJX substeps) then an observation of its 3 cameras at 128 x 128
(RGB + depth, the renderer culling geoms per tile), jitted and vmapped over the batch (median of repeated
calls after warm-up, block_until_ready), on 1 CPU device and with the batch spread over one CPU device per core
(`KitchenEnv.spread`). Both are timed in `--rounds` rounds, back to back; the record holds every round and the
median of the rounds' ratios (best rendered env-steps/s of ours over robosuite's best).
"""

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
VENV = ROOT / ".cache" / "robosuite" / "venv"
ROBOSUITE_PINS = ("robosuite==1.5.2", "mujoco==3.3.7")
CAMERAS = ("agentview", "sideview", "robot0_eye_in_hand")


def robosuite_worker(task: str, steps: int, size: int, seed: int) -> dict:
    """Runs inside robosuite's venv (no jax here): steps/s of one robosuite env, with and without its cameras."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import numpy as np
    import robosuite

    out = {}
    for cameras in (True, False):
        env = robosuite.make(
            task, robots="Panda", has_renderer=False, has_offscreen_renderer=cameras, use_camera_obs=cameras,
            camera_names=list(CAMERAS), camera_heights=size, camera_widths=size, camera_depths=True,
            control_freq=20, horizon=10 * steps,
        )  # fmt: skip
        env.reset()
        rng = np.random.default_rng(seed)
        low, high = env.action_spec
        for _ in range(5):  # warm-up
            env.step(rng.uniform(low, high))
        # three timed blocks, their median rate: one run of 60 steps once measured 84 rendered steps/s against
        # 4-6 in every other run, so a single block is not trusted
        rates, wrist, changed = [], None, 0
        for _ in range(3):
            start = time.perf_counter()
            for _ in range(steps // 3):
                obs, *_ = env.step(rng.uniform(low, high))
                if cameras:  # the moving wrist camera's frame must change every step, or nothing was rendered
                    frame = obs["robot0_eye_in_hand_image"]
                    changed += wrist is not None and not np.array_equal(frame, wrist)
                    wrist = frame
            rates.append((steps // 3) / (time.perf_counter() - start))
        key = "steps_per_s_with_rendering" if cameras else "steps_per_s"
        out[key], out[key + "_blocks"] = float(np.median(rates)), rates
        if cameras:
            out["observation"] = {k: list(obs[k].shape) for k in obs if k.startswith(CAMERAS)}
            compared = 3 * (steps // 3) - 1
            if changed < compared:
                raise RuntimeError(f"robosuite ({task}): the wrist frame did not change in {compared - changed} of "
                                   f"{compared} steps, so it was not rendered")  # fmt: skip
        out["control_freq_hz"], out["timestep_s"] = env.control_freq, float(env.sim.model.opt.timestep)
        out["controller"] = type(env.robots[0].composite_controller).__name__
        env.close()
    return out


def _robosuite_python() -> pathlib.Path:
    python = VENV / "bin" / "python"
    if not python.exists():
        uv = ROOT / ".cache" / "bootstrap" / "bin" / "uv"
        if not uv.exists():
            raise FileNotFoundError(f"{uv} is missing: run `bash scripts/setup.sh` first (it installs uv there).")
        subprocess.run([str(uv), "venv", "--quiet", "--python", sys.executable, str(VENV)], check=True)
        subprocess.run([str(uv), "pip", "install", "--quiet", "--python", str(python), *ROBOSUITE_PINS], check=True)
    return python


def run_robosuite(task: str, steps: int, size: int, processes: int) -> dict:
    """`processes` robosuite workers side by side on `task`; their summed and per-process steps/s."""
    python = _robosuite_python()
    code = (
        "import json, sys; sys.path.insert(0, sys.argv[1]); from benchmarks.robosuite_bench import robosuite_worker;"
        "task, *ints = sys.argv[2:]; print('RESULT', json.dumps(robosuite_worker(task, *map(int, ints))))"
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("PYTHONPATH", None)
    procs = [
        subprocess.Popen(
            [str(python), "-c", code, str(ROOT), task, str(steps), str(size), str(seed)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for seed in range(processes)
    ]
    results = []
    for proc in procs:
        stdout, stderr = proc.communicate()
        lines = [line for line in stdout.splitlines() if line.startswith("RESULT ")]
        if proc.returncode or not lines:
            raise RuntimeError(f"robosuite worker ({task}) failed with code {proc.returncode}:\n{stderr[-2000:]}")
        results.append(json.loads(lines[-1][len("RESULT ") :]))
    return {
        "task": task,
        "processes": processes,
        "steps_per_s_with_rendering": sum(r["steps_per_s_with_rendering"] for r in results),
        "steps_per_s": sum(r["steps_per_s"] for r in results),
        "per_process": results,
    }


def kitchen_timer(batch: int, size: int, devices: int):
    """Our kitchen's programs at one batch size, the batch split over the first `devices` devices: one control
    step, and one control step then an observation (3 cameras), both vmapped and compiled here. Returns
    `measure(repeats) -> row` of env-steps/s without and with rendering."""
    import jax

    from benchmarks.record import time_fn
    from benchmarks.sim_bench import frames
    from pointmap_jax.sim.env import make_env
    from pointmap_jax.sim.tasks import TASKS

    tasks = [t for t in sorted(TASKS) if TASKS[t].family == "kitchen"]
    env = make_env(tasks, camera_jitter="low", image_size=size, render_options={"cull": True})
    env, spread = env.spread(jax.devices()[:devices])
    state = jax.jit(jax.vmap(env.reset))(jax.device_put(jax.random.split(jax.random.key(0), batch), spread))
    actions = jax.device_put(0.3 * jax.random.normal(jax.random.key(1), (batch, 7)), spread)
    step = jax.jit(jax.vmap(env.step))
    # RGB and depth both returned, as robosuite's camera observations hold both (XLA drops what is not returned)
    step_observe = jax.jit(lambda s, a: frames(jax.vmap(env.observe)(jax.vmap(env.step)(s, a))))
    jax.block_until_ready((step(state, actions), step_observe(state, actions)))

    def measure(repeats: int) -> dict:
        step_t = time_fn(step, state, actions, warmup=1, repeats=repeats)["median_s"]
        both_t = time_fn(step_observe, state, actions, warmup=1, repeats=repeats)["median_s"]
        return {
            "batch": batch, "devices": devices, "steps_per_s": batch / step_t,
            "steps_per_s_with_rendering": batch / both_t,
        }  # fmt: skip

    return measure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[8, 16], help="our kitchen's batch sizes")
    parser.add_argument(
        "--devices", type=int, nargs="+", default=[1, os.cpu_count() or 1],
        help="CPU devices the kitchen's batch is spread over (batches that do not divide are skipped)",
    )  # fmt: skip
    parser.add_argument("--robosuite-tasks", nargs="+", default=["Lift", "Door"])
    parser.add_argument("--robosuite-steps", type=int, default=60, help="timed steps per robosuite process")
    parser.add_argument("--processes", type=int, nargs="+", default=[1, os.cpu_count() or 1])
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=3, help="rounds of robosuite then kitchen timings")
    args = parser.parse_args()
    import jax

    from pointmap_jax import runtime

    jax.config.update("jax_num_cpu_devices", max(args.devices))  # before the CPU backend starts
    runtime.setup()
    from benchmarks.record import write_record

    timers = [
        kitchen_timer(batch, args.image_size, devices)
        for devices in sorted(set(args.devices))
        for batch in args.batch
        if batch % devices == 0
    ]
    # This VM's speed drifts by up to +-30% over minutes: each round times both simulators back to back, and the
    # ratio is taken per round, so a slow spell falls on both sides of one ratio.
    rounds = []
    for r in range(args.rounds):
        robosuite = []
        for task in args.robosuite_tasks:
            for n in sorted(set(args.processes)):
                row = run_robosuite(task, args.robosuite_steps, args.image_size, n)
                robosuite.append(row)
                print(f"round {r}: robosuite {task:5s} x{n} processes: {row['steps_per_s_with_rendering']:7.2f} "
                      f"rendered steps/s, {row['steps_per_s']:8.1f} without cameras", flush=True)  # fmt: skip
        kitchen = []
        for measure in timers:
            row = measure(args.repeats)
            kitchen.append(row)
            print(f"round {r}: kitchen batch {row['batch']:4d} on {row['devices']} devices: "
                  f"{row['steps_per_s_with_rendering']:7.2f} rendered env-steps/s, {row['steps_per_s']:8.1f} "
                  "without rendering", flush=True)  # fmt: skip
        best_ours = max(row["steps_per_s_with_rendering"] for row in kitchen)
        best_theirs = max(row["steps_per_s_with_rendering"] for row in robosuite)
        rounds.append({"robosuite": robosuite, "kitchen": kitchen, "ratio_rendered": best_ours / best_theirs})
        print(f"round {r}: ratio (our best rendered env-steps/s / robosuite's best): {best_ours / best_theirs:.2f}")
    payload = {
        "image_size": args.image_size,
        "cameras": 3,
        "rounds": rounds,
        "ratio_rendered_per_round": [row["ratio_rendered"] for row in rounds],
        "ratio_rendered": statistics.median(row["ratio_rendered"] for row in rounds),
    }
    print(f"ratio, median of {args.rounds} rounds: {payload['ratio_rendered']:.2f}")
    print(f"wrote {write_record('robosuite_bench', payload)}")


if __name__ == "__main__":
    main()
