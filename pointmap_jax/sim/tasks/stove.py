"""Stove knob tasks (RoboCasa `kitchen_stove.py`): TurnOnStove / TurnOffStove.

The knob (variant, among the four burners' knobs) is drawn uniformly. A burner is on when its knob angle mod
2 pi is in [0.35, 2 pi - 0.35]. TurnOn starts every knob at 0; TurnOff starts the chosen knob on: with
p = 0.5 U(0.50, pi/2), else U(3 pi/2, 2 pi - 0.50). Horizon 500.
"""

import math

import jax
import jax.numpy as jnp

from pointmap_jax.sim.fixtures import KNOBS
from pointmap_jax.sim.tasks import Task, no_flags, register, wrapped_angle
from pointmap_jax.sim.tasks.waypoints import CLOSE, OPEN, v, waypoints

KNOB_ON_RAD = 0.35


def knob_angles(h, data) -> jax.Array:
    return jnp.stack([wrapped_angle(data, knob.qpos) for knob in h.knobs])


def burner_on(h, data, variant) -> jax.Array:
    angle = knob_angles(h, data)[variant]
    return (angle >= KNOB_ON_RAD) & (angle <= 2 * math.pi - KNOB_ON_RAD)


def _init(on: bool):
    def init(key, h, qpos):
        k_knob, k_side, k_angle = jax.random.split(key, 3)
        variant = jax.random.randint(k_knob, (), 0, len(KNOBS))
        if on:
            low = jax.random.uniform(k_angle, (), minval=0.50, maxval=math.pi / 2)
            high = jax.random.uniform(k_angle, (), minval=3 * math.pi / 2, maxval=2 * math.pi - 0.50)
            angle = jnp.where(jax.random.bernoulli(k_side), low, high)
            for i, knob in enumerate(h.knobs):
                qpos = qpos.at[knob.qpos].set(jnp.where(variant == i, angle, 0.0))
        return qpos, variant, no_flags()

    return init


def _knob(h, data, variant):
    sites = jnp.stack([data.site_xpos[knob.site] for knob in h.knobs])
    angles = jnp.stack([data.qpos[knob.qpos] for knob in h.knobs])
    return sites[variant], angles[variant]


def _stove_on(h, data, variant):
    site, angle = _knob(h, data, variant)
    return _turn_knob(site, angle, angle + 1.0)


def _stove_off(h, data, variant):
    site, angle = _knob(h, data, variant)
    wrapped = jnp.mod(angle + math.pi, 2 * math.pi) - math.pi  # the short way back to 0
    return _turn_knob(site, wrapped, jnp.zeros(()))


def _turn_knob(site, start_yaw, end_yaw):
    """Pinch the knob's grip bar from above (the hand yawed to the bar) and turn the hand to end_yaw."""
    grip = site + v(0, 0, -0.012)
    mid = (start_yaw + end_yaw) / 2
    return waypoints(
        (grip + v(0, 0, 0.08), OPEN, start_yaw, 0.01, 80),
        (grip, OPEN, start_yaw, 0.005, 40),
        (grip, CLOSE, start_yaw, 0.0, 12),
        (grip, CLOSE, mid, 0.005, 30, 0.3),
        (grip, CLOSE, end_yaw, 0.005, 30, 0.3),
        (grip, OPEN, end_yaw, 0.0, 8),
        (grip + v(0, 0, 0.15), OPEN, end_yaw, 0.02, 40),
    )


_BURNERS = tuple(loc.replace("_", " ") for loc in KNOBS)
register(Task(
    name="TurnOnStove", category="Turn objects", family="kitchen",
    instructions=tuple(f"turn on the {b} burner of the stove" for b in _BURNERS), anchors=("cooktop",),
    horizon=500, init=_init(False), success=lambda h, data, variant, flags: burner_on(h, data, variant),
    expert=_stove_on,
))  # fmt: skip
register(Task(
    name="TurnOffStove", category="Turn objects", family="kitchen",
    instructions=tuple(f"turn off the {b} burner of the stove" for b in _BURNERS), anchors=("cooktop",),
    horizon=500, init=_init(True), success=lambda h, data, variant, flags: ~burner_on(h, data, variant),
    expert=_stove_off,
))  # fmt: skip
