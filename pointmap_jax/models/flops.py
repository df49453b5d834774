"""Analytic matmul FLOP counts of pi0 / pi0.5 (2 FLOPs per multiply-add), for MFU reporting.

Counts every matmul / einsum of the forward pass (patch embedding, SigLIP blocks and head, Gemma projections,
attention logits and values over all keys, GeGLU MLPs, action/time projections); elementwise work (norms,
softmax, RoPE, activations) is excluded. A training step is 3x the forward pass (forward + backward);
rematerialisation's recomputation is not counted, as is conventional for MFU.
"""

from pointmap_jax.models.gemma import GemmaConfig
from pointmap_jax.models.geometry_encoders import IN_CHANNELS
from pointmap_jax.models.pi0 import Pi0Config
from pointmap_jax.models.siglip import SiglipConfig


def siglip_flops(cfg: SiglipConfig, out_width: int, num_images: int, in_channels: int = 3) -> int:
    t, w, m = cfg.num_tokens, cfg.width, cfg.mlp_dim
    per_layer = 2 * t * w * w * 4 + 2 * 2 * t * t * w + 2 * 2 * t * w * m
    embed = 2 * t * cfg.patch_size**2 * in_channels * w
    head = 2 * t * w * out_width
    return num_images * (embed + cfg.depth * per_layer + head)


def gemma_flops(
    configs: tuple[GemmaConfig, ...], tokens: tuple[int, ...], keys: int, adarms: tuple[bool, ...] | None = None
) -> int:
    """Expert i runs `tokens[i]` queries; every query attends `keys` keys (prefix + suffix, or cache + new).
    Adaptive norms (`adarms[i]`) add one conditioning Dense (width -> 3 width) per norm and example."""
    total = 0
    for i, (cfg, t) in enumerate(zip(configs, tokens, strict=True)):
        if t == 0:
            continue
        if adarms is not None and adarms[i]:
            total += (2 * cfg.depth + 1) * 2 * cfg.width * 3 * cfg.width
        n, k, d, h = cfg.num_heads, cfg.num_kv_heads, cfg.width, cfg.head_dim
        proj = 2 * t * d * (n * h + 2 * k * h) + 2 * t * n * h * d
        attn = 2 * 2 * t * keys * n * h
        mlp = 3 * 2 * t * d * cfg.mlp_dim
        total += cfg.depth * (proj + attn + mlp)
    return total


def _suffix_proj_flops(config: Pi0Config, horizon: int) -> int:
    w, a = config.action_expert.width, config.action_dim
    flops = 2 * horizon * a * w * 2  # action_in_proj, action_out_proj
    if config.pi05:
        flops += 2 * 2 * w * w  # time MLP on one vector per example
    else:
        flops += 2 * a * w + 2 * horizon * (2 * w * w + w * w)  # state_proj, action-time MLP
    return flops


def geometry_tokens_per_camera(config: Pi0Config) -> int:
    """Extra prefix tokens per camera: only with fusion='concat'."""
    geo = config.geometry
    if not geo.enabled or geo.fusion != "concat":
        return 0
    return geo.pointcloud_tokens if geo.kind == "pointcloud" else config.siglip.num_tokens


def geometry_encoder_flops(config: Pi0Config, num_images: int) -> int:
    geo = config.geometry
    if not geo.enabled:
        return 0
    if geo.kind == "pointcloud":
        h = geo.pointcloud_hidden
        per_point = 2 * (3 * (h // 2) + (h // 2) * h)
        return num_images * (geo.num_points * per_point + 2 * h * geo.pointcloud_tokens * config.paligemma.width)
    channels = IN_CHANNELS[geo.kind]
    size = config.siglip.image_size
    proj = 0 if channels == 3 else num_images * 2 * size * size * channels * 3
    return proj + siglip_flops(config.siglip, config.paligemma.width, num_images)


def prefix_len(config: Pi0Config) -> int:
    per_camera = config.siglip.num_tokens + geometry_tokens_per_camera(config)
    return len(config.image_keys) * per_camera + config.max_token_len


def suffix_len(config: Pi0Config) -> int:
    return config.action_horizon + (0 if config.pi05 else 1)


def _vision_flops(config: Pi0Config) -> int:
    cameras = len(config.image_keys)
    return siglip_flops(config.siglip, config.paligemma.width, cameras) + geometry_encoder_flops(config, cameras)


def forward_flops(config: Pi0Config, batch: int) -> int:
    """One joint prefix + suffix forward (the training loss), per batch."""
    pre, suf = prefix_len(config), suffix_len(config)
    vision = _vision_flops(config)
    llm = gemma_flops((config.paligemma, config.action_expert), (pre, suf), pre + suf, (False, config.pi05))
    return batch * (vision + llm + _suffix_proj_flops(config, config.action_horizon))


def train_step_flops(config: Pi0Config, batch: int) -> int:
    return 3 * forward_flops(config, batch)


def sample_flops(config: Pi0Config, batch: int, num_steps: int = 10) -> int:
    """sample_actions: the prefix pass once, then `num_steps` suffix passes over the cached prefix."""
    pre, suf = prefix_len(config), suffix_len(config)
    vision = _vision_flops(config)
    prefill = gemma_flops((config.paligemma, config.action_expert), (pre, 0), pre)
    step = gemma_flops((config.paligemma, config.action_expert), (0, suf), pre + suf, (False, config.pi05))
    return batch * (vision + prefill + num_steps * (step + _suffix_proj_flops(config, config.action_horizon)))
