"""Drawer tasks (RoboCasa `kitchen_drawer.py`): OpenDrawer and CloseDrawer on the top drawer of a stack.

Openness = slide displacement / (0.55 x drawer depth). OpenDrawer starts closed and succeeds at openness
>= 0.95; CloseDrawer starts 90-100% open and succeeds at openness <= 0.05. Horizon 500 control steps.
"""

import jax

from pointmap_jax.sim.kitchen import DRAWER_OPEN_STROKE_M
from pointmap_jax.sim.tasks import Task, register


def openness(handles: dict, data) -> jax.Array:
    return data.qpos[handles["drawer_qpos"]] / DRAWER_OPEN_STROKE_M


def _set_openness(qpos: jax.Array, handles: dict, value: jax.Array) -> jax.Array:
    return qpos.at[handles["drawer_qpos"]].set(value * DRAWER_OPEN_STROKE_M)


register(Task(
    name="OpenDrawer", family="drawers", instruction="open the {side} drawer", horizon=500,
    init=lambda key, h, qpos: _set_openness(qpos, h, 0.0),
    success=lambda h, data: openness(h, data) >= 0.95,
))  # fmt: skip
register(Task(
    name="CloseDrawer", family="drawers", instruction="close the {side} drawer", horizon=500,
    init=lambda key, h, qpos: _set_openness(qpos, h, jax.random.uniform(key, (), minval=0.9, maxval=1.0)),
    success=lambda h, data: openness(h, data) <= 0.05,
))  # fmt: skip
