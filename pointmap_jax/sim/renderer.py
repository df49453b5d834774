"""Batched pure-JAX ray caster for MuJoCo scenes built from primitives: RGB, metric z-depth, geom ids.

Supports planes, spheres, ellipsoids, boxes, cylinders and capsules (the geom types the kitchen scenes
render). Geoms are grouped by type once per compiled model (`RenderScene.from_model`), so every ray is
tested only against the formula of each geom's own type; pixels are traced in tiles (`lax.map`) to bound
memory, and any leading batch/camera axes are vmapped. It renders arbitrary camera poses of a given state
(viewpoint augmentation) and matches MuJoCo's own OpenGL renderer on depth and segmentation (tests).

Camera convention: MuJoCo's (looks along -z, +y up; `cam_xmat` columns are the camera axes in the world),
pixel (row i, col j) at image coordinates (u, v) = (j, i) with centres at integers, fx = fy = (H/2)/tan(fovy/2),
cx = (W-1)/2, cy = (H-1)/2 -- the same K as `geometry.intrinsics_from_fovy`. Depth is z-depth along the
optical axis in metres; pixels that hit nothing get depth 0 (invalid) and geom id -1.
"""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

_INF = jnp.inf
_SUPPORTED = {
    mujoco.mjtGeom.mjGEOM_PLANE: "plane",
    mujoco.mjtGeom.mjGEOM_SPHERE: "sphere",
    mujoco.mjtGeom.mjGEOM_ELLIPSOID: "ellipsoid",
    mujoco.mjtGeom.mjGEOM_BOX: "box",
    mujoco.mjtGeom.mjGEOM_CYLINDER: "cylinder",
    mujoco.mjtGeom.mjGEOM_CAPSULE: "capsule",
}


@dataclasses.dataclass(frozen=True, eq=False)  # hashed by identity: usable as a static jit argument
class RenderScene:
    """Static render data of a compiled model: for each primitive type, the ids and sizes of its visible geoms,
    plus per-geom colours and the headlight."""

    groups: tuple[tuple[str, np.ndarray, np.ndarray], ...]  # (type name, geom ids [n], sizes [n, 3])
    rgba: np.ndarray  # [ngeom, 4]
    headlight_ambient: float
    headlight_diffuse: float

    @classmethod
    def from_model(cls, model: mujoco.MjModel, geom_groups: tuple[int, ...] = (0, 1, 2)) -> "RenderScene":
        """Visible geoms: in `geom_groups` (MuJoCo's default visible groups) with alpha > 0."""
        rgba = np.array(model.geom_rgba, np.float32)
        with_material = model.geom_matid >= 0
        rgba[with_material] = model.mat_rgba[model.geom_matid[with_material]]
        visible = np.isin(model.geom_group, geom_groups) & (rgba[:, 3] > 0)
        unsupported = sorted({int(t) for t in model.geom_type[visible] if int(t) not in _SUPPORTED})
        if unsupported:
            names = [mujoco.mjtGeom(t).name for t in unsupported]
            raise ValueError(f"renderer: visible geoms of unsupported types {names}; use primitives or hide them.")
        groups = []
        for gtype, name in _SUPPORTED.items():
            ids = np.flatnonzero(visible & (model.geom_type == gtype))
            if ids.size:
                groups.append((name, ids.astype(np.int32), np.asarray(model.geom_size[ids], np.float32)))
        return cls(
            groups=tuple(groups),
            rgba=rgba,
            headlight_ambient=float(model.vis.headlight.ambient[0]),
            headlight_diffuse=float(model.vis.headlight.diffuse[0]),
        )


# -- ray / primitive intersections in the geom's local frame. o, d: [..., 3]; size: [3]. -> (t, normal) ------
def _quadratic_min_root(a, b, c):
    """Smallest root t > 0 of a t^2 + 2 b t + c = 0 (inf if none)."""
    disc = b * b - a * c
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    t0 = (-b - sq) / a
    t1 = (-b + sq) / a
    t = jnp.where(t0 > 0, t0, jnp.where(t1 > 0, t1, _INF))
    return jnp.where(disc >= 0, t, _INF)


def _plane(o, d, size):
    t = -o[..., 2] / jnp.where(jnp.abs(d[..., 2]) > 1e-12, d[..., 2], 1e-12)
    p = o + t[..., None] * d
    finite = (size[0] <= 0) | ((jnp.abs(p[..., 0]) <= size[0]) & (jnp.abs(p[..., 1]) <= size[1]))
    hit = (t > 0) & (o[..., 2] > 0) & finite  # seen from its +z side, as MuJoCo draws it
    normal = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0]), d.shape)
    return jnp.where(hit, t, _INF), normal


def _ellipsoid(o, d, radii):
    os, ds = o / radii, d / radii
    t = _quadratic_min_root(jnp.sum(ds * ds, -1), jnp.sum(os * ds, -1), jnp.sum(os * os, -1) - 1.0)
    p = o + jnp.where(jnp.isfinite(t), t, 0.0)[..., None] * d
    return t, p / (radii * radii)


def _sphere(o, d, size):
    return _ellipsoid(o, d, jnp.broadcast_to(size[0], (3,)))


def _box(o, d, size):
    inv = 1.0 / jnp.where(jnp.abs(d) > 1e-12, d, 1e-12)
    t_lo, t_hi = (-size - o) * inv, (size - o) * inv
    t_near = jnp.max(jnp.minimum(t_lo, t_hi), -1)
    t_far = jnp.min(jnp.maximum(t_lo, t_hi), -1)
    t = jnp.where((t_near <= t_far) & (t_far > 0), jnp.where(t_near > 0, t_near, t_far), _INF)
    p = o + jnp.where(jnp.isfinite(t), t, 0.0)[..., None] * d
    q = p / size
    axis = jnp.argmax(jnp.abs(q), -1)
    normal = jax.nn.one_hot(axis, 3) * jnp.sign(jnp.take_along_axis(q, axis[..., None], -1))
    return t, normal


def _cylinder_side(o, d, radius, half):
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = o[..., 0] * d[..., 0] + o[..., 1] * d[..., 1]
    c = o[..., 0] ** 2 + o[..., 1] ** 2 - radius**2
    safe_a = jnp.where(a > 1e-12, a, 1.0)
    disc = b * b - a * c
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    roots = jnp.stack([(-b - sq) / safe_a, (-b + sq) / safe_a], -1)
    z = o[..., 2:3] + roots * d[..., 2:3]
    ok = (roots > 0) & (jnp.abs(z) <= half) & (disc >= 0)[..., None] & (a > 1e-12)[..., None]
    return jnp.min(jnp.where(ok, roots, _INF), -1)


def _cylinder(o, d, size):
    radius, half = size[0], size[1]
    t_side = _cylinder_side(o, d, radius, half)
    caps = []
    for sign in (-1.0, 1.0):
        tc = (sign * half - o[..., 2]) / jnp.where(jnp.abs(d[..., 2]) > 1e-12, d[..., 2], 1e-12)
        p = o + tc[..., None] * d
        caps.append(jnp.where((tc > 0) & (p[..., 0] ** 2 + p[..., 1] ** 2 <= radius**2), tc, _INF))
    t = jnp.minimum(t_side, jnp.minimum(*caps))
    p = o + jnp.where(jnp.isfinite(t), t, 0.0)[..., None] * d
    on_cap = jnp.abs(jnp.abs(p[..., 2]) - half) < 1e-5 * jnp.maximum(half, 1.0)
    normal = jnp.where(on_cap[..., None], jnp.stack([0 * p[..., 0], 0 * p[..., 0], jnp.sign(p[..., 2])], -1),
                       p * jnp.array([1.0, 1.0, 0.0]))  # fmt: skip
    return t, normal


def _capsule(o, d, size):
    radius, half = size[0], size[1]
    t = _cylinder_side(o, d, radius, half)
    for sign in (-1.0, 1.0):
        centre = jnp.array([0.0, 0.0, sign * half])
        oc = o - centre
        t = jnp.minimum(
            t, _quadratic_min_root(jnp.sum(d * d, -1), jnp.sum(oc * d, -1), jnp.sum(oc * oc, -1) - radius**2)
        )
    p = o + jnp.where(jnp.isfinite(t), t, 0.0)[..., None] * d
    axis_point = jnp.stack([0 * p[..., 0], 0 * p[..., 0], jnp.clip(p[..., 2], -half, half)], -1)
    return t, p - axis_point


_INTERSECT = {
    "plane": _plane, "sphere": _sphere, "ellipsoid": _ellipsoid, "box": _box,
    "cylinder": _cylinder, "capsule": _capsule,
}  # fmt: skip


def camera_rays(cam_pos, cam_rot, fovy_deg, height: int, width: int):
    """World-frame ray origins [3] and directions [H*W, 3] with camera-frame z = -1 (so t is z-depth)."""
    f = (height / 2.0) / jnp.tan(jnp.deg2rad(fovy_deg) / 2.0)
    v, u = jnp.meshgrid(jnp.arange(height, dtype=jnp.float32), jnp.arange(width, dtype=jnp.float32), indexing="ij")
    dirs = jnp.stack([(u - (width - 1) / 2.0) / f, -(v - (height - 1) / 2.0) / f, -jnp.ones_like(u)], -1)
    return cam_pos, dirs.reshape(-1, 3) @ cam_rot.T


def _trace(scene: RenderScene, geom_xpos, geom_xmat, origin, dirs, geom_size=None):
    """dirs [N, 3] -> (t [N], geom id [N], world normal [N, 3])."""
    best_t = jnp.full(dirs.shape[:1], _INF)
    best_id = jnp.full(dirs.shape[:1], -1, jnp.int32)
    best_n = jnp.zeros_like(dirs)
    for name, ids, sizes in scene.groups:
        sizes = sizes if geom_size is None else geom_size[ids]
        pos, rot = geom_xpos[ids], geom_xmat[ids]  # [n, 3], [n, 3, 3]
        o_local = jnp.einsum("nji,nj->ni", rot, origin[None] - pos)  # R^T (o - p)
        d_local = jnp.einsum("nji,rj->rni", rot, dirs)  # [N, n, 3]
        t, n_local = jax.vmap(_INTERSECT[name], in_axes=(0, 1, 0), out_axes=1)(o_local, d_local, jnp.asarray(sizes))
        k = jnp.argmin(t, axis=1)
        t_k = jnp.take_along_axis(t, k[:, None], 1)[:, 0]
        n_k = jnp.einsum("rij,rj->ri", rot[k], jnp.take_along_axis(n_local, k[:, None, None], 1)[:, 0])
        closer = t_k < best_t
        best_t = jnp.where(closer, t_k, best_t)
        best_id = jnp.where(closer, jnp.asarray(ids)[k], best_id)
        best_n = jnp.where(closer[:, None], n_k, best_n)
    return best_t, best_id, best_n


def render(
    scene: RenderScene,
    geom_xpos: jax.Array,
    geom_xmat: jax.Array,
    cam_pos: jax.Array,
    cam_rot: jax.Array,
    fovy_deg: float | jax.Array,
    height: int,
    width: int,
    *,
    tile: int = 4096,
    rgba: jax.Array | None = None,
    geom_size: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """One camera of one state -> (rgb uint8 [H, W, 3], depth float32 [H, W] metres, geom id int32 [H, W]).

    geom_xpos [ngeom, 3], geom_xmat [ngeom, 3, 3] or [ngeom, 9] (mjData / mjx.Data); cam_pos [3] and cam_rot
    [3, 3] (MuJoCo camera axes in the world); `rgba` [ngeom, 4] and `geom_size` [ngeom, 3] override the
    model's colours and sizes (per-episode palettes and object sizes; visibility and geom types stay the
    compiled scene's). Vmap over envs and cameras for batches.
    """
    geom_xpos = jnp.asarray(geom_xpos, jnp.float32)
    geom_xmat = jnp.asarray(geom_xmat, jnp.float32).reshape(-1, 3, 3)
    cam_pos, cam_rot = jnp.asarray(cam_pos, jnp.float32), jnp.asarray(cam_rot, jnp.float32)
    origin, dirs = camera_rays(cam_pos, cam_rot, fovy_deg, height, width)
    n = dirs.shape[0]
    pad = (-n) % tile
    tiles = jnp.pad(dirs, ((0, pad), (0, 0))).reshape(-1, tile, 3)
    sizes = None if geom_size is None else jnp.asarray(geom_size, jnp.float32)
    t, ids, normals = jax.lax.map(lambda d: _trace(scene, geom_xpos, geom_xmat, origin, d, sizes), tiles)
    t, ids, normals = t.reshape(-1)[:n], ids.reshape(-1)[:n], normals.reshape(-1, 3)[:n]
    hit = jnp.isfinite(t)
    depth = jnp.where(hit, t, 0.0).reshape(height, width)
    # Lambertian shading under the headlight (a light at the camera): ambient + diffuse * |cos|.
    unit_n = normals / jnp.maximum(jnp.linalg.norm(normals, axis=-1, keepdims=True), 1e-12)
    unit_d = dirs / jnp.linalg.norm(dirs, axis=-1, keepdims=True)
    shade = scene.headlight_ambient + scene.headlight_diffuse * jnp.abs(jnp.sum(unit_n * unit_d, -1))
    colour = (
        jnp.asarray(scene.rgba if rgba is None else rgba)[jnp.maximum(ids, 0), :3] * jnp.clip(shade, 0.0, 1.0)[:, None]
    )
    rgb = jnp.where(hit[:, None], colour, 0.0)
    rgb = jnp.round(255.0 * jnp.clip(rgb, 0.0, 1.0)).astype(jnp.uint8).reshape(height, width, 3)
    return rgb, depth, jnp.where(hit, ids, -1).reshape(height, width)
