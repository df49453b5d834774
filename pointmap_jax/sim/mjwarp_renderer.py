"""MuJoCo Warp's batched BVH ray tracer behind the kitchen's cameras: `make_env(..., renderer="mjwarp")`.

The physics stays MJX's JAX implementation; only the frames come from MuJoCo Warp (`mjx.render`, through
`warp-lang`, the `mjwarp` extra). It renders a *render model*: the env's compiled kitchen plus one world
camera per env camera (`rig.CAMERAS`, at `rig.FOVY_DEG`), whose poses are written into the render data per
world each call (the third-person cameras' episode poses, the wrist camera's pose from the hand), with the
episode's palette and geom sizes as per-world model fields. Geoms keep their ids (cameras are not geoms),
so the geom ids it returns are the physics model's. MuJoCo Warp traces meshes exactly (through a BVH),
where the JAX renderer traces their convex hulls, and it shades with the model's lights, so its frames
differ from `renderer.render`'s while depth and geom ids agree with MuJoCo's own renderer (tests).

Batching: a MuJoCo Warp render context serves a fixed number of worlds, so `WarpCameras.render` is written
for one state and gets its batched form from a custom vmap rule, which renders the whole batch in one call
with a context made (once per batch size, on the host at trace time) for that many worlds. `jax.vmap` of
`KitchenEnv.observe`, as every caller uses it, is therefore one MuJoCo Warp launch; an unbatched call is a
batch of one. One level of vmap is supported (MuJoCo Warp's own rule flattens nested vmaps into worlds, which
a context of fixed size cannot follow).

Output contract (as `renderer.render`): per camera, RGB uint8 [H, W, 3], metric z-depth float32 [H, W] with
0 where no geom is hit within [`renderer.NEAR_M`, `rig.MAX_DEPTH_M`], geom id int32 [H, W] (-1: none).
"""

import importlib.util

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from pointmap_jax.sim import cameras as rig
from pointmap_jax.sim.renderer import NEAR_M

RENDER_CAMERA_PREFIX = "render_"  # the render model's world cameras: render_<env camera name>


def warp_available() -> bool:
    """Whether warp-lang (MuJoCo Warp's kernel compiler) is installed."""
    return importlib.util.find_spec("warp") is not None


def render_model(xml: str, geom_visible: np.ndarray, cameras: tuple[str, ...] = rig.CAMERAS) -> mujoco.MjModel:
    """The kitchen model `xml` as MuJoCo Warp renders it: one world camera per name in `cameras` (fovy from
    `rig.FOVY_DEG`; their poses are overwritten per call), geoms the env does not draw (`geom_visible` [ngeom]
    False: groups past 2 or alpha 0) moved to group 5, which the render context leaves out, and the clip planes
    at `NEAR_M` and `rig.MAX_DEPTH_M` (MuJoCo scales them by the model's extent)."""
    spec = mujoco.MjSpec.from_string(xml)
    for name in cameras:
        spec.worldbody.add_camera(name=RENDER_CAMERA_PREFIX + name, fovy=rig.FOVY_DEG[name])
    model = spec.compile()
    if len(geom_visible) != model.ngeom:
        raise ValueError(f"geom_visible has {len(geom_visible)} entries for a model of {model.ngeom} geoms.")
    model.geom_group[~np.asarray(geom_visible, bool)] = 5
    model.vis.map.znear = NEAR_M / model.stat.extent
    model.vis.map.zfar = rig.MAX_DEPTH_M / model.stat.extent
    return model


class WarpCameras:
    """MuJoCo Warp rendering of a kitchen's cameras at `image_size` x `image_size` (see the module docstring).

    `model`: the render model (`render_model`). Every world camera named `render_<name>` is rendered, in
    `cameras` order; the rest of the model's cameras (the wrist camera of the arm's MJCF) are inactive."""

    def __init__(self, model: mujoco.MjModel, image_size: int, cameras: tuple[str, ...] = rig.CAMERAS):
        if not warp_available():
            raise ImportError(
                "renderer='mjwarp' needs warp-lang (MuJoCo Warp's kernels): pip install 'pointmap_jax[mjwarp]' "
                "(warp-lang==1.18.0, the version mujoco-mjx 3.17 pins), or use renderer='jax'."
            )
        import warp
        from mujoco import mjx

        # no device banner and no per-module load lines in every process's logs (warnings and errors still show)
        warp.config.quiet, warp.config.log_level = True, warp.LOG_WARNING
        if (model.light_bodyid != 0).any():
            raise ValueError("WarpCameras: lights must be fixed in the world (their poses are computed once).")
        self.model, self.image_size, self.cameras = model, image_size, tuple(cameras)
        self.camera_ids = np.asarray([model.camera(RENDER_CAMERA_PREFIX + c).id for c in self.cameras])
        self.mjx_model = mjx.put_model(model, impl="warp")
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        self._light_xpos = np.asarray(data.light_xpos, np.float32)
        self._light_xdir = np.asarray(data.light_xdir, np.float32)
        # one world's MuJoCo Warp data, on the host (made here, outside any trace); render reads only the poses
        # set per call
        self._template = jax.device_get(mjx.make_data(model, impl="warp"))
        self._contexts: dict[int, object] = {}
        self.render = self._batched_render()

    def context(self, nworld: int):
        """The render context for `nworld` worlds (made on first use: host-side BVH and buffers)."""
        if nworld not in self._contexts:
            from mujoco import mjx

            self._contexts[nworld] = mjx.create_render_context(
                mjm=self.model, nworld=nworld, cam_res=(self.image_size, self.image_size), use_textures=False,
                use_shadows=False, render_rgb=True, render_depth=True, render_seg=True,
                enabled_geom_groups=[0, 1, 2], cam_active=[int(i) for i in self.camera_ids],
            )  # fmt: skip
        return self._contexts[nworld]

    def _batched_render(self):
        """render(geom_xpos [G, 3], geom_xmat [G, 3, 3], cam_pos [C, 3], cam_rot [C, 3, 3], rgba [G, 4],
        geom_size [G, 3]) -> (rgb uint8 [C, H, W, 3], depth float32 [C, H, W] m, geom id int32 [C, H, W]), world
        frame, MuJoCo camera axes (`cam_rot` columns), C = len(cameras); vmappable once (see the module)."""

        @jax.custom_batching.custom_vmap
        def render(geom_xpos, geom_xmat, cam_pos, cam_rot, rgba, geom_size):
            out = self.render_worlds(*(x[None] for x in (geom_xpos, geom_xmat, cam_pos, cam_rot, rgba, geom_size)))
            return tuple(o[0] for o in out)

        @render.def_vmap
        def render_vmap(axis_size, in_batched, *args):
            pairs = zip(args, in_batched, strict=True)
            args = [a if b else jnp.broadcast_to(a, (axis_size, *a.shape)) for a, b in pairs]
            return self.render_worlds(*args), (True, True, True)

        return render

    def render_worlds(self, geom_xpos, geom_xmat, cam_pos, cam_rot, rgba, geom_size):
        """`render` for a batch of B worlds: every argument with a leading [B] axis; one MuJoCo Warp launch."""
        from mujoco import mjx

        nworld = geom_xpos.shape[0]
        ctx = self.context(nworld)
        template, ids = self._template, jnp.asarray(self.camera_ids)
        light = {"_impl.light_xpos": jnp.asarray(self._light_xpos), "_impl.light_xdir": jnp.asarray(self._light_xdir)}

        def one_world(geom_xpos, geom_xmat, cam_pos, cam_rot, rgba, geom_size):
            model = self.mjx_model.replace(geom_rgba=rgba, geom_size=geom_size)
            data = template.replace(
                geom_xpos=geom_xpos, geom_xmat=geom_xmat.reshape(-1, 3, 3),
                cam_xpos=jnp.asarray(template.cam_xpos).at[ids].set(cam_pos),
                cam_xmat=jnp.asarray(template.cam_xmat).at[ids].set(cam_rot),
            ).tree_replace(light)  # fmt: skip
            data = mjx.refit_bvh(model, data, ctx.pytree())
            return mjx.render_with_segmentation(model, data, ctx.pytree())[:3]

        # MJX's own vmap rule turns this into one launch over the context's worlds (and broadcasts the data's
        # per-world fields)
        args = (geom_xpos, geom_xmat, cam_pos, cam_rot, rgba, geom_size)
        packed_rgb, raw_depth, seg = jax.vmap(one_world)(*(jnp.asarray(x, jnp.float32) for x in args))
        size = self.image_size
        # packed buffers [B, pixels of every active camera]; each camera's block at its address, row-major
        warp_ctx = _warp_context(ctx)
        rgb_adr, depth_adr = warp_ctx.rgb_adr.numpy(), warp_ctx.depth_adr.numpy()
        seg_adr = warp_ctx.seg_adr.numpy()
        pixels = size * size
        rgb, depth, geom = [], [], []
        # the context lists its active cameras in model order: each of ours at its rank among them
        for c in np.searchsorted(np.sort(self.camera_ids), self.camera_ids):
            packed = packed_rgb[:, rgb_adr[c] : rgb_adr[c] + pixels].reshape(nworld, size, size)
            # uint32 0xAARRGGBB per pixel
            channels = [(packed >> shift) & 0xFF for shift in (16, 8, 0)]
            rgb.append(jnp.stack(channels, -1).astype(jnp.uint8))
            ids_c = seg[:, seg_adr[c] : seg_adr[c] + pixels].reshape(nworld, size, size, 2)
            hit = (ids_c[..., 0] >= 0) & (ids_c[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))
            geom.append(jnp.where(hit, ids_c[..., 0], -1).astype(jnp.int32))
            z = raw_depth[:, depth_adr[c] : depth_adr[c] + pixels].reshape(nworld, size, size)
            # a missed ray writes no depth (the buffer keeps what it held): only hit pixels carry one
            depth.append(jnp.where(hit & (z <= rig.MAX_DEPTH_M), z, 0.0).astype(jnp.float32))
        return jnp.stack(rgb, 1), jnp.stack(depth, 1), jnp.stack(geom, 1)


def _warp_context(ctx):
    from mujoco.mjx.warp import render_context

    return render_context.get(ctx.pytree())
