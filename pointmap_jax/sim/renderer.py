"""Batched pure-JAX ray caster for MuJoCo scenes: RGB, metric z-depth, geom ids.

Supports planes, spheres, ellipsoids, boxes, cylinders and capsules (the geom types the kitchen scenes
render) exactly, and meshes as convex half-space sets: each mesh is traced as its convex hull (exact for a
convex mesh, the hull of a non-convex one such as Menagerie's Panda visuals), reduced to at most
`max_mesh_planes` face planes (its largest faces plus its bounding box, so the set stays bounded and contains
the mesh). Geoms are grouped by type once per compiled model (`RenderScene.from_model`), so every ray is
tested only against the formula of each geom's own type; pixels are traced in square tiles (`lax.map`) to
bound memory, optionally testing per tile only the geoms that project onto it (`cull`), and any leading
batch/camera axes are vmapped. It renders arbitrary camera poses of a given state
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
from scipy.spatial import ConvexHull

_INF = jnp.inf
_SUPPORTED = {
    mujoco.mjtGeom.mjGEOM_PLANE: "plane",
    mujoco.mjtGeom.mjGEOM_SPHERE: "sphere",
    mujoco.mjtGeom.mjGEOM_ELLIPSOID: "ellipsoid",
    mujoco.mjtGeom.mjGEOM_BOX: "box",
    mujoco.mjtGeom.mjGEOM_CYLINDER: "cylinder",
    mujoco.mjtGeom.mjGEOM_CAPSULE: "capsule",
    mujoco.mjtGeom.mjGEOM_MESH: "mesh",
}
MAX_MESH_PLANES = 24
NEAR_M = 1e-3  # near plane (z-depth, m): nothing closer to the camera is drawn, as in OpenGL


def hull_planes(vertices: np.ndarray, max_planes: int = MAX_MESH_PLANES) -> np.ndarray:
    """[P, 4] half-spaces (n, h) with n . x <= h, n unit, of the convex hull of `vertices` [V, 3] (the geom's
    frame, metres). Coplanar hull triangles merge into one plane. A hull with more than `max_planes` faces keeps
    its largest faces plus the 6 planes of its axis-aligned bounding box: a convex superset of the hull,
    bounded whatever faces are dropped, with its largest surfaces exact. Padded to `max_planes` by repeating
    the first plane (a repeated half-space changes nothing)."""
    if max_planes < 6:
        raise ValueError(f"max_planes must be >= 6 (the bounding box), got {max_planes}.")
    hull = ConvexHull(np.asarray(vertices, np.float64))
    planes: dict[tuple, list] = {}  # rounded plane -> [exact plane, area]
    for (a, b, c), eq in zip(hull.points[hull.simplices], hull.equations, strict=True):
        plane = np.array([*eq[:3], -eq[3]])
        entry = planes.setdefault(tuple(np.round(plane, 6)), [plane, 0.0])
        entry[1] += 0.5 * np.linalg.norm(np.cross(b - a, c - a))
    faces = [p for p, _ in sorted(planes.values(), key=lambda e: -e[1])]
    if len(faces) > max_planes:
        lo, hi = hull.points.min(0), hull.points.max(0)
        eye = np.eye(3)
        box = [np.array([*eye[i], hi[i]]) for i in range(3)] + [np.array([*-eye[i], -lo[i]]) for i in range(3)]
        faces = faces[: max_planes - 6] + box
    faces += [faces[0]] * (max_planes - len(faces))
    return np.asarray(faces, np.float32)


@dataclasses.dataclass(frozen=True, eq=False)  # hashed by identity: usable as a static jit argument
class RenderScene:
    """Static render data of a compiled model: for each primitive type, the ids and sizes of its visible geoms,
    plus per-geom colours and the headlight."""

    # (type name, geom ids [n], sizes [n, 3]; for meshes hull half-spaces [n, P, 4], see `hull_planes`)
    groups: tuple[tuple[str, np.ndarray, np.ndarray], ...]
    rgba: np.ndarray  # [ngeom, 4]
    mesh_bounds: np.ndarray  # [n_mesh, 6] vertex bounding box per mesh geom: centre, half extents (geom frame, m)
    headlight_ambient: float
    headlight_diffuse: float

    @classmethod
    def from_model(
        cls, model: mujoco.MjModel, geom_groups: tuple[int, ...] = (0, 1, 2), max_mesh_planes: int = MAX_MESH_PLANES
    ) -> "RenderScene":
        """Visible geoms: in `geom_groups` (MuJoCo's default visible groups) with alpha > 0."""
        rgba = np.array(model.geom_rgba, np.float32)
        with_material = model.geom_matid >= 0
        rgba[with_material] = model.mat_rgba[model.geom_matid[with_material]]
        visible = np.isin(model.geom_group, geom_groups) & (rgba[:, 3] > 0)
        unsupported = sorted({int(t) for t in model.geom_type[visible] if int(t) not in _SUPPORTED})
        if unsupported:
            names = [mujoco.mjtGeom(t).name for t in unsupported]
            raise ValueError(
                f"renderer: visible geoms of unsupported types {names}; use primitives or meshes, or hide them."
            )
        groups, mesh_bounds = [], np.zeros((0, 6), np.float32)
        for gtype, name in _SUPPORTED.items():
            ids = np.flatnonzero(visible & (model.geom_type == gtype))
            if not ids.size:
                continue
            if name == "mesh":
                # mesh_vert is in the mesh's frame, which the compiler made the geom's frame
                adr, num = model.mesh_vertadr[model.geom_dataid[ids]], model.mesh_vertnum[model.geom_dataid[ids]]
                verts = [model.mesh_vert[a : a + n] for a, n in zip(adr, num, strict=True)]
                params = np.stack([hull_planes(v, max_mesh_planes) for v in verts])
                # the traced set lies within the vertices' bounding box (`hull_planes`): bound that box
                lo, hi = np.stack([v.min(0) for v in verts]), np.stack([v.max(0) for v in verts])
                mesh_bounds = np.concatenate([(lo + hi) / 2, (hi - lo) / 2], 1)
                mesh_bounds = mesh_bounds.astype(np.float32)
            else:
                params = np.asarray(model.geom_size[ids], np.float32)
            groups.append((name, ids.astype(np.int32), params))
        return cls(
            groups=tuple(groups),
            rgba=rgba,
            mesh_bounds=mesh_bounds,
            headlight_ambient=float(model.vis.headlight.ambient[0]),
            headlight_diffuse=float(model.vis.headlight.diffuse[0]),
        )


# -- ray / primitive intersections in the geom's local frame. o, d: [..., 3]; size: [3] -------------------------
# Each type has a `_T` function (o, d, size) -> t, the ray parameter of its nearest hit (inf if none), and an
# `_N` function (o, d, size, t) -> the local normal there: the tracer tests every candidate for t and takes the
# normal of the nearest one only.
def _quadratic_min_root(a, b, c):
    """Smallest root t > 0 of a t^2 + 2 b t + c = 0 (inf if none)."""
    disc = b * b - a * c
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    t0 = (-b - sq) / a
    t1 = (-b + sq) / a
    t = jnp.where(t0 > 0, t0, jnp.where(t1 > 0, t1, _INF))
    return jnp.where(disc >= 0, t, _INF)


def _hit_point(o, d, t):
    return o + jnp.where(jnp.isfinite(t), t, 0.0)[..., None] * d


def _plane_t(o, d, size):
    t = -o[..., 2] / jnp.where(jnp.abs(d[..., 2]) > 1e-12, d[..., 2], 1e-12)
    p = o + t[..., None] * d
    finite = (size[0] <= 0) | ((jnp.abs(p[..., 0]) <= size[0]) & (jnp.abs(p[..., 1]) <= size[1]))
    hit = (t > 0) & (o[..., 2] > 0) & finite  # seen from its +z side, as MuJoCo draws it
    return jnp.where(hit, t, _INF)


def _plane_n(o, d, size, t):
    return jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0]), d.shape)


def _ellipsoid_t(o, d, radii):
    os, ds = o / radii, d / radii
    return _quadratic_min_root(jnp.sum(ds * ds, -1), jnp.sum(os * ds, -1), jnp.sum(os * os, -1) - 1.0)


def _ellipsoid_n(o, d, radii, t):
    return _hit_point(o, d, t) / (radii * radii)


def _sphere_t(o, d, size):
    return _ellipsoid_t(o, d, jnp.broadcast_to(size[0], (3,)))


def _sphere_n(o, d, size, t):
    return _ellipsoid_n(o, d, jnp.broadcast_to(size[0], (3,)), t)


def _box_t(o, d, size):
    inv = 1.0 / jnp.where(jnp.abs(d) > 1e-12, d, 1e-12)
    t_lo, t_hi = (-size - o) * inv, (size - o) * inv
    t_near = jnp.max(jnp.minimum(t_lo, t_hi), -1)
    t_far = jnp.min(jnp.maximum(t_lo, t_hi), -1)
    return jnp.where((t_near <= t_far) & (t_far > 0), jnp.where(t_near > 0, t_near, t_far), _INF)


def _box_n(o, d, size, t):
    q = _hit_point(o, d, t) / size
    axis = jnp.argmax(jnp.abs(q), -1)
    return jax.nn.one_hot(axis, 3) * jnp.sign(jnp.take_along_axis(q, axis[..., None], -1))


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


def _cylinder_t(o, d, size):
    radius, half = size[0], size[1]
    t_side = _cylinder_side(o, d, radius, half)
    caps = []
    for sign in (-1.0, 1.0):
        tc = (sign * half - o[..., 2]) / jnp.where(jnp.abs(d[..., 2]) > 1e-12, d[..., 2], 1e-12)
        p = o + tc[..., None] * d
        caps.append(jnp.where((tc > 0) & (p[..., 0] ** 2 + p[..., 1] ** 2 <= radius**2), tc, _INF))
    return jnp.minimum(t_side, jnp.minimum(*caps))


def _cylinder_n(o, d, size, t):
    half = size[1]
    p = _hit_point(o, d, t)
    on_cap = jnp.abs(jnp.abs(p[..., 2]) - half) < 1e-5 * jnp.maximum(half, 1.0)
    return jnp.where(on_cap[..., None], jnp.stack([0 * p[..., 0], 0 * p[..., 0], jnp.sign(p[..., 2])], -1),
                     p * jnp.array([1.0, 1.0, 0.0]))  # fmt: skip


def _capsule_t(o, d, size):
    radius, half = size[0], size[1]
    t = _cylinder_side(o, d, radius, half)
    for sign in (-1.0, 1.0):
        centre = jnp.array([0.0, 0.0, sign * half])
        oc = o - centre
        t = jnp.minimum(
            t, _quadratic_min_root(jnp.sum(d * d, -1), jnp.sum(oc * d, -1), jnp.sum(oc * oc, -1) - radius**2)
        )
    return t


def _capsule_n(o, d, size, t):
    half = size[1]
    p = _hit_point(o, d, t)
    return p - jnp.stack([0 * p[..., 0], 0 * p[..., 0], jnp.clip(p[..., 2], -half, half)], -1)


def _convex_crossings(o, d, planes):
    """Per plane of the half-spaces n . x <= h (planes [P, 4]): n . d [..., P] and the ray parameter t_p of the
    crossing."""
    normals, offsets = planes[:, :3], planes[:, 3]
    nd = d @ normals.T  # [N, P]
    gap = offsets - o @ normals.T  # [P], >= 0 where the origin is inside that half-space
    return nd, gap, gap / jnp.where(jnp.abs(nd) > 1e-12, nd, 1e-12)


def _convex_t(o, d, planes):
    """The intersection of half-spaces: the ray enters through the last plane it crosses inwards and leaves
    through the first it crosses outwards."""
    nd, gap, t_p = _convex_crossings(o, d, planes)
    t_near = jnp.max(jnp.where(nd < -1e-12, t_p, -_INF), -1)
    t_far = jnp.min(jnp.where(nd > 1e-12, t_p, _INF), -1)
    parallel_outside = jnp.any((jnp.abs(nd) <= 1e-12) & (gap < 0), -1)
    ok = (t_near <= t_far) & (t_far > 0) & ~parallel_outside
    return jnp.where(ok, jnp.where(t_near > 0, t_near, t_far), _INF)


def _convex_n(o, d, planes, t):
    """The normal of the entry plane (the last one crossed inwards)."""
    nd, _, t_p = _convex_crossings(o, d, planes)
    return planes[jnp.argmax(jnp.where(nd < -1e-12, t_p, -_INF), -1), :3]


_T = {
    "plane": _plane_t, "sphere": _sphere_t, "ellipsoid": _ellipsoid_t, "box": _box_t,
    "cylinder": _cylinder_t, "capsule": _capsule_t, "mesh": _convex_t,
}  # fmt: skip
_N = {
    "plane": _plane_n, "sphere": _sphere_n, "ellipsoid": _ellipsoid_n, "box": _box_n,
    "cylinder": _cylinder_n, "capsule": _capsule_n, "mesh": _convex_n,
}  # fmt: skip


def _focal(fovy_deg, height: int):
    """Focal length in pixels, fx = fy = (H/2) / tan(fovy/2)."""
    return (height / 2.0) / jnp.tan(jnp.deg2rad(fovy_deg) / 2.0)


def camera_rays(cam_pos, cam_rot, fovy_deg, height: int, width: int):
    """World-frame ray origin [3] and directions [H, W, 3] with camera-frame z = -1 (so t is z-depth)."""
    f = _focal(fovy_deg, height)
    v, u = jnp.meshgrid(jnp.arange(height, dtype=jnp.float32), jnp.arange(width, dtype=jnp.float32), indexing="ij")
    dirs = jnp.stack([(u - (width - 1) / 2.0) / f, -(v - (height - 1) / 2.0) / f, -jnp.ones_like(u)], -1)
    return cam_pos, dirs @ cam_rot.T


def _local_boxes(scene: RenderScene, name: str, params):
    """Boxes in each geom's frame that contain what the ray caster traces of it: centres [n, 3] and half
    extents [n, 3] (m); infinite planes get inf extents."""
    if name == "mesh":
        return jnp.asarray(scene.mesh_bounds[:, :3]), jnp.asarray(scene.mesh_bounds[:, 3:])
    s = params
    half = {
        "plane": lambda: jnp.where(s[:, :1] <= 0, _INF, s.at[:, 2].set(0.0)),
        "sphere": lambda: jnp.repeat(s[:, :1], 3, 1),
        "ellipsoid": lambda: s,
        "box": lambda: s,
        "cylinder": lambda: jnp.stack([s[:, 0], s[:, 0], s[:, 1]], 1),
        "capsule": lambda: jnp.stack([s[:, 0], s[:, 0], s[:, 1] + s[:, 0]], 1),
    }[name]()
    return jnp.zeros_like(half), half


_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float32)
_EDGES = np.array([(i, i | bit) for bit in (1, 2, 4) for i in range(8) if not i & bit])  # [12, 2] corner pairs


def _tile_candidates(centre, half, pos, rot, cam_pos, cam_rot, focal, height, width, tile_px, near):
    """[rows * cols, n] whether each geom (a box centre / half extents [n, 3] in its frame at pos [n, 3], rot
    [n, 3, 3]) can cover a pixel centre of each tile at z-depth beyond `near`. The part of a convex geom
    beyond the near plane lies in its box clipped there, whose projection is the convex hull of the projected
    corners and edge crossings beyond it, so inside their bounding rectangle (grown by half a pixel). Never
    drops a geom that a ray of the tile hits; a geom with infinite extent is a candidate everywhere."""
    finite = jnp.all(jnp.isfinite(half), -1)
    corners = centre[:, None] + jnp.where(finite[:, None], half, 0.0)[:, None] * _CORNERS  # [n, 8, 3]
    cam = (pos[:, None] + jnp.einsum("nij,nkj->nki", rot, corners) - cam_pos) @ cam_rot  # MuJoCo camera frame
    depth = -cam[..., 2]
    a, b = cam[:, _EDGES[:, 0]], cam[:, _EDGES[:, 1]]  # [n, 12, 3]
    da, db = depth[:, _EDGES[:, 0]], depth[:, _EDGES[:, 1]]
    crosses = (da - near) * (db - near) < 0
    w = (near - da) / jnp.where(crosses, db - da, 1.0)
    points = jnp.concatenate([cam, a + w[..., None] * (b - a)], 1)  # [n, 20, 3]
    valid = jnp.concatenate([depth >= near, crosses], 1)
    z = jnp.maximum(jnp.concatenate([depth, jnp.full_like(da, near)], 1), near)
    u = (width - 1) / 2.0 + focal * points[..., 0] / z  # column coordinate of the pixel grid
    v = (height - 1) / 2.0 - focal * points[..., 1] / z  # row coordinate
    margin = 0.5
    u_lo, u_hi = jnp.min(jnp.where(valid, u, _INF), -1) - margin, jnp.max(jnp.where(valid, u, -_INF), -1) + margin
    v_lo, v_hi = jnp.min(jnp.where(valid, v, _INF), -1) - margin, jnp.max(jnp.where(valid, v, -_INF), -1) + margin
    rows, cols = -(-height // tile_px), -(-width // tile_px)
    r0 = (jnp.arange(rows) * tile_px).astype(jnp.float32)
    c0 = (jnp.arange(cols) * tile_px).astype(jnp.float32)
    in_rows = (v_hi[None] >= r0[:, None]) & (v_lo[None] <= r0[:, None] + tile_px - 1)  # [rows, n]
    in_cols = (u_hi[None] >= c0[:, None]) & (u_lo[None] <= c0[:, None] + tile_px - 1)  # [cols, n]
    overlap = in_rows[:, None] & in_cols[None]  # [rows, cols, n]
    return (overlap | ~finite).reshape(rows * cols, -1)


def _nearest(name, params, pos, rot, origin, dirs, near, valid=None):
    """Nearest hit beyond z-depth `near` of rays dirs [N, 3] (camera z = -1, so t is z-depth) among geoms of
    one type (pos [n, 3], rot [n, 3, 3], params [n, ...]): (t [N], index k into the n geoms [N], world normal
    [N, 3]). `valid` [n] masks geoms out. Only the nearest geom's normal is computed."""
    o_local = jnp.einsum("nji,nj->ni", rot, origin[None] - pos)  # R^T (o - p)
    d_local = jnp.einsum("nji,rj->rni", rot, dirs)  # [N, n, 3]
    t = jax.vmap(_T[name], in_axes=(0, 1, 0), out_axes=1)(o_local, d_local, params)
    keep = t > near
    t = jnp.where(keep if valid is None else keep & valid[None], t, _INF)
    k = jnp.argmin(t, axis=1)
    t_k = jnp.take_along_axis(t, k[:, None], 1)[:, 0]
    d_k = jnp.take_along_axis(d_local, k[:, None, None], 1)[:, 0]
    n_k = jax.vmap(_N[name])(o_local[k], d_k, params[k], t_k)
    return t_k, k, jnp.einsum("rij,rj->ri", rot[k], n_k)


def _trace_tile(groups, origin, dirs, candidates, chunk: int, near: float):
    """The nearest hit of one tile's rays dirs [N, 3] over all groups -> (t [N], geom id [N], normal [N, 3]).

    `groups`: (name, ids, params, pos, rot) per group; `candidates`: per group, None (test every geom) or a [n]
    mask of the geoms that may cover one of the tile's pixels. Candidates are tested `chunk` at a time, in
    geom order, until none is left, so the result is the one of testing every geom (same ties, same ids)."""
    best = (jnp.full(dirs.shape[:1], _INF), jnp.full(dirs.shape[:1], -1, jnp.int32), jnp.zeros_like(dirs))

    def keep_closer(best, t, gid, normal):
        closer = t < best[0]
        return (
            jnp.where(closer, t, best[0]),
            jnp.where(closer, gid, best[1]),
            jnp.where(closer[:, None], normal, best[2]),
        )

    for (name, ids, params, pos, rot), mask in zip(groups, candidates, strict=True):
        ids = jnp.asarray(ids)
        if mask is None:
            t, k, normal = _nearest(name, params, pos, rot, origin, dirs, near)
            best = keep_closer(best, t, ids[k], normal)
            continue
        n = ids.shape[0]
        count = jnp.sum(mask)
        # the candidates' indices in geom order, then padding (masked out by `valid`); XLA's CPU sort was slower
        order = jnp.nonzero(mask, size=n + (-n) % chunk, fill_value=0)[0]

        def body(carry, ids=ids, name=name, params=params, pos=pos, rot=rot, order=order, count=count):
            start, best = carry
            sel = jax.lax.dynamic_slice(order, (start,), (chunk,))
            valid = start + jnp.arange(chunk) < count
            t, k, normal = _nearest(name, params[sel], pos[sel], rot[sel], origin, dirs, near, valid)
            return start + chunk, keep_closer(best, t, ids[sel][k], normal)

        best = jax.lax.while_loop(lambda carry, count=count: carry[0] < count, body, (jnp.int32(0), best))[1]
    return best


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
    tile_px: int = 8,
    tiles_per_step: int = 16,
    chunk: int = 4,
    cull: bool = False,
    near: float = NEAR_M,
    rgba: jax.Array | None = None,
    geom_size: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """One camera of one state -> (rgb uint8 [H, W, 3], depth float32 [H, W] metres, geom id int32 [H, W]).

    geom_xpos [ngeom, 3], geom_xmat [ngeom, 3, 3] or [ngeom, 9] (mjData / mjx.Data); cam_pos [3] and cam_rot
    [3, 3] (MuJoCo camera axes in the world); `rgba` [ngeom, 4] and `geom_size` [ngeom, 3] override the
    model's colours and sizes (per-episode palettes and object sizes; visibility, geom types and mesh shapes
    stay the compiled scene's). Vmap over envs and cameras for batches.

    Pixels are traced in square tiles of `tile_px`, `tiles_per_step` tiles at a time (`lax.map`, bounding
    memory). With `cull`, each type group of more than `chunk` geoms is culled per tile: only geoms whose
    bounding box, clipped at the `near` plane, projects onto the tile are tested, `chunk` at a time, the tiles
    traced in order of their candidate count (tiles traced together loop in lockstep). Geom ids
    and depth are those of testing every geom (tests); the shading of a few edge pixels can differ by rounding,
    so culling stays opt-in until the committed demo set, whose frames must re-render bit for bit, is
    re-rendered with it.
    """
    geom_xpos = jnp.asarray(geom_xpos, jnp.float32)
    geom_xmat = jnp.asarray(geom_xmat, jnp.float32).reshape(-1, 3, 3)
    cam_pos, cam_rot = jnp.asarray(cam_pos, jnp.float32), jnp.asarray(cam_rot, jnp.float32)
    origin, grid = camera_rays(cam_pos, cam_rot, fovy_deg, height, width)
    # [tiles, tile_px^2, 3]: the image padded to whole tiles (the padding rays are traced, then cropped)
    rows, cols = -(-height // tile_px), -(-width // tile_px)
    grid = jnp.pad(grid, ((0, rows * tile_px - height), (0, cols * tile_px - width), (0, 0)), mode="edge")
    dirs = grid.reshape(rows, tile_px, cols, tile_px, 3).transpose(0, 2, 1, 3, 4).reshape(rows * cols, -1, 3)
    sizes = None if geom_size is None else jnp.asarray(geom_size, jnp.float32)
    focal = _focal(fovy_deg, height)
    groups, culled = [], []
    for name, ids, params in scene.groups:
        params = jnp.asarray(params if sizes is None or name == "mesh" else sizes[ids])
        pos, rot = geom_xpos[ids], geom_xmat[ids]
        groups.append((name, ids, params, pos, rot))
        if cull and len(ids) > chunk:
            centre, half = _local_boxes(scene, name, params)
            culled.append(
                _tile_candidates(centre, half, pos, rot, cam_pos, cam_rot, focal, height, width, tile_px, near)
            )
        else:
            culled.append(None)
    masks = [m for m in culled if m is not None]
    if masks:
        # Tiles traced together run their candidate loops in lockstep, as long as the tile with the most: trace
        # them in order of their loop count, so each batch holds tiles of similar counts (the same per-tile
        # computation, in another order).
        loops = sum(-(-jnp.sum(m, -1) // chunk) for m in masks)
        order = jnp.argsort(loops)
        dirs, culled = dirs[order], [None if m is None else m[order] for m in culled]
    # (a None entry is an empty pytree: lax.map passes it through to `_trace_tile` as None)
    t, ids, normals = jax.lax.map(
        lambda xs: _trace_tile(groups, origin, xs[0], xs[1], chunk, near), (dirs, culled), batch_size=tiles_per_step
    )
    if masks:
        unsort = jnp.argsort(order)
        t, ids, normals = t[unsort], ids[unsort], normals[unsort]

    def untile(x):  # [tiles, tile_px^2, ...] -> [H * W, ...] in row-major pixel order
        x = x.reshape(rows, cols, tile_px, tile_px, *x.shape[2:]).swapaxes(1, 2)
        return x.reshape(rows * tile_px, cols * tile_px, *x.shape[4:])[:height, :width].reshape(
            height * width, *x.shape[4:]
        )

    t, ids, normals = untile(t), untile(ids), untile(normals)
    dirs = grid[:height, :width].reshape(-1, 3)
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
