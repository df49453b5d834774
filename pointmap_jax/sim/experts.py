"""Scripted experts: privileged-state waypoint followers producing the env's 7-D actions at 20 Hz, batched.

Each expert is a list of waypoints computed from the current simulator state (handle, button, knob and
object positions, in the world frame): a fingertip position, a gripper command and a hand yaw. The expert
moves the TCP towards the active waypoint (P-control, clipped to the action's +-0.05 m / +-0.5 rad per step;
the base frame is the world's, translated) and advances when it is within the waypoint's tolerance or its
step budget runs out; after the last waypoint it holds. The hand keeps the reset orientation (fingers down,
closing along world y), pitched by the waypoints' `pitch` (a fraction of a right angle about the closing axis:
1 points the fingers at the fixtures, +x), and turned by the waypoint's yaw.

Pick-and-place experts grasp top-down across the object's narrow side, carry it clear of both supports and
release it just above its destination (`_pick_and_place`); into a cabinet or the microwave, the grasp stays top-down
and the hand pitches 45 degrees on the way up, in front of the opening (the enclosure's floor is out of reach with
the fingers down). Door-opening experts hook the handle bar with one open finger's pad and pull it along the hinge
arc (`_pull_open`).

`EXPERTS[name](h, data, variant) -> Waypoints` is registered per task; `expert_action(env, state, expert)`
returns (action, next ExpertState) for one env (vmap over a batch). Tasks without an expert are listed by
`missing_experts()`.
"""

import dataclasses
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp

from pointmap_jax.geometry import mat_to_axis_angle
from pointmap_jax.sim import fixtures as fx
from pointmap_jax.sim.objects import PROXIES
from pointmap_jax.sim.tasks import TASKS
from pointmap_jax.sim.tasks import placement as pl
from pointmap_jax.sim.tasks.pnp import PAN_FLOOR_Z, SHELL_FLOOR_Z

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


def _wrap_half_turn(angle):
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
    straight: jax.Array  # [K] bool: the position step keeps its direction (`position_step`), else each axis clips


MAX_WAYPOINTS = 32  # every task's list is padded to this length (an expert's frozen copy has a fixed shape)


def waypoints(*points: tuple, pitch=0.0, latch: tuple[int, ...] = (), straight: bool = False) -> Waypoints:
    """From (pos [3], grip, yaw, tol, budget[, speed]) tuples; `pitch` (one for all, or one per waypoint) tilts
    the fingers from down (0) to +x (1); `latch`: indices of the waypoints on entering which the list is frozen;
    `straight`: the hand moves along straight lines between them (see `position_step`)."""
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


EXPERTS: dict[str, Callable] = {}


def register(name: str):
    def deco(fn):
        EXPERTS[name] = fn
        return fn

    return deco


def missing_experts() -> list[str]:
    return sorted(set(TASKS) - set(EXPERTS))


def _site(h, data, name):
    return data.site_xpos[h["sites"][name]]


def _geom(h, data, name):
    return data.geom_xpos[h["geoms"][name]]


def _v(*xs):
    return jnp.asarray(xs, jnp.float32)


# -- drawers ---------------------------------------------------------------------------------------------------
@register("CloseDrawer")
def _close_drawer(h, data, variant):
    handle = _site(h, data, "drawer_handle_site")
    start = handle + _v(-0.06, 0.0, -0.04)
    return waypoints(
        (start + _v(0, 0, 0.15), CLOSE, 0.0, 0.02, 60),
        (start, CLOSE, 0.0, 0.01, 40),
        (start + _v(0.40, 0, 0), CLOSE, 0.0, 0.01, 80),
        (start + _v(0.10, 0, 0.20), CLOSE, 0.0, 0.02, 40),
    )


@register("OpenDrawer")
def _open_drawer(h, data, variant):
    handle = _site(h, data, "drawer_handle_site")
    yaw = math.pi / 2  # fingers close along world x: around the bar's 2 cm thickness
    return waypoints(
        (handle + _v(0, 0, 0.12), OPEN, yaw, 0.015, 60),
        (handle + _v(0, 0, 0.005), OPEN, yaw, 0.008, 40),
        (handle + _v(0, 0, 0.005), CLOSE, yaw, 0.0, 12),
        (handle + _v(-0.40, 0, 0.005), CLOSE, yaw, 0.01, 100),
        (handle + _v(-0.40, 0, 0.005), OPEN, yaw, 0.0, 8),
        (handle + _v(-0.40, 0, 0.15), OPEN, yaw, 0.02, 30),
    )


# -- buttons ---------------------------------------------------------------------------------------------------
def _press_front(button, depth=0.012):
    """Press a button on a front (-x facing) panel with the closed fingertips pointing at it, then back off."""
    before = button + _v(-0.08, 0, 0.0)
    return waypoints(
        (before + _v(-0.05, 0, -0.10), CLOSE, 0.0, 0.03, 60),
        (before, CLOSE, 0.0, 0.01, 60),
        (button + _v(depth, 0, 0), CLOSE, 0.0, 0.004, 30),
        (before + _v(-0.15, 0, -0.05), CLOSE, 0.0, 0.02, 60),
        pitch=1.0,
    )


@register("TurnOnMicrowave")
def _microwave_on(h, data, variant):
    return _press_front(_geom(h, data, "microwave_start_button"))


@register("TurnOffMicrowave")
def _microwave_off(h, data, variant):
    return _press_front(_geom(h, data, "microwave_stop_button"))


@register("CoffeePressButton")
def _coffee_press(h, data, variant):
    button = _geom(h, data, "coffee_start_button")
    return waypoints(
        (button + _v(0, 0, 0.08), CLOSE, 0.0, 0.01, 80),
        (button + _v(0, 0, -0.004), CLOSE, 0.0, 0.004, 30),
        (button + _v(-0.05, 0, 0.25), CLOSE, 0.0, 0.02, 60),
    )


# -- sink ------------------------------------------------------------------------------------------------------
@register("TurnOffSinkFaucet")
def _faucet_off(h, data, variant):
    tip = _site(h, data, "sink_lever_site")
    return waypoints(
        (tip + _v(0, 0, 0.08), CLOSE, 0.0, 0.01, 80),
        (tip + _v(0.01, 0, -0.06), CLOSE, 0.0, 0.01, 60, 0.25),
        (tip + _v(-0.05, 0, 0.15), CLOSE, 0.0, 0.02, 40),
    )


LEVER_LENGTH_M, LEVER_HALF_THICKNESS_M = 0.12, 0.008  # the water lever's arm (fixtures.sink), from its hinge
FINGER_HALF_WIDTH_M = 0.012  # the closed fingers' half width across their face, plus a little clearance
FAUCET_PITCH = 0.5


@register("TurnOnSinkFaucet")
def _faucet_on(h, data, variant):
    """Lift the lever by its tip's bottom edge, which rides up the closed fingers' upper face (the fingers 45 deg
    down towards the faucet, a ramp under the tip): the hand rises along the tip's arc to 0.5 rad.

    A pinch of the lever's 18 mm sides slid up them at 0.21-0.24 rad of the 0.40 needed, and with the fingers
    straight forward (a flat face under the lever) the IK did not reach the faucet from the reset pose."""
    hinge = jnp.asarray(h["site_pos"]["sink_lever_site"]) + _v(0.10, 0, 0)  # the site is 0.10 m out on the arm
    rot = hand_rotation(FAUCET_PITCH, 0.0)
    face_normal, fingers = rot[:, 0], rot[:, 2]  # the fingers' upper face faces up and towards the faucet

    def tcp(angle, lower=0.0):
        """The TCP with the tip's bottom edge (at lever `angle`) on the fingers' face, 1 cm up from the TCP."""
        along = jnp.stack([-jnp.cos(angle), 0.0, jnp.sin(angle)])
        up = jnp.stack([jnp.sin(angle), 0.0, jnp.cos(angle)])
        edge = hinge + LEVER_LENGTH_M * along - LEVER_HALF_THICKNESS_M * up
        return edge - FINGER_HALF_WIDTH_M * face_normal + 0.01 * fingers - _v(0, 0, lower)

    # 5 mm under the tip: the fingertips stay clear of the spout arm 4 cm below the lever
    start = tcp(0.0, lower=0.005)
    lift = [(tcp(a), CLOSE, 0.0, 0.006, 40, 0.25) for a in (0.1, 0.2, 0.3, 0.4, 0.5)]
    return waypoints(
        (start + _v(-0.10, 0, -0.03), CLOSE, 0.0, 0.015, 80),
        (start, CLOSE, 0.0, 0.006, 40, 0.3),
        *lift,
        (lift[-1][0] + _v(-0.12, 0, 0.0), CLOSE, 0.0, 0.02, 40),
        pitch=FAUCET_PITCH,
    )


@register("TurnSinkSpout")
def _spout(h, data, variant):
    """Sweep the closed fingertips around the spout's pivot on the side opposite the requested direction, so
    the arm is pushed 45 degrees that way (left = negative spout angle = towards +y)."""
    # The site sits 0.17 m out on the arm. The TCP goes 15 mm below the arm's axis so the pads' faces cover its
    # whole 26 mm height: level with it, the pads' lower edges met the round arm above its middle and rode over it.
    pivot = jnp.asarray(h["site_pos"]["sink_spout_site"]) + _v(0.17, 0, -0.015)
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
        (point(side * jnp.deg2rad(-5.0)) + _v(0, 0, 0.10), CLOSE, 0.0, 0.01, 80),
        *sweep,
        (sweep[-1][0] + _v(-0.08, 0, 0.12), CLOSE, sweep[-1][2], 0.02, 40),
    )


# -- stove -----------------------------------------------------------------------------------------------------
def _knob(h, data, variant):
    sites = jnp.stack([_site(h, data, f"knob_{loc}_site") for loc in fx.KNOBS])
    angles = jnp.stack([data.qpos[h["qpos"][f"knob_{loc}"]] for loc in fx.KNOBS])
    return sites[variant], angles[variant]


@register("TurnOnStove")
def _stove_on(h, data, variant):
    site, angle = _knob(h, data, variant)
    return _turn_knob(site, angle, angle + 1.0)


@register("TurnOffStove")
def _stove_off(h, data, variant):
    site, angle = _knob(h, data, variant)
    wrapped = jnp.mod(angle + math.pi, 2 * math.pi) - math.pi  # the short way back to 0
    return _turn_knob(site, wrapped, jnp.zeros(()))


def _turn_knob(site, start_yaw, end_yaw):
    """Pinch the knob's grip bar from above (the hand yawed to the bar) and turn the hand to end_yaw."""
    grip = site + _v(0, 0, -0.012)
    mid = (start_yaw + end_yaw) / 2
    return waypoints(
        (grip + _v(0, 0, 0.08), OPEN, start_yaw, 0.01, 80),
        (grip, OPEN, start_yaw, 0.005, 40),
        (grip, CLOSE, start_yaw, 0.0, 12),
        (grip, CLOSE, mid, 0.005, 30, 0.3),
        (grip, CLOSE, end_yaw, 0.005, 30, 0.3),
        (grip, OPEN, end_yaw, 0.0, 8),
        (grip + _v(0, 0, 0.15), OPEN, end_yaw, 0.02, 40),
    )


# -- doors -----------------------------------------------------------------------------------------------------
def _door_point(hinge_xy, radius, sign, angle, outward):
    """A point `radius` along a door from its hinge at opening `angle`, `outward` off its outer face (the face
    towards the room when closed). sign: +1 right-hinged (opens with a positive angle), -1 left-hinged."""
    along = jnp.stack([-jnp.sin(angle), sign * jnp.cos(angle)])
    normal = jnp.stack([-jnp.cos(angle), -sign * jnp.sin(angle)])
    return jnp.asarray(hinge_xy, jnp.float32) + radius * along + outward * normal


def _push_closed(hinge_xy, door_width, sign, bottom_z):
    """Close an open door from its outside: pass under the door's bottom edge to its outer side, rise, then sweep
    around the hinge back to the closed plane, pushing the outer face."""
    radius, push_z, under_z = 0.6 * door_width, bottom_z + 0.06, bottom_z - 0.09
    deg = jnp.deg2rad
    inner = _door_point(hinge_xy, radius, sign, deg(95.0), -0.10)
    outer = _door_point(hinge_xy, radius, sign, deg(95.0), 0.06)
    points = [
        (jnp.concatenate([inner, _v(under_z)]), CLOSE, 0.0, 0.02, 60),
        (jnp.concatenate([outer, _v(under_z)]), CLOSE, 0.0, 0.015, 40),
        (jnp.concatenate([outer, _v(push_z)]), CLOSE, 0.0, 0.015, 30),
    ]
    for a in (80.0, 60.0, 40.0, 20.0, 8.0, 2.0):  # 2 deg: pushing a shut door jammed the wrist
        xy = _door_point(hinge_xy, radius, sign, deg(a), 0.025)
        points.append((jnp.concatenate([xy, _v(push_z)]), CLOSE, 0.0, 0.015, 40, 0.5))
    points.append((points[-1][0] + _v(-0.20, 0, 0), CLOSE, 0.0, 0.02, 40))
    return waypoints(*points)


def _door_hinges(h):
    """(hinge xy, width, sign, bottom z) of the single cabinet door, the microwave door, the double doors."""
    layout, mw = h["layout"], fx.MICROWAVE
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


def _rot_z(angle):
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])])


def _pull_open(h, data, door: str, hinge_xy, door_width, sign, bottom_z):
    """Hook the handle of `door` (qpos handle name) and pull it open to PULL_ANGLES_DEG[-1]; then slide the pad
    out along the bar and back away. The door as `_door_hinges` gives it (its width is not needed: the handle
    site is); sign: +1 right-hinged (opens with a positive angle), -1 left-hinged."""
    body = {"single_door": "single_cabinet_door", "microwave_door": "microwave_door",
            "double_door_r": "double_cabinet_door_r", "double_door_l": "double_cabinet_door_l"}[door]  # fmt: skip
    handle = _site(h, data, f"{body}_handle_site")
    angle = data.qpos[h["qpos"][door]]  # the door's rotation about world z (sign * openness * pi / 2)
    hinge = jnp.asarray(hinge_xy, jnp.float32)
    # In the closed door's frame (from the hinge): -x is out of the door, -sign * y towards the hinge.
    hook = _rot_z(-angle) @ (handle[:2] - hinge) + _v(-HOOK_OUT_M, -sign * HOOK_PAST_M)

    def point(deg, tol, budget, speed=1.0, back=0.0, out=0.0, z=None, hand_deg=None):
        """An open-hand waypoint at the hook point with the door `deg` open, `back` m against the approach (away
        from the hinge) and `out` m out of the door (at height `z`, default the handle's); the fingers point
        along -sign * y turned with the door (or as with the door `hand_deg` open)."""
        a = sign * jnp.deg2rad(deg)
        xy = hinge + _rot_z(a) @ (hook + _v(-out, sign * back))
        z = handle[2:] if z is None else _v(z)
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


@register("OpenSingleDoor")
def _open_single(h, data, variant):
    doors = _door_hinges(h)
    cabinet = _pull_open(h, data, "single_door", *doors["single"])
    microwave = _pull_open(h, data, "microwave_door", *doors["microwave"])
    return jax.tree.map(lambda a, b: jnp.where(variant == 0, a, b), cabinet, microwave)


@register("OpenDoubleDoor")
def _open_double(h, data, variant):
    doors = _door_hinges(h)
    # The left door first: the right door's hook approaches past its free edge, where the closed left door's
    # handle is.
    left = _pull_open(h, data, "double_door_l", *doors["double_l"])
    right = _pull_open(h, data, "double_door_r", *doors["double_r"])
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), left, right)


@register("CloseSingleDoor")
def _close_single(h, data, variant):
    doors = _door_hinges(h)
    cabinet, microwave = _push_closed(*doors["single"]), _push_closed(*doors["microwave"])
    return jax.tree.map(lambda a, b: jnp.where(variant == 0, a, b), cabinet, microwave)


@register("CloseDoubleDoor")
def _close_double(h, data, variant):
    doors = _door_hinges(h)
    right, left = _push_closed(*doors["double_r"]), _push_closed(*doors["double_l"])
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), right, left)


# -- pick and place --------------------------------------------------------------------------------------------
# The TCP this far below the object's centre puts the object's widest section at the middle of the 4 cm pads
# (they reach 5 mm below the TCP): a sphere pinched near the pads' lower edge slipped below it and was squeezed
# out downwards.
GRASP_BELOW_CENTRE_M = 0.012
RELEASE_GAP_M = 0.012  # the object's bottom this far above its destination's top face when the fingers open
CARRY_CLEARANCE_M = 0.12  # the object's bottom this far above both supports while it is carried
CARRY_SPEED = 0.35  # of the action's full step (0.05 m): faster carries shake spheres out of the flat pads
ENCLOSURE_CLEARANCE_M = 0.05  # the object's bottom over a floor while it moves in or out of a cabinet / microwave
ENCLOSURE_PITCH = 0.5  # fingers 45 deg down: the upper floor (1.41 m) is out of reach with them straight down


def _object_yaw(h, data, variant):
    """Yaw of the hand that closes the fingers across the target object's narrow side: along a box's local y
    (the categories' boxes are longest along x), across a capsule's axis; wrapped to [-pi/2, pi/2)."""
    geom = pl.target_geom(h, variant)
    rot = data.geom_xmat[geom].reshape(3, 3)
    is_capsule = jnp.asarray(h["category_proxy"])[variant] == PROXIES.index("capsule")
    axis = jnp.where(is_capsule, rot[:, 2], rot[:, 0])  # a capsule's long axis is its geom z
    return _wrap_half_turn(jnp.arctan2(axis[1], axis[0]))


def _pick_and_place(h, data, variant, *args, **kwargs):
    """`_carry` of the task's target object: grasped across its narrow side."""
    obj, yaw, half = pl.target_pos(h, data, variant), _object_yaw(h, data, variant), pl.target_half_height(h, variant)
    return _carry(obj, yaw, half, *args, **kwargs)


def _tilted_lowest(h, variant, pitch: float):
    """How far the target object's lowest point lies below its centre, m, when it was grasped top-down across its
    narrow side (`_object_yaw`: a box's long local x, a capsule's axis along the hand's x) and the hand has then
    pitched by `pitch` about the closing axis."""
    angle = 0.5 * math.pi * pitch
    size = jnp.asarray(h["category_sizes"])[variant]
    proxy = jnp.asarray(h["category_proxy"])[variant]
    box = size[0] * math.sin(angle) + size[2] * math.cos(angle)
    capsule = size[1] * math.sin(angle) + size[0]  # (radius, half length of the segment)
    return jnp.select([proxy == PROXIES.index("box"), proxy == PROXIES.index("capsule")], [box, capsule], size[0])


def _carry(obj, yaw, half_height, source_top, dest_xy, dest_top, retreat=(-0.25, 0.0, 0.15), pitch=0.0,
           front_x=None, place_pitch=None, tilted_lowest=None, exit_z=None):  # fmt: skip
    """Grasp an object at `obj` (its centre, world; `half_height` above its bottom) with the hand at `yaw`
    (fingers down, or tilted towards +x by `pitch`), carry it at a clearance over both supports, lower until its
    bottom is RELEASE_GAP_M over `dest_top` at `dest_xy`, open, and back away. source_top / dest_top: world z of
    the faces the object leaves and lands on (constants or fixture state, never the moving object, so the carry
    height stays put). With `front_x`, the object leaves and enters through the front of an enclosure (a
    cabinet, the microwave): out to x = front_x at its lift height, across at the destination's carry height,
    and in (with `exit_z`, down only to exit_z in front of the enclosure, then in and down together). With
    `place_pitch` (into an enclosure), the object goes across at its lift height instead, and the
    hand turns to yaw 0 and pitches to `place_pitch` as it rises in front of the opening (the enclosure's floor is
    out of reach with the fingers down), tilting the held object: `tilted_lowest` (its lowest point below its
    centre then) sets its clearance and release height."""
    approach = hand_rotation(pitch, yaw)[:, 2]  # the direction the fingers point along
    grasp = obj + GRASP_BELOW_CENTRE_M * approach
    tilted_in = place_pitch is not None
    if not tilted_in:
        place_pitch, place_yaw, lowest, held = pitch, yaw, half_height, grasp - obj
    else:
        place_yaw, lowest = jnp.zeros_like(yaw), tilted_lowest
        held = GRASP_BELOW_CENTRE_M * hand_rotation(place_pitch, place_yaw)[:, 2]  # the TCP from the object's centre
    place_approach = hand_rotation(place_pitch, place_yaw)[:, 2]
    release_z = jnp.asarray(dest_top + RELEASE_GAP_M + lowest, jnp.float32)  # every term may be a Python float
    dest = jnp.concatenate([jnp.asarray(dest_xy, jnp.float32), release_z[None]]) + held
    if front_x is None:
        carry_z = jnp.maximum(source_top, dest_top) + CARRY_CLEARANCE_M + half_height
        carry = [
            (jnp.stack([obj[0], obj[1], carry_z]), yaw, pitch),
            (jnp.stack([dest[0], dest[1], carry_z]), yaw, pitch),
        ]
    else:
        lift_z = source_top + ENCLOSURE_CLEARANCE_M + half_height
        dest_carry_z = dest_top + ENCLOSURE_CLEARANCE_M + lowest + held[2]
        exit_z = dest_carry_z if exit_z is None else jnp.maximum(exit_z, dest_carry_z)
        carry = [(jnp.stack([obj[0], obj[1], lift_z]), yaw, pitch), (jnp.stack([front_x, obj[1], lift_z]), yaw, pitch),
                 (jnp.stack([front_x, dest[1], exit_z]), place_yaw, place_pitch),
                 (jnp.stack([dest[0], dest[1], dest_carry_z]), place_yaw, place_pitch)]  # fmt: skip
        if tilted_in:
            # Across at the lift height first, then up and tilted in front of the opening: a held object slipped
            # out of the pads when the hand turned, pitched, rose 0.5 m and moved 0.4 m sideways in one waypoint
            # (and rising first, over the object, runs the arm into an upper cabinet).
            carry.insert(2, (jnp.stack([front_x, dest[1], lift_z]), yaw, pitch))
    points = [
        (obj - 0.12 * approach, OPEN, yaw, 0.01 - 0.005 * (pitch > 0), 60),
        (grasp, OPEN, yaw, 0.005, 40, 0.4 - 0.15 * (pitch > 0)),  # a tilted descent drifts more sideways
        (grasp, CLOSE, yaw, 0.0, 12),
        *[(p, CLOSE, y, 0.02, 60, CARRY_SPEED) for p, y, _ in carry],
        (dest, CLOSE, place_yaw, 0.008, 50, 0.3),
        (dest, OPEN, place_yaw, 0.0, 10),
        (dest - 0.10 * place_approach, OPEN, place_yaw, 0.02, 30, 0.3),  # slowly: fast pads dragged the object out
        (dest + _v(*retreat), OPEN, place_yaw, 0.02, 40),
    ]
    pitches = [pitch] * 3 + [p for _, _, p in carry] + [place_pitch] * 4
    return waypoints(
        *points,
        pitch=jnp.stack([jnp.asarray(p, jnp.float32) for p in pitches]),
        # Frozen on the descent (a pad that nudges the object must not send the hand after it, off the counter)
        # and again on closing: from then on the object moves with the hand, and targets computed from its
        # pose each step would chase themselves (a held object's yaw offset turned the hand round and round; its
        # y offset walked the carry out past the cabinet's side wall).
        latch=(1, 2),
        straight=True,
    )


def _enclosure_front(fixture: str) -> float:
    """World x a carried object passes through in front of an enclosure's opening."""
    front = fx.UPPER_FRONT_X if fixture == "cabinet" else fx.WALL_X - fx.MICROWAVE["depth"]
    return front - 0.10


def _tilted_in(h, variant) -> dict:
    """`_carry`'s arguments for a counter object put into an enclosure: grasped top-down (a tilted descent pushed
    objects across the counter) and pitched to ENCLOSURE_PITCH on the rise to the enclosure's floor."""
    return {"place_pitch": ENCLOSURE_PITCH, "tilted_lowest": _tilted_lowest(h, variant, ENCLOSURE_PITCH)}


@register("PnPCounterToCabinet")
def _pnp_counter_to_cabinet(h, data, variant):
    dest = jnp.stack([fx.UPPER_FRONT_X + 0.12, pl.target_pos(h, data, variant)[1]])
    return _pick_and_place(h, data, variant, fx.COUNTER_TOP_M, dest, SHELL_FLOOR_Z, retreat=(-0.30, 0.0, 0.0),
                           front_x=_enclosure_front("cabinet"), **_tilted_in(h, variant))  # fmt: skip


# The arm stands 0.2 m in front of the counter below the cabinet: lowering the tilted hand to the counter right in
# front of the cabinet (x 0.10-0.15 m) folded the elbow (joint 4) onto its limit about 0.16 m above the counter,
# and every phase down there ran out its budget. The object comes down to this height in front of the cabinet
# and goes on down and forward, to the middle of the counter under the cabinet (clear of the distractor behind).
CABINET_EXIT_Z_M = fx.UPPER_BOTTOM_M - 0.14
CABINET_TO_COUNTER_X_M = 0.30


@register("PnPCabinetToCounter")
def _pnp_cabinet_to_counter(h, data, variant):
    dest = jnp.stack([CABINET_TO_COUNTER_X_M, pl.target_pos(h, data, variant)[1]])
    return _pick_and_place(h, data, variant, SHELL_FLOOR_Z, dest, fx.COUNTER_TOP_M, pitch=ENCLOSURE_PITCH,
                           front_x=_enclosure_front("cabinet"), exit_z=CABINET_EXIT_Z_M)  # fmt: skip


@register("PnPCounterToMicrowave")
def _pnp_counter_to_microwave(h, data, variant):
    xy, top = _receptacle(h, data, "plate")
    return _pick_and_place(h, data, variant, fx.COUNTER_TOP_M, xy, top, retreat=(-0.30, 0.0, 0.0),
                           front_x=_enclosure_front("microwave"), **_tilted_in(h, variant))  # fmt: skip


@register("PnPMicrowaveToCounter")
def _pnp_microwave_to_counter(h, data, variant):
    xy, top = _receptacle(h, data, "plate")
    return _pick_and_place(h, data, variant, SHELL_FLOOR_Z, xy, top, pitch=ENCLOSURE_PITCH,
                           front_x=_enclosure_front("microwave"))  # fmt: skip


# The mug is grasped across its 7 cm body (the pads close along its local x, away from the handle on local +y),
# its walls mid-pad: the grasp reference sits this far above the mug's origin (the base's top face).
MUG_GRASP_Z_M = 0.042
MUG_BOTTOM_M = 0.046  # from the grasp reference down to the base's underside


def _mug(h, data):
    """(grasp reference [3], hand yaw) of the mug where it is now."""
    rot = data.xmat[h["bodies"]["mug"]].reshape(3, 3)
    yaw = _wrap_half_turn(jnp.arctan2(rot[1, 0], rot[0, 0]) - math.pi / 2)  # closing along the mug's local x
    return pl.body_pos(h, data, "mug") + _v(0, 0, MUG_GRASP_Z_M), yaw


@register("CoffeeSetupMug")
def _coffee_setup_mug(h, data, variant):
    site = jnp.asarray(h["site_pos"]["coffee_receptacle"])
    obj, yaw = _mug(h, data)
    return _carry(obj, yaw, MUG_BOTTOM_M, fx.COUNTER_TOP_M, site[:2], site[2], retreat=(-0.30, 0.0, 0.05))


@register("CoffeeServeMug")
def _coffee_serve_mug(h, data, variant):
    site = jnp.asarray(h["site_pos"]["coffee_receptacle"])
    obj, yaw = _mug(h, data)
    dest = jnp.stack([jnp.asarray(0.14, jnp.float32), site[1] - 0.25])  # free counter to the machine's right
    return _carry(obj, yaw, MUG_BOTTOM_M, site[2], dest, fx.COUNTER_TOP_M)


def _receptacle(h, data, name):
    """(xy, top z of its floor) of the plate or the pan, where it is now."""
    return pl.body_pos(h, data, name)[:2], pl.support_top(h, data, f"{name}_base")


@register("PnPCounterToSink")
def _pnp_counter_to_sink(h, data, variant):
    lo, hi = pl.interior(h, "sink")
    return _pick_and_place(h, data, variant, fx.COUNTER_TOP_M, (lo[:2] + hi[:2]) / 2, lo[2])


def _to_receptacle(name, source_top):
    def expert(h, data, variant):
        xy, top = _receptacle(h, data, name)
        return _pick_and_place(h, data, variant, jnp.asarray(source_top, jnp.float32), xy, top)

    return expert


for _task, _dest, _source_top in (
    ("PnPSinkToCounter", "plate", fx.SINK_BOTTOM_Z), ("PnPCounterToStove", "pan", fx.COUNTER_TOP_M),
    ("PnPStoveToCounter", "plate", PAN_FLOOR_Z),
):  # fmt: skip
    register(_task)(_to_receptacle(_dest, _source_top))


def expert_waypoints(env, state) -> Waypoints:
    """The current waypoints of this env's task (tasks without an expert hold still)."""
    h, d, v = env.handles_for(state.layout), state.data, state.variant

    def hold(h, data, variant):
        ee = data.site_xpos[h["ee_site"]]
        return waypoints((ee, OPEN, 0.0, 1.0, 1))

    fns = [EXPERTS.get(t, hold) for t in env.tasks]
    sizes = {t: jax.eval_shape(lambda f=f: f(h, d, v)).pos.shape[0] for t, f in zip(env.tasks, fns, strict=True)}
    too_long = {t: k for t, k in sizes.items() if k > MAX_WAYPOINTS}
    if too_long:
        raise ValueError(f"experts {too_long} have more than MAX_WAYPOINTS = {MAX_WAYPOINTS} waypoints; raise it.")
    width = MAX_WAYPOINTS

    def padded(f):
        def run(h, data, variant):
            w = f(h, data, variant)
            k = w.pos.shape[0]
            pad = width - k
            return jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)]), w)

        return run

    branches = [lambda dv, f=f: padded(f)(h, dv[0], dv[1]) for f in fns]
    return jax.lax.switch(state.task, branches, (d, v))


@jax.tree_util.register_dataclass
@dataclasses.dataclass
class ExpertState:
    phase: jax.Array  # int32 active waypoint
    timer: jax.Array  # int32 steps spent on it
    frozen: Waypoints  # [MAX_WAYPOINTS] the list as it was when the last latching waypoint was entered
    is_frozen: jax.Array  # bool: follow `frozen` instead of the list recomputed from the state

    @classmethod
    def init(cls) -> "ExpertState":
        zeros = lambda *shape, dtype=jnp.float32: jnp.zeros((MAX_WAYPOINTS, *shape), dtype)
        frozen = Waypoints(pos=zeros(3), grip=zeros(), yaw=zeros(), pitch=zeros(), speed=zeros(), tol=zeros(),
                           budget=zeros(dtype=jnp.int32), latch=zeros(dtype=bool),
                           straight=zeros(dtype=bool))  # fmt: skip
        return cls(phase=jnp.zeros((), jnp.int32), timer=jnp.zeros((), jnp.int32), frozen=frozen,
                   is_frozen=jnp.zeros((), bool))  # fmt: skip


def position_step(error: jax.Array, pos_scale: float, speed: jax.Array) -> jax.Array:
    """The action's position part [3] for a TCP position error [3] (m, base frame): error / pos_scale, scaled down
    as a whole so that no axis exceeds `speed`. It keeps its direction: clipping each axis on its own sent the
    hand off a diagonal approach line, its unsaturated axes done first (a tilted descent onto a box came 4-6 mm off
    the line across the fingers and a pad landed on the box's top edge); the arrival time is the same. The carries
    (`_carry`) move straight; the fixture experts keep the per-axis clip they were tuned with (pushing a single
    door closed along straight lines succeeded in 3 of 8 CPU episodes against 8 of 8)."""
    step = error / pos_scale
    return step * jnp.minimum(1.0, speed / jnp.maximum(jnp.max(jnp.abs(step)), 1e-9))


def expert_action(env, state, expert: ExpertState) -> tuple[jax.Array, ExpertState]:
    """One 7-D action towards the active waypoint; advances the phase on arrival or when its budget runs out.
    Waypoints are recomputed from the state every step (e.g. a handle that moves with its door) until a
    waypoint marked `latch` is entered: from then on the list computed at that step is followed."""
    live = expert_waypoints(env, state)
    w = jax.tree.map(lambda f, x: jnp.where(expert.is_frozen, f, x), expert.frozen, live)
    k = jnp.minimum(expert.phase, w.pos.shape[0] - 1)
    d = state.data
    h = env.handles
    ee = d.site_xpos[h["ee_site"]]
    ee_rot = d.site_xmat[h["ee_site"]].reshape(3, 3)
    error = w.pos[k] - ee
    target_rot = hand_rotation(w.pitch[k], w.yaw[k])
    rot_error = mat_to_axis_angle(target_rot @ ee_rot.T)
    action = jnp.concatenate([
        jnp.where(w.straight[k], position_step(error, env.controller.pos_scale, w.speed[k]),
                  jnp.clip(error / env.controller.pos_scale, -w.speed[k], w.speed[k])),
        jnp.clip(rot_error / env.controller.rot_scale, -w.speed[k], w.speed[k]),
        w.grip[k][None],
    ])  # fmt: skip
    arrived = (jnp.linalg.norm(error) < w.tol[k]) & (jnp.linalg.norm(rot_error) < 0.1)
    advance = arrived | (expert.timer >= w.budget[k])
    phase = jnp.where(advance, jnp.minimum(expert.phase + 1, w.pos.shape[0]), expert.phase)
    latching = advance & live.latch[jnp.minimum(phase, w.pos.shape[0] - 1)] & (phase < w.pos.shape[0])
    nxt = ExpertState(
        phase=phase,
        timer=jnp.where(advance, 0, expert.timer + 1),
        frozen=jax.tree.map(lambda x, f: jnp.where(latching, x, f), live, expert.frozen),
        is_frozen=expert.is_frozen | latching,
    )
    return action, nxt
