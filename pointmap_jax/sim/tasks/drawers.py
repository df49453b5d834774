"""Drawer tasks (RoboCasa `kitchen_drawer.py`): OpenDrawer and CloseDrawer on the top drawer of the base stack,
the robot standing beside it (the drawer on its right).

Openness = slide displacement / (0.55 x drawer depth). OpenDrawer starts closed and succeeds at openness
>= 0.95; CloseDrawer starts 90-100% open and succeeds at openness <= 0.05. Horizon 500 control steps.
"""

import jax
import jax.numpy as jnp

from pointmap_jax.sim.fixtures import DRAWER_OPEN_STROKE_M
from pointmap_jax.sim.tasks import Task, no_flags, register


def openness(h: dict, data) -> jax.Array:
    return data.qpos[h["qpos"]["drawer"]] / DRAWER_OPEN_STROKE_M


def set_openness(qpos: jax.Array, h: dict, value: jax.Array) -> jax.Array:
    return qpos.at[h["qpos"]["drawer"]].set(value * DRAWER_OPEN_STROKE_M)


def _init(fraction):
    def init(key, h, qpos):
        return set_openness(qpos, h, fraction(key)), jnp.int32(0), no_flags()

    return init


register(Task(
    name="OpenDrawer", category="Drawers", family="kitchen", instructions=("open the right drawer",),
    anchors=("drawer",), horizon=500, init=_init(lambda key: 0.0),
    success=lambda h, data, variant, flags: openness(h, data) >= 0.95,
))  # fmt: skip
register(Task(
    name="CloseDrawer", category="Drawers", family="kitchen", instructions=("close the right drawer",),
    anchors=("drawer",), horizon=500, init=_init(lambda key: jax.random.uniform(key, (), minval=0.9, maxval=1.0)),
    success=lambda h, data, variant, flags: openness(h, data) <= 0.05,
))  # fmt: skip
