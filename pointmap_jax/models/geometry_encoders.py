"""Geometry inputs of the model and their encoders (paper §2-4 and its baselines), all inside jit.

Per camera slot, from raw depth [B, H, W] (metres), intrinsics [B, 3, 3], cam_to_base [B, 4, 4] and
ee_pos [B, 3], at model resolution (depth resized like the RGB image, K adjusted to match):

| kind            | input per pixel                                | encoder                                   |
| --------------- | ---------------------------------------------- | ----------------------------------------- |
| `pointmap`      | P_EE or P_base (3 ch, `normalize_pointmap`)    | SigLIP tower (RGB architecture)           |
| `plucker`       | ray direction d, moment m / scale (6 ch)       | learnable 1x1 conv 6 -> 3, SigLIP tower   |
| `plucker_depth` | Plücker + depth / depth_scale_m (7 ch)         | learnable 1x1 conv 7 -> 3, SigLIP tower   |
| `depth`         | depth / depth_scale_m (1 ch)                   | learnable 1x1 conv 1 -> 3, SigLIP tower   |
| `pointcloud`    | `num_points` valid pixels' points per camera   | shared-MLP set encoder, max-pooled        |

Invalid pixels (no depth, broken calibration) are exactly 0 in every channel: the "no geometry" value.
With `init="rgb"` a SigLIP geometry tower starts as a copy of the RGB tower (including its projection head).
`fusion="add"` sums each camera's geometry tokens onto its RGB tokens (no new tokens); `fusion="concat"`
appends them to the prefix after that camera's RGB tokens (point clouds can only concat).
"""

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp
from flax import nnx

from pointmap_jax import geometry as geo
from pointmap_jax.models import params as P
from pointmap_jax.models.siglip import SigLIP, SiglipConfig

Kind = Literal["none", "pointmap", "plucker", "plucker_depth", "depth", "pointcloud"]

# Top-level parameter subtree of each kind (mirrors `PaliGemma/img/...` for the SigLIP towers).
TOWER_NAMES = {
    "pointmap": "PointmapTower",
    "plucker": "PluckerTower",
    "plucker_depth": "PluckerDepthTower",
    "depth": "DepthTower",
    "pointcloud": "PointCloudEncoder",
}
IN_CHANNELS = {  # input channels per SigLIP-tower kind
    "pointmap": 3,
    "plucker": 6,
    "plucker_depth": 7,
    "depth": 1,
}


@dataclasses.dataclass(frozen=True)
class GeometryConfig:
    """Which geometry the model sees and how it is fused. The normalisation constants are fixed per
    checkpoint (they are written to its assets): points and Plücker moments as clip(x / scale_m, -clip, clip),
    depth as clip(depth / depth_scale_m, 0, clip)."""

    kind: Kind = "none"
    frame: Literal["ee", "base"] = "ee"
    fusion: Literal["add", "concat"] = "add"
    init: Literal["rgb", "scratch"] = "rgb"
    scale_m: float = geo.POINTMAP_SCALE_M
    clip: float = geo.POINTMAP_CLIP
    depth_scale_m: float = 2.0
    num_points: int = 1024
    pointcloud_tokens: int = 8
    pointcloud_hidden: int = 256

    def __post_init__(self) -> None:
        if self.kind not in ("none", *TOWER_NAMES):
            raise ValueError(f"GeometryConfig.kind must be one of {['none', *TOWER_NAMES]}, got {self.kind!r}.")
        if self.frame not in ("ee", "base"):
            raise ValueError(f"GeometryConfig.frame must be 'ee' or 'base', got {self.frame!r}.")
        if self.fusion not in ("add", "concat"):
            raise ValueError(f"GeometryConfig.fusion must be 'add' or 'concat', got {self.fusion!r}.")
        if self.init not in ("rgb", "scratch"):
            raise ValueError(f"GeometryConfig.init must be 'rgb' or 'scratch', got {self.init!r}.")
        if self.kind == "pointcloud" and self.fusion != "concat":
            raise ValueError("GeometryConfig: kind='pointcloud' produces set tokens and needs fusion='concat'.")

    @property
    def enabled(self) -> bool:
        return self.kind != "none"

    @property
    def tower_name(self) -> str | None:
        return TOWER_NAMES.get(self.kind)

    @property
    def uses_ee(self) -> bool:
        return self.kind in ("pointmap", "pointcloud") and self.frame == "ee"

    def new_params_regex(self) -> str | None:
        """Paths that an openpi checkpoint cannot provide (initialised as configured when loading)."""
        return None if not self.enabled else f"{self.tower_name}/.*"

    def assets(self) -> dict:
        """The conventions a checkpoint must carry so that serving computes the same inputs."""
        return {
            **dataclasses.asdict(self),
            "depth_units": "metres (z-depth along the optical axis)",
            "camera_frame": "OpenCV (+x right, +y down, +z forward)",
            "extrinsics": "cam_to_base 4x4",
            "pixel_convention": "pixel (row i, col j) has (u, v) = (j, i), integer coordinates at centres",
        }


def geometry_input(
    cfg: GeometryConfig,
    depth: jax.Array,
    intrinsics: jax.Array,
    cam_to_base: jax.Array,
    ee_pos: jax.Array | None,
    hw: tuple[int, int],
    pad: geo.Pad = "centre",
) -> tuple[jax.Array, jax.Array]:
    """One camera slot's dense geometry input at model resolution -> (channels [B, h, w, C], valid [B, h, w]).

    Depth is resized with nearest-neighbour + pad (`resize_depth_with_pad`) and K adjusted, exactly like the
    RGB image's resize_with_pad (the same `pad` placement as the model's RGB), before anything is unprojected.
    """
    depth, k = geo.resize_depth_with_pad(depth.astype(jnp.float32), intrinsics.astype(jnp.float32), hw, pad)
    cam_to_base = cam_to_base.astype(jnp.float32)
    frame = cfg.frame if cfg.kind in ("pointmap", "pointcloud") else "base"
    points, valid = geo.pointmap(depth, k, cam_to_base, ee_pos if frame == "ee" else None, frame=frame)
    if cfg.kind in ("pointmap", "pointcloud"):
        return geo.normalize_pointmap(points, valid, scale=cfg.scale_m, clip=cfg.clip), valid
    depth_channel = jnp.where(valid, jnp.clip(depth / cfg.depth_scale_m, 0.0, cfg.clip), 0.0)[..., None]
    if cfg.kind == "depth":
        return depth_channel, valid
    rays = geo.plucker_rays(k, cam_to_base, *hw)
    calib_ok = jnp.all(jnp.isfinite(k), axis=(-2, -1)) & jnp.all(jnp.isfinite(cam_to_base), axis=(-2, -1))
    rays = jnp.concatenate([rays[..., :3], jnp.clip(rays[..., 3:] / cfg.scale_m, -cfg.clip, cfg.clip)], axis=-1)
    rays = jnp.where(calib_ok[:, None, None, None], jnp.nan_to_num(rays), 0.0)
    if cfg.kind == "plucker":
        return rays, jnp.broadcast_to(calib_ok[:, None, None], rays.shape[:-1])
    return jnp.concatenate([rays, depth_channel], axis=-1), valid


class SiglipGeometryTower(SigLIP):
    """A SigLIP tower of the RGB tower's architecture (same leaf paths as `PaliGemma/img/...`), with a
    learnable 1x1 conv `input_proj` (C -> 3) in front when the input does not have 3 channels."""

    def __init__(
        self, kind: str, siglip: SiglipConfig, out_width: int, *, dtype: str, remat_policy, attention="einsum", rngs
    ) -> None:
        super().__init__(siglip, out_width, dtype=dtype, remat_policy=remat_policy, attention=attention, rngs=rngs)
        channels = IN_CHANNELS[kind]
        if channels != 3:
            self.input_proj = P.ParamGroup(
                kernel=P.init(jax.nn.initializers.lecun_normal(), rngs, (channels, 3)), bias=P.zeros((3,))
            )

    def __call__(self, inputs: jax.Array) -> jax.Array:
        """inputs [N, 224, 224, C] -> tokens [N, 256, out_width]."""
        x = inputs.astype(jnp.float32)
        if hasattr(self, "input_proj"):
            proj = self.input_proj
            x = x @ P.param_value(proj.kernel).astype(jnp.float32) + P.param_value(proj.bias).astype(jnp.float32)
        return super().__call__(x)


class PointCloudEncoder(nnx.Module):
    """PointNet-style set encoder: shared MLP per point (3 -> hidden/2 -> hidden), masked max-pool over the
    camera's points, then a linear map to `num_tokens` tokens of the LLM width."""

    def __init__(self, cfg: GeometryConfig, out_width: int, *, rngs: nnx.Rngs) -> None:
        hidden, lecun = cfg.pointcloud_hidden, jax.nn.initializers.lecun_normal()
        self.num_tokens, self.out_width = cfg.pointcloud_tokens, out_width
        self.Dense_0 = P.ParamGroup(kernel=P.init(lecun, rngs, (3, hidden // 2)), bias=P.zeros((hidden // 2,)))
        self.Dense_1 = P.ParamGroup(kernel=P.init(lecun, rngs, (hidden // 2, hidden)), bias=P.zeros((hidden,)))
        self.head = P.ParamGroup(
            kernel=P.init(lecun, rngs, (hidden, cfg.pointcloud_tokens * out_width)),
            bias=P.zeros((cfg.pointcloud_tokens * out_width,)),
        )

    def __call__(self, points: jax.Array, mask: jax.Array) -> jax.Array:
        """points [N, M, 3] (normalised), mask [N, M] -> tokens [N, num_tokens, out_width] (float32)."""
        p = P.module_arrays(self)
        x = jax.nn.gelu(points @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"])
        x = jax.nn.gelu(x @ p["Dense_1"]["kernel"] + p["Dense_1"]["bias"])
        pooled = jnp.max(jnp.where(mask[..., None], x, -jnp.inf), axis=1)
        pooled = jnp.where(jnp.any(mask, axis=1)[:, None], pooled, 0.0)  # a camera with no valid point
        tokens = pooled @ p["head"]["kernel"] + p["head"]["bias"]
        return tokens.reshape(points.shape[0], self.num_tokens, self.out_width)


def make_geometry_encoder(
    cfg: GeometryConfig,
    siglip: SiglipConfig,
    out_width: int,
    *,
    dtype: str,
    remat_policy,
    attention: str = "einsum",
    rngs: nnx.Rngs,
) -> nnx.Module:
    if cfg.kind == "pointcloud":
        return PointCloudEncoder(cfg, out_width, rngs=rngs)
    return SiglipGeometryTower(
        cfg.kind, siglip, out_width, dtype=dtype, remat_policy=remat_policy, attention=attention, rngs=rngs
    )


class GeometryFusion:
    """The geometry side of a policy (mixed into `Pi0` and `SmolVLA`): builds the configured encoder's inputs
    from raw depth and calibration, runs it, and fuses its tokens with the RGB tower's.

    The policy provides `config` (with `geometry`, `image_keys`, `image_resolution`), `rgb_tower` (its SigLIP
    tower), `image_pad` (where its RGB resize puts the padding) and `embed_images(obs)` (per-slot RGB tokens).
    """

    image_pad: geo.Pad

    @property
    def geometry_encoder(self) -> nnx.Module | None:
        name = self.config.geometry.tower_name
        return None if name is None else getattr(self, name)

    def init_geometry_from_rgb(self) -> list[str]:
        """Copies the RGB tower's parameters (head / connector included) into the geometry tower (same relative
        paths); extra geometry parameters (a 1x1 input conv) keep their init. Call it again after loading RGB
        weights from a checkpoint. Returns the copied relative paths."""
        encoder = self.geometry_encoder
        if encoder is None or self.config.geometry.kind == "pointcloud":
            return []
        targets = dict(P.iter_params(encoder))
        copied = []
        for path, param in P.iter_params(self.rgb_tower):
            value = P.param_value(param)
            if not isinstance(value, jax.ShapeDtypeStruct):
                value = jnp.array(value, copy=True)  # distinct buffers: the train step donates both
            P.set_param_value(targets[path], value)
            copied.append(path)
        return copied

    def geometry_inputs(self, obs) -> dict[str, tuple[jax.Array, jax.Array]]:
        """Per image slot, the encoder input at model resolution (`config.image_resolution`, 224 x 224 for openpi
        models): (channels [B, H, W, C], valid [B, H, W]).

        Computed from the observation's raw depth, intrinsics, cam_to_base (and ee_pos) -- never precomputed.
        """
        cfg = self.config.geometry
        for field in ("depth", "intrinsics", "cam_to_base"):
            given = getattr(obs, field) or {}
            missing = [k for k in self.config.image_keys if k not in given]
            if missing:
                raise ValueError(
                    f"Geometry kind {cfg.kind!r} needs Observation.{field} for every image slot; missing: {missing}. "
                    "A camera without depth is given with zero depth and mask False."
                )
        if cfg.kind != "depth" and cfg.uses_ee and obs.ee_pos is None:
            raise ValueError(f"Geometry kind {cfg.kind!r} with frame='ee' needs Observation.ee_pos [B, 3].")
        return {
            k: geometry_input(
                cfg,
                obs.depth[k],
                obs.intrinsics[k],
                obs.cam_to_base[k],
                obs.ee_pos,
                self.config.image_resolution,
                self.image_pad,
            )
            for k in self.config.image_keys
        }

    def _geometry_tokens(self, obs, key: jax.Array) -> list[jax.Array]:
        """Per slot, the geometry tokens [B, T_g, width] (one batched encoder call over all slots)."""
        cfg, keys = self.config.geometry, self.config.image_keys
        inputs = self.geometry_inputs(obs)
        channels = jnp.concatenate([inputs[k][0] for k in keys], axis=0)
        if cfg.kind == "pointcloud":
            valid = jnp.concatenate([inputs[k][1] for k in keys], axis=0)
            points, mask = geo.sample_point_cloud(channels, valid, cfg.num_points, key)
            tokens = self.geometry_encoder(points, mask)
        else:
            tokens = self.geometry_encoder(channels)
        return list(jnp.split(tokens, len(keys), axis=0))

    def embed_cameras(self, obs, geometry_key: jax.Array | None = None) -> list[list[jax.Array]]:
        """Per image slot, its token blocks in prefix order: [rgb (+ geometry if fused by add)] or, with
        fusion='concat', [rgb, geometry]. geometry_key drives point-cloud sampling (default: fixed)."""
        rgb = self.embed_images(obs)
        cfg = self.config.geometry
        if not cfg.enabled:
            return [[t] for t in rgb]
        key = jax.random.key(0) if geometry_key is None else geometry_key
        geom = self._geometry_tokens(obs, key)
        if cfg.fusion == "add":
            return [[r + g.astype(r.dtype)] for r, g in zip(rgb, geom, strict=True)]
        return [[r, g.astype(r.dtype)] for r, g in zip(rgb, geom, strict=True)]
