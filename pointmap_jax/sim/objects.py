"""Free objects of the pick-and-place and mug tasks: per-category primitive proxies, a plate, a pan and a mug
built as shells so "in receptacle" checks have a floor and walls, and a distractor.

Target objects come from `CATEGORIES` (RoboCasa food categories, all graspable; each names its proxy
primitive, its half-sizes in metres and its colour). The model holds one proxy body per primitive kind; an
episode activates its category's proxy at the category's size (model field `geom_size`) and colour, and
leaves the other proxies and unused receptacles parked on the far end of the counter, out of reach. Instance
split "A" (training) uses the nominal sizes, "B" (evaluation) sizes scaled by 1.08: held-out instances of
seen categories, as RoboCasa holds out object instances. Collision geoms of the shells are
boxes (MJX has no cylinder-box collider); the plate renders as a cylinder over its collision box, which is
hidden from the renderers (group 3).
"""

import dataclasses

import numpy as np

from pointmap_jax.sim.fixtures import COUNTER_TOP_M
from pointmap_jax.sim.mjcf import Mjcf


@dataclasses.dataclass(frozen=True)
class Category:
    name: str
    proxy: str  # "box" | "sphere" | "capsule"
    size: tuple[float, float, float]  # MuJoCo half-sizes (sphere: r; capsule: r, half-length)
    rgb: tuple[float, float, float]


CATEGORIES = (
    Category("apple", "sphere", (0.036, 0, 0), (0.75, 0.10, 0.10)),
    Category("orange", "sphere", (0.035, 0, 0), (0.95, 0.55, 0.10)),
    Category("lemon", "sphere", (0.030, 0, 0), (0.95, 0.90, 0.25)),
    Category("tomato", "sphere", (0.030, 0, 0), (0.85, 0.20, 0.12)),
    Category("peach", "sphere", (0.033, 0, 0), (0.98, 0.70, 0.50)),
    Category("banana", "capsule", (0.018, 0.065, 0), (0.95, 0.85, 0.30)),
    Category("carrot", "capsule", (0.016, 0.060, 0), (0.95, 0.50, 0.10)),
    Category("cucumber", "capsule", (0.020, 0.070, 0), (0.25, 0.55, 0.20)),
    Category("corn", "capsule", (0.022, 0.060, 0), (0.95, 0.80, 0.35)),
    Category("sausage", "capsule", (0.015, 0.050, 0), (0.60, 0.30, 0.20)),
    Category("butter", "box", (0.045, 0.025, 0.018), (0.98, 0.92, 0.60)),
    Category("cheese", "box", (0.035, 0.032, 0.020), (0.98, 0.80, 0.30)),
    Category("tofu", "box", (0.040, 0.030, 0.024), (0.95, 0.95, 0.90)),
    Category("chocolate", "box", (0.050, 0.025, 0.010), (0.35, 0.20, 0.10)),
    Category("bread", "box", (0.050, 0.035, 0.030), (0.80, 0.60, 0.35)),
)
PROXIES = ("box", "sphere", "capsule")
INSTANCE_SCALE = {"A": 1.0, "B": 1.08}
MAX_SCALE = max(INSTANCE_SCALE.values())
PLATE_RADIUS_M = 0.10
PAN_RADIUS_M = 0.10
# Parking spots (world x, y) on the counter's far end for objects an episode does not use.
PARKING = {
    "obj_box": (0.45, 2.15), "obj_sphere": (0.45, 2.30), "obj_capsule": (0.45, 2.45), "plate": (0.20, 2.20),
    "pan": (0.20, 2.45), "mug": (0.45, 2.60), "distractor": (0.20, 2.65),
}  # fmt: skip
COUNTER_SUPPORTS = ("counter_left", "counter_right", "counter_sink_front", "counter_sink_back")
# The supports each object can rest on (its contact pairs): targets on every support, shells where tasks put them.
SUPPORTS = {
    "plate": (*COUNTER_SUPPORTS, "microwave_bottom"), "pan": (*COUNTER_SUPPORTS, "cooktop_plate"),
    "mug": (*COUNTER_SUPPORTS, "coffee_tray"), "distractor": COUNTER_SUPPORTS,
}  # fmt: skip


def category_table(split: str):
    """(sizes [n, 3] float32, proxy index [n] int32, rgb [n, 3] float32) of the categories in a split."""
    if split not in INSTANCE_SCALE:
        raise ValueError(f"object instance split must be one of {sorted(INSTANCE_SCALE)}, got {split!r}")
    sizes = np.asarray([c.size for c in CATEGORIES], np.float32) * INSTANCE_SCALE[split]
    proxies = np.asarray([PROXIES.index(c.proxy) for c in CATEGORIES], np.int32)
    return sizes, proxies, np.asarray([c.rgb for c in CATEGORIES], np.float32)


def _proxy_size(proxy: str) -> tuple[float, float, float]:
    """The compiled (largest) size of a proxy: episodes only shrink it, so MJX's bounding radii stay valid."""
    sizes = [c.size for c in CATEGORIES if c.proxy == proxy]
    return tuple(MAX_SCALE * max(s[i] for s in sizes) for i in range(3))


def resting_height(proxy: str, size) -> float:
    """Height of a proxy's centre above the surface it rests on (box on a face, capsule lying down)."""
    return {"box": size[2], "sphere": size[0], "capsule": size[0]}[proxy]


def add_objects(m: Mjcf) -> dict[str, list[str]]:
    """Adds every free object (parked) and returns {object name: its geoms that rest on supports}."""
    top = COUNTER_TOP_M
    bottoms: dict[str, list[str]] = {}
    colours = {"box": "food_box", "sphere": "food_round", "capsule": "food_long"}
    for proxy in PROXIES:
        name = f"obj_{proxy}"
        size = _proxy_size(proxy)
        x, y = PARKING[name]
        m.body(name, (x, y, top + resting_height(proxy, size) + 0.002)).raw(f'<freejoint name="{name}_joint"/>')
        m.inertial(0.1, (5e-5, 5e-5, 5e-5))
        kind_size = {"box": size, "sphere": size[:1], "capsule": size[:2]}[proxy]
        quat = (0.7071068, 0, 0.7071068, 0) if proxy == "capsule" else None  # capsules lie along x
        m.geom(name, proxy, (0, 0, 0), kind_size, colours[proxy], "object", quat=quat, friction="1.5 0.01 0.001")
        m.end()
        bottoms[name] = [name]

    x, y = PARKING["plate"]
    m.body("plate", (x, y, top + 0.008)).raw('<freejoint name="plate_joint"/>')
    m.inertial(0.2, (5e-4, 5e-4, 1e-3))
    m.geom("plate_visual", "cylinder", (0, 0, 0), (PLATE_RADIUS_M, 0.006), "ceramic")
    m.geom("plate_base", "box", (0, 0, 0), (0.075, 0.075, 0.006), "ceramic", "receptacle", group=3)
    m.end()
    bottoms["plate"] = ["plate_base"]

    x, y = PARKING["pan"]
    r, wall_h, t = PAN_RADIUS_M, 0.025, 0.005
    m.body("pan", (x, y, top + t + 0.002)).raw('<freejoint name="pan_joint"/>')
    m.inertial(0.4, (1e-3, 1e-3, 2e-3))
    m.box("pan_base", (-r, -r, -t), (r, r, t), "metal_dark", "receptacle")
    for side, (lo, hi) in {
        "front": ((-r - t, -r, t), (-r + t, r, t + wall_h)), "back": ((r - t, -r, t), (r + t, r, t + wall_h)),
        "left": ((-r, r - t, t), (r, r + t, t + wall_h)), "right": ((-r, -r - t, t), (r, -r + t, t + wall_h)),
    }.items():  # fmt: skip
        m.box(f"pan_wall_{side}", lo, hi, "metal_dark", "receptacle")
    m.box("pan_handle", (-0.02, -r - 0.16, t), (0.02, -r - t, t + 0.02), "metal_dark", "object")
    m.end()
    bottoms["pan"] = ["pan_base"]

    x, y = PARKING["mug"]
    r, h, t = 0.035, 0.09, 0.004
    m.body("mug", (x, y, top + t + 0.002)).raw('<freejoint name="mug_joint"/>')
    m.inertial(0.2, (3e-4, 3e-4, 3e-4), pos=(0, 0, h / 2))
    m.box("mug_base", (-r, -r, -t), (r, r, t), "ceramic_accent", "object")
    for side, (lo, hi) in {
        "front": ((-r, -r, t), (-r + t, r, h)), "back": ((r - t, -r, t), (r, r, h)),
        "left": ((-r + t, r - t, t), (r - t, r, h)), "right": ((-r + t, -r, t), (r - t, -r + t, h)),
    }.items():  # fmt: skip
        m.box(f"mug_wall_{side}", lo, hi, "ceramic_accent", "object")
    m.box("mug_handle", (-0.008, r, 0.02), (0.008, r + 0.03, 0.07), "ceramic_accent", "object")
    m.site("mug_centre", (0, 0, 0))
    m.end()
    bottoms["mug"] = ["mug_base"]

    x, y = PARKING["distractor"]
    m.body("distractor", (x, y, top + 0.03)).raw('<freejoint name="distractor_joint"/>')
    m.inertial(0.1, (5e-5, 5e-5, 5e-5))
    m.geom("distractor", "box", (0, 0, 0), (0.03, 0.03, 0.028), "distractor", "object")
    m.end()
    bottoms["distractor"] = ["distractor"]
    return bottoms
