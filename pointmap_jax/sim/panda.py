"""A Franka Emika Panda built from Franka's published kinematics, with primitive geoms (no asset files).

Kinematics: Franka's modified Denavit-Hartenberg parameters (Craig convention; per joint i the child frame is
RotX(alpha) TransX(a) RotZ(q_i) TransZ(d)), joint limits from Franka's datasheet, the hand on the flange
(0.107 m) rotated -45 deg about z, fingers on coupled slide joints (0 .. 0.04 m each), and the TCP site
`ee` 0.1034 m in front of the hand base. Links are capsules (visual and collision), the hand a box, the
fingertips boxes, so the model renders with the project's ray caster and collides cheaply in MJX.
Stiff, near-critically damped joint position servos (kp 30000 N m/rad, kv 550 N m s/rad) with gravity
compensation drive the 7 joints, so a 20 Hz EE-delta controller settles within its 50 ms step (Menagerie's
softer gains lag ~4 mm behind a 2 cm step); a soft position servo drives the coupled finger pair (see
GRIPPER_CTRL_RANGE).

Menagerie's `mjx_panda.xml` (mesh visuals, Menagerie's gains) is the alternative (`menagerie_panda.py`); both
give the kitchen a `RobotMjcf` with the same element names.
"""

import dataclasses
import math

# (a, d, alpha) per joint, metres / radians (Franka "Robot and interface specifications").
DH = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
)
FLANGE_D = 0.107
TCP_OFFSET = 0.1034
JOINT_LIMITS = (
    (-2.8973, 2.8973),
    (-1.7628, 1.7628),
    (-2.8973, 2.8973),
    (-3.0718, -0.0698),
    (-2.8973, 2.8973),
    (-0.0175, 3.7525),
    (-2.8973, 2.8973),
)
HOME_QPOS = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
FINGER_RANGE = (0.0, 0.04)
# The finger servo: "closed" targets 3 cm past the joint's 0 stop, so the squeeze is 300 N/m x (width/2 + 0.03 m),
# 12-21 N for every graspable width (a knob bar as much as a bread loaf); a stiffer servo aimed at 0 squeezed
# up to 80 N and drove the pads centimetres into light objects through the soft finger coupling.
GRIPPER_KP, GRIPPER_KV = 300, 10
GRIPPER_CTRL_RANGE = (-0.03, 0.04)
KP = (30000, 30000, 30000, 30000, 30000, 30000, 30000)
KV = (550, 550, 550, 550, 550, 550, 550)
# The wrist camera on the hand body: behind the fingers, looking along the approach axis.
WRIST_CAMERA = {"pos": (0.05, 0, 0.03), "quat": (0, 0.7071068, 0.7071068, 0), "fovy": 75}
# Capsule from the joint frame towards the next joint: (fromto endpoints in the link frame, radius).
_LINK_GEOMS = (
    ((0, 0, -0.15), (0, 0, 0.05), 0.06),
    ((0, 0, 0), (0, -0.19, 0), 0.06),
    ((0, 0, -0.12), (0.08, 0, 0), 0.055),
    ((0, 0, 0), (-0.08, 0.1, 0), 0.055),
    ((0, 0, -0.25), (0, 0.04, 0.02), 0.05),
    ((0, 0, 0.0), (0.088, 0, 0), 0.045),
    ((0, 0, -0.02), (0, 0, 0.08), 0.04),
)


def mjcf_value(value) -> str:
    """An MJCF attribute value: sequences joined with spaces."""
    return " ".join(map(str, value)) if isinstance(value, tuple | list) else str(value)


def _tag(element: str, close: bool = True, **attrs) -> str:
    """An MJCF element with `mjcf_value` attribute values."""
    parts = [f'{k}="{mjcf_value(v)}"' for k, v in attrs.items()]
    return f"<{element} {' '.join(parts)}{'/' if close else ''}>"


def _quat_rotx(alpha: float) -> tuple[float, ...]:
    return (round(math.cos(alpha / 2), 9), round(math.sin(alpha / 2), 9), 0, 0)


@dataclasses.dataclass(frozen=True)
class RobotMjcf:
    """MJCF fragments of a robot for a scene: `<default>` and `<asset>` children, the body tree (link0 first,
    to nest in the caller's mount body) and the `<actuator>` / `<equality>` sections. Element names follow
    the primitive Panda's (`panda_joint1..7`, `panda_act1..7`, `panda_gripper`, `panda_finger_left/right`,
    `panda_ee`, `panda_wrist`, `panda_left/right_fingertip`)."""

    defaults: str
    assets: str
    body: str
    actuators: str


def primitive_panda_mjcf() -> RobotMjcf:
    """The primitive Panda for the kitchen: no defaults or assets, no collision bits (the kitchen collides
    through explicit fingertip pairs)."""
    return RobotMjcf(
        defaults="",
        assets="",
        body=panda_body_xml(contype=0, conaffinity=0, finger_contype=0, finger_conaffinity=0),
        actuators=panda_actuators_xml(),
    )


def panda_body_xml(
    prefix: str = "panda_",
    rgba: str = "0.92 0.92 0.95 1",
    contype: int = 1,
    conaffinity: int = 1,
    finger_contype: int | None = None,
    finger_conaffinity: int | None = None,
) -> str:
    """The Panda's kinematic tree as MJCF (link0 = the base frame, a child of the caller's body). Angles are
    radians: the enclosing model needs `<compiler angle="radian"/>`. Collision bits apply to the links and
    hand; the fingertips take `finger_*` when given (scenes usually let only the fingertips touch)."""
    collide = {"contype": contype, "conaffinity": conaffinity}
    fingers = {
        "contype": contype if finger_contype is None else finger_contype,
        "conaffinity": conaffinity if finger_conaffinity is None else finger_conaffinity,
    }
    lines = [
        _tag("body", close=False, name=f"{prefix}link0"),
        _tag("geom", type="cylinder", size=(0.07, 0.07), pos=(0, 0, 0.07), rgba=rgba, contype=0, conaffinity=0),
    ]
    for i, ((a, d, alpha), (lo, hi), (p0, p1, radius)) in enumerate(zip(DH, JOINT_LIMITS, _LINK_GEOMS, strict=True)):
        pos = (round(a, 6), round(-d * math.sin(alpha), 6), round(d * math.cos(alpha), 6))
        lines += [
            _tag("body", close=False, name=f"{prefix}link{i + 1}", pos=pos, quat=_quat_rotx(alpha), gravcomp=1),
            _tag("inertial", pos=(0, 0, 0), mass=2.5, diaginertia=(0.02, 0.02, 0.01)),
            _tag("joint", name=f"{prefix}joint{i + 1}", axis=(0, 0, 1), range=(lo, hi), armature=0.1, damping=1),
            _tag("geom", type="capsule", fromto=(*p0, *p1), size=radius, rgba=rgba, **collide),
        ]
    hand_quat = (round(math.cos(math.pi / 8), 9), 0, 0, round(-math.sin(math.pi / 8), 9))  # -45 deg about z
    lines += [
        _tag("body", close=False, name=f"{prefix}hand", pos=(0, 0, FLANGE_D), quat=hand_quat, gravcomp=1),
        _tag("inertial", pos=(0, 0, 0.03), mass=0.7, diaginertia=(0.002, 0.002, 0.002)),
        _tag("geom", type="box", size=(0.03, 0.1, 0.03), pos=(0, 0, 0.03), rgba=rgba, **collide),
        _tag("site", name=f"{prefix}ee", pos=(0, 0, TCP_OFFSET), size=0.005),
        _tag("camera", name=f"{prefix}wrist", **WRIST_CAMERA),
    ]
    for side, sign in (("left", 1), ("right", -1)):
        lines += [
            _tag("body", close=False, name=f"{prefix}{side}_finger", pos=(0, 0, 0.0584), gravcomp=1),
            _tag("inertial", pos=(0, 0, 0.02), mass=0.015, diaginertia=(2e-5, 2e-5, 2e-5)),
            _tag(
                "joint", name=f"{prefix}finger_{side}", type="slide", axis=(0, sign, 0), range=FINGER_RANGE, damping=10
            ),
            _tag(
                "geom",
                name=f"{prefix}{side}_fingertip",
                type="box",
                size=(0.01, 0.006, 0.02),
                pos=(0, sign * 0.006, 0.03),
                rgba="0.2 0.2 0.2 1",
                friction=(1.5, 0.01, 0.001),
                **fingers,
            ),
            "</body>",
        ]
    lines += ["</body>"] * (len(DH) + 2)  # the links, the hand and link0
    return "\n".join(lines)


def panda_actuators_xml(prefix: str = "panda_") -> str:
    """Position actuators on the 7 joints and on the left finger; the right finger follows by an equality."""
    acts = [
        _tag("position", name=f"{prefix}act{i + 1}", joint=f"{prefix}joint{i + 1}", kp=kp, kv=kv, ctrlrange=(lo, hi))
        for i, ((lo, hi), kp, kv) in enumerate(zip(JOINT_LIMITS, KP, KV, strict=True))
    ]
    acts.append(
        _tag(
            "position",
            name=f"{prefix}gripper",
            joint=f"{prefix}finger_left",
            kp=GRIPPER_KP,
            kv=GRIPPER_KV,
            ctrlrange=GRIPPER_CTRL_RANGE,
        )
    )
    # A stiff coupling (0.005 s): with MuJoCo's default 0.02 s the squeezed right finger gave way and the pair
    # pushed a held object sideways.
    coupling = _tag(
        "joint", joint1=f"{prefix}finger_left", joint2=f"{prefix}finger_right", polycoef=(0, 1, 0, 0, 0),
        solref=(0.005, 1),
    )  # fmt: skip
    return "<actuator>\n" + "\n".join(acts) + "\n</actuator>\n<equality>" + coupling + "</equality>"


# Compiler and solver settings of every scene (radians; Menagerie's MJX solver settings; a near clip plane that
# lets MuJoCo's renderer see the gripper's surroundings).
MJX_SCENE_SETTINGS = """<compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" iterations="5" ls_iterations="8">
    <flag eulerdamp="disable"/>
  </option>
  <visual><map znear="0.002"/></visual>"""


def panda_scene_xml(prefix: str = "panda_") -> str:
    """A standalone MJCF: floor, the Panda on the origin, MJX-friendly solver settings."""
    return f"""<mujoco model="panda">
  {MJX_SCENE_SETTINGS}
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.1" rgba="0.6 0.6 0.6 1" contype="0" conaffinity="0"/>
    {panda_body_xml(prefix, contype=0, conaffinity=0)}
  </worldbody>
  {panda_actuators_xml(prefix)}
</mujoco>"""
