"""The procedural kitchen: one straight counter run holding every fixture the 24 atomic tasks need, compiled
once, with the robot placed per episode in front of the task's target fixture (RoboCasa's
`compute_robot_base_placement_pose`) and a colour palette drawn per episode.

Layout along the run (y, metres; +y is the robot's left): a base stack with the top drawer, the sink, the
cooktop with the microwave above it, a single-door upper cabinet, and a double-door upper cabinet above the
coffee machine. Robot placement (`ANCHORS`): the arm mount 0.70 m above the floor, 0.20 m in front of the
counter's front edge and aligned with the fixture; for the drawer tasks beside the drawer (lateral offset
drawer width / 2 + 0.30 m, the drawer on the robot's right) and 0.30 m out. The mount's world position is the
per-episode model field `body_pos[robot_mount]` (an `mjx.Model` field batched through the env state), so one
compiled model serves every task and placement.

Contact budget (MJX tests every listed pair on every substep; there is no broadphase): the fixtures kitchen
lists 38 pairs (2 fingertips x 19 interactive parts: drawer front and handle, 4 door panels and their handles
(3 cabinet doors, the microwave's), 3 buttons, 4 knob grips, lever, spout); the objects kitchen adds the
free objects for 155 (target proxies x every support and receptacle, shells x the supports their tasks use,
fingertips x object geoms). Robot links and fixture bodies never collide with each other. MJX builds and solves
a constraint row for every contact of every pair (4 per box pair) on every substep, touching or not, so each
kitchen keeps only its most penetrating contacts (`MAX_CONTACT_POINTS`).

Palettes stand in for RoboCasa's styles: each gives every surface class (counter, cabinet, wall, floor, ...)
a colour; the last two are held out (`UNSEEN_PALETTES`) for unseen-style evaluation.
"""

import dataclasses
import math

import numpy as np

from pointmap_jax.sim import fixtures as fx
from pointmap_jax.sim import objects as obj
from pointmap_jax.sim import panda
from pointmap_jax.sim.cameras import MOUNT_HEIGHT_M
from pointmap_jax.sim.mjcf import Mjcf, contact_pairs

COUNTER_TOP_M = fx.COUNTER_TOP_M
STAND_OFF_M = 0.20
DRAWER_STAND_OFF_M = 0.30
DRAWER_SIDE_GAP_M = 0.30
# The farthest a double-door cabinet's hinge may be from the arm mount along the counter for the expert to close
# that door from its outer side (measured in varied kitchens: closed up to 0.568 m, missed at 0.573 m with the hand
# 3 cm short of the door's outer side, never closed at 0.59-0.63 m; hinge height 1.39 m).
ARM_DOOR_REACH_M = 0.55
# The farthest (horizontally, m) an object or receptacle on the counter may be from the arm mount for the expert's
# top-down grasp and placement: objects 0.78-0.85 m away failed about half the time (the hand stopped up to 10 cm
# short), every one nearer succeeded. The spawn deviation keeps a task's `Task.reach` points within it
# (`KitchenEnv.reset`); RoboCasa's mobile base would drive closer, this arm stands still.
ARM_COUNTER_REACH_M = 0.78
FINGERS = ("panda_left_fingertip", "panda_right_fingertip")
# MJX's `max_contact_points` per kitchen (fixtures only / with objects): each condim group of contacts keeps its N
# most penetrating. A contact that does not penetrate (distance >= its margin, 0 here) gets an all-zero constraint
# row, so while fewer than N penetrate the physics is that of keeping them all (up to summation order). Along the
# experts' rollouts (eval seeds, 2 episodes per task) at most 8 (fixtures) and 38 (objects, condim 3: the objects
# at rest and the pads on a button) penetrated at once; `KitchenEnv.contact_headroom` tells how near a state is.
MAX_CONTACT_POINTS = {False: 32, True: 64}

# Per palette, the hex colour of each surface class, in _PALETTE_CLASSES order.
_PALETTE_CLASSES = ("counter", "cabinet", "wall", "floor", "appliance", "appliance_dark", "metal", "handle")
_PALETTES_HEX = (
    ("d1ccc2", "8c6647", "e6e6e0", "736b66", "d9d9db", "333338", "b2b5ba", "bfbfc7"),
    ("404045", "edede6", "ccd6db", "998061", "bfc2c7", "1f1f24", "ccccd1", "4c4c52"),
    ("f2f0eb", "335273", "f5eddb", "594c47", "e6e6e6", "404040", "a6a8ad", "d9b259"),
    ("8c7359", "597354", "ebe0cc", "b2ada3", "333338", "1a1a1a", "b8b8bd", "333333"),
    ("e0dbd6", "c7332e", "d9d9d9", "4c4c52", "cccccc", "26262b", "bfbfc4", "e6e6eb"),
    ("66615c", "9e8c73", "b2bfb2", "8c5940", "999ea6", "333840", "adadb2", "8c8c94"),
    ("f5f5f5", "1a1a1f", "66738c", "d9d1bf", "f2f2f2", "4c4c4c", "99999e", "f2cc33"),
    ("4c3326", "d9bf8c", "994c40", "33404c", "73737a", "0d0d0d", "d9d9de", "265999"),
)
PALETTES = tuple(tuple(tuple(int(h[i : i + 2], 16) / 255 for i in (0, 2, 4)) for h in p) for p in _PALETTES_HEX)
SEEN_PALETTES = tuple(range(len(PALETTES) - 2))
UNSEEN_PALETTES = (len(PALETTES) - 2, len(PALETTES) - 1)
# Surface classes that keep one colour in every palette.
FIXED_COLOURS = {
    "floor_trim": (0.15, 0.15, 0.15), "glass": (0.12, 0.12, 0.14), "burner": (0.05, 0.05, 0.05),
    "start": (0.15, 0.70, 0.25), "stop": (0.80, 0.15, 0.12), "ceramic": (0.95, 0.95, 0.93),
    "ceramic_accent": (0.25, 0.45, 0.70), "metal_dark": (0.22, 0.22, 0.24), "distractor": (0.55, 0.35, 0.65),
    "food_box": (0.9, 0.8, 0.5), "food_round": (0.8, 0.2, 0.1), "food_long": (0.9, 0.8, 0.3),
}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class KitchenLayout:
    """Fixture positions along the run (y of each fixture's centre, metres) and the run's extent."""

    y_min: float = -2.45
    y_max: float = 2.8  # the far end (y > 2.05) parks objects an episode does not use
    drawer_y: float = -2.10
    drawer_width: float = 0.5
    sink_y: float = -1.35
    cooktop_y: float = -0.35
    single_cabinet_y: float = 0.45
    single_cabinet_width: float = 0.5
    double_cabinet_y: float = 1.35
    double_cabinet_width: float = 1.0
    coffee_y: float = 1.35

    def anchor(self, fixture: str) -> tuple[float, float]:
        """World (x, y) of the arm mount for a task whose target is `fixture`. "microwave" (its door and keypad)
        faces the cooktop's centre; "microwave_cavity" (something carried into it) faces the cavity, which the
        keypad moves 0.10 m towards the counter beside the cooktop: from the cooktop's centre, an object on that
        counter lay 0.78-0.85 m from the mount with RoboCasa365's spawn deviation away from it, beyond what the
        fixed-base arm grasps top-down (half of those episodes failed; every one nearer succeeded)."""
        ys = {
            "sink": self.sink_y, "cooktop": self.cooktop_y, "microwave": self.cooktop_y,
            "microwave_cavity": self.cooktop_y + fx.MICROWAVE["keypad"] / 2,
            "single_cabinet": self.single_cabinet_y, "double_cabinet": self.double_cabinet_y, "coffee": self.coffee_y,
        }  # fmt: skip
        if fixture == "drawer":
            return (-DRAWER_STAND_OFF_M, self.drawer_y + self.drawer_width / 2 + DRAWER_SIDE_GAP_M)
        if fixture not in ys:
            raise ValueError(f"unknown anchor fixture {fixture!r}; known: drawer, {', '.join(ys)}")
        return (-STAND_OFF_M, ys[fixture])

    def along_reach(self, fixture: str) -> float:
        """How far (m) the arm mount may stand off its anchor along the counter with the task at `fixture` still
        within the fixed-base arm's reach; inf where the spawn deviation never puts it out of reach. Only the
        double-door cabinet is bounded: both doors are closed from their outer sides, and with a door's hinge more
        than ARM_DOOR_REACH_M from the mount, the hand cannot reach round the open door at its height (RoboCasa's
        mobile base could drive over; this arm stands still)."""
        if fixture == "double_cabinet":
            return max(0.0, ARM_DOOR_REACH_M - self.double_cabinet_width / 2)
        return math.inf


@dataclasses.dataclass(frozen=True, eq=False)
class KitchenSpec:
    """The kitchen's MJCF and what the env needs to know about it by name."""

    xml: str
    surface: dict[str, str]  # geom name -> surface class
    roles: dict[str, list[str]]
    layout: KitchenLayout


PANDAS = ("primitive", "menagerie")


def build_kitchen(
    layout: KitchenLayout | None = None, *, objects: bool = False, panda_model: str = "primitive"
) -> KitchenSpec:
    """The whole kitchen with the Panda on `robot_mount` (placed at the first anchor; episodes move it); with
    `objects`, also the free objects of the pick-and-place and mug tasks and their contact pairs.
    `panda_model`: "primitive" (Franka's kinematics with primitive geoms, no assets) or "menagerie"
    (Menagerie's `mjx_panda.xml` with its meshes; `menagerie_panda.py`)."""
    if panda_model not in PANDAS:
        raise ValueError(f"panda must be one of {PANDAS}, got {panda_model!r}.")
    if panda_model == "menagerie":
        from pointmap_jax.sim.menagerie_panda import menagerie_panda_mjcf

        robot = menagerie_panda_mjcf()
    else:
        robot = panda.primitive_panda_mjcf()
    layout = layout or KitchenLayout()
    m = Mjcf()
    m.raw('<light pos="0 0 3" dir="0 0 -1" directional="true"/>')
    m.geom("floor", "plane", (0, 0, 0), (0, 0, 0.1), "floor")
    m.box("back_wall", (fx.WALL_X, layout.y_min - 0.1, 0.0), (fx.WALL_X + 0.10, layout.y_max + 0.1, 2.6), "wall")
    fx.counter_run(m, layout.y_min, layout.y_max, layout.sink_y, layout.drawer_y, layout.drawer_width)
    fx.drawer_stack(m, layout.drawer_y, layout.drawer_width)
    fx.sink(m, layout.sink_y)
    fx.cooktop(m, layout.cooktop_y)
    fx.microwave(m, layout.cooktop_y)
    fx.upper_cabinet(m, "single_cabinet", layout.single_cabinet_y, layout.single_cabinet_width, doors=1)
    fx.upper_cabinet(m, "double_cabinet", layout.double_cabinet_y, layout.double_cabinet_width, doors=2)
    fx.coffee_machine(m, layout.coffee_y)
    x, y = layout.anchor("drawer")
    m.body("robot_mount", (x, y, MOUNT_HEIGHT_M))
    m.box("pedestal", (-0.15, -0.15, -MOUNT_HEIGHT_M), (0.15, 0.15, 0.0), "appliance_dark")
    m.raw(robot.body)
    m.end()
    pairs = [(f, g, 1.5) for f in FINGERS for g in m.roles["interactive"]]
    grasp, rolling = [], []
    if objects:
        bottoms = obj.add_objects(m)
        receptacles = m.roles["receptacle"]
        for name, geoms in bottoms.items():
            # + the floor: an object knocked off (or squeezed through) its support must land, not fall forever
            supports = (*obj.SUPPORTS.get(name, tuple(m.roles["support"])), "floor")
            pairs += [(g, s, 1.0) for g in geoms for s in supports]
            if name.startswith("obj_"):
                pairs += [(g, r, 1.0) for g in geoms for r in receptacles]
            if name == "obj_sphere":
                rolling = [(g, s) for g in geoms for s in (*supports, *receptacles)]
        grasp = [(f, g) for f in FINGERS for g in m.roles["object"]]
        pairs += [(f, g, 1.5) for f, g in grasp]
    xml = f"""<mujoco model="kitchen">
  {panda.MJX_SCENE_SETTINGS}
  <default>{robot.defaults}</default>
  <asset>{robot.assets}</asset>
  <worldbody>
{m.xml()}
  </worldbody>
  {contact_pairs(pairs, frozenset(grasp), frozenset(rolling))}
  {robot.actuators}
  <custom><numeric name="max_contact_points" data="{MAX_CONTACT_POINTS[objects]}"/></custom>
</mujoco>"""
    return KitchenSpec(xml=xml, surface=dict(m.surface), roles={k: list(v) for k, v in m.roles.items()}, layout=layout)


def palette_rgba(model, spec: KitchenSpec) -> np.ndarray:
    """[n_palettes, ngeom, 4] float32 geom colours per palette (geoms the kitchen did not colour keep the
    colour in the MJCF: the robot)."""
    out = np.empty((len(PALETTES), model.ngeom, 4), np.float32)
    classes = {c: i for i, c in enumerate(_PALETTE_CLASSES)}
    for p, colours in enumerate(PALETTES):
        out[p] = model.geom_rgba
        for name, surface in spec.surface.items():
            rgb = colours[classes[surface]] if surface in classes else FIXED_COLOURS[surface]
            out[p, model.geom(name).id] = (*rgb, 1.0)
    return out
