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
from pointmap_jax.sim.tasks.waypoints import CLOSE, hand_rotation, v, waypoints


def water_on(h, data) -> jax.Array:
    angle = wrapped_angle(data, h.sink.lever_qpos)
    return (angle > LEVER_ON_RAD) & (angle < math.pi)


def spout_side(h, data) -> jax.Array:
    """0 = left, 1 = right, 2 = centre."""
    angle = wrapped_angle(data, h.sink.spout_qpos)
    left = (angle >= math.pi) & (angle <= 2 * math.pi - math.pi / 6)
    right = (angle >= math.pi / 6) & (angle <= math.pi)
    return jnp.where(left, 0, jnp.where(right, 1, 2))


def _lever_on(key):
    return jax.random.uniform(key, (), minval=0.40, maxval=0.50)


def _faucet_init(on: bool):
    def init(key, h, qpos):
        return qpos.at[h.sink.lever_qpos].set(_lever_on(key) if on else 0.0), jnp.int32(0), no_flags()

    return init


def _spout_init(key, h, qpos):
    k_side, k_on, k_lever = jax.random.split(key, 3)
    lever = jnp.where(jax.random.bernoulli(k_on), _lever_on(k_lever), 0.0)
    return qpos.at[h.sink.lever_qpos].set(lever), jax.random.randint(k_side, (), 0, 2), no_flags()


def _faucet_off(h, data, variant):
    """Press the lever's tip down with the closed fingertips, the fingers pitched towards the faucet as
    `_faucet_on`'s: with them straight down the hand stopped 6 cm short of the tip (the arm at its reach) when
    the robot stood 0.73 m from the lever, 5 cm further back than its anchor (RoboCasa365's spawn deviation)."""
    tip = data.site_xpos[h.sink.lever_site]
    return waypoints(
        (tip + v(0, 0, 0.08), CLOSE, 0.0, 0.01, 80),
        (tip + v(0.01, 0, -0.06), CLOSE, 0.0, 0.01, 60, 0.25),
        (tip + v(-0.05, 0, 0.15), CLOSE, 0.0, 0.02, 40),
        pitch=FAUCET_PITCH,
    )


LEVER_LENGTH_M, LEVER_HALF_THICKNESS_M = 0.12, 0.008  # the water lever's arm (fixtures.sink), from its hinge
FINGER_HALF_WIDTH_M = 0.012  # the closed fingers' half width across their face, plus a little clearance
FAUCET_PITCH = 0.5


def _faucet_on(h, data, variant):
    """Lift the lever by its tip's bottom edge, which rides up the closed fingers' upper face (the fingers 45 deg
    down towards the faucet, a ramp under the tip): the hand rises along the tip's arc to 0.5 rad.

    A pinch of the lever's 18 mm sides slid up them at 0.21-0.24 rad of the 0.40 needed, and with the fingers
    straight forward (a flat face under the lever) the IK did not reach the faucet from the reset pose."""
    hinge = jnp.asarray(h.site_rest[h.sink.lever_site]) + v(0.10, 0, 0)  # the site is 0.10 m out on the arm
    rot = hand_rotation(FAUCET_PITCH, 0.0)
    face_normal, fingers = rot[:, 0], rot[:, 2]  # the fingers' upper face faces up and towards the faucet

    def tcp(angle, lower=0.0):
        """The TCP with the tip's bottom edge (at lever `angle`) on the fingers' face, 1 cm up from the TCP."""
        along = jnp.stack([-jnp.cos(angle), 0.0, jnp.sin(angle)])
        up = jnp.stack([jnp.sin(angle), 0.0, jnp.cos(angle)])
        edge = hinge + LEVER_LENGTH_M * along - LEVER_HALF_THICKNESS_M * up
        return edge - FINGER_HALF_WIDTH_M * face_normal + 0.01 * fingers - v(0, 0, lower)

    # 5 mm under the tip: the fingertips stay clear of the spout arm 4 cm below the lever
    start = tcp(0.0, lower=0.005)
    lift = [(tcp(a), CLOSE, 0.0, 0.006, 40, 0.25) for a in (0.1, 0.2, 0.3, 0.4, 0.5)]
    return waypoints(
        (start + v(-0.10, 0, -0.03), CLOSE, 0.0, 0.015, 80),
        (start, CLOSE, 0.0, 0.006, 40, 0.3),
        *lift,
        (lift[-1][0] + v(-0.12, 0, 0.0), CLOSE, 0.0, 0.02, 40),
        pitch=FAUCET_PITCH,
    )


def _spout(h, data, variant):
    """Sweep the closed fingertips around the spout's pivot on the side opposite the requested direction, so
    the arm is pushed 45 degrees that way (left = negative spout angle = towards +y)."""
    # The site sits 0.17 m out on the arm. The TCP goes 15 mm below the arm's axis so the pads' faces cover its
    # whole 26 mm height: level with it, the pads' lower edges met the round arm above its middle and rode over it.
    pivot = jnp.asarray(h.site_rest[h.sink.spout_site]) + v(0.17, 0, -0.015)
    side = jnp.where(variant == 0, -1.0, 1.0)  # the sign of the target angle
    radius, off = 0.13, 0.02  # off: the fingertip pair (+-0.012 m) pressed 5 mm into the arm (r 0.013 m)

    def point(angle):
        arm = jnp.stack([-jnp.cos(angle), -jnp.sin(angle), 0.0])
        normal = side * jnp.stack([-jnp.sin(angle), jnp.cos(angle), 0.0])  # the side we push from
        return pivot + radius * arm + off * normal

    # The hand yaws with the arm, so the pads' faces stay across its tangent (with a fixed yaw the round arm slid
    # along the pads' faces and off their 2 cm width after 18 degrees).
    sweep = [(point(side * jnp.deg2rad(a)), CLOSE, side * jnp.deg2rad(a), 0.008, 30, 0.3)
             for a in (-5.0, 10.0, 25.0, 40.0, 55.0, 65.0)]  # fmt: skip
    return waypoints(
        (point(side * jnp.deg2rad(-5.0)) + v(0, 0, 0.10), CLOSE, 0.0, 0.01, 80),
        *sweep,
        (sweep[-1][0] + v(-0.08, 0, 0.12), CLOSE, sweep[-1][2], 0.02, 40),
    )


register(Task(
    name="TurnOnSinkFaucet", category="Turn objects", family="kitchen", instructions=("turn on the sink faucet",),
    anchors=("sink",), horizon=500, init=_faucet_init(False),
    success=lambda h, data, variant, flags: water_on(h, data), expert=_faucet_on,
))  # fmt: skip
register(Task(
    name="TurnOffSinkFaucet", category="Turn objects", family="kitchen", instructions=("turn off the sink faucet",),
    anchors=("sink",), horizon=500, init=_faucet_init(True),
    success=lambda h, data, variant, flags: ~water_on(h, data), expert=_faucet_off,
))  # fmt: skip
register(Task(
    name="TurnSinkSpout", category="Turn objects", family="kitchen",
    instructions=("turn the sink spout to the left", "turn the sink spout to the right"), anchors=("sink",),
    horizon=500, init=_spout_init, success=lambda h, data, variant, flags: spout_side(h, data) == variant,
    expert=_spout,
))  # fmt: skip
