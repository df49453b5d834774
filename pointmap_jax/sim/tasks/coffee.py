"""Coffee tasks (RoboCasa `kitchen_coffee.py`), in the objects kitchen, with the mug.

* CoffeeSetupMug: the mug on the counter beside the machine (yaw 45-90 degrees); success: the mug's centre
  within 0.04 m (xy) and 0.10 m (z) of the machine's receptacle site, the gripper > 0.25 m from the mug.
  Horizon 600.
* CoffeeServeMug: the mug under the dispenser (yaw 22.5-45 degrees); success: the mug resting on the counter,
  the gripper > 0.25 m away. Horizon 600.
* CoffeePressButton: the mug under the dispenser, the machine off; it latches on (`coffee_on` flag) the first
  time a fingertip touches its start button; success: on, and the gripper >= 0.15 m from the button.
  Horizon 300.
"""

import jax
import jax.numpy as jnp

from pointmap_jax.sim import fixtures as fx
from pointmap_jax.sim.objects import COUNTER_SUPPORTS
from pointmap_jax.sim.tasks import BUTTON_FAR_M, FLAGS, Task, gripper_distance, no_flags, register
from pointmap_jax.sim.tasks import placement as pl

ON = FLAGS.index("coffee_on")
MUG_XY_M, MUG_Z_M = 0.04, 0.10
MUG_BASE_Z = 0.004


def _mug_under_dispenser(key, h, qpos):
    site = jnp.asarray(h["site_pos"]["coffee_receptacle"])
    yaw = pl.sample_yaw(key, (22.5, 45.0))
    return pl.place(qpos, h, "mug", site + jnp.asarray([0.0, 0.0, MUG_BASE_Z + 0.002]), yaw)


def _setup_init(key, h, qpos):
    k_side, k_xy, k_yaw = jax.random.split(key, 3)
    side = jnp.where(jax.random.bernoulli(k_side), 1.0, -1.0)
    xy = pl.sample_xy(k_xy, (0.12, 0.28), (0.20, 0.32))
    pos = jnp.stack([xy[0], h["layout"].coffee_y + side * xy[1], fx.COUNTER_TOP_M + MUG_BASE_Z + 0.002])
    return pl.place(qpos, h, "mug", pos, pl.sample_yaw(k_yaw, (45.0, 90.0))), jnp.int32(0), no_flags()


def _setup_success(h, data, variant, flags):
    mug = data.site_xpos[h["sites"]["mug_centre"]]
    site = jnp.asarray(h["site_pos"]["coffee_receptacle"])
    placed = (jnp.linalg.norm(mug[:2] - site[:2]) < MUG_XY_M) & (jnp.abs(mug[2] - site[2]) < MUG_Z_M)
    return placed & pl.gripper_far(h, data, pl.body_pos(h, data, "mug"))


def _serve_success(h, data, variant, flags):
    corners = pl.receptacle_corners(h, data, "mug")
    origin = pl.body_pos(h, data, "mug")
    return pl.resting_on(h, data, corners, origin, COUNTER_SUPPORTS) & pl.gripper_far(h, data, origin)


def _press_success(h, data, variant, flags):
    return flags[ON] & (gripper_distance(h, data, h["geoms"]["coffee_start_button"]) >= BUTTON_FAR_M)


_SERVE = ("pick the mug from under the coffee machine dispenser and place it on the counter",)
register(Task(
    name="CoffeeSetupMug", category="Coffee", family="kitchen_objects",
    instructions=("pick the mug from the counter and place it under the coffee machine dispenser",),
    anchors=("coffee",), horizon=600, init=_setup_init, success=_setup_success,
))  # fmt: skip
register(Task(
    name="CoffeeServeMug", category="Coffee", family="kitchen_objects", instructions=_SERVE, anchors=("coffee",),
    horizon=600, init=lambda key, h, qpos: (_mug_under_dispenser(key, h, qpos), jnp.int32(0), no_flags()),
    success=_serve_success,
))  # fmt: skip
register(Task(
    name="CoffeePressButton", category="Coffee", family="kitchen_objects",
    instructions=("press the button on the coffee machine to serve coffee",), anchors=("coffee",), horizon=300,
    init=lambda key, h, qpos: (_mug_under_dispenser(key, h, qpos), jnp.int32(0), no_flags()),
    success=_press_success,
))  # fmt: skip
