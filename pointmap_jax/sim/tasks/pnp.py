"""Pick-and-place tasks (RoboCasa `kitchen_pnp.py`), the 8 of the paper, in the objects kitchen.

The variant is the object category (`objects.CATEGORIES`; its name fills `{obj}`). Regions are RoboCasa's,
mapped to this kitchen's frame (counter front edge at x = 0; the robot 0.20 m in front, facing +x), each with
one distractor at the back of the counter. Simplifications: the source object sits directly on the counter
(RoboCasa puts foods on a plate), PnPMicrowaveToCounter's object sits on the microwave floor (the kitchen has
one plate), and the cabinet tasks use the single-door upper cabinet.

| task | initial state | success (and the gripper > 0.25 m from the object) |
| PnPCounterToCabinet | object on the counter before the cabinet; door 90-100% open | bbox in the cabinet (5 cm) |
| PnPCabinetToCounter | object in the cabinet, front half; door open | resting on the counter |
| PnPCounterToSink | object on the counter beside the sink | origin inside the basin |
| PnPSinkToCounter | object in the sink; plate beside it | in the plate, plate on the counter |
| PnPCounterToMicrowave | plate in the microwave; object on the counter; door open | in the plate, plate inside |
| PnPMicrowaveToCounter | object inside the microwave; plate on the counter; door open | in the plate |
| PnPCounterToStove | pan on a random burner; object on the counter beside the cooktop | in the pan (xy < 0.07 m) |
| PnPStoveToCounter | object in the pan on a burner; plate on the counter | in the plate (xy < 0.07 m) |

The experts carry the target object (`tasks.carry`) from where it is to its destination: into a cabinet or the
microwave through the front of the opening, the hand pitched on the way in.
"""

import math

import jax
import jax.numpy as jnp

from pointmap_jax.sim import fixtures as fx
from pointmap_jax.sim.handles import Door
from pointmap_jax.sim.objects import CATEGORIES, COUNTER_SUPPORTS, PLATE_RADIUS_M
from pointmap_jax.sim.tasks import Task, no_flags, register
from pointmap_jax.sim.tasks import placement as pl
from pointmap_jax.sim.tasks.carry import ENCLOSURE_PITCH, Enclosure, pick_and_place, tilted_lowest

TOP = fx.COUNTER_TOP_M
SHELL_FLOOR_Z = fx.UPPER_BOTTOM_M + 0.02  # top of a cabinet's / the microwave's bottom panel
PAN_THRESHOLD_M = 0.07
PAN_FLOOR_Z = TOP + 0.015 + 0.01 + 0.002  # top of the pan's floor on a burner


def _instructions(template: str) -> tuple[str, ...]:
    return tuple(template.format(obj=c.name) for c in CATEGORIES)


def _category(key):
    return jax.random.randint(key, (), 0, len(CATEGORIES))


def _open_door(qpos, key, door: Door):
    return qpos.at[door.qpos].set(door.sign * jax.random.uniform(key, (), minval=0.9, maxval=1.0) * math.pi / 2)


def _distractor(qpos, h, key, y_centre: float | jax.Array, half_width: float = 0.30):
    """One distractor at the back of the counter (x 0.47-0.55 m) within half_width of y_centre."""
    xy = pl.sample_xy(key, (0.47, 0.55), (y_centre - half_width, y_centre + half_width))
    return pl.place(qpos, h, "distractor", jnp.concatenate([xy, jnp.asarray([TOP + 0.03])]))


def _side(key):
    return jnp.where(jax.random.bernoulli(key), 1.0, -1.0)


def _target_state(h, data, variant):
    return pl.target_corners(h, data, variant), pl.target_pos(h, data, variant)


# -- cabinet -------------------------------------------------------------------------------------------------
def _counter_to_cab_init(key, h, qpos):
    k = jax.random.split(key, 6)
    y = h.layout.single_cabinet_y
    variant = _category(k[0])
    qpos = _open_door(qpos, k[1], h.single_door)
    xy = pl.sample_xy(k[2], (0.14, 0.36), (y - 0.20, y + 0.20))
    qpos = pl.place_target(qpos, h, variant, xy, TOP, pl.sample_yaw(k[3]))
    return _distractor(qpos, h, k[4], y), variant, no_flags()


def _counter_to_cab_success(h, data, variant, flags):
    corners, origin = _target_state(h, data, variant)
    lo, hi = pl.interior(h, "single_cabinet")
    return pl.inside_box(corners, lo, hi) & pl.gripper_far(h, data, origin)


def _cab_to_counter_init(key, h, qpos):
    k = jax.random.split(key, 6)
    y = h.layout.single_cabinet_y
    variant = _category(k[0])
    qpos = _open_door(qpos, k[1], h.single_door)
    xy = pl.sample_xy(k[2], (fx.UPPER_FRONT_X + 0.07, fx.UPPER_FRONT_X + 0.14), (y - 0.12, y + 0.12))
    qpos = pl.place_target(qpos, h, variant, xy, SHELL_FLOOR_Z, pl.sample_yaw(k[3]))
    return _distractor(qpos, h, k[4], y), variant, no_flags()


def _cab_to_counter_success(h, data, variant, flags):
    corners, origin = _target_state(h, data, variant)
    return pl.resting_on(h, data, corners, origin, COUNTER_SUPPORTS) & pl.gripper_far(h, data, origin)


# -- sink ----------------------------------------------------------------------------------------------------
def _beside_sink(key, h, x_range=(0.12, 0.36)):
    k_side, k_xy = jax.random.split(key)
    xy = pl.sample_xy(k_xy, x_range, (0.44, 0.56))
    return jnp.stack([xy[0], h.layout.sink_y + _side(k_side) * xy[1]])


def _counter_to_sink_init(key, h, qpos):
    k = jax.random.split(key, 5)
    variant = _category(k[0])
    target = _beside_sink(k[1], h)
    qpos = pl.place_target(qpos, h, variant, target, TOP, pl.sample_yaw(k[2]))
    return _distractor(qpos, h, k[3], target[1], half_width=0.05), variant, no_flags()


def _counter_to_sink_success(h, data, variant, flags):
    origin = pl.target_pos(h, data, variant)
    lo, hi = pl.interior(h, "sink")
    return pl.inside_box(origin[None], lo, hi, tolerance=0.0) & pl.gripper_far(h, data, origin)


def _sink_to_counter_init(key, h, qpos):
    k = jax.random.split(key, 5)
    y = h.layout.sink_y
    variant = _category(k[0])
    xy = pl.sample_xy(k[1], (0.30, 0.40), (y - 0.15, y + 0.15))
    qpos = pl.place_target(qpos, h, variant, xy, fx.SINK_BOTTOM_Z, pl.sample_yaw(k[2]))
    plate = _beside_sink(k[3], h, x_range=(0.14, 0.30))
    qpos = pl.place(qpos, h, "plate", jnp.concatenate([plate, jnp.asarray([TOP + 0.008])]))
    return qpos, variant, no_flags()


def _sink_to_counter_success(h, data, variant, flags):
    corners, origin = _target_state(h, data, variant)
    plate_on_counter = pl.resting_on(
        h, data, pl.receptacle_corners(h, data, "plate"), pl.body_pos(h, data, "plate"), COUNTER_SUPPORTS
    )
    in_plate = pl.in_receptacle(h, data, corners, origin, "plate", 0.7 * PLATE_RADIUS_M)
    return in_plate & plate_on_counter & pl.gripper_far(h, data, origin)


# -- microwave -----------------------------------------------------------------------------------------------
def _microwave_centre(h):
    mw = fx.MICROWAVE
    y_right = h.layout.cooktop_y - mw["width"] / 2 + mw["keypad"]
    y_left = h.layout.cooktop_y + mw["width"] / 2
    return jnp.asarray([fx.WALL_X - mw["depth"] / 2, (y_right + y_left) / 2], jnp.float32)


def _beside_cooktop(key, h):
    """The counter between the cooktop and the single cabinet's counter, left of the cooktop."""
    lo = h.layout.cooktop_y + fx.COOKTOP_HALF_Y + 0.06
    return pl.sample_xy(key, (0.12, 0.32), (lo, lo + 0.12))


def _counter_to_microwave_init(key, h, qpos):
    k = jax.random.split(key, 5)
    variant = _category(k[0])
    qpos = _open_door(qpos, k[1], h.microwave_door)
    qpos = pl.place(qpos, h, "plate", jnp.concatenate([_microwave_centre(h), jnp.asarray([SHELL_FLOOR_Z + 0.008])]))
    qpos = pl.place_target(qpos, h, variant, _beside_cooktop(k[2], h), TOP, pl.sample_yaw(k[3]))
    return qpos, variant, no_flags()


def _counter_to_microwave_success(h, data, variant, flags):
    corners, origin = _target_state(h, data, variant)
    in_plate = pl.in_receptacle(h, data, corners, origin, "plate", 0.7 * PLATE_RADIUS_M)
    plate_in = pl.resting_on(
        h, data, pl.receptacle_corners(h, data, "plate"), pl.body_pos(h, data, "plate"), ("microwave_bottom",)
    )
    return in_plate & plate_in & pl.gripper_far(h, data, origin)


def _microwave_to_counter_init(key, h, qpos):
    k = jax.random.split(key, 5)
    variant = _category(k[0])
    qpos = _open_door(qpos, k[1], h.microwave_door)
    centre = _microwave_centre(h) + pl.sample_xy(k[2], (-0.05, 0.0), (-0.05, 0.05))
    qpos = pl.place_target(qpos, h, variant, centre, SHELL_FLOOR_Z, pl.sample_yaw(k[3]))
    plate = _beside_cooktop(k[4], h)
    return pl.place(qpos, h, "plate", jnp.concatenate([plate, jnp.asarray([TOP + 0.008])])), variant, no_flags()


def _microwave_to_counter_success(h, data, variant, flags):
    corners, origin = _target_state(h, data, variant)
    in_plate = pl.in_receptacle(h, data, corners, origin, "plate", 0.7 * PLATE_RADIUS_M)
    return in_plate & pl.gripper_far(h, data, origin)


# -- stove ---------------------------------------------------------------------------------------------------
def _pan_on_burner(qpos, h, key):
    k_burner, k_side, k_yaw = jax.random.split(key, 3)
    sites = jnp.stack([jnp.asarray(h.site_rest[knob.burner_place]) for knob in h.knobs])
    burner = sites[jax.random.randint(k_burner, (), 0, len(h.knobs))]
    yaw = _side(k_side) * jnp.deg2rad(jax.random.uniform(k_yaw, (), minval=45.0, maxval=67.5))
    pan_z = TOP + 0.015 + 0.005 + 0.002
    return pl.place(qpos, h, "pan", jnp.stack([burner[0], burner[1], pan_z]), yaw), burner


def _counter_to_stove_init(key, h, qpos):
    k = jax.random.split(key, 5)
    variant = _category(k[0])
    qpos, _ = _pan_on_burner(qpos, h, k[1])
    qpos = pl.place_target(qpos, h, variant, _beside_cooktop(k[2], h), TOP, pl.sample_yaw(k[3]))
    return qpos, variant, no_flags()


def _counter_to_stove_success(h, data, variant, flags):
    corners, origin = _target_state(h, data, variant)
    return pl.in_receptacle(h, data, corners, origin, "pan", PAN_THRESHOLD_M) & pl.gripper_far(h, data, origin)


def _stove_to_counter_init(key, h, qpos):
    k = jax.random.split(key, 5)
    variant = _category(k[0])
    qpos, burner = _pan_on_burner(qpos, h, k[1])
    qpos = pl.place_target(qpos, h, variant, burner[:2], PAN_FLOOR_Z, pl.sample_yaw(k[2]))
    plate = _beside_cooktop(k[3], h)
    return pl.place(qpos, h, "plate", jnp.concatenate([plate, jnp.asarray([TOP + 0.008])])), variant, no_flags()


def _stove_to_counter_success(h, data, variant, flags):
    corners, origin = _target_state(h, data, variant)
    return pl.in_receptacle(h, data, corners, origin, "plate", PAN_THRESHOLD_M) & pl.gripper_far(h, data, origin)


# -- experts: the carry (`tasks.carry`) from the object's place to its destination ---------------------------
def _front(fixture: str) -> float:
    """World x a carried object passes through in front of an enclosure's opening."""
    front = fx.UPPER_FRONT_X if fixture == "cabinet" else fx.WALL_X - fx.MICROWAVE["depth"]
    return front - 0.10


def _into(fixture: str, h, variant) -> Enclosure:
    """A counter object put into an enclosure: grasped top-down (a tilted descent pushed objects across the
    counter) and pitched to ENCLOSURE_PITCH on the rise to the enclosure's floor."""
    return Enclosure(front_x=_front(fixture), place_pitch=ENCLOSURE_PITCH,
                     tilted_lowest=tilted_lowest(h, variant, ENCLOSURE_PITCH))  # fmt: skip


def _pnp_counter_to_cabinet(h, data, variant):
    dest = jnp.stack([fx.UPPER_FRONT_X + 0.12, pl.target_pos(h, data, variant)[1]])
    return pick_and_place(h, data, variant, fx.COUNTER_TOP_M, dest, SHELL_FLOOR_Z, retreat=(-0.30, 0.0, 0.0),
                          enclosure=_into("cabinet", h, variant))  # fmt: skip


# The arm stands 0.2 m in front of the counter below the cabinet: lowering the tilted hand to the counter right in
# front of the cabinet (x 0.10-0.15 m) folded the elbow (joint 4) onto its limit about 0.16 m above the counter,
# and every phase down there ran out its budget. The object comes down to this height in front of the cabinet
# and goes on down and forward, to the middle of the counter under the cabinet (clear of the distractor behind).
CABINET_EXIT_Z_M = fx.UPPER_BOTTOM_M - 0.14
CABINET_TO_COUNTER_X_M = 0.30


def _pnp_cabinet_to_counter(h, data, variant):
    dest = jnp.stack([CABINET_TO_COUNTER_X_M, pl.target_pos(h, data, variant)[1]])
    return pick_and_place(h, data, variant, SHELL_FLOOR_Z, dest, fx.COUNTER_TOP_M, pitch=ENCLOSURE_PITCH,
                          enclosure=Enclosure(front_x=_front("cabinet"), exit_z=CABINET_EXIT_Z_M))  # fmt: skip


def _pnp_counter_to_microwave(h, data, variant):
    xy, top = _receptacle(h, data, "plate")
    return pick_and_place(h, data, variant, fx.COUNTER_TOP_M, xy, top, retreat=(-0.30, 0.0, 0.0),
                          enclosure=_into("microwave", h, variant))  # fmt: skip


def _pnp_microwave_to_counter(h, data, variant):
    xy, top = _receptacle(h, data, "plate")
    return pick_and_place(h, data, variant, SHELL_FLOOR_Z, xy, top, pitch=ENCLOSURE_PITCH,
                          enclosure=Enclosure(front_x=_front("microwave")))  # fmt: skip


def _receptacle(h, data, name):
    """(xy, top z of its floor) of the plate or the pan, where it is now."""
    return pl.body_pos(h, data, name)[:2], pl.support_top(h, data, f"{name}_base")


def _pnp_counter_to_sink(h, data, variant):
    lo, hi = pl.interior(h, "sink")
    return pick_and_place(h, data, variant, fx.COUNTER_TOP_M, (lo[:2] + hi[:2]) / 2, lo[2])


def _reach(*receptacles: str):
    """Task.reach: the target object and the named receptacles (plate, pan), where the task's init put them."""

    def reach(h, qpos, variant):
        return jnp.stack([pl.target_qpos_xy(qpos, h, variant), *(pl.qpos_xy(qpos, h, r) for r in receptacles)])

    return reach


def _to_receptacle(name, source_top):
    def expert(h, data, variant):
        xy, top = _receptacle(h, data, name)
        return pick_and_place(h, data, variant, jnp.asarray(source_top, jnp.float32), xy, top)

    return expert


for name, template, anchor, horizon, init, success, expert, reach in (
    ("PnPCounterToCabinet", "pick the {obj} from the counter and place it in the cabinet", "single_cabinet", 500,
     _counter_to_cab_init, _counter_to_cab_success, _pnp_counter_to_cabinet, _reach()),
    ("PnPCabinetToCounter", "pick the {obj} from the cabinet and place it on the counter", "single_cabinet", 500,
     _cab_to_counter_init, _cab_to_counter_success, _pnp_cabinet_to_counter, _reach()),
    ("PnPCounterToSink", "pick the {obj} from the counter and place it in the sink", "sink", 700,
     _counter_to_sink_init, _counter_to_sink_success, _pnp_counter_to_sink, _reach()),
    ("PnPSinkToCounter", "pick the {obj} from the sink and place it on the plate located on the counter", "sink", 500,
     _sink_to_counter_init, _sink_to_counter_success, _to_receptacle("plate", fx.SINK_BOTTOM_Z), _reach("plate")),
    ("PnPCounterToMicrowave", "pick the {obj} from the counter and place it in the microwave", "microwave_cavity", 600,
     _counter_to_microwave_init, _counter_to_microwave_success, _pnp_counter_to_microwave, _reach("plate")),
    ("PnPMicrowaveToCounter", "pick the {obj} from the microwave and place it on plate located on the counter",
     "microwave", 500, _microwave_to_counter_init, _microwave_to_counter_success, _pnp_microwave_to_counter,
     _reach("plate")),
    ("PnPCounterToStove", "pick the {obj} from the counter and place it in the pan", "cooktop", 500,
     _counter_to_stove_init, _counter_to_stove_success, _to_receptacle("pan", fx.COUNTER_TOP_M), _reach("pan")),
    ("PnPStoveToCounter", "pick the {obj} from the pan and place it on the plate", "cooktop", 500,
     _stove_to_counter_init, _stove_to_counter_success, _to_receptacle("plate", PAN_FLOOR_Z), _reach("plate")),
):  # fmt: skip
    register(Task(name=name, category="Pick-and-place", family="kitchen_objects", instructions=_instructions(template),
                  anchors=(anchor,), horizon=horizon, init=init, success=success, expert=expert,
                  reach=reach))  # fmt: skip
