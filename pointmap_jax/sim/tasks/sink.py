"""Sink tasks (RoboCasa `kitchen_sink.py`): TurnOnSinkFaucet, TurnOffSinkFaucet, TurnSinkSpout.

Water is on iff the lever angle (mod 2 pi) is in (0.40, pi). TurnOn starts with the lever at 0; TurnOff with
the lever at U(0.40, 0.50). TurnSinkSpout draws the direction (variant 0 = left, 1 = right) and the lever
randomly on or off, the spout centred; the spout is "left" when its angle mod 2 pi is in [pi, 2 pi - pi/6]
(negative joint angles) and "right" in [pi/6, pi]: success needs >= 30 degrees the requested way. Horizon 500.
"""

import math

import jax
import jax.numpy as jnp

from pointmap_jax.sim.fixtures import LEVER_ON_RAD
from pointmap_jax.sim.tasks import Task, no_flags, register, wrapped_angle


def water_on(h, data) -> jax.Array:
    angle = wrapped_angle(data, h["qpos"]["sink_lever"])
    return (angle > LEVER_ON_RAD) & (angle < math.pi)


def spout_side(h, data) -> jax.Array:
    """0 = left, 1 = right, 2 = centre."""
    angle = wrapped_angle(data, h["qpos"]["sink_spout"])
    left = (angle >= math.pi) & (angle <= 2 * math.pi - math.pi / 6)
    right = (angle >= math.pi / 6) & (angle <= math.pi)
    return jnp.where(left, 0, jnp.where(right, 1, 2))


def _lever_on(key):
    return jax.random.uniform(key, (), minval=0.40, maxval=0.50)


def _faucet_init(on: bool):
    def init(key, h, qpos):
        return qpos.at[h["qpos"]["sink_lever"]].set(_lever_on(key) if on else 0.0), jnp.int32(0), no_flags()

    return init


def _spout_init(key, h, qpos):
    k_side, k_on, k_lever = jax.random.split(key, 3)
    lever = jnp.where(jax.random.bernoulli(k_on), _lever_on(k_lever), 0.0)
    return qpos.at[h["qpos"]["sink_lever"]].set(lever), jax.random.randint(k_side, (), 0, 2), no_flags()


register(Task(
    name="TurnOnSinkFaucet", category="Turn objects", family="kitchen", instructions=("turn on the sink faucet",),
    anchors=("sink",), horizon=500, init=_faucet_init(False),
    success=lambda h, data, variant, flags: water_on(h, data),
))  # fmt: skip
register(Task(
    name="TurnOffSinkFaucet", category="Turn objects", family="kitchen", instructions=("turn off the sink faucet",),
    anchors=("sink",), horizon=500, init=_faucet_init(True),
    success=lambda h, data, variant, flags: ~water_on(h, data),
))  # fmt: skip
register(Task(
    name="TurnSinkSpout", category="Turn objects", family="kitchen",
    instructions=("turn the sink spout to the left", "turn the sink spout to the right"), anchors=("sink",),
    horizon=500, init=_spout_init, success=lambda h, data, variant, flags: spout_side(h, data) == variant,
))  # fmt: skip
