"""The scripted experts' driver: each task's expert (`Task.expert`, in its task file) computes waypoints
(`tasks.waypoints`) from privileged simulator state, and `expert_action(env, state, expert)` follows them,
batched with vmap, producing the env's 7-D actions at 20 Hz.

The expert moves the TCP towards the active waypoint (P-control, clipped to the action's +-0.05 m / +-0.5 rad per
step; the base frame is the world's, translated) and advances when it is within the waypoint's tolerance or its
step budget runs out; after the last waypoint it holds. The waypoints are recomputed from the state every step
until a latching waypoint freezes them (`ExpertState.frozen`).
"""

import dataclasses

import jax
import jax.numpy as jnp

from pointmap_jax.geometry import mat_to_axis_angle
from pointmap_jax.sim.tasks import TASKS
from pointmap_jax.sim.tasks.waypoints import MAX_WAYPOINTS, Waypoints, hand_rotation


def expert_waypoints(env, state) -> Waypoints:
    """The current waypoints of this env's task (its `Task.expert`), padded to MAX_WAYPOINTS."""
    h, d, v = env.handles_for(state.layout), state.data, state.variant
    fns = [TASKS[t].expert for t in env.tasks]
    sizes = {t: jax.eval_shape(lambda f=f: f(h, d, v)).pos.shape[0] for t, f in zip(env.tasks, fns, strict=True)}
    too_long = {t: k for t, k in sizes.items() if k > MAX_WAYPOINTS}
    if too_long:
        raise ValueError(f"experts {too_long} have more than MAX_WAYPOINTS = {MAX_WAYPOINTS} waypoints; raise it.")
    width = MAX_WAYPOINTS

    def padded(f):
        def run(h, data, variant):
            w = f(h, data, variant)
            k = w.pos.shape[0]
            pad = width - k
            return jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)]), w)

        return run

    branches = [lambda dv, f=f: padded(f)(h, dv[0], dv[1]) for f in fns]
    return jax.lax.switch(state.task, branches, (d, v))


@jax.tree_util.register_dataclass
@dataclasses.dataclass
class ExpertState:
    phase: jax.Array  # int32 active waypoint
    timer: jax.Array  # int32 steps spent on it
    frozen: Waypoints  # [MAX_WAYPOINTS] the list as it was when the last latching waypoint was entered
    is_frozen: jax.Array  # bool: follow `frozen` instead of the list recomputed from the state

    @classmethod
    def init(cls) -> "ExpertState":
        zeros = lambda *shape, dtype=jnp.float32: jnp.zeros((MAX_WAYPOINTS, *shape), dtype)
        frozen = Waypoints(pos=zeros(3), grip=zeros(), yaw=zeros(), pitch=zeros(), speed=zeros(), tol=zeros(),
                           budget=zeros(dtype=jnp.int32), latch=zeros(dtype=bool),
                           straight=zeros(dtype=bool))  # fmt: skip
        return cls(phase=jnp.zeros((), jnp.int32), timer=jnp.zeros((), jnp.int32), frozen=frozen,
                   is_frozen=jnp.zeros((), bool))  # fmt: skip


def position_step(error: jax.Array, pos_scale: float, speed: jax.Array) -> jax.Array:
    """The action's position part [3] for a TCP position error [3] (m, base frame): error / pos_scale, scaled down
    as a whole so that no axis exceeds `speed`. It keeps its direction: clipping each axis on its own sent the
    hand off a diagonal approach line, its unsaturated axes done first (a tilted descent onto a box came 4-6 mm off
    the line across the fingers and a pad landed on the box's top edge); the arrival time is the same. The carries
    (`_carry`) move straight; the fixture experts keep the per-axis clip they were tuned with (pushing a single
    door closed along straight lines succeeded in 3 of 8 CPU episodes against 8 of 8)."""
    step = error / pos_scale
    return step * jnp.minimum(1.0, speed / jnp.maximum(jnp.max(jnp.abs(step)), 1e-9))


def expert_action(env, state, expert: ExpertState) -> tuple[jax.Array, ExpertState]:
    """One 7-D action towards the active waypoint; advances the phase on arrival or when its budget runs out.
    Waypoints are recomputed from the state every step (e.g. a handle that moves with its door) until a
    waypoint marked `latch` is entered: from then on the list computed at that step is followed."""
    live = expert_waypoints(env, state)
    w = jax.tree.map(lambda f, x: jnp.where(expert.is_frozen, f, x), expert.frozen, live)
    k = jnp.minimum(expert.phase, w.pos.shape[0] - 1)
    d = state.data
    h = env.handles
    ee = d.site_xpos[h.ee_site]
    ee_rot = d.site_xmat[h.ee_site].reshape(3, 3)
    error = w.pos[k] - ee
    target_rot = hand_rotation(w.pitch[k], w.yaw[k])
    rot_error = mat_to_axis_angle(target_rot @ ee_rot.T)
    action = jnp.concatenate([
        jnp.where(w.straight[k], position_step(error, env.controller.pos_scale, w.speed[k]),
                  jnp.clip(error / env.controller.pos_scale, -w.speed[k], w.speed[k])),
        jnp.clip(rot_error / env.controller.rot_scale, -w.speed[k], w.speed[k]),
        w.grip[k][None],
    ])  # fmt: skip
    arrived = (jnp.linalg.norm(error) < w.tol[k]) & (jnp.linalg.norm(rot_error) < 0.1)
    advance = arrived | (expert.timer >= w.budget[k])
    phase = jnp.where(advance, jnp.minimum(expert.phase + 1, w.pos.shape[0]), expert.phase)
    latching = advance & live.latch[jnp.minimum(phase, w.pos.shape[0] - 1)] & (phase < w.pos.shape[0])
    nxt = ExpertState(
        phase=phase,
        timer=jnp.where(advance, 0, expert.timer + 1),
        frozen=jax.tree.map(lambda x, f: jnp.where(latching, x, f), live, expert.frozen),
        is_frozen=expert.is_frozen | latching,
    )
    return action, nxt
