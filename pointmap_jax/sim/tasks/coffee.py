"""Coffee tasks (RoboCasa `kitchen_coffee.py`), in the objects kitchen, with the mug.

* CoffeeSetupMug: the mug on the counter beside the machine (yaw 45-90 degrees); success: the mug's centre
  within 0.04 m (xy) and 0.10 m (z) of the machine's receptacle site, the gripper > 0.25 m from the mug.
  Horizon 600.
* CoffeeServeMug: the mug under the dispenser (yaw 22.5-45 degrees); success: the mug resting on the counter,
  the gripper > 0.25 m away. Horizon 600.
* CoffeePressButton: the mug under the dispenser, the machine off; it latches on (`coffee_on` flag) the first
  time a fingertip touches its start button; success: on, and the gripper >= 0.15 m from the button.
  Horizon 300.
The mug experts grasp the mug across its body and carry it (`tasks.carry`); the button expert presses down on
the start button from above.
"""

import math

import jax
import jax.numpy as jnp

from pointmap_jax.sim import fixtures as fx
from pointmap_jax.sim.objects import COUNTER_SUPPORTS
from pointmap_jax.sim.tasks import BUTTON_FAR_M, FLAGS, Task, gripper_distance, no_flags, register
from pointmap_jax.sim.tasks import placement as pl
from pointmap_jax.sim.tasks.carry import carry
from pointmap_jax.sim.tasks.waypoints import CLOSE, v, waypoints, wrap_half_turn

ON = FLAGS.index("coffee_on")
MUG_XY_M, MUG_Z_M = 0.04, 0.10
MUG_BASE_Z = 0.004


def _mug_under_dispenser(key, h, qpos):
    site = jnp.asarray(h.site_rest[h.coffee_receptacle])
    yaw = pl.sample_yaw(key, (22.5, 45.0))
    return pl.place(qpos, h, "mug", site + jnp.asarray([0.0, 0.0, MUG_BASE_Z + 0.002]), yaw)


def _setup_init(key, h, qpos):
    k_side, k_xy, k_yaw = jax.random.split(key, 3)
    side = jnp.where(jax.random.bernoulli(k_side), 1.0, -1.0)
    xy = pl.sample_xy(k_xy, (0.12, 0.28), (0.20, 0.32))
    pos = jnp.stack([xy[0], h.layout.coffee_y + side * xy[1], fx.COUNTER_TOP_M + MUG_BASE_Z + 0.002])
    return pl.place(qpos, h, "mug", pos, pl.sample_yaw(k_yaw, (45.0, 90.0))), jnp.int32(0), no_flags()


def _setup_success(h, data, variant, flags):
    mug = data.site_xpos[h.mug_centre]
    site = jnp.asarray(h.site_rest[h.coffee_receptacle])
    placed = (jnp.linalg.norm(mug[:2] - site[:2]) < MUG_XY_M) & (jnp.abs(mug[2] - site[2]) < MUG_Z_M)
    return placed & pl.gripper_far(h, data, pl.body_pos(h, data, "mug"))


def _serve_success(h, data, variant, flags):
    corners = pl.receptacle_corners(h, data, "mug")
    origin = pl.body_pos(h, data, "mug")
    return pl.resting_on(h, data, corners, origin, COUNTER_SUPPORTS) & pl.gripper_far(h, data, origin)


def _press_success(h, data, variant, flags):
    return flags[ON] & (gripper_distance(h, data, h.buttons.coffee_start) >= BUTTON_FAR_M)


def _coffee_press(h, data, variant):
    button = data.geom_xpos[h.buttons.coffee_start]
    return waypoints(
        (button + v(0, 0, 0.08), CLOSE, 0.0, 0.01, 80),
        (button + v(0, 0, -0.004), CLOSE, 0.0, 0.004, 30),
        (button + v(-0.05, 0, 0.25), CLOSE, 0.0, 0.02, 60),
    )


# The mug is grasped across its 7 cm body (the pads close along its local x, away from the handle on local +y),
# its walls mid-pad: the grasp reference sits this far above the mug's origin (the base's top face).
MUG_GRASP_Z_M = 0.042
MUG_BOTTOM_M = 0.046  # from the grasp reference down to the base's underside
# The hand stops above the mug, centred within 3 mm, with the pads' lower edge 1.5 cm over its rim (the rim is
# 4.8 cm above the grasp reference, the pads reach 5 mm below the TCP), and descends from there: the open fingers
# clear the 7 cm mug by 5 mm a side, and on the carries' 12 cm straight descent the arm's sag carried the hand up
# to 9 mm sideways before the pads passed the rim, which tipped the mug over (CoffeeSetupMug, varied kitchens).
MUG_APPROACH = (0.068, 0.003)  # (m above the grasp reference, tolerance m)


def _mug(h, data):
    """(grasp reference [3], hand yaw) of the mug where it is now."""
    rot = data.xmat[h.free_bodies["mug"].body].reshape(3, 3)
    yaw = wrap_half_turn(jnp.arctan2(rot[1, 0], rot[0, 0]) - math.pi / 2)  # closing along the mug's local x
    return pl.body_pos(h, data, "mug") + v(0, 0, MUG_GRASP_Z_M), yaw


def _coffee_setup_mug(h, data, variant):
    site = jnp.asarray(h.site_rest[h.coffee_receptacle])
    obj, yaw = _mug(h, data)
    return carry(
        obj, yaw, MUG_BOTTOM_M, fx.COUNTER_TOP_M, site[:2], site[2], retreat=(-0.30, 0.0, 0.05), approach=MUG_APPROACH
    )


def _coffee_serve_mug(h, data, variant):
    site = jnp.asarray(h.site_rest[h.coffee_receptacle])
    obj, yaw = _mug(h, data)
    dest = jnp.stack([jnp.asarray(0.14, jnp.float32), site[1] - 0.25])  # free counter to the machine's right
    return carry(obj, yaw, MUG_BOTTOM_M, site[2], dest, fx.COUNTER_TOP_M, approach=MUG_APPROACH)


_SERVE = ("pick the mug from under the coffee machine dispenser and place it on the counter",)
register(Task(
    name="CoffeeSetupMug", category="Coffee", family="kitchen_objects",
    instructions=("pick the mug from the counter and place it under the coffee machine dispenser",),
    anchors=("coffee",), horizon=600, init=_setup_init, success=_setup_success, expert=_coffee_setup_mug,
))  # fmt: skip
register(Task(
    name="CoffeeServeMug", category="Coffee", family="kitchen_objects", instructions=_SERVE, anchors=("coffee",),
    horizon=600, init=lambda key, h, qpos: (_mug_under_dispenser(key, h, qpos), jnp.int32(0), no_flags()),
    success=_serve_success, expert=_coffee_serve_mug,
))  # fmt: skip
register(Task(
    name="CoffeePressButton", category="Coffee", family="kitchen_objects",
    instructions=("press the button on the coffee machine to serve coffee",), anchors=("coffee",), horizon=300,
    init=lambda key, h, qpos: (_mug_under_dispenser(key, h, qpos), jnp.int32(0), no_flags()),
    success=_press_success, expert=_coffee_press,
))  # fmt: skip
