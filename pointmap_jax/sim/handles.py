"""The kitchen model's ids and constants that the tasks, their experts and the env read, resolved once from the
compiled MuJoCo model into named fields (`resolve_handles`): a misspelt handle fails when the code is written
(an attribute error at import or trace time names the field), and a missing MJCF name fails when the env is
built, naming it.

Ids are Python ints (qpos addresses, site, geom and body ids) closed over by the jitted functions. What differs
between the varied layouts (`sim.layouts`) is an array: `site_rest` (every site's world position at rest, [nsite,
3], m), `geom_size` ([ngeom, 3], MuJoCo half-sizes, m) and `layout` (`KitchenLayout`); `KitchenEnv.handles_for`
swaps in the episode's. Groups whose members the tasks pick by name from their own tables (support geoms, free
bodies, fixture interiors) are `Table`s: read-only maps whose unknown names fail with the names there are.
"""

import dataclasses
from collections.abc import Iterator, Mapping

import mujoco
import numpy as np

from pointmap_jax.sim import fixtures as fx
from pointmap_jax.sim import objects as obj
from pointmap_jax.sim.kitchen import FINGERS, KitchenLayout, KitchenSpec

FREE_BODIES = ("obj_box", "obj_sphere", "obj_capsule", "plate", "pan", "mug", "distractor")
INTERIORS = ("single_cabinet", "double_cabinet", "microwave", "sink")


class Table(Mapping):
    """A read-only name -> handle map of one kind (support geoms, free bodies, interiors)."""

    def __init__(self, kind: str, items: dict):
        self._kind, self._items = kind, dict(items)

    def __getitem__(self, name: str):
        try:
            return self._items[name]
        except KeyError:
            raise KeyError(f"no {self._kind} {name!r} in this kitchen; it has {sorted(self._items)}.") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)


@dataclasses.dataclass(frozen=True)
class Door:
    """A hinged door: `qpos` its hinge's qpos address (rad about world z), `handle` its handle site id, `sign` +1
    for a right-hinged door (it opens with a positive angle), -1 for a left-hinged one."""

    qpos: int
    handle: int
    sign: float


@dataclasses.dataclass(frozen=True)
class Knob:
    """A stove knob: its joint's qpos address (rad), its grip site and its burner's place site (site ids)."""

    qpos: int
    site: int
    burner_place: int


@dataclasses.dataclass(frozen=True)
class Sink:
    """The faucet: the water lever's and the spout's joint qpos addresses (rad) and their sites (ids)."""

    lever_qpos: int
    spout_qpos: int
    lever_site: int
    spout_site: int


@dataclasses.dataclass(frozen=True)
class Buttons:
    """Push buttons (box geom ids)."""

    microwave_start: int
    microwave_stop: int
    coffee_start: int


@dataclasses.dataclass(frozen=True)
class Interior:
    """A fixture's interior box: the site ids of its world-aligned low and high corners."""

    lo: int
    hi: int


@dataclasses.dataclass(frozen=True)
class FreeBody:
    """A free body: its body id and its free joint's qpos address (position [3], then quaternion wxyz [4])."""

    body: int
    qpos: int


@dataclasses.dataclass(frozen=True)
class Handles:
    drawer_qpos: int  # the top drawer's slide joint (m)
    drawer_handle: int  # site
    single_door: Door
    microwave_door: Door
    double_door_r: Door
    double_door_l: Door
    knobs: tuple[Knob, ...]  # in fixtures.KNOBS order
    sink: Sink
    buttons: Buttons
    coffee_receptacle: int  # site under the coffee dispenser
    mug_centre: int  # site at the mug's centre (-1 outside the objects kitchen)
    interiors: Table  # of Interior, by fixture (INTERIORS)
    supports: Table  # of geom ids, by geom name: the faces an object may rest on
    free_bodies: Table  # of FreeBody, by body name (empty outside the objects kitchen)
    finger_qpos: int  # the left finger's slide joint (the gripper opening, m)
    fingertips: tuple[int, ...]  # fingertip box geoms
    ee_site: int  # the TCP site
    wrist_camera: int
    mount_body: int  # the arm mount (its body_pos is the episode's placement)
    layout: KitchenLayout  # this layout's values (traced per episode in varied kitchens)
    site_rest: np.ndarray  # [nsite, 3] world site positions at rest (fixture sites do not move with qpos0)
    geom_size: np.ndarray  # [ngeom, 3]
    proxy_geoms: np.ndarray  # [len(objects.PROXIES)] int32 geom ids of the target proxies (empty: no objects)
    category_sizes: np.ndarray  # [n_categories, 3] the target proxy's size per category (objects.category_table)
    category_proxy: np.ndarray  # [n_categories] int32 index into objects.PROXIES
    category_rgb: np.ndarray  # [n_categories, 3]

    @property
    def doors(self) -> tuple[Door, ...]:
        return (self.single_door, self.microwave_door, self.double_door_r, self.double_door_l)


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    index = mujoco.mj_name2id(model, kind, name)
    if index < 0:
        raise ValueError(f"the kitchen model has no {kind.name[6:].lower()} {name!r} (sim.fixtures builds it).")
    return int(index)


def resolve_handles(model: mujoco.MjModel, spec: KitchenSpec, instances: str) -> Handles:
    """The handles of a compiled kitchen `model` (built from `spec`); `instances`: the object instance split ("A"
    or "B") whose category sizes the target proxies take."""
    site = lambda name: _id(model, mujoco.mjtObj.mjOBJ_SITE, name)
    geom = lambda name: _id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
    qpos = lambda joint: int(model.jnt_qposadr[_id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)])
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)  # fixture sites are static: their qpos0 positions hold in every episode
    free = {b: _id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in FREE_BODIES
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) >= 0}  # fmt: skip
    sizes, proxies, rgb = obj.category_table(instances)
    supports = spec.roles["support"] + [g for g in ("plate_base", "pan_base", "mug_base") if g in spec.surface]

    def door(name: str, sign: float) -> Door:
        return Door(qpos=qpos(f"{name}_hinge"), handle=site(f"{name}_handle_site"), sign=sign)

    return Handles(
        drawer_qpos=qpos("drawer_slide"), drawer_handle=site("drawer_handle_site"),
        single_door=door("single_cabinet_door", 1.0), microwave_door=door("microwave_door", -1.0),
        double_door_r=door("double_cabinet_door_r", 1.0), double_door_l=door("double_cabinet_door_l", -1.0),
        knobs=tuple(Knob(qpos=qpos(f"knob_{loc}_joint"), site=site(f"knob_{loc}_site"),
                         burner_place=site(f"burner_{loc}_place")) for loc in fx.KNOBS),
        sink=Sink(lever_qpos=qpos("sink_lever_joint"), spout_qpos=qpos("sink_spout_joint"),
                  lever_site=site("sink_lever_site"), spout_site=site("sink_spout_site")),
        buttons=Buttons(microwave_start=geom("microwave_start_button"), microwave_stop=geom("microwave_stop_button"),
                        coffee_start=geom("coffee_start_button")),
        coffee_receptacle=site("coffee_receptacle"),
        mug_centre=site("mug_centre") if "mug" in free else -1,
        interiors=Table("interior", {n: Interior(lo=site(f"{n}_interior_lo"), hi=site(f"{n}_interior_hi"))
                                     for n in INTERIORS}),
        supports=Table("support geom", {g: geom(g) for g in supports}),
        free_bodies=Table("free body", {b: FreeBody(body=i, qpos=int(model.jnt_qposadr[model.body_jntadr[i]]))
                                        for b, i in free.items()}),
        finger_qpos=qpos("panda_finger_left"), fingertips=tuple(geom(f) for f in FINGERS),
        ee_site=site("panda_ee"), wrist_camera=_id(model, mujoco.mjtObj.mjOBJ_CAMERA, "panda_wrist"),
        mount_body=_id(model, mujoco.mjtObj.mjOBJ_BODY, "robot_mount"), layout=spec.layout,
        site_rest=np.asarray(data.site_xpos, np.float32), geom_size=np.asarray(model.geom_size, np.float32),
        proxy_geoms=np.asarray([geom(f"obj_{p}") for p in obj.PROXIES] if free else [], np.int32),
        category_sizes=sizes, category_proxy=proxies, category_rgb=rgb,
    )  # fmt: skip
