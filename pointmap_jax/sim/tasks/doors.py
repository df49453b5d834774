"""Door tasks (RoboCasa `kitchen_doors.py`).

Single-door tasks use a DOOR_TOP_HINGE_SINGLE fixture: the single-door upper cabinet (variant 0) or the
microwave (variant 1), drawn uniformly; double-door tasks the double-door upper cabinet. Openness = the
sign-corrected hinge angle / (pi / 2). Open* start closed and succeed at openness >= 0.90 (every door);
Close* start each door 90-100% open and succeed at openness <= 0.05. Horizons: 500, OpenDoubleDoor 1000,
CloseDoubleDoor 700.
"""

import math

import jax
import jax.numpy as jnp

from pointmap_jax.sim import fixtures as fx
from pointmap_jax.sim.handles import Door, Handles
from pointmap_jax.sim.tasks import Task, hinge_openness, no_flags, register
from pointmap_jax.sim.tasks.waypoints import CLOSE, OPEN, v, waypoints, wrap_half_turn


def single_doors(h: Handles) -> tuple[Door, Door]:
    """The single-door tasks' doors, by variant: the single-door upper cabinet's, the microwave's."""
    return h.single_door, h.microwave_door


def double_doors(h: Handles) -> tuple[Door, Door]:
    return h.double_door_r, h.double_door_l


RIGHT_ANGLE = jnp.pi / 2


def _open_fraction(key, closed: bool):
    return jnp.zeros(()) if closed else jax.random.uniform(key, (), minval=0.9, maxval=1.0)


def _single_init(closed: bool):
    def init(key, h, qpos):
        k_variant, k_open = jax.random.split(key)
        doors = single_doors(h)
        variant = jax.random.randint(k_variant, (), 0, len(doors))
        fraction = _open_fraction(k_open, closed)
        for i, door in enumerate(doors):
            qpos = qpos.at[door.qpos].set(jnp.where(variant == i, door.sign * fraction * RIGHT_ANGLE, 0.0))
        return qpos, variant, no_flags()

    return init


def _single_openness(h, data, variant):
    values = jnp.stack([hinge_openness(data, door.qpos, door.sign) for door in single_doors(h)])
    return values[variant]


def _double_init(closed: bool):
    def init(key, h, qpos):
        for door, k in zip(double_doors(h), jax.random.split(key), strict=True):
            qpos = qpos.at[door.qpos].set(door.sign * _open_fraction(k, closed) * RIGHT_ANGLE)
        return qpos, jnp.int32(0), no_flags()

    return init


def _double_openness(h, data):
    return jnp.stack([hinge_openness(data, door.qpos, door.sign) for door in double_doors(h)])


def _door_point(hinge_xy, radius, sign, angle, outward):
    """A point `radius` along a door from its hinge at opening `angle`, `outward` off its outer face (the face
    towards the room when closed). sign: +1 right-hinged (opens with a positive angle), -1 left-hinged."""
    along = jnp.stack([-jnp.sin(angle), sign * jnp.cos(angle)])
    normal = jnp.stack([-jnp.cos(angle), -sign * jnp.sin(angle)])
    return jnp.asarray(hinge_xy, jnp.float32) + radius * along + outward * normal


def _push_closed(hinge_xy, door_width, sign, bottom_z, turn_with_door=False):
    """Close an open door from its outside: pass under the door's bottom edge to its outer side, rise, then sweep
    around the hinge back to the closed plane, pushing the outer face. `turn_with_door`: the hand turns with the
    door, its closing axis (the palm's long side) along the door, as the double doors need (across it, the palm
    reached under the door's bottom edge from the outer side and caught it on the way up); else the hand keeps
    yaw 0 (turning with the microwave's door, the push lost the door at 61 deg in 3 of 11 fixed-kitchen scenes)."""
    radius, push_z, under_z = 0.6 * door_width, bottom_z + 0.06, bottom_z - 0.09
    deg = jnp.deg2rad

    def along_door(a):
        return wrap_half_turn(sign * deg(a)) if turn_with_door else jnp.zeros(())

    inner = _door_point(hinge_xy, radius, sign, deg(95.0), -0.10)
    outer = _door_point(hinge_xy, radius, sign, deg(95.0), 0.06)
    points = [
        (jnp.concatenate([inner, v(under_z)]), CLOSE, along_door(95.0), 0.02, 60),
        (jnp.concatenate([outer, v(under_z)]), CLOSE, along_door(95.0), 0.015, 40),
        (jnp.concatenate([outer, v(push_z)]), CLOSE, along_door(95.0), 0.015, 30),
    ]
    # The hand turned with the door pushes to the closed plane (at 2 deg some double doors stayed 5-6 deg open);
    # at yaw 0 it stops at 2 deg (pushing a shut door with it jammed the wrist).
    last = 0.0 if turn_with_door else 2.0
    for a in (80.0, 60.0, 40.0, 20.0, 8.0, last):
        xy = _door_point(hinge_xy, radius, sign, deg(a), 0.025)
        points.append((jnp.concatenate([xy, v(push_z)]), CLOSE, along_door(a), 0.015, 40, 0.5))
    points.append((points[-1][0] + v(-0.20, 0, 0), CLOSE, along_door(last), 0.02, 40))
    return waypoints(*points)


def _door_hinges(h):
    """(hinge xy, width, sign, bottom z) of the single cabinet door, the microwave door, the double doors."""
    layout, mw = h.layout, fx.MICROWAVE
    x = fx.UPPER_FRONT_X - fx.DOOR_T / 2
    half = layout.double_cabinet_width / 2
    return {
        "single": ((x, layout.single_cabinet_y - layout.single_cabinet_width / 2), layout.single_cabinet_width, 1.0,
                   fx.UPPER_BOTTOM_M),
        "microwave": ((fx.WALL_X - mw["depth"] - fx.DOOR_T / 2, layout.cooktop_y + mw["width"] / 2),
                      mw["width"] - mw["keypad"], -1.0, fx.UPPER_BOTTOM_M),
        "double_r": ((x, layout.double_cabinet_y - half), half, 1.0, fx.UPPER_BOTTOM_M),
        "double_l": ((x, layout.double_cabinet_y + half), half, -1.0, fx.UPPER_BOTTOM_M),
    }  # fmt: skip


# The open-door experts hook the handle: the fingers (open) point along the door towards its hinge, one pad slid
# into the gap between the handle bar and the door, and the hand pulls the bar along its arc with that pad's face.
# Pulling across the pads (a grasp with the fingers pointing at the door) slid the bar out along them.
# Each waypoint is the hook point with the door turned to the next angle; the hand yaws with the door.
PULL_ANGLES_DEG = (10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 87.0)  # success at 81; the microwave stops at 90
PULL_SPEED = 0.4
HOOK_OUT_M = 0.02  # TCP this far out from the bar's centre (the door-side pad sits between bar and door)
HOOK_PAST_M = 0.015  # and this far past it towards the hinge (the bar at the middle of the 4 cm pads)
# and this far below the bar's centre (its lower post is 8 cm below): at the centre, 1.55 m up, the hand fell short
# of the bar when the robot stood 4-5 cm further back than its anchor
HOOK_BELOW_M = 0.045


def _rot_z(angle):
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])])


def _pull_open(data, door: Door, hinge_xy, door_width, sign, bottom_z):
    """Hook the handle of `door` and pull it open to PULL_ANGLES_DEG[-1]; then slide the pad out along the bar
    and back away. The door as `_door_hinges` gives it (its width is not needed: the handle site is); sign: +1
    right-hinged (opens with a positive angle), -1 left-hinged."""
    handle = data.site_xpos[door.handle]
    angle = data.qpos[door.qpos]  # the door's rotation about world z (sign * openness * pi / 2)
    hinge = jnp.asarray(hinge_xy, jnp.float32)
    # In the closed door's frame (from the hinge): -x is out of the door, -sign * y towards the hinge.
    hook = _rot_z(-angle) @ (handle[:2] - hinge) + v(-HOOK_OUT_M, -sign * HOOK_PAST_M)

    def point(deg, tol, budget, speed=1.0, back=0.0, out=0.0, z=None, hand_deg=None):
        """An open-hand waypoint at the hook point with the door `deg` open, `back` m against the approach (away
        from the hinge) and `out` m out of the door (at height `z`, default the hook's); the fingers point
        along -sign * y turned with the door (or as with the door `hand_deg` open)."""
        a = sign * jnp.deg2rad(deg)
        xy = hinge + _rot_z(a) @ (hook + v(-out, sign * back))
        z = handle[2:] - HOOK_BELOW_M if z is None else v(z)
        yaw = sign * jnp.deg2rad(deg if hand_deg is None else hand_deg) - sign * math.pi / 2
        return jnp.concatenate([xy, z]), OPEN, yaw, tol, budget, speed

    end = PULL_ANGLES_DEG[-1]
    return waypoints(
        point(0.0, 0.02, 60, back=0.07, out=0.16),
        point(0.0, 0.01, 30, back=0.07),
        point(0.0, 0.006, 40, 0.3),
        *[point(d, 0.015, 40, PULL_SPEED) for d in PULL_ANGLES_DEG],
        point(end, 0.015, 30, back=0.06),  # the pad slides along the door past the bar's end
        point(end, 0.02, 30, back=0.06, out=0.10),
        # The hand is now on the open door's far side: back to the front of the cabinet under the door's bottom
        # edge (crossing the door would push it shut).
        point(end, 0.02, 30, back=0.06, out=0.10, z=bottom_z - 0.09),
        point(0.0, 0.03, 40, back=0.07, out=0.16, z=bottom_z - 0.09, hand_deg=end),
        pitch=1.0,
    )


def _open_single(h, data, variant):
    doors = _door_hinges(h)
    cabinet = _pull_open(data, h.single_door, *doors["single"])
    microwave = _pull_open(data, h.microwave_door, *doors["microwave"])
    return jax.tree.map(lambda a, b: jnp.where(variant == 0, a, b), cabinet, microwave)


def _open_double(h, data, variant):
    doors = _door_hinges(h)
    # The left door first: the right door's hook approaches past its free edge, where the closed left door's
    # handle is.
    left = _pull_open(data, h.double_door_l, *doors["double_l"])
    right = _pull_open(data, h.double_door_r, *doors["double_r"])
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), left, right)


def _close_single(h, data, variant):
    doors = _door_hinges(h)
    cabinet, microwave = _push_closed(*doors["single"]), _push_closed(*doors["microwave"])
    return jax.tree.map(lambda a, b: jnp.where(variant == 0, a, b), cabinet, microwave)


def _close_double(h, data, variant):
    doors = _door_hinges(h)
    right, left = (
        _push_closed(*doors["double_r"], turn_with_door=True),
        _push_closed(*doors["double_l"], turn_with_door=True),
    )
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), right, left)


register(Task(
    name="OpenSingleDoor", category="Doors", family="kitchen",
    instructions=("open the cabinet door", "open the microwave door"), anchors=("single_cabinet", "microwave"),
    horizon=500, init=_single_init(closed=True),
    success=lambda h, data, variant, flags: _single_openness(h, data, variant) >= 0.90,
    expert=_open_single,
))  # fmt: skip
register(Task(
    name="CloseSingleDoor", category="Doors", family="kitchen",
    instructions=("close the cabinet door", "close the microwave door"), anchors=("single_cabinet", "microwave"),
    horizon=500, init=_single_init(closed=False),
    success=lambda h, data, variant, flags: _single_openness(h, data, variant) <= 0.05,
    expert=_close_single,
))  # fmt: skip
register(Task(
    name="OpenDoubleDoor", category="Doors", family="kitchen", instructions=("open the cabinet doors",),
    anchors=("double_cabinet",), horizon=1000, init=_double_init(closed=True),
    success=lambda h, data, variant, flags: jnp.all(_double_openness(h, data) >= 0.90),
    expert=_open_double,
))  # fmt: skip
register(Task(
    name="CloseDoubleDoor", category="Doors", family="kitchen", instructions=("close the cabinet doors",),
    anchors=("double_cabinet",), horizon=700, init=_double_init(closed=False),
    success=lambda h, data, variant, flags: jnp.all(_double_openness(h, data) <= 0.05),
    expert=_close_double,
))  # fmt: skip
