"""MJX kitchen simulation: scene generation, robot, cameras, the batched RGB-D renderer, tasks.

The environment contract: `from pointmap_jax.sim import make_env, TASKS`.
"""

from pointmap_jax.sim import _mjx_import  # noqa: F401  (first: imports mujoco.mjx without its Warp notices)
from pointmap_jax.sim.env import make_env
from pointmap_jax.sim.tasks import TASKS

__all__ = ["TASKS", "make_env"]
