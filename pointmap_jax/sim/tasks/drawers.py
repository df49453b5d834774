"""Drawer tasks (RoboCasa `kitchen_drawer.py`): OpenDrawer and CloseDrawer on the top drawer of the base stack,
the robot standing beside it (the drawer on its right).

Openness = slide displacement / (0.55 x drawer depth). OpenDrawer starts closed and succeeds at openness
>= 0.95; CloseDrawer starts 90-100% open and succeeds at openness <= 0.05. Horizon 500 control steps.
Experts: CloseDrawer pushes the drawer front in with the closed fingers; OpenDrawer grips the handle bar (the
fingers closing along world x, around its 2 cm thickness) and pulls.
"""

import math

import jax
import jax.numpy as jnp

from pointmap_jax.sim.fixtures import DRAWER_OPEN_STROKE_M
from pointmap_jax.sim.handles import Handles
from pointmap_jax.sim.tasks import Task, no_flags, register
from pointmap_jax.sim.tasks.waypoints import CLOSE, OPEN, v, waypoints


def openness(h: Handles, data) -> jax.Array:
    return data.qpos[h.drawer_qpos] / DRAWER_OPEN_STROKE_M


def set_openness(qpos: jax.Array, h: Handles, value: jax.Array) -> jax.Array:
    return qpos.at[h.drawer_qpos].set(value * DRAWER_OPEN_STROKE_M)


def _init(fraction):
    def init(key, h, qpos):
        return set_openness(qpos, h, fraction(key)), jnp.int32(0), no_flags()

    return init


def _close_drawer(h, data, variant):
    handle = data.site_xpos[h.drawer_handle]
    start = handle + v(-0.06, 0.0, -0.04)
    return waypoints(
        (start + v(0, 0, 0.15), CLOSE, 0.0, 0.02, 60),
        (start, CLOSE, 0.0, 0.01, 40),
        (start + v(0.40, 0, 0), CLOSE, 0.0, 0.01, 80),
        (start + v(0.10, 0, 0.20), CLOSE, 0.0, 0.02, 40),
    )


def _open_drawer(h, data, variant):
    handle = data.site_xpos[h.drawer_handle]
    yaw = math.pi / 2  # fingers close along world x: around the bar's 2 cm thickness
    return waypoints(
        (handle + v(0, 0, 0.12), OPEN, yaw, 0.015, 60),
        (handle + v(0, 0, 0.005), OPEN, yaw, 0.008, 40),
        (handle + v(0, 0, 0.005), CLOSE, yaw, 0.0, 12),
        (handle + v(-0.40, 0, 0.005), CLOSE, yaw, 0.01, 100),
        (handle + v(-0.40, 0, 0.005), OPEN, yaw, 0.0, 8),
        (handle + v(-0.40, 0, 0.15), OPEN, yaw, 0.02, 30),
    )


register(Task(
    name="OpenDrawer", category="Drawers", family="kitchen", instructions=("open the right drawer",),
    anchors=("drawer",), horizon=500, init=_init(lambda key: 0.0),
    success=lambda h, data, variant, flags: openness(h, data) >= 0.95, expert=_open_drawer,
))  # fmt: skip
register(Task(
    name="CloseDrawer", category="Drawers", family="kitchen", instructions=("close the right drawer",),
    anchors=("drawer",), horizon=500, init=_init(lambda key: jax.random.uniform(key, (), minval=0.9, maxval=1.0)),
    success=lambda h, data, variant, flags: openness(h, data) <= 0.05, expert=_close_drawer,
))  # fmt: skip
