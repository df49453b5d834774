"""The pick-and-place experts' carry (the pick-and-place and coffee tasks use it): grasp an object top-down
across its narrow side, carry it clear of both supports and release it just above its destination; into a
cabinet or the microwave, the grasp stays top-down and the hand pitches 45 degrees on the way up, in front of
the opening (the enclosure's floor is out of reach with the fingers down).
"""

import dataclasses
import math

import jax
import jax.numpy as jnp

from pointmap_jax.sim.handles import Handles
from pointmap_jax.sim.objects import PROXIES
from pointmap_jax.sim.tasks import placement as pl
from pointmap_jax.sim.tasks.waypoints import CLOSE, OPEN, hand_rotation, v, waypoints, wrap_half_turn

# The TCP this far below the object's centre puts the object's widest section at the middle of the 4 cm pads
# (they reach 5 mm below the TCP): a sphere pinched near the pads' lower edge slipped below it and was squeezed
# out downwards.
GRASP_BELOW_CENTRE_M = 0.012
RELEASE_GAP_M = 0.012  # the object's bottom this far above its destination's top face when the fingers open
CARRY_CLEARANCE_M = 0.12  # the object's bottom this far above both supports while it is carried
CARRY_SPEED = 0.35  # of the action's full step (0.05 m): faster carries shake spheres out of the flat pads
ENCLOSURE_CLEARANCE_M = 0.05  # the object's bottom over a floor while it moves in or out of a cabinet / microwave
ENCLOSURE_PITCH = 0.5  # fingers 45 deg down: the upper floor (1.41 m) is out of reach with them straight down


def object_yaw(h: Handles, data, variant):
    """Yaw of the hand that closes the fingers across the target object's narrow side: along a box's local y
    (the categories' boxes are longest along x), across a capsule's axis; wrapped to [-pi/2, pi/2)."""
    geom = pl.target_geom(h, variant)
    rot = data.geom_xmat[geom].reshape(3, 3)
    is_capsule = jnp.asarray(h.category_proxy)[variant] == PROXIES.index("capsule")
    axis = jnp.where(is_capsule, rot[:, 2], rot[:, 0])  # a capsule's long axis is its geom z
    return wrap_half_turn(jnp.arctan2(axis[1], axis[0]))


def pick_and_place(h, data, variant, source_top, dest_xy, dest_top, **kwargs):
    """`carry` of the task's target object: grasped across its narrow side (`kwargs`: carry's `pitch`,
    `retreat`, `enclosure`)."""
    obj, yaw, half = pl.target_pos(h, data, variant), object_yaw(h, data, variant), pl.target_half_height(h, variant)
    return carry(obj, yaw, half, source_top, dest_xy, dest_top, **kwargs)


def tilted_lowest(h, variant, pitch: float):
    """How far the target object's lowest point lies below its centre, m, when it was grasped top-down across its
    narrow side (`object_yaw`: a box's long local x, a capsule's axis along the hand's x) and the hand has then
    pitched by `pitch` about the closing axis."""
    angle = 0.5 * math.pi * pitch
    size = jnp.asarray(h.category_sizes)[variant]
    proxy = jnp.asarray(h.category_proxy)[variant]
    box = size[0] * math.sin(angle) + size[2] * math.cos(angle)
    capsule = size[1] * math.sin(angle) + size[0]  # (radius, half length of the segment)
    return jnp.select([proxy == PROXIES.index("box"), proxy == PROXIES.index("capsule")], [box, capsule], size[0])


@dataclasses.dataclass(frozen=True)
class Enclosure:
    """A carry through the front of an enclosure (a cabinet, the microwave): the object passes x = `front_x` in
    front of its opening. Out of one, `exit_z` (optional) is as low as it goes in front before going on down and
    forward together; into one, `place_pitch` (optional) tilts the hand on the way up in front of the opening (its
    floor is out of reach with the fingers down), the held object's lowest point then `tilted_lowest` below its
    centre."""

    front_x: float
    exit_z: float | None = None
    place_pitch: float | None = None
    tilted_lowest: jax.Array | None = None


def carry(obj, yaw, half_height, source_top, dest_xy, dest_top, *, retreat=(-0.25, 0.0, 0.15), pitch=0.0,
          enclosure: Enclosure | None = None, approach: tuple[float, float] | None = None):  # fmt: skip
    """Grasp an object at `obj` (its centre, world; `half_height` above its bottom) with the hand at `yaw`
    (fingers down, or tilted towards +x by `pitch`), carry it at a clearance over both supports, lower until its
    bottom is RELEASE_GAP_M over `dest_top` at `dest_xy`, open, and back away by `retreat` (m). source_top /
    dest_top: world z of the faces the object leaves and lands on (constants or fixture state, never the moving
    object, so the carry height stays put). With an `enclosure`, the object leaves or enters through its front
    (`_through_front`): out to x = front_x at its lift height, across at the destination's carry height, and in;
    with the enclosure's `place_pitch`, across at the lift height instead, the hand turning to yaw 0 and
    pitching as it rises in front of the opening, tilting the held object. `approach`: (distance m back from `obj`
    along the fingers, tolerance m) of the point the hand goes to first (default 0.12 m, 1 cm; 5 mm tilted)."""
    approach_dir = hand_rotation(pitch, yaw)[:, 2]  # the direction the fingers point along
    grasp = obj + GRASP_BELOW_CENTRE_M * approach_dir
    tilted_in = enclosure is not None and enclosure.place_pitch is not None
    if not tilted_in:
        place_pitch, place_yaw, lowest, held = pitch, yaw, half_height, grasp - obj
    else:
        place_pitch, place_yaw, lowest = enclosure.place_pitch, jnp.zeros_like(yaw), enclosure.tilted_lowest
        held = GRASP_BELOW_CENTRE_M * hand_rotation(place_pitch, place_yaw)[:, 2]  # the TCP from the object's centre
    place_approach = hand_rotation(place_pitch, place_yaw)[:, 2]
    release_z = jnp.asarray(dest_top + RELEASE_GAP_M + lowest, jnp.float32)  # every term may be a Python float
    dest = jnp.concatenate([jnp.asarray(dest_xy, jnp.float32), release_z[None]]) + held
    if enclosure is None:
        carry_z = jnp.maximum(source_top, dest_top) + CARRY_CLEARANCE_M + half_height
        path = [
            (jnp.stack([obj[0], obj[1], carry_z]), yaw, pitch),
            (jnp.stack([dest[0], dest[1], carry_z]), yaw, pitch),
        ]
    else:
        path = _through_front(enclosure, obj, yaw, pitch, half_height, source_top, dest, dest_top,
                              (place_yaw, place_pitch, lowest, held))  # fmt: skip
    above, above_tol = (0.12, 0.01 - 0.005 * (pitch > 0)) if approach is None else approach
    points = [
        (obj - above * approach_dir, OPEN, yaw, above_tol, 60),
        (grasp, OPEN, yaw, 0.005, 40, 0.4 - 0.15 * (pitch > 0)),  # a tilted descent drifts more sideways
        (grasp, CLOSE, yaw, 0.0, 12),
        *[(p, CLOSE, y, 0.02, 60, CARRY_SPEED) for p, y, _ in path],
        (dest, CLOSE, place_yaw, 0.008, 50, 0.3),
        (dest, OPEN, place_yaw, 0.0, 10),
        (dest - 0.10 * place_approach, OPEN, place_yaw, 0.02, 30, 0.3),  # slowly: fast pads dragged the object out
        (dest + v(*retreat), OPEN, place_yaw, 0.02, 40),
    ]
    pitches = [pitch] * 3 + [p for _, _, p in path] + [place_pitch] * 4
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


def _through_front(enclosure: Enclosure, obj, yaw, pitch, half_height, source_top, dest, dest_top, placing):
    """`carry`'s path [(TCP position [3], yaw, pitch)] out of or into an enclosure through its front; `placing`:
    (yaw, pitch, the object's lowest point below its centre, the TCP from its centre) while it is put down."""
    place_yaw, place_pitch, lowest, held = placing
    front_x = enclosure.front_x
    lift_z = source_top + ENCLOSURE_CLEARANCE_M + half_height
    dest_carry_z = dest_top + ENCLOSURE_CLEARANCE_M + lowest + held[2]
    exit_z = dest_carry_z if enclosure.exit_z is None else jnp.maximum(enclosure.exit_z, dest_carry_z)
    path = [(jnp.stack([obj[0], obj[1], lift_z]), yaw, pitch), (jnp.stack([front_x, obj[1], lift_z]), yaw, pitch),
            (jnp.stack([front_x, dest[1], exit_z]), place_yaw, place_pitch),
            (jnp.stack([dest[0], dest[1], dest_carry_z]), place_yaw, place_pitch)]  # fmt: skip
    if enclosure.place_pitch is not None:
        # Across at the lift height first, then up and tilted in front of the opening: a held object slipped
        # out of the pads when the hand turned, pitched, rose 0.5 m and moved 0.4 m sideways in one waypoint
        # (and rising first, over the object, runs the arm into an upper cabinet).
        path.insert(2, (jnp.stack([front_x, dest[1], lift_z]), yaw, pitch))
    return path
