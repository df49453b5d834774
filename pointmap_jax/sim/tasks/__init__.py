"""Task registry: `TASKS[name]` -> Task (RoboCasa's instruction templates, initial-state sampler, success check,
horizon, where the robot stands, and its scripted expert).

One file per RoboCasa task file (kitchen_doors, kitchen_drawer, kitchen_microwave, kitchen_sink, kitchen_stove,
kitchen_coffee, ...); each registers its tasks here on import, each task with its expert beside it. `h` is the
kitchen's `sim.handles.Handles`. A task's `init(key, h, qpos)` returns (qpos with the task's fixture state,
variant, fixture flags): the variant indexes the task's instructions and anchors (which drawer side, which
knob, spout direction, cabinet or microwave door); `reach(h, qpos, variant)`, for the pick-and-place tasks, the
xy of what the arm must reach from that state. `success(h, data, variant, flags)` is RoboCasa's check;
`flags` carries the latched fixture states (`FLAGS`) that RoboCasa keeps as Python attributes, updated once per
control step by `update_flags`. `expert(h, data, variant)` returns the waypoints (`tasks.waypoints`) that the
expert follows from this state (`sim.experts.expert_action`).
"""

import dataclasses
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp

from pointmap_jax.sim.handles import Handles

FLAGS = ("microwave_on", "coffee_on")
NUM_FLAGS = len(FLAGS)
BUTTON_FAR_M = 0.15  # RoboCasa: the gripper must leave a pressed button by this much
OBJECT_FAR_M = 0.25
TOUCH_MARGIN_M = 0.003

InitFn = Callable[[jax.Array, Handles, jax.Array], tuple[jax.Array, jax.Array, jax.Array]]
SuccessFn = Callable[[Handles, object, jax.Array, jax.Array], jax.Array]
ExpertFn = Callable[[Handles, object, jax.Array], "Waypoints"]  # noqa: F821  (tasks.waypoints.Waypoints)
ReachFn = Callable[[Handles, jax.Array, jax.Array], jax.Array]


@dataclasses.dataclass(frozen=True)
class Task:
    name: str
    category: str  # the paper's table category
    family: str  # kitchen family: tasks of one family share a compiled model (a batch may mix them)
    instructions: tuple[str, ...]  # one per variant
    anchors: tuple[str, ...]  # the fixture the robot stands at, one per variant (or one for all)
    horizon: int  # control steps (20 Hz), RoboCasa's evaluation horizon
    init: InitFn
    success: SuccessFn
    expert: ExpertFn
    # (h, initial qpos, variant) -> world xy [k, 2] of what the arm must reach on the counter (the object it
    # grasps, the receptacle it places on): the spawn deviation keeps them within ARM_COUNTER_REACH_M of the
    # mount. None: nothing beyond the anchor's fixture.
    reach: ReachFn | None = None

    def anchor(self, variant: int) -> str:
        return self.anchors[variant if len(self.anchors) > 1 else 0]


TASKS: dict[str, Task] = {}


def register(task: Task) -> Task:
    if task.name in TASKS:
        raise ValueError(f"task {task.name!r} registered twice")
    if len(task.anchors) not in (1, len(task.instructions)):
        raise ValueError(f"task {task.name!r}: give one anchor or one per instruction variant")
    TASKS[task.name] = task
    return task


def no_flags() -> jax.Array:
    return jnp.zeros(NUM_FLAGS, bool)


def flags_with(**values: bool | jax.Array) -> jax.Array:
    flags = no_flags()
    for name, value in values.items():
        flags = flags.at[FLAGS.index(name)].set(value)
    return flags


def hinge_openness(data, qpos_index: int, sign: float) -> jax.Array:
    """RoboCasa's door openness: the sign-corrected hinge angle / (pi / 2)."""
    return sign * data.qpos[qpos_index] / (math.pi / 2)


def wrapped_angle(data, qpos_index: int) -> jax.Array:
    """A joint angle mod 2 pi, in [0, 2 pi)."""
    return jnp.mod(data.qpos[qpos_index], 2 * math.pi)


def boxes_overlap(pos_a, rot_a, half_a, pos_b, rot_b, half_b) -> jax.Array:
    """Whether two oriented boxes (centre [3], rotation [3, 3] with the box axes as columns, half-sizes [3])
    intersect: the separating-axis test over the 3 + 3 face normals and the 9 edge cross products."""
    axes = [rot_a[:, i] for i in range(3)] + [rot_b[:, i] for i in range(3)]
    axes += [jnp.cross(rot_a[:, i], rot_b[:, j]) for i in range(3) for j in range(3)]
    axes = jnp.stack(axes)  # [15, 3]
    norms = jnp.linalg.norm(axes, axis=-1)
    # parallel edges give a zero cross product: such an axis never separates
    unit = axes / jnp.maximum(norms, 1e-9)[:, None]
    radius_a = jnp.abs(unit @ rot_a) @ half_a
    radius_b = jnp.abs(unit @ rot_b) @ half_b
    separated = (jnp.abs(unit @ (pos_b - pos_a)) > radius_a + radius_b) & (norms > 1e-6)
    return ~jnp.any(separated)


def touching(h: Handles, data, geom: int) -> jax.Array:
    """Whether a fingertip touches box geom `geom`: a fingertip box intersects the geom's box grown by a 3 mm
    margin (RoboCasa counts a MuJoCo contact between any gripper geom and the button)."""
    half = jnp.asarray(h.geom_size[geom], jnp.float32) + TOUCH_MARGIN_M
    rot = data.geom_xmat[geom].reshape(3, 3)
    hits = [
        boxes_overlap(data.geom_xpos[geom], rot, half, data.geom_xpos[f], data.geom_xmat[f].reshape(3, 3),
                      jnp.asarray(h.geom_size[f], jnp.float32))
        for f in h.fingertips
    ]  # fmt: skip
    return jnp.any(jnp.stack(hits))


def gripper_distance(h: Handles, data, geom: int) -> jax.Array:
    """Distance (m) from the EE site to a geom's centre."""
    return jnp.linalg.norm(data.site_xpos[h.ee_site] - data.geom_xpos[geom])


def update_flags(h: Handles, data, flags: jax.Array) -> jax.Array:
    """Once per control step, after the action (RoboCasa's `update_state`): the microwave runs while its door is
    closed, toggled by its start / stop buttons (door open => off); the coffee machine latches on at the first
    touch of its start button."""
    on = flags[FLAGS.index("microwave_on")]
    door_open = hinge_openness(data, h.microwave_door.qpos, h.microwave_door.sign) > 0.005
    pressed_stop = touching(h, data, h.buttons.microwave_stop)
    pressed_start = touching(h, data, h.buttons.microwave_start)
    on = jnp.where(door_open, False, jnp.where(on, ~pressed_stop, pressed_start))
    coffee_on = flags[FLAGS.index("coffee_on")] | touching(h, data, h.buttons.coffee_start)
    return flags.at[FLAGS.index("microwave_on")].set(on).at[FLAGS.index("coffee_on")].set(coffee_on)


from pointmap_jax.sim.tasks import coffee, doors, drawers, microwave, pnp, sink, stove  # noqa: E402,F401  (registers)
