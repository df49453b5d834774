"""Where an env-step's time goes: each stage of the kitchen's 20 Hz control step timed on its own, batched.

    python -m benchmarks.sim_profile [--batch 2048] [--family kitchen] [--image-size 128]

One control step = the IK solve + `substeps` MJX physics substeps (each: position stage = kinematics, inertia,
collision, constraint build; velocity, actuation and acceleration stages; constraint solve; integration), then
an observation = one render per camera. Every stage is jitted and vmapped over the batch on its own, fed the
state a real rollout reached (so contacts are live), and timed as the median of repeated calls after warm-up
(block_until_ready). Stages run alone miss the fusion across stage boundaries that `mjx.step` gets, so the
parts need not sum to the whole; the record keeps both. Per env-step microseconds = stage time / batch
(x substeps for the physics stages).
"""

import argparse

import jax
from mujoco import mjx

from benchmarks.record import time_fn, write_record
from pointmap_jax.sim import cameras as rig
from pointmap_jax.sim.controller import control_step, ee_pose_in_base, solve_ik, step_target
from pointmap_jax.sim.env import make_env
from pointmap_jax.sim.renderer import render
from pointmap_jax.sim.tasks import TASKS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=2048)
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--family", default="kitchen", choices=("kitchen", "kitchen_objects"))
    args = parser.parse_args()
    tasks = [t for t in sorted(TASKS) if TASKS[t].family == args.family]
    env = make_env(tasks, camera_jitter="low", image_size=args.image_size)
    substeps = max(1, round(1.0 / (env.controller.control_hz * float(env.mj_model.opt.timestep))))
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), args.batch))
    actions = 0.3 * jax.random.normal(jax.random.key(1), (3, args.batch, 7))
    step = jax.jit(jax.vmap(env.step))
    for a in actions:  # a few steps in, so the arm moves and contacts exist
        state = step(state, a)
    jax.block_until_ready(state)
    a0 = actions[0]

    def staged(fn):
        """fn(model, data, action) of one env -> jitted over the batch of states (the model carries the
        episode's fields, as in env.step)."""
        return jax.jit(jax.vmap(lambda s, a: fn(env.model(s), s.data, a)))

    def target(action, d):
        return step_target(action, *ee_pose_in_base(d, env.arm), env.controller)

    size = args.image_size
    stages = {
        "control step (IK + substeps)": (staged(lambda m, d, a: control_step(m, d, a, env.arm, env.controller)), 1),
        "IK solve": (staged(lambda m, d, a: solve_ik(m, d, env.arm, *target(a, d), env.controller)), 1),
        "physics substep (mjx.step)": (staged(lambda m, d, a: mjx.step(m, d)), substeps),
        "  position: kinematics + com": (staged(lambda m, d, a: mjx.com_pos(m, mjx.kinematics(m, d))), substeps),
        "  position: collision": (staged(lambda m, d, a: mjx.collision(m, d)), substeps),
        "  position: make_constraint": (staged(lambda m, d, a: mjx.make_constraint(m, d)), substeps),
        "  position: whole stage": (staged(lambda m, d, a: mjx.fwd_position(m, d)), substeps),
        "  velocity + actuation + acceleration": (
            staged(lambda m, d, a: mjx.fwd_acceleration(m, mjx.fwd_actuation(m, mjx.fwd_velocity(m, d)))), substeps),
        "  constraint solve": (staged(lambda m, d, a: mjx.solve(m, d)), substeps),
        "observe (3 cameras)": (jax.jit(jax.vmap(lambda s, a: env.observe(s)["depth"])), 1),
    }  # fmt: skip
    for c, cam in enumerate(env.cameras):

        def one_camera(s, a, c=c, fovy=rig.FOVY_DEG[cam]):
            s = env.pose_from_qpos(s)
            pos, rot, _ = env.camera_world_poses(s)
            return render(env.scene, s.data.geom_xpos, s.data.geom_xmat, pos[c], rot[c], fovy, size, size)[1]

        stages[f"  render {cam}"] = (jax.jit(jax.vmap(one_camera)), 1)
    rows = []
    for name, (fn, per_step) in stages.items():
        t = time_fn(fn, state, a0, warmup=1, repeats=args.repeats)
        us = 1e6 * t["median_s"] * per_step / args.batch
        rows.append({"stage": name, "median_s": t["median_s"], "calls_per_env_step": per_step,
                     "us_per_env_step": us})  # fmt: skip
        print(f"{name:40s} {t['median_s'] * 1e3:9.2f} ms/call  {us:8.1f} us per env-step", flush=True)
    record = {"family": args.family, "batch": args.batch, "image_size": size, "substeps": substeps,
              "ngeom": int(env.mj_model.ngeom), "npair": int(env.mj_model.npair), "rows": rows}  # fmt: skip
    print(f"wrote {write_record('sim_profile', record)}")


if __name__ == "__main__":
    main()
