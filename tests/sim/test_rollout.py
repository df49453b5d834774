"""The shared rollout program: the collector's and the evaluator's kitchens trace it to one computation."""

import dataclasses

import jax
import jax.numpy as jnp

from pointmap_jax.eval import rollout as eval_rollout
from pointmap_jax.shared_jit import jaxpr_digest
from pointmap_jax.sim import collect
from pointmap_jax.sim.rollout import batched_reset, chunk_program, initial_experts

XDIST_GROUP = "kitchen_small"  # the collection and evaluation tests' kitchens (built once per process)
TASKS = ("CloseDrawer", "TurnOnMicrowave")


def _rollout_digests(envs, steps: int = collect.CHUNK_STEPS, batch: int = 2) -> list[str]:
    """The digest of each env's `chunk_program(env, steps)` traced on a batch's shapes (no compile; the state's
    shapes from the first env's reset)."""
    keys = jax.random.split(jax.random.key(0), batch)
    state = jax.eval_shape(batched_reset(envs[0]), keys, jnp.zeros(batch, jnp.int32), jnp.zeros(2))
    args = (state, jax.eval_shape(lambda: initial_experts(batch)), jnp.zeros(batch, bool),
            jnp.zeros(batch, jnp.int32), jnp.full(batch, 50, jnp.int32), jnp.zeros((batch, steps, 7)),
            jax.random.key(1), jnp.int32(0))  # fmt: skip
    return [jaxpr_digest(chunk_program(env, steps).jitted.trace(*args).jaxpr) for env in envs]


def test_collector_and_evaluator_kitchens_trace_one_rollout_program_and_physics_separates_them():
    """The evaluator's kitchen (held-out palettes and instances, no camera jitter) runs the collector's compiled
    rollout program; a kitchen whose bodies weigh 1% more does not."""
    collector_env = collect._env(TASKS, "low", 32)
    eval_env = eval_rollout._env(TASKS, 32, "unseen", "B")
    assert eval_rollout.EvalConfig(tasks=TASKS).execute_steps == collect.CHUNK_STEPS
    model = collector_env.mjx_model
    heavier = dataclasses.replace(collector_env, mjx_model=model.replace(body_mass=model.body_mass * 1.01))
    collector, evaluator, other = _rollout_digests([collector_env, eval_env, heavier])
    assert evaluator == collector and other != collector
