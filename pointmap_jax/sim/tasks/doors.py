"""Door tasks (RoboCasa `kitchen_doors.py`).

Single-door tasks use a DOOR_TOP_HINGE_SINGLE fixture: the single-door upper cabinet (variant 0) or the
microwave (variant 1), drawn uniformly; double-door tasks the double-door upper cabinet. Openness = the
sign-corrected hinge angle / (pi / 2). Open* start closed and succeed at openness >= 0.90 (every door);
Close* start each door 90-100% open and succeed at openness <= 0.05. Horizons: 500, OpenDoubleDoor 1000,
CloseDoubleDoor 700.
"""

import jax
import jax.numpy as jnp

from pointmap_jax.sim.tasks import Task, hinge_openness, no_flags, register

# (qpos handle, sign of the opening angle) per door
SINGLE_DOORS = (("single_door", 1.0), ("microwave_door", -1.0))
DOUBLE_DOORS = (("double_door_r", 1.0), ("double_door_l", -1.0))
RIGHT_ANGLE = jnp.pi / 2


def _open_fraction(key, closed: bool):
    return jnp.zeros(()) if closed else jax.random.uniform(key, (), minval=0.9, maxval=1.0)


def _single_init(closed: bool):
    def init(key, h, qpos):
        k_variant, k_open = jax.random.split(key)
        variant = jax.random.randint(k_variant, (), 0, len(SINGLE_DOORS))
        fraction = _open_fraction(k_open, closed)
        for i, (door, sign) in enumerate(SINGLE_DOORS):
            qpos = qpos.at[h["qpos"][door]].set(jnp.where(variant == i, sign * fraction * RIGHT_ANGLE, 0.0))
        return qpos, variant, no_flags()

    return init


def _single_openness(h, data, variant):
    values = jnp.stack([hinge_openness(data, h["qpos"][door], sign) for door, sign in SINGLE_DOORS])
    return values[variant]


def _double_init(closed: bool):
    def init(key, h, qpos):
        for (door, sign), k in zip(DOUBLE_DOORS, jax.random.split(key), strict=True):
            qpos = qpos.at[h["qpos"][door]].set(sign * _open_fraction(k, closed) * RIGHT_ANGLE)
        return qpos, jnp.int32(0), no_flags()

    return init


def _double_openness(h, data):
    return jnp.stack([hinge_openness(data, h["qpos"][door], sign) for door, sign in DOUBLE_DOORS])


register(Task(
    name="OpenSingleDoor", category="Doors", family="kitchen",
    instructions=("open the cabinet door", "open the microwave door"), anchors=("single_cabinet", "microwave"),
    horizon=500, init=_single_init(closed=True),
    success=lambda h, data, variant, flags: _single_openness(h, data, variant) >= 0.90,
))  # fmt: skip
register(Task(
    name="CloseSingleDoor", category="Doors", family="kitchen",
    instructions=("close the cabinet door", "close the microwave door"), anchors=("single_cabinet", "microwave"),
    horizon=500, init=_single_init(closed=False),
    success=lambda h, data, variant, flags: _single_openness(h, data, variant) <= 0.05,
))  # fmt: skip
register(Task(
    name="OpenDoubleDoor", category="Doors", family="kitchen", instructions=("open the cabinet doors",),
    anchors=("double_cabinet",), horizon=1000, init=_double_init(closed=True),
    success=lambda h, data, variant, flags: jnp.all(_double_openness(h, data) >= 0.90),
))  # fmt: skip
register(Task(
    name="CloseDoubleDoor", category="Doors", family="kitchen", instructions=("close the cabinet doors",),
    anchors=("double_cabinet",), horizon=700, init=_double_init(closed=False),
    success=lambda h, data, variant, flags: jnp.all(_double_openness(h, data) <= 0.05),
))  # fmt: skip
