"""The batched rollout program that the demo collector and the evaluator share: E control steps of a batch of
kitchens in one `lax.scan` on device, with the scripted experts, random or zero actions, or a policy's action
chunk, each environment frozen once it succeeds or reaches its horizon.

`chunk_program(env, steps)` is jitted once per (env, steps), and envs that differ only in what it never reads
(palettes, camera jitter) share one compiled program (`SharedJit`); the policy kind is traced (an index into
`POLICY_KINDS`), so one compiled program serves every policy. Per step it records the state it acted from (qpos,
qvel), the action and whether the environment has succeeded by the end of the step: the collector keeps a
demo's steps up to its first success, the evaluator the success, the step counts and (for videos) the qpos.
"""

import functools

import jax
import jax.numpy as jnp

from pointmap_jax.shared_jit import SharedJit
from pointmap_jax.sim.env import KitchenEnv
from pointmap_jax.sim.experts import ExpertState, expert_action

POLICY_KINDS = ("expert", "random", "zero", "model")


def where(mask: jax.Array, new, old):
    """Per-env select over a batched pytree (mask [B])."""
    return jax.tree.map(lambda a, b: jnp.where(mask.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), new, old)


def initial_experts(batch: int) -> ExpertState:
    """Fresh expert states for a batch of `batch` environments."""
    return jax.vmap(lambda _: ExpertState.init())(jnp.arange(batch))


@functools.lru_cache(maxsize=8)
def batched_reset(env: KitchenEnv):
    """jit(keys [B], tasks [B] int32, jitter [2] = (camera pos std m, rot std deg)) -> states [B]. The jitter is
    traced (the same draws as the named level's), so every camera protocol of an evaluation sweep shares one
    compiled reset; the collector resets through it too."""
    return jax.jit(jax.vmap(lambda key, task, jitter: env.reset(key, task, camera_jitter=(jitter[0], jitter[1])),
                            in_axes=(0, 0, None)))  # fmt: skip


@functools.lru_cache(maxsize=8)
def chunk_program(env: KitchenEnv, steps: int):
    """jit(state, expert, succeeded [B], steps_taken [B], horizon [B], chunk [B, E, 7], key, kind) ->
    (state, expert, succeeded, steps_taken, trace, headroom [B]) after E = `steps` control steps.

    An environment steps while it has not succeeded and has taken fewer than its horizon's steps; `kind` indexes
    POLICY_KINDS (`model` plays `chunk`, the others ignore it). trace: per step, stacked [E, B, ...]: `qpos`,
    `qvel` (the state acted from), `action` and `succeeded` (by the end of the step). headroom: each env's least
    contact headroom over its stepped states (`KitchenEnv.contact_headroom`; int32 max if it did not step)."""

    def one(carry, xs, kind):
        state, ex, succeeded, steps_taken, horizon = carry
        chunk_action, key = xs
        n = state.task.shape[0]
        expert, ex_next = jax.vmap(lambda s, e: expert_action(env, s, e))(state, ex)
        action = jax.lax.switch(kind, [
            lambda: expert,
            lambda: jax.random.uniform(key, (n, 7), minval=-1.0, maxval=1.0),
            lambda: jnp.zeros((n, 7)).at[:, 6].set(-1.0),
            lambda: chunk_action,
        ])  # fmt: skip
        live = ~succeeded & (steps_taken < horizon)
        record = {"qpos": state.data.qpos, "qvel": state.data.qvel, "action": action}
        state = where(live, jax.vmap(env.step)(state, action), state)
        ex = where(live, ex_next, ex)
        now = jax.vmap(env.success)(state)
        succeeded = succeeded | (live & now)
        steps_taken = steps_taken + live.astype(jnp.int32)
        room = jnp.where(live, jax.vmap(env.contact_headroom)(state), jnp.iinfo(jnp.int32).max)
        return (state, ex, succeeded, steps_taken, horizon), ({**record, "succeeded": succeeded}, room)

    def advance(state, ex, succeeded, steps_taken, horizon, chunk, key, kind):
        xs = (jnp.swapaxes(chunk, 0, 1), jax.random.split(key, steps))  # chunk as [E, B, 7]
        carry = (state, ex, succeeded, steps_taken, horizon)
        (state, ex, succeeded, steps_taken, _), (trace, room) = jax.lax.scan(lambda c, x: one(c, x, kind), carry, xs)
        return state, ex, succeeded, steps_taken, trace, jnp.min(room, 0)

    # the collector's and the evaluator's kitchens differ in what this program never reads (palettes, camera
    # jitter, held-out styles): one compiled program serves both
    return SharedJit(advance)
