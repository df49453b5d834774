"""Menagerie's `mjx_panda.xml` as MJCF fragments for the kitchen (`make_env(..., panda="menagerie")`).

The model comes from the `mujoco-menagerie` package (`mujoco_menagerie.get("franka_emika_panda")`), which
reads a local copy when `MENAGERIE_ROOT` points at a folder holding `franka_emika_panda/` and downloads it
otherwise; the project ships none of its files. The fragments keep Menagerie's kinematics, inertias, meshes,
materials, actuator gains and finger coupling, and change only what the kitchen's contract needs:

- names: every body, joint, geom, site, mesh and material gets the `panda_` prefix, and the elements the
  controller and tasks look up are renamed to the primitive Panda's names (`panda_act1..7`, `panda_gripper`,
  `panda_finger_left/right`, the TCP site `panda_ee`, the fingertip pads `panda_left/right_fingertip`);
- collisions: every robot geom gets contype = conaffinity = 0, since the kitchen collides only through its
  explicit fingertip pairs (the pads are Menagerie's `fingertip_pad_collision_4` boxes);
- gravity compensation on every link (`gravcomp="1"`), as the real arm's controller compensates gravity:
  Menagerie's kp 1000 servos sag ~2 cm under the arm's weight, which a delta-EE controller cannot track;
- a wrist camera on the hand at the primitive Panda's pose, and no light of its own (the kitchen lights it);
- mesh files by absolute path, so the kitchen's MJCF compiles from a string.

The gripper actuator is Menagerie's: ctrl 0 .. 0.04 m per finger, 350 N/m, so it squeezes a grasped object
far more gently than the primitive Panda's servo (`panda.GRIPPER_KP`); the scripted experts are tuned on the
primitive Panda.
"""

import pathlib
import xml.etree.ElementTree as ET

from pointmap_jax.sim import panda

# Menagerie name (after the prefix) -> the kitchen contract's name (after the prefix).
_RENAMES = {
    "joint": {"finger_joint1": "finger_left", "finger_joint2": "finger_right"},
    "site": {"gripper": "ee"},
    "geom": {"left_finger_pad": "left_fingertip", "right_finger_pad": "right_fingertip"},
    "actuator": {**{f"actuator{i}": f"act{i}" for i in range(1, 8)}, "actuator8": "gripper"},
}
_NAMED = ("body", "joint", "geom", "site", "camera")


def menagerie_xml_path() -> pathlib.Path:
    """Path of Menagerie's `mjx_panda.xml` through the `mujoco-menagerie` package, with a clear error when it
    is neither under MENAGERIE_ROOT nor downloadable."""
    import mujoco_menagerie

    try:
        return pathlib.Path(mujoco_menagerie.get("franka_emika_panda").xml("mjx_panda"))
    except mujoco_menagerie.MenagerieError as err:
        raise RuntimeError(
            "panda='menagerie' needs Menagerie's franka_emika_panda model, which could not be found or "
            f"downloaded ({err}). Set MENAGERIE_ROOT to a folder containing franka_emika_panda/ "
            "(e.g. a clone of github.com/google-deepmind/mujoco_menagerie), or use panda='primitive'."
        ) from err


def _rename(kind: str, name: str, prefix: str) -> str:
    return prefix + _RENAMES.get(kind, {}).get(name, name)


def menagerie_panda_mjcf(path: pathlib.Path | None = None, prefix: str = "panda_") -> panda.RobotMjcf:
    """The fragments of Menagerie's MJX Panda (see the module docstring) from `path` (default: through the
    `mujoco-menagerie` package)."""
    path = pathlib.Path(path or menagerie_xml_path())
    root = ET.parse(path).getroot()
    compiler = root.find("compiler")
    if compiler is None or compiler.get("angle") != "radian":
        raise ValueError(f"{path}: expected <compiler angle='radian'> (the kitchen's MJCF is in radians).")
    mesh_dir = path.parent / compiler.get("meshdir", "")

    assets = root.find("asset")
    for element in assets:
        if element.tag == "mesh":
            file = element.get("file")
            element.set("name", prefix + element.get("name", pathlib.Path(file).stem))
            element.set("file", str((mesh_dir / file).resolve()))
        else:
            element.set("name", prefix + element.get("name"))

    (base,) = root.find("worldbody").findall("body")
    for element in base.iter():
        if element.tag == "body":
            element.set("gravcomp", "1")
        if element.tag in _NAMED and element.get("name"):
            element.set("name", _rename(element.tag, element.get("name"), prefix))
        if element.tag == "geom":
            if element.get("mesh"):
                element.set("mesh", prefix + element.get("mesh"))
            if element.get("material"):
                element.set("material", prefix + element.get("material"))
            element.set("contype", "0")
            element.set("conaffinity", "0")
    hand = next(b for b in base.iter("body") if b.get("name") == f"{prefix}hand")
    camera = {k: panda.mjcf_value(v) for k, v in panda.WRIST_CAMERA.items()}
    ET.SubElement(hand, "camera", name=f"{prefix}wrist", **camera)

    actuators = root.find("actuator")
    for act in actuators:
        act.set("name", _rename("actuator", act.get("name"), prefix))
        act.set("joint", _rename("joint", act.get("joint"), prefix))
    equality = root.find("equality")
    for eq in equality:
        for ref in ("joint1", "joint2"):
            eq.set(ref, _rename("joint", eq.get(ref), prefix))

    text = lambda elements: "\n".join(ET.tostring(e, encoding="unicode") for e in elements)
    return panda.RobotMjcf(
        defaults=text(root.find("default")),
        assets=text(assets),
        body=ET.tostring(base, encoding="unicode"),
        actuators=ET.tostring(actuators, encoding="unicode") + ET.tostring(equality, encoding="unicode"),
    )
