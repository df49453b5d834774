"""Kitchen fixtures as primitive MJCF (RoboCasa's dimensions: docs/simulator.md, "RoboCasa facts").

Frame: the kitchen's world frame, z up, floor at z = 0; a straight counter run along y with its front edge at
x = 0 and the wall at x = 0.65; the robot stands at x < 0 facing +x, so +y is the robot's left. Every builder
writes into an `Mjcf` and names its parts `<fixture>_<part>`; joints follow RoboCasa's conventions:

* upper cabinet doors: hinge about z at the front edge of the hinge side; right-hinged doors open with a
  positive angle (0 .. 3.0 rad), left-hinged ones with a negative angle (-3.0 .. 0); damping 2.
* drawer: slide towards the robot (0 = closed, + = open, 0 .. depth), damping 10.
* microwave door: hinged at its left edge, opens with a negative angle (-pi/2 .. 0), damping 2,
  frictionloss 2; start and stop buttons are static boxes on the keypad.
* sink: water lever (hinge about y, 0 .. 0.52 rad, positive lifts the lever's tip), spout yaw (hinge about
  z, +-pi/2, negative = left); both damped 1 (RoboCasa: 10, on heavier parts), the lever balanced on its
  hinge and held by friction.
* cooktop: four burners with place sites and one unlimited knob hinge (about z) per burner; damping 0.05 and
  frictionloss 0.02 (RoboCasa: damping 1), so that a parallel-jaw pinch can turn it.
* coffee machine: static, a start button on the dispenser head, a receptacle site under the dispenser.
Roles: fingertips touch `interactive` parts; objects rest on `support` parts.
"""

import math

from pointmap_jax.sim.mjcf import Mjcf

COUNTER_TOP_M = 0.92
COUNTER_SLAB_M = 0.03
COUNTER_DEPTH_M = 0.65
WALL_X = COUNTER_DEPTH_M
BASE_FRONT_X = 0.05  # base cabinets recessed under the 0.05 m overhang
UPPER_BOTTOM_M = 1.39
UPPER_HEIGHT_M = 0.92
UPPER_DEPTH_M = 0.40
UPPER_FRONT_X = WALL_X - UPPER_DEPTH_M
DOOR_T = 0.02
DRAWER_HEIGHT_M = 0.21
DRAWER_DEPTH_M = 0.60
DRAWER_OPEN_STROKE_M = 0.55 * DRAWER_DEPTH_M  # RoboCasa's openness normalisation
DRAWER_CENTRE_Z = COUNTER_TOP_M - COUNTER_SLAB_M - DRAWER_HEIGHT_M / 2 - 0.005
SINK_HALF_Y = 0.28
SINK_X = (0.12, 0.50)  # basin interior, front to back
SINK_BOTTOM_Z = 0.72
LEVER_ON_RAD = 0.40  # water on iff the lever angle is in (0.40, pi)
KNOBS = ("front_left", "rear_left", "rear_right", "front_right")
KNOB_OFFSETS_Y = {"front_left": 0.27, "rear_left": 0.09, "rear_right": -0.09, "front_right": -0.27}
BURNER_OFFSETS = {
    "front_left": (0.24, 0.18),
    "rear_left": (0.46, 0.18),
    "rear_right": (0.46, -0.18),
    "front_right": (0.24, -0.18),
}
COOKTOP_HALF_Y = 0.39
KNOB_X = 0.09
MICROWAVE = {"width": 0.75, "depth": 0.45, "height": 0.42, "keypad": 0.20}


def counter_run(m: Mjcf, y_min: float, y_max: float, sink_y: float, stack_y: float, stack_w: float) -> None:
    """Counter top slabs around the sink cut-out, base cabinets below (lower under the sink), plinth."""
    z0, z1 = COUNTER_TOP_M - COUNTER_SLAB_M, COUNTER_TOP_M
    s0, s1 = sink_y - SINK_HALF_Y - 0.02, sink_y + SINK_HALF_Y + 0.02
    m.box("counter_right", (0, y_min, z0), (COUNTER_DEPTH_M, s0, z1), "counter", "support")
    m.box("counter_left", (0, s1, z0), (COUNTER_DEPTH_M, y_max, z1), "counter", "support")
    m.box("counter_sink_front", (0, s0, z0), (SINK_X[0] - 0.02, s1, z1), "counter", "support")
    m.box("counter_sink_back", (SINK_X[1] + 0.02, s0, z0), (COUNTER_DEPTH_M, s1, z1), "counter", "support")
    a0, a1 = stack_y - stack_w / 2 - 0.02, stack_y + stack_w / 2 + 0.02
    m.box("base_right", (BASE_FRONT_X, y_min, 0.05), (WALL_X, a0, z0), "cabinet")
    m.box("base_mid", (BASE_FRONT_X, a1, 0.05), (WALL_X, s0, z0), "cabinet")
    m.box("base_sink", (BASE_FRONT_X, s0, 0.05), (WALL_X, s1, SINK_BOTTOM_Z - 0.03), "cabinet")
    m.box("base_sink_front", (BASE_FRONT_X, s0, SINK_BOTTOM_Z - 0.03), (BASE_FRONT_X + 0.02, s1, z0), "cabinet")
    m.box("base_left", (BASE_FRONT_X, s1, 0.05), (WALL_X, y_max, z0), "cabinet")
    m.box("plinth", (BASE_FRONT_X + 0.07, y_min, 0.0), (WALL_X, y_max, 0.05), "floor_trim")


def drawer_stack(m: Mjcf, y: float, width: float) -> None:
    """A base stack whose top drawer (joint `drawer_slide`) is RoboCasa's TOP_DRAWER (centre 0.7-0.9 m)."""
    h, d, w, zc = DRAWER_HEIGHT_M, DRAWER_DEPTH_M, width, DRAWER_CENTRE_Z
    x0 = BASE_FRONT_X
    m.box("stack_lower", (x0, y - w / 2 - 0.02, 0.05), (WALL_X, y + w / 2 + 0.02, zc - h / 2 - 0.01), "cabinet")
    m.box("stack_side_l", (x0, y + w / 2, zc - h / 2 - 0.01), (WALL_X, y + w / 2 + 0.02, zc + h / 2), "cabinet")
    m.box("stack_side_r", (x0, y - w / 2 - 0.02, zc - h / 2 - 0.01), (WALL_X, y - w / 2, zc + h / 2), "cabinet")
    xc = x0 + d / 2
    m.body("drawer", (xc, y, zc)).joint("drawer_slide", "slide", (-1, 0, 0), range_=(0, d), damping=10)
    m.inertial(2.0, (0.05, 0.05, 0.05))
    m.box(
        "drawer_bottom",
        (-d / 2 + 0.01, -w / 2 + 0.01, -h / 2 + 0.005),
        (d / 2 - 0.01, w / 2 - 0.01, -h / 2 + 0.025),
        "cabinet",
        "support",
    )
    m.box(
        "drawer_wall_l", (-d / 2, w / 2 - 0.025, -h / 2 + 0.005), (d / 2 - 0.01, w / 2 - 0.005, h / 2 - 0.03), "cabinet"
    )
    m.box(
        "drawer_wall_r",
        (-d / 2, -w / 2 + 0.005, -h / 2 + 0.005),
        (d / 2 - 0.01, -w / 2 + 0.025, h / 2 - 0.03),
        "cabinet",
    )
    m.box(
        "drawer_back",
        (d / 2 - 0.03, -w / 2 + 0.01, -h / 2 + 0.005),
        (d / 2 - 0.01, w / 2 - 0.01, h / 2 - 0.03),
        "cabinet",
    )
    m.box("drawer_front", (-d / 2 - 0.02, -w / 2, -h / 2), (-d / 2, w / 2, h / 2), "cabinet", "interactive")
    m.box("drawer_handle", (-d / 2 - 0.06, -w / 4, 0.02), (-d / 2 - 0.04, w / 4, 0.04), "handle", "interactive")
    for side, yy in (("l", w / 4 - 0.01), ("r", -w / 4 + 0.01)):
        m.box(
            f"drawer_handle_post_{side}",
            (-d / 2 - 0.04, yy - 0.008, 0.022),
            (-d / 2 - 0.02, yy + 0.008, 0.038),
            "handle",
        )
    m.site("drawer_handle_site", (-d / 2 - 0.05, 0, 0.03))
    m.end()


def _cabinet_shell(m: Mjcf, name: str, y: float, width: float, height: float = UPPER_HEIGHT_M) -> None:
    x0, x1, z0, z1, w, t = UPPER_FRONT_X, WALL_X, UPPER_BOTTOM_M, UPPER_BOTTOM_M + height, width, 0.02
    m.box(f"{name}_bottom", (x0, y - w / 2, z0), (x1, y + w / 2, z0 + t), "cabinet", "support")
    m.box(f"{name}_top", (x0, y - w / 2, z1 - t), (x1, y + w / 2, z1), "cabinet")
    m.box(f"{name}_back", (x1 - t, y - w / 2, z0 + t), (x1, y + w / 2, z1 - t), "cabinet")
    m.box(f"{name}_side_l", (x0, y + w / 2 - t, z0 + t), (x1 - t, y + w / 2, z1 - t), "cabinet")
    m.box(f"{name}_side_r", (x0, y - w / 2, z0 + t), (x1 - t, y - w / 2 + t, z1 - t), "cabinet")
    zs = z0 + height / 2
    m.box(
        f"{name}_shelf",
        (x0 + 0.02, y - w / 2 + t, zs - t / 2),
        (x1 - t, y + w / 2 - t, zs + t / 2),
        "cabinet",
        "support",
    )
    # RoboCasa's interior box (`int_p*` sites): the inside of the shell.
    m.site(f"{name}_interior_lo", (x0, y - w / 2 + t, z0 + t))
    m.site(f"{name}_interior_hi", (x1 - t, y + w / 2 - t, z1 - t))


def _door(
    m: Mjcf,
    name: str,
    hinge_y: float,
    width: float,
    z_centre: float,
    height: float,
    right_hinged: bool,
    hinge_range: float,
    handle_z: float,
    damping: float = 2.0,
    **joint_attrs,
) -> None:
    """A door slab hinged about z at (UPPER_FRONT_X - DOOR_T / 2, hinge_y); its handle near the free edge."""
    sign = 1.0 if right_hinged else -1.0  # free edge at +y of a right-hinged door
    x_hinge = UPPER_FRONT_X - DOOR_T / 2
    m.body(f"{name}", (x_hinge, hinge_y, z_centre))
    rng = (0.0, hinge_range) if right_hinged else (-hinge_range, 0.0)
    m.joint(f"{name}_hinge", "hinge", (0, 0, 1), range_=rng, damping=damping, **joint_attrs)
    m.inertial(1.0, (0.02, 0.02, 0.02), pos=(0, sign * width / 2, 0))
    y_lo, y_hi = sorted((0.003 * sign, sign * (width - 0.003)))
    m.box(f"{name}_panel", (-DOOR_T / 2, y_lo, -height / 2), (DOOR_T / 2, y_hi, height / 2), "cabinet", "interactive")
    hy = sign * (width - 0.05)
    m.box(
        f"{name}_handle",
        (-DOOR_T / 2 - 0.05, hy - 0.008, handle_z - 0.10),
        (-DOOR_T / 2 - 0.034, hy + 0.008, handle_z + 0.10),
        "handle",
        "interactive",
    )
    for end, dz in (("lo", -0.08), ("hi", 0.08)):
        m.box(
            f"{name}_handle_post_{end}",
            (-DOOR_T / 2 - 0.034, hy - 0.006, handle_z + dz - 0.006),
            (-DOOR_T / 2, hy + 0.006, handle_z + dz + 0.006),
            "handle",
        )
    m.site(f"{name}_handle_site", (-DOOR_T / 2 - 0.042, hy, handle_z))
    m.end()


def upper_cabinet(m: Mjcf, name: str, y: float, width: float, doors: int) -> None:
    """An upper cabinet (bottom 1.39 m, 0.92 m high, 0.40 m deep) with one right-hinged door or two doors."""
    _cabinet_shell(m, name, y, width)
    zc, h = UPPER_BOTTOM_M + UPPER_HEIGHT_M / 2, UPPER_HEIGHT_M
    handle_z = -h / 2 + 0.16  # upper-cabinet handles sit low on the door, within reach
    if doors == 1:
        _door(m, f"{name}_door", y - width / 2, width, zc, h, True, 3.0, handle_z)
    elif doors == 2:
        _door(m, f"{name}_door_r", y - width / 2, width / 2, zc, h, True, 3.0, handle_z)
        _door(m, f"{name}_door_l", y + width / 2, width / 2, zc, h, False, 3.0, handle_z)
    else:
        raise ValueError(f"upper cabinet {name!r}: doors must be 1 or 2, got {doors}")


def microwave(m: Mjcf, y: float) -> None:
    """A microwave over the cooktop (bottom at the upper cabinets' 1.39 m): shell, keypad with start/stop buttons
    on the right, and a door hinged at its left edge."""
    w, d, h, kp = MICROWAVE["width"], MICROWAVE["depth"], MICROWAVE["height"], MICROWAVE["keypad"]
    x0, x1, z0, z1, t = WALL_X - d, WALL_X, UPPER_BOTTOM_M, UPPER_BOTTOM_M + h, 0.02
    yr, yl = y - w / 2, y + w / 2
    m.box("microwave_bottom", (x0, yr + kp, z0), (x1, yl, z0 + t), "appliance", "support")
    m.box("microwave_top", (x0, yr, z1 - t), (x1, yl, z1), "appliance")
    m.box("microwave_back", (x1 - t, yr + kp, z0 + t), (x1, yl, z1 - t), "appliance")
    m.box("microwave_side_l", (x0, yl - t, z0 + t), (x1 - t, yl, z1 - t), "appliance")
    m.box("microwave_keypad", (x0, yr, z0), (x1, yr + kp, z1 - t), "appliance_dark")
    for button, zb in (("start", z0 + 0.25), ("stop", z0 + 0.15)):
        m.box(
            f"microwave_{button}_button",
            (x0 - 0.012, yr + 0.06, zb - 0.025),
            (x0, yr + 0.14, zb + 0.025),
            button,
            "interactive",
        )
    m.site("microwave_interior_lo", (x0 + 0.02, yr + kp, z0 + t))
    m.site("microwave_interior_hi", (x1 - t, yl - t, z1 - t))
    door_w = w - kp
    m.body("microwave_door", (x0 - DOOR_T / 2, yl, z0 + h / 2))
    m.joint(
        "microwave_door_hinge", "hinge", (0, 0, 1), range_=(-math.pi / 2, 0.0), damping=2, frictionloss=2, armature=0.01
    )
    m.inertial(1.0, (0.02, 0.02, 0.02), pos=(0, -door_w / 2, 0))
    m.box(
        "microwave_door_panel",
        (-DOOR_T / 2, -door_w + 0.003, -h / 2 + 0.003),
        (DOOR_T / 2, -0.003, h / 2 - 0.003),
        "glass",
        "interactive",
    )
    m.box(
        "microwave_door_handle",
        (-DOOR_T / 2 - 0.045, -door_w + 0.035, -0.12),
        (-DOOR_T / 2 - 0.03, -door_w + 0.05, 0.12),
        "handle",
        "interactive",
    )
    for end, dz in (("lo", -0.10), ("hi", 0.10)):
        m.box(
            f"microwave_door_handle_post_{end}",
            (-DOOR_T / 2 - 0.03, -door_w + 0.037, dz - 0.006),
            (-DOOR_T / 2, -door_w + 0.048, dz + 0.006),
            "handle",
        )
    m.site("microwave_door_handle_site", (-DOOR_T / 2 - 0.037, -door_w + 0.042, 0.0))
    m.end()


def sink(m: Mjcf, y: float) -> None:
    """A basin in the counter cut-out (0.20 m deep) with a faucet at the back: spout yaw and water lever."""
    (xa, xb), hy, t, zb = SINK_X, SINK_HALF_Y, 0.02, SINK_BOTTOM_Z
    top = COUNTER_TOP_M
    m.box("sink_bottom", (xa, y - hy, zb - t), (xb, y + hy, zb), "metal", "support")
    m.box("sink_wall_front", (xa - t, y - hy - t, zb - t), (xa, y + hy + t, top), "metal", "support")
    m.box("sink_wall_back", (xb, y - hy - t, zb - t), (xb + t, y + hy + t, top), "metal", "support")
    m.box("sink_wall_l", (xa, y + hy, zb - t), (xb, y + hy + t, top), "metal", "support")
    m.box("sink_wall_r", (xa, y - hy - t, zb - t), (xb, y - hy, top), "metal", "support")
    m.site("sink_interior_lo", (xa, y - hy, zb))
    m.site("sink_interior_hi", (xb, y + hy, top))
    fx = (xb + COUNTER_DEPTH_M) / 2 + 0.01
    m.geom("sink_faucet_column", "cylinder", (fx, y, top + 0.09), (0.022, 0.09), "metal")
    m.body("sink_spout", (fx, y, top + 0.15)).joint(
        "sink_spout_joint", "hinge", (0, 0, 1), range_=(-math.pi / 2, math.pi / 2), damping=1
    )
    m.inertial(0.1, (1e-4, 1e-4, 1e-4))
    m.geom(
        "sink_spout_arm",
        "capsule",
        (-0.10, 0, 0),
        (0.013, 0.09),
        "metal",
        "interactive",
        quat=(0.7071068, 0, 0.7071068, 0),
    )
    m.geom("sink_spout_nozzle", "capsule", (-0.19, 0, -0.03), (0.011, 0.025), "metal")
    m.site("sink_spout_site", (-0.17, 0, 0))
    m.end()
    m.body("sink_lever", (fx, y, top + 0.21)).joint(
        "sink_lever_joint", "hinge", (0, 1, 0), range_=(0.0, 0.52), damping=1, frictionloss=0.5
    )
    # Balanced on its hinge: MJX's friction loss is a soft constraint, so a gravity torque made the lever creep
    # down (0.02 rad/s) and turn the water off by itself within 10 control steps.
    m.inertial(0.05, (1e-4, 1e-4, 1e-4))
    m.box("sink_lever_arm", (-0.12, -0.009, -0.008), (0.0, 0.009, 0.008), "metal", "interactive")
    m.site("sink_lever_site", (-0.10, 0, 0))
    m.end()


def cooktop(m: Mjcf, y: float) -> None:
    """A cooktop on the counter: plate, four burners with `burner_<loc>_place` sites, four knobs in a row at the
    front (joint `knob_<loc>_joint`, unlimited, about z)."""
    top = COUNTER_TOP_M
    m.box(
        "cooktop_plate",
        (BASE_FRONT_X, y - COOKTOP_HALF_Y, top),
        (0.60, y + COOKTOP_HALF_Y, top + 0.015),
        "appliance_dark",
        "support",
    )
    for loc, (bx, by) in BURNER_OFFSETS.items():
        m.geom(f"burner_{loc}", "cylinder", (bx, y + by, top + 0.017), (0.075, 0.002), "burner")
        m.site(f"burner_{loc}_place", (bx, y + by, top + 0.02))
    for loc in KNOBS:
        m.body(f"knob_{loc}", (KNOB_X, y + KNOB_OFFSETS_Y[loc], top + 0.015))
        m.joint(f"knob_{loc}_joint", "hinge", (0, 0, 1), damping=0.05, frictionloss=0.02)
        m.inertial(0.05, (1e-4, 1e-4, 1e-4))
        m.geom(f"knob_{loc}_base", "cylinder", (0, 0, 0.006), (0.022, 0.006), "metal")
        m.box(f"knob_{loc}_grip", (-0.022, -0.006, 0.012), (0.022, 0.006, 0.036), "metal", "interactive")
        m.site(f"knob_{loc}_site", (0, 0, 0.03))
        m.end()


def coffee_machine(m: Mjcf, y: float) -> None:
    """A static coffee machine at the back of the counter: body, dispenser head with the start button on top,
    drip tray and `coffee_receptacle` site (the mug spot) under the dispenser."""
    top = COUNTER_TOP_M
    m.box("coffee_body", (0.35, y - 0.13, top), (0.62, y + 0.13, top + 0.38), "appliance")
    m.box("coffee_head", (0.20, y - 0.08, top + 0.26), (0.35, y + 0.08, top + 0.38), "appliance")
    m.box("coffee_start_button", (0.23, y - 0.025, top + 0.38), (0.29, y + 0.025, top + 0.392), "start", "interactive")
    m.box("coffee_tray", (0.17, y - 0.09, top), (0.35, y + 0.09, top + 0.01), "appliance_dark", "support")
    m.site("coffee_receptacle", (0.26, y, top + 0.01))
