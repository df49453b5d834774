"""SigLIP ViT image encoder as PaliGemma / openpi use it (big_vision `vit.py` semantics).

Patch conv (float32) -> + learned position embedding (float32) -> cast to the compute dtype -> pre-LN
encoder blocks (scanned, stacked params) -> final LayerNorm -> per-token `head` projection to the LLM
width. No pooling: a 224 x 224 image with 14 x 14 patches gives 256 tokens.

SmolVLM's vision tower (SmolVLA) is the same network with a different connector: `pixel_shuffle = s` folds
each s x s block of neighbouring tokens into one token of s^2 x width channels before the head, which then
has no bias (`head_bias=False`): a 512 x 512 image with 16 x 16 patches gives 1024 tokens, 64 after s = 4.
"""

import dataclasses
import re

import jax
import jax.numpy as jnp
from flax import nnx

from pointmap_jax.models import params as P
from pointmap_jax.models.attention import check_attention, fused_attention
from pointmap_jax.models.sharding_hints import constrain_batch

# (width, depth, mlp_dim, num_heads) per big_vision variant; "dummy" is the tiny tower of the openpi
# fixtures (big_vision "mu" with depth 2).
_VARIANTS = {
    "dummy": (32, 2, 128, 2),
    "mu": (32, 1, 128, 2),
    "Ti": (192, 12, 768, 3),
    "S": (384, 12, 1536, 6),
    "M": (512, 12, 2048, 8),
    "B": (768, 12, 3072, 12),
    "L": (1024, 24, 4096, 16),
    "So400m": (1152, 27, 4304, 16),
}


@dataclasses.dataclass(frozen=True)
class SiglipConfig:
    width: int
    depth: int
    mlp_dim: int
    num_heads: int
    patch_size: int = 14
    image_size: int = 224
    pixel_shuffle: int = 1  # s: each s x s token block becomes one token (SmolVLM's connector; 1 = none)
    head_bias: bool = True

    def __post_init__(self) -> None:
        grid = self.image_size // self.patch_size
        if grid % self.pixel_shuffle:
            raise ValueError(
                f"SiglipConfig: the {grid} x {grid} patch grid (image_size {self.image_size} / patch_size "
                f"{self.patch_size}) is not divisible by pixel_shuffle {self.pixel_shuffle}."
            )

    @property
    def head_dim(self) -> int:
        return self.width // self.num_heads

    @property
    def num_tokens(self) -> int:
        """Patch tokens through the encoder."""
        return (self.image_size // self.patch_size) ** 2

    @property
    def num_output_tokens(self) -> int:
        """Tokens the tower returns (after the pixel shuffle)."""
        return self.num_tokens // self.pixel_shuffle**2


def pixel_shuffle(x: jax.Array, scale: int) -> jax.Array:
    """[N, g*g, D] row-major patch tokens -> [N, (g/s)^2, s*s*D]: the token of block (R, C) holds, for l, k < s,
    patch (R*s + l, C*s + k) at channels (l*s + k)*D ... +D (SmolVLM's `SmolVLMConnector.pixel_shuffle`)."""
    n, tokens, d = x.shape
    g = round(tokens**0.5)
    x = x.reshape(n, g // scale, scale, g // scale, scale, d).transpose(0, 1, 3, 2, 4, 5)
    return x.reshape(n, (g // scale) ** 2, scale * scale * d)


def decode_variant(variant: str, **overrides) -> SiglipConfig:
    """'So400m/14' -> SiglipConfig(width=1152, depth=27, mlp_dim=4304, num_heads=16, patch_size=14)."""
    match = re.fullmatch(r"([A-Za-z0-9]+)/(\d+)", variant)
    if not match or match.group(1) not in _VARIANTS:
        raise ValueError(f"Unknown SigLIP variant {variant!r}; known: {sorted(_VARIANTS)} as '<name>/<patch>'.")
    width, depth, mlp_dim, heads = _VARIANTS[match.group(1)]
    cfg = SiglipConfig(width, depth, mlp_dim, heads, patch_size=int(match.group(2)))
    return dataclasses.replace(cfg, **overrides)


def layer_norm(x: jax.Array, scale: jax.Array, bias: jax.Array, dtype, eps: float = 1e-6) -> jax.Array:
    """flax.linen.LayerNorm: float32 statistics with the fast variance E[x^2] - E[x]^2, output in `dtype`."""
    xf = x.astype(jnp.float32)
    mean = jnp.mean(xf, axis=-1, keepdims=True)
    var = jnp.maximum(0.0, jnp.mean(jnp.square(xf), axis=-1, keepdims=True) - jnp.square(mean))
    y = (x - mean) * (jax.lax.rsqrt(var + eps) * scale)
    return (y + bias).astype(dtype)


def _dense(x: jax.Array, kernel: jax.Array, bias: jax.Array | None, dtype) -> jax.Array:
    x = x.astype(dtype)
    y = jax.lax.dot_general(x, kernel.astype(dtype), (((x.ndim - 1,), (0,)), ((), ())))
    return y if bias is None else y + bias.astype(dtype)


def _encoder_block(x: jax.Array, p: dict, num_heads: int, dtype, attention: str) -> jax.Array:
    """One pre-LN block: x + MHA(LN(x)); x + MLP(LN(x)). x [N, T, W] in `dtype`; attention: the kernel
    (`models.attention.ATTENTION`)."""
    x = constrain_batch(x)
    attn = p["MultiHeadDotProductAttention_0"]
    y = layer_norm(x, p["LayerNorm_0"]["scale"], p["LayerNorm_0"]["bias"], dtype)
    q, k, v = (
        jnp.einsum("ntw,whd->nthd", y, attn[n]["kernel"].astype(dtype)) + attn[n]["bias"].astype(dtype)
        for n in ("query", "key", "value")
    )
    q = q / jnp.sqrt(q.shape[-1]).astype(dtype)
    if attention == "einsum":
        logits = jnp.einsum("nqhd,nkhd->nhqk", q, k)
        weights = jax.nn.softmax(logits).astype(dtype)
        o = jnp.einsum("nhqk,nkhd->nqhd", weights, v)
    else:
        o = fused_attention(q, k, v, None, attention)
    y = jnp.einsum("nthd,hdw->ntw", o, attn["out"]["kernel"].astype(dtype)) + attn["out"]["bias"].astype(dtype)
    x = x + y
    mlp = p["MlpBlock_0"]
    y = layer_norm(x, p["LayerNorm_1"]["scale"], p["LayerNorm_1"]["bias"], dtype)
    y = jax.nn.gelu(_dense(y, mlp["Dense_0"]["kernel"], mlp["Dense_0"]["bias"], dtype))
    y = _dense(y, mlp["Dense_1"]["kernel"], mlp["Dense_1"]["bias"], dtype)
    return x + y


def siglip_embed(p: dict, images: jax.Array, cfg: SiglipConfig) -> jax.Array:
    """Patch conv + learned position embedding: images [N, H, W, C] -> [N, num_tokens, width] float32."""
    x = jnp.asarray(images, jnp.float32)
    x = jax.lax.conv_general_dilated(
        x,
        p["embedding"]["kernel"].astype(jnp.float32),
        window_strides=(cfg.patch_size, cfg.patch_size),
        padding="VALID",
        dimension_numbers=("NHWC", "HWIO", "NHWC"),
    )
    x = x + p["embedding"]["bias"].astype(jnp.float32)
    n, h, w, c = x.shape
    return x.reshape(n, h * w, c) + p["pos_embedding"].astype(jnp.float32)


def siglip_encode(
    p: dict, embedded: jax.Array, cfg: SiglipConfig, dtype, remat_policy: str | None, attention: str = "einsum"
) -> jax.Array:
    """Encoder blocks + final LayerNorm: [N, num_tokens, width] -> same shape in `dtype`."""

    def body(carry, layer):
        return _encoder_block(carry, layer[0], cfg.num_heads, dtype, attention), None

    x, _ = P.scan_layers(body, embedded.astype(dtype), p["Transformer"]["encoderblock"], policy_name=remat_policy)
    norm = p["Transformer"]["encoder_norm"]
    return layer_norm(x, norm["scale"], norm["bias"], dtype)


def siglip_head(p: dict, encoded: jax.Array, cfg: SiglipConfig, dtype) -> jax.Array:
    """(Pixel shuffle and) the head: [N, num_tokens, width] -> [N, num_output_tokens, out_width]."""
    if cfg.pixel_shuffle > 1:
        encoded = pixel_shuffle(encoded, cfg.pixel_shuffle)
    return _dense(encoded, p["head"]["kernel"], p["head"].get("bias"), dtype)


def siglip_forward(
    p: dict, images: jax.Array, cfg: SiglipConfig, dtype, remat_policy: str | None, attention: str = "einsum"
) -> jax.Array:
    """images [N, H, W, C] float (in [-1, 1] for RGB) -> tokens [N, num_output_tokens, out_width] in `dtype`."""
    encoded = siglip_encode(p, siglip_embed(p, images, cfg), cfg, dtype, remat_policy, attention)
    return siglip_head(p, encoded, cfg, dtype)


class SigLIP(nnx.Module):
    """SigLIP tower with openpi's parameter names (`embedding`, `pos_embedding`, `Transformer`, `head`).

    in_channels is 3 for RGB and pointmaps; geometry variants may use other channel counts. `attention`: the
    attention kernel (`models.attention.ATTENTION`).
    """

    def __init__(
        self,
        cfg: SiglipConfig,
        out_width: int,
        *,
        dtype: str = "bfloat16",
        remat_policy: str | None = "nothing_saveable",
        attention: str = "einsum",
        in_channels: int = 3,
        rngs: nnx.Rngs,
    ) -> None:
        check_attention(attention)
        self.cfg, self.dtype, self.remat_policy, self.attention = cfg, jnp.dtype(dtype), remat_policy, attention
        w, d, m, heads, hd, ps = (
            cfg.width,
            cfg.depth,
            cfg.mlp_dim,
            cfg.num_heads,
            cfg.head_dim,
            cfg.patch_size,
        )
        lecun, xavier = jax.nn.initializers.lecun_normal(), jax.nn.initializers.xavier_uniform()
        self.embedding = P.ParamGroup(kernel=P.init(lecun, rngs, (ps, ps, in_channels, w)), bias=P.zeros((w,)))
        self.pos_embedding = nnx.Param(P.init(jax.nn.initializers.normal(1 / w**0.5), rngs, (1, cfg.num_tokens, w)))

        def mha_proj(shape_in, shape_out):
            return P.ParamGroup(kernel=P.stacked(xavier, rngs, d, shape_in), bias=P.zeros((d, *shape_out)))

        def norm():
            return P.ParamGroup(scale=P.ones((d, w)), bias=P.zeros((d, w)))

        block = P.ParamGroup(
            LayerNorm_0=norm(),
            LayerNorm_1=norm(),
            MlpBlock_0=P.ParamGroup(
                Dense_0=P.ParamGroup(kernel=P.stacked(xavier, rngs, d, (w, m)), bias=P.zeros((d, m))),
                Dense_1=P.ParamGroup(kernel=P.stacked(xavier, rngs, d, (m, w)), bias=P.zeros((d, w))),
            ),
            MultiHeadDotProductAttention_0=P.ParamGroup(
                key=mha_proj((w, heads, hd), (heads, hd)),
                out=mha_proj((heads, hd, w), (w,)),
                query=mha_proj((w, heads, hd), (heads, hd)),
                value=mha_proj((w, heads, hd), (heads, hd)),
            ),
        )
        self.Transformer = P.ParamGroup(
            encoder_norm=P.ParamGroup(scale=P.ones((w,)), bias=P.zeros((w,))), encoderblock=block
        )
        # big_vision zero-initialises the head (head_zeroinit=True); SmolVLM's connector is a plain linear map.
        head_in = w * cfg.pixel_shuffle**2
        if cfg.head_bias:
            self.head = P.ParamGroup(kernel=P.zeros((head_in, out_width)), bias=P.zeros((out_width,)))
        else:
            self.head = P.ParamGroup(kernel=P.init(lecun, rngs, (head_in, out_width)))

    def __call__(self, images: jax.Array) -> jax.Array:
        """images [N, image_size, image_size, C] -> tokens [N, num_output_tokens, out_width] (compute dtype)."""
        return siglip_forward(P.module_arrays(self), images, self.cfg, self.dtype, self.remat_policy, self.attention)
