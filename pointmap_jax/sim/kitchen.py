"""Procedural kitchen MJCF (RoboCasa dimensions). The first family: a counter run with a base-cabinet stack
whose top drawer the robot stands beside, as RoboCasa places it for the drawer tasks.

World frame: z up, floor at z = 0, the robot faces +x. The arm mount (the Panda's link0, the robot base
frame) sits 0.70 m above the floor (RoboCasa's mount height at torso 0). Counter: top surface 0.92 m, 0.03 m
slab, depth 0.65 m, front edge 0.30 m ahead of the mount. Base stack: 0.60 m deep, 0.05 m recessed; its top
drawer is 0.21 m high, 0.60 m deep, 0.5 m wide, centred 0.785 m above the floor (RoboCasa's TOP_DRAWER band
0.7-0.9 m), laterally offset by (width / 2 + 0.30) m from the robot, sliding out towards the robot on joint
`drawer_slide` (0 = closed, + = open; openness = displacement / (0.55 x depth), RoboCasa's normalisation).
Contacts are explicit: only the fingertips touch the drawer handle and front (contype/conaffinity bits).
"""

import dataclasses

from pointmap_jax.sim import panda
from pointmap_jax.sim.cameras import MOUNT_HEIGHT_M

COUNTER_TOP_M = 0.92
COUNTER_DEPTH_M = 0.65
COUNTER_FRONT_X = 0.30
DRAWER_HEIGHT_M = 0.21
DRAWER_DEPTH_M = 0.60
DRAWER_OPEN_STROKE_M = 0.55 * DRAWER_DEPTH_M  # openness 1.0


@dataclasses.dataclass(frozen=True)
class DrawerKitchen:
    drawer_width: float = 0.5
    side: float = -1.0  # -1: the drawer is on the robot's right, +1: left
    counter_rgba: str = "0.82 0.80 0.76 1"
    cabinet_rgba: str = "0.55 0.40 0.28 1"

    @property
    def drawer_y(self) -> float:
        return self.side * (self.drawer_width / 2 + 0.30)

    @property
    def side_name(self) -> str:
        return "right" if self.side < 0 else "left"


def _box(name: str, pos, size, rgba: str, collide: bool = False) -> str:
    bits = 'contype="2" conaffinity="1"' if collide else 'contype="0" conaffinity="0"'
    p, s = " ".join(f"{x:.4f}" for x in pos), " ".join(f"{x:.4f}" for x in size)
    return f'<geom name="{name}" type="box" pos="{p}" size="{s}" rgba="{rgba}" {bits}/>'


def drawer_kitchen_xml(layout: DrawerKitchen | None = None) -> str:
    """The compiled-once MJCF of the drawer kitchen family, with the Panda."""
    layout = layout or DrawerKitchen()
    top_z = COUNTER_TOP_M - 0.015
    back_x = COUNTER_FRONT_X + COUNTER_DEPTH_M
    stack_front = COUNTER_FRONT_X + 0.05
    w, h, d = layout.drawer_width, DRAWER_HEIGHT_M, DRAWER_DEPTH_M
    y, zc = layout.drawer_y, COUNTER_TOP_M - 0.03 - h / 2 - 0.005
    xc = stack_front + d / 2
    cab = layout.cabinet_rgba
    fixtures = [
        _box("counter_top", (COUNTER_FRONT_X + COUNTER_DEPTH_M / 2, y, top_z), (COUNTER_DEPTH_M / 2, 1.2, 0.015),
             layout.counter_rgba),
        _box("stack_lower", (xc, y, (zc - h / 2) / 2), (d / 2, w / 2 + 0.02, (zc - h / 2) / 2), cab),
        _box("stack_left", (xc, y + w / 2 + 0.01, zc), (d / 2, 0.01, h / 2), cab),
        _box("stack_right", (xc, y - w / 2 - 0.01, zc), (d / 2, 0.01, h / 2), cab),
        _box("cabinets_beside", (xc, y - layout.side * (w / 2 + 0.6), COUNTER_TOP_M / 2 - 0.015),
             (d / 2, 0.58, COUNTER_TOP_M / 2 - 0.015), cab),
        _box("back_wall", (back_x + 0.05, y, 1.3), (0.05, 1.6, 1.3), "0.9 0.9 0.88 1"),
        _box("pedestal", (0.0, 0.0, MOUNT_HEIGHT_M / 2), (0.15, 0.15, MOUNT_HEIGHT_M / 2), "0.3 0.3 0.32 1"),
    ]  # fmt: skip
    drawer = [
        f'<body name="drawer" pos="{xc:.4f} {y:.4f} {zc:.4f}">',
        f'<joint name="drawer_slide" type="slide" axis="-1 0 0" range="0 {d:.3f}" damping="10"/>',
        '<inertial pos="0 0 0" mass="2" diaginertia="0.05 0.05 0.05"/>',
        _box("drawer_bottom", (0, 0, -h / 2 + 0.01), (d / 2 - 0.01, w / 2 - 0.01, 0.01), cab),
        _box("drawer_side_l", (0, w / 2 - 0.015, 0), (d / 2 - 0.01, 0.01, h / 2 - 0.02), cab),
        _box("drawer_side_r", (0, -w / 2 + 0.015, 0), (d / 2 - 0.01, 0.01, h / 2 - 0.02), cab),
        _box("drawer_back", (d / 2 - 0.02, 0, 0), (0.01, w / 2 - 0.01, h / 2 - 0.02), cab),
        _box("drawer_front", (-d / 2, 0, 0), (0.01, w / 2, h / 2), cab, collide=True),
        _box("drawer_handle", (-d / 2 - 0.04, 0, 0.03), (0.01, w / 4, 0.01), "0.75 0.75 0.78 1", collide=True),
        _box("drawer_handle_l", (-d / 2 - 0.025, w / 4 - 0.01, 0.03), (0.015, 0.008, 0.008), "0.75 0.75 0.78 1"),
        _box("drawer_handle_r", (-d / 2 - 0.025, -w / 4 + 0.01, 0.03), (0.015, 0.008, 0.008), "0.75 0.75 0.78 1"),
        f'<site name="drawer_handle_site" pos="{-d / 2 - 0.04:.4f} 0 0.03" size="0.01"/>',
        "</body>",
    ]
    # Fingertips collide (contype 1) only with geoms that have conaffinity 1 and contype 2: the drawer front
    # and handle; everything else is visual.
    robot = panda.panda_body_xml(contype=0, conaffinity=0, finger_contype=1, finger_conaffinity=2)
    return f"""<mujoco model="drawer_kitchen">
  {panda.MJX_SCENE_SETTINGS}
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.1" rgba="0.45 0.42 0.40 1" contype="0" conaffinity="0"/>
    {chr(10).join(fixtures)}
    {chr(10).join(drawer)}
    <body name="robot_mount" pos="0 0 {MOUNT_HEIGHT_M}">
      {robot}
    </body>
  </worldbody>
  {panda.panda_actuators_xml()}
</mujoco>"""
