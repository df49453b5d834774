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

KNOB_ON_RAD = 0.35


def knob_angles(h, data) -> jax.Array:
    return jnp.stack([wrapped_angle(data, h["qpos"][f"knob_{loc}"]) for loc in KNOBS])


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
            for i, loc in enumerate(KNOBS):
                qpos = qpos.at[h["qpos"][f"knob_{loc}"]].set(jnp.where(variant == i, angle, 0.0))
        return qpos, variant, no_flags()

    return init


_BURNERS = tuple(loc.replace("_", " ") for loc in KNOBS)
register(Task(
    name="TurnOnStove", category="Turn objects", family="kitchen",
    instructions=tuple(f"turn on the {b} burner of the stove" for b in _BURNERS), anchors=("cooktop",),
    horizon=500, init=_init(False), success=lambda h, data, variant, flags: burner_on(h, data, variant),
))  # fmt: skip
register(Task(
    name="TurnOffStove", category="Turn objects", family="kitchen",
    instructions=tuple(f"turn off the {b} burner of the stove" for b in _BURNERS), anchors=("cooktop",),
    horizon=500, init=_init(True), success=lambda h, data, variant, flags: ~burner_on(h, data, variant),
))  # fmt: skip
