"""The scripted experts' vocabulary: waypoints for the TCP and the hand, computed by each task's expert (in its
task file) from privileged simulator state, and followed by `sim.experts.expert_action`.

A waypoint is a fingertip (TCP) position in the world frame, a gripper command (OPEN / CLOSE), a hand yaw and
pitch, a speed, a tolerance and a step budget. The hand keeps the reset orientation (fingers down, closing
along world y), pitched by `pitch` (a fraction of a right angle about the closing axis: 1 points the fingers at
the fixtures, +x), and turned by the yaw about world z.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp

OPEN, CLOSE = -1.0, 1.0
DOWN = jnp.asarray([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # TCP axes (columns): fingers down


def pitched(pitch):
    """TCP axes [3, 3] (columns) with the fingers tilted from down (pitch 0) towards +x (pitch 1, the fixtures)
    about the closing axis (world y)."""
    angle = -0.5 * math.pi * pitch
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.asarray([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]) @ DOWN


def hand_rotation(pitch, yaw):
    """World TCP axes [3, 3] (columns) for a pitch (see `pitched`) and a hand yaw about world z, rad."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.asarray([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ pitched(pitch)


def wrap_half_turn(angle):
    """An angle wrapped to [-pi/2, pi/2): a hand yaw and that yaw + pi close the fingers along the same axis."""
    return jnp.mod(angle + math.pi / 2, math.pi) - math.pi / 2


@jax.tree_util.register_dataclass
@dataclasses.dataclass
class Waypoints:
    pos: jax.Array  # [K, 3] world TCP targets
    grip: jax.Array  # [K] -1 open / +1 close
    yaw: jax.Array  # [K] hand yaw about world z relative to DOWN, rad
    pitch: jax.Array  # [K] 0: fingers down (DOWN) .. 1: fingers pointing +x (at the fixtures)
    speed: jax.Array  # [K] fraction of the action's full step (slow pushes keep contacts from tunnelling)
    tol: jax.Array  # [K] m
    budget: jax.Array  # [K] control steps before moving on regardless
    latch: jax.Array  # [K] bool: on entering this waypoint, freeze the list as computed then (see expert_action)
    straight: (
        jax.Array
    )  # [K] bool: the position step keeps its direction (`experts.position_step`), else each axis clips


MAX_WAYPOINTS = 32  # every task's list is padded to this length (an expert's frozen copy has a fixed shape)


def waypoints(*points: tuple, pitch=0.0, latch: tuple[int, ...] = (), straight: bool = False) -> Waypoints:
    """From (pos [3], grip, yaw, tol, budget[, speed]) tuples; `pitch` (one for all, or one per waypoint) tilts
    the fingers from down (0) to +x (1); `latch`: indices of the waypoints on entering which the list is frozen;
    `straight`: the hand moves along straight lines between them (see `experts.position_step`)."""
    points = [p if len(p) == 6 else (*p, 1.0) for p in points]
    pos, grip, yaw, tol, budget, speed = zip(*points, strict=True)
    return Waypoints(
        latch=jnp.asarray([i in latch for i in range(len(pos))]),
        straight=jnp.full((len(pos),), straight),
        pitch=jnp.broadcast_to(jnp.asarray(pitch, jnp.float32), (len(pos),)),
        speed=jnp.asarray(speed, jnp.float32),
        pos=jnp.stack([jnp.asarray(p, jnp.float32) for p in pos]),
        grip=jnp.asarray(grip, jnp.float32),
        yaw=jnp.stack([jnp.asarray(y, jnp.float32) for y in yaw]),
        tol=jnp.asarray(tol, jnp.float32),
        budget=jnp.asarray(budget, jnp.int32),
    )


def v(*xs) -> jax.Array:
    """A float32 vector (offsets in metres)."""
    return jnp.asarray(xs, jnp.float32)
