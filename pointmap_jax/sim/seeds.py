"""Episode seeds: one key stream per purpose, so that evaluation never replays a demonstration's scene.

An episode's reset key is `key(seed)` -> `fold_in(stream)` -> `fold_in(task index)` -> `fold_in(index)`, where
the task index is the task's position in the sorted task list and `index` counts the episodes (evaluation) or
the attempts (collection) of that task. The stream constant differs between demo collection and evaluation,
so the same `--seed` (and any pair of seeds) gives disjoint scenes in the two: a default `eval.py` run never
re-draws the kitchens, arm noise, object placements or cameras that the demos were collected in.
Every episode records `[stream, seed, task index, index]`.
"""

import jax
import jax.numpy as jnp

from pointmap_jax.sim.tasks import TASKS

# Arbitrary distinct 31-bit constants (ASCII "coll" / "eval"), fixed forever: changing one re-draws every scene.
STREAMS = {"collect": 0x636F6C6C, "eval": 0x6576616C}
TASK_ORDER = tuple(sorted(TASKS))


def episode_key(stream: str, seed: int, task: str, index: int | jax.Array) -> jax.Array:
    """The reset key of episode (or attempt) `index` of `task` in `stream` ("collect" or "eval")."""
    if stream not in STREAMS:
        raise ValueError(f"stream must be one of {sorted(STREAMS)}, got {stream!r}")
    key = jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), STREAMS[stream]), TASK_ORDER.index(task))
    return jax.random.fold_in(key, index)


def episode_keys(stream: str, seed: int, task: str, indices) -> jax.Array:
    """Keys [N] of episodes `indices` (ints) of `task` in `stream`."""
    return jax.vmap(lambda i: episode_key(stream, seed, task, i))(jnp.asarray(indices, jnp.int32))


def episode_seed(stream: str, seed: int, task: str, index: int) -> list:
    """What an episode records of its key: [stream, seed, task index, index]."""
    return [stream, int(seed), TASK_ORDER.index(task), int(index)]
