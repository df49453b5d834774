"""Object placement for task initial states and RoboCasa's object success checks (docs/simulator.md, "RoboCasa facts").

Placement: `place(qpos, h, body, pos, yaw)` writes a free body's pose; `sample_xy` draws a point in a world
rectangle. The target object is one of three proxies (box, sphere, capsule) chosen by the episode's category
(the task variant); `place_target` poses the active proxy and leaves the others parked.

Checks, all on world-frame geometry of the current state:
* `inside_box`: every corner of the object's bounding box lies inside an interior box (RoboCasa
  `obj_inside_of`, 0.05 m tolerance; `origin_only` tests the origin with no tolerance, as for the sink);
* `resting_on`: the object's lowest point is within 5 mm of a support's top face and its origin above that
  face (RoboCasa tests a MuJoCo contact between object and fixture);
* `in_receptacle`: resting on the receptacle's floor with the origins' xy distance under a threshold
  (RoboCasa `check_obj_in_receptacle`: contact and xy < 0.7 x the receptacle's radius, or 0.07 m for pans);
* `gripper_far`: the EE site farther than 0.25 m from the object's origin.
"""

import jax
import jax.numpy as jnp

from pointmap_jax.sim.handles import Handles
from pointmap_jax.sim.objects import PROXIES
from pointmap_jax.sim.tasks import OBJECT_FAR_M

CONTACT_GAP_M = 0.005


def yaw_quat(yaw: jax.Array) -> jax.Array:
    return jnp.stack([jnp.cos(yaw / 2), 0.0 * yaw, 0.0 * yaw, jnp.sin(yaw / 2)])


def place(qpos: jax.Array, h: Handles, body: str, pos: jax.Array, yaw: jax.Array | float = 0.0) -> jax.Array:
    adr = h.free_bodies[body].qpos
    return qpos.at[adr : adr + 3].set(pos).at[adr + 3 : adr + 7].set(yaw_quat(jnp.asarray(yaw, jnp.float32)))


def sample_xy(key: jax.Array, x_range, y_range) -> jax.Array:
    lo = jnp.asarray([x_range[0], y_range[0]], jnp.float32)
    hi = jnp.asarray([x_range[1], y_range[1]], jnp.float32)
    return jax.random.uniform(key, (2,), minval=lo, maxval=hi)


def sample_yaw(key: jax.Array, degrees=(-45.0, 45.0)) -> jax.Array:
    """RoboCasa's default object yaw range U(-45, 45) degrees."""
    return jnp.deg2rad(jax.random.uniform(key, (), minval=degrees[0], maxval=degrees[1]))


def target_half_height(h: Handles, category: jax.Array) -> jax.Array:
    """Centre height above the support of the category's proxy at rest (box on a face, capsule lying down)."""
    size = jnp.asarray(h.category_sizes)[category]
    proxy = jnp.asarray(h.category_proxy)[category]
    return jnp.where(proxy == PROXIES.index("box"), size[2], size[0])


def place_target(qpos, h: Handles, category: jax.Array, xy: jax.Array, support_z, yaw) -> jax.Array:
    """Poses the category's proxy on a support at height `support_z`; the other proxies keep their qpos."""
    pos = jnp.concatenate([xy, jnp.asarray(support_z, jnp.float32)[None] + target_half_height(h, category) + 0.002])
    proxy = jnp.asarray(h.category_proxy)[category]
    for i, name in enumerate(PROXIES):
        qpos = jnp.where(proxy == i, place(qpos, h, f"obj_{name}", pos, yaw), qpos)
    return qpos


def qpos_xy(qpos: jax.Array, h: Handles, body: str) -> jax.Array:
    """World xy [2] of a free body in a qpos (no kinematics: a task's initial state, before any step)."""
    adr = h.free_bodies[body].qpos
    return qpos[adr : adr + 2]


def target_qpos_xy(qpos: jax.Array, h: Handles, category: jax.Array) -> jax.Array:
    """World xy [2] of the category's active proxy in a qpos."""
    proxy = jnp.asarray(h.category_proxy)[category]
    xys = jnp.stack([qpos_xy(qpos, h, f"obj_{name}") for name in PROXIES])
    return xys[proxy]


def target_geom(h: Handles, category: jax.Array) -> jax.Array:
    return jnp.asarray(h.proxy_geoms)[jnp.asarray(h.category_proxy)[category]]


_CORNER_SIGNS = tuple((sx, sy, sz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1))


def _geom_corners(data, geom, local_half: jax.Array, aligned: jax.Array | bool = False) -> jax.Array:
    """[8, 3] world corners of a geom's local bounding box (`aligned`: of the world-aligned box instead)."""
    rot = jnp.where(aligned, jnp.eye(3), data.geom_xmat[geom].reshape(3, 3))
    return data.geom_xpos[geom] + (jnp.asarray(_CORNER_SIGNS, jnp.float32) * local_half) @ rot.T


def target_corners(h: Handles, data, category: jax.Array) -> jax.Array:
    """World corners [8, 3] of the active proxy's bounding box: a box's own (oriented) box; for a sphere or a
    capsule the exact world-aligned box, half-extents r + half_length * |axis| (axis: the capsule's local z in
    the world; a sphere's half-length is 0)."""
    size = jnp.asarray(h.category_sizes)[category]
    proxy = jnp.asarray(h.category_proxy)[category]
    geom = target_geom(h, category)
    axis = data.geom_xmat[geom].reshape(3, 3)[:, 2]
    # Round shapes' extents do not turn with their local frame: a rolled sphere's rotated bounding cube reaches up
    # to sqrt(3) r below its lowest point, a capsule rolled about its own axis up to sqrt(2) r, and both then fail
    # "resting on" checks they physically meet (a carrot released on the plate was not counted).
    is_box = proxy == PROXIES.index("box")
    half = jnp.where(is_box, size, size[0] + size[1] * jnp.abs(axis))
    return _geom_corners(data, geom, half, aligned=~is_box)


def body_pos(h: Handles, data, body: str) -> jax.Array:
    return data.xpos[h.free_bodies[body].body]


def target_pos(h: Handles, data, category: jax.Array) -> jax.Array:
    return data.geom_xpos[target_geom(h, category)]


def inside_box(corners: jax.Array, lo, hi, tolerance: float = 0.05) -> jax.Array:
    lo, hi = jnp.asarray(lo) - tolerance, jnp.asarray(hi) + tolerance
    return jnp.all((corners >= lo) & (corners <= hi))


def interior(h: Handles, name: str) -> tuple[jax.Array, jax.Array]:
    """(lo [3], hi [3]) world corners of a fixture's interior box (its `<name>_interior_lo/hi` sites at rest)."""
    box = h.interiors[name]
    return jnp.asarray(h.site_rest[box.lo]), jnp.asarray(h.site_rest[box.hi])


def support_top(h: Handles, data, name: str) -> jax.Array:
    """World z of a support geom's top face (a fixture's, or a plate's / pan's `<name>_base`), where it is now."""
    geom = h.supports[name]
    return data.geom_xpos[geom][2] + h.geom_size[geom][2]


def resting_on(h: Handles, data, corners: jax.Array, origin: jax.Array, supports: tuple[str, ...]) -> jax.Array:
    """The object's lowest point within CONTACT_GAP_M of any support's top face, its origin over that face."""
    bottom = jnp.min(corners[:, 2])
    hits = []
    for name in supports:
        geom = h.supports[name]
        centre, half = data.geom_xpos[geom], jnp.asarray(h.geom_size[geom])
        over = jnp.all(jnp.abs(origin[:2] - centre[:2]) <= half[:2])
        hits.append(over & (jnp.abs(bottom - support_top(h, data, name)) <= CONTACT_GAP_M))
    return jnp.any(jnp.stack(hits))


def in_receptacle(h: Handles, data, corners, origin, receptacle: str, threshold: float) -> jax.Array:
    """On the receptacle's floor (within CONTACT_GAP_M above it, up to its rim) and xy within `threshold`."""
    top = support_top(h, data, f"{receptacle}_base")
    bottom = jnp.min(corners[:, 2])
    near = jnp.linalg.norm(origin[:2] - body_pos(h, data, receptacle)[:2]) < threshold
    return near & (bottom >= top - CONTACT_GAP_M) & (bottom <= top + 2 * CONTACT_GAP_M)


def gripper_far(h: Handles, data, origin: jax.Array, distance: float = OBJECT_FAR_M) -> jax.Array:
    return jnp.linalg.norm(data.site_xpos[h.ee_site] - origin) > distance


def receptacle_corners(h: Handles, data, name: str) -> jax.Array:
    """World corners of a receptacle's base box (`<name>_base`)."""
    geom = h.supports[f"{name}_base"]
    return _geom_corners(data, geom, jnp.asarray(h.geom_size[geom]))
