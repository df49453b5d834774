"""Multi-expert Gemma as openpi runs it (PaliGemma's Gemma 2B + the action expert in one attention).

Each expert has its own weights; their token sequences are concatenated (expert 0 first) for one shared
multi-query attention. RoPE (split halves, base 10000), RMSNorm (or adaptive RMSNorm: scale, shift, gate
from a conditioning vector, for pi0.5's action expert), GeGLU MLP, gated residuals, float32 softmax, no
soft-capping. Parameter names follow openpi: expert 0 unsuffixed, expert i > 0 with `_i` on the module name.
"""

import dataclasses

import jax
import jax.numpy as jnp
from flax import nnx

from pointmap_jax.models import lora as lora_lib
from pointmap_jax.models import params as P
from pointmap_jax.models.attention import check_attention, fused_attention
from pointmap_jax.models.sharding_hints import constrain_batch

PALIGEMMA_VOCAB_SIZE = 257_152
BIG_NEG = -2.3819763e38  # openpi's mask value


@dataclasses.dataclass(frozen=True)
class GemmaConfig:
    width: int
    depth: int
    mlp_dim: int
    num_heads: int
    num_kv_heads: int
    head_dim: int
    lora_attn: lora_lib.LoRAConfig | None = None
    lora_ffn: lora_lib.LoRAConfig | None = None


_GEMMA_VARIANTS = {
    "dummy": GemmaConfig(64, 4, 128, 8, 1, 16),
    "dummy_expert_w32": GemmaConfig(32, 4, 96, 8, 1, 16),
    "gemma_300m": GemmaConfig(1024, 18, 4096, 8, 1, 256),
    "gemma_2b": GemmaConfig(2048, 18, 16_384, 8, 1, 256),
    "gemma_300m_lora": GemmaConfig(
        1024, 18, 4096, 8, 1, 256, lora_lib.LoRAConfig(32, 32.0), lora_lib.LoRAConfig(32, 32.0)
    ),
    "gemma_2b_lora": GemmaConfig(
        2048, 18, 16_384, 8, 1, 256, lora_lib.LoRAConfig(16, 16.0), lora_lib.LoRAConfig(16, 16.0)
    ),
}


def gemma_variant(name: str) -> GemmaConfig:
    """openpi's Gemma variant table (`dummy`, `gemma_300m`, `gemma_2b`, and their `_lora` versions)."""
    if name not in _GEMMA_VARIANTS:
        raise ValueError(f"Unknown Gemma variant {name!r}; known: {sorted(_GEMMA_VARIANTS)}.")
    return _GEMMA_VARIANTS[name]


def expert_name(base: str, i: int) -> str:
    """openpi's naming rule: expert 0 keeps the name (PaliGemma weights load as-is), expert i gets `_i`."""
    return base if i == 0 else f"{base}_{i}"


def rms_norm(x: jax.Array, p: dict, cond: jax.Array | None) -> tuple[jax.Array, jax.Array | None]:
    """RMSNorm with (1 + scale); adaptive when `cond` [B, C] is given: (1 + scale), shift and gate from
    `Dense_0(cond)` (computed in x's dtype). Statistics in float32; output in x's dtype."""
    dtype = x.dtype
    var = jnp.mean(jnp.square(x.astype(jnp.float32)), axis=-1, keepdims=True)
    normed = x * jnp.reciprocal(jnp.sqrt(var + 1e-6))
    if cond is None:
        return (normed * (1 + p["scale"])).astype(dtype), None
    dense = p["Dense_0"]
    cond = cond.astype(dtype)
    modulation = jax.lax.dot_general(cond, dense["kernel"].astype(dtype), (((cond.ndim - 1,), (0,)), ((), ())))
    modulation = modulation + dense["bias"].astype(dtype)
    scale, shift, gate = jnp.split(modulation[:, None, :], 3, axis=-1)
    return (normed * (1 + scale) + shift).astype(dtype), gate


def apply_rope(x: jax.Array, positions: jax.Array, max_wavelength: int = 10_000) -> jax.Array:
    """Rotary embedding, split-halves convention, float32 math. x [B, T, N, H], positions [B, T]."""
    half = x.shape[-1] // 2
    freq_exponents = (2.0 / x.shape[-1]) * jnp.arange(half, dtype=jnp.float32)
    timescale = max_wavelength**freq_exponents
    radians = (positions[..., None] / timescale[None, None, :])[..., None, :]
    sin, cos = jnp.sin(radians), jnp.cos(radians)
    x1, x2 = jnp.split(x, 2, axis=-1)
    return jnp.concatenate([x1 * cos - x2 * sin, x2 * cos + x1 * sin], axis=-1).astype(x.dtype)


def _gated_residual(x, y, gate):
    return x + y if gate is None else x + y * gate


def _feed_forward(x: jax.Array, p: dict, cfg: lora_lib.LoRAConfig | None) -> jax.Array:
    """GeGLU: gelu(x W_gate) * (x W_up) @ W_down, with openpi's (unscaled) FFN LoRA."""
    dtype = x.dtype

    def dot(inp, w, lora_a=None, lora_b=None):
        out = jnp.dot(inp, w.astype(dtype))
        if lora_a is not None:
            out = out + jnp.dot(jnp.dot(inp, lora_a.astype(dtype)), lora_b.astype(dtype))
        return out

    w = p["gating_einsum"]
    lora = cfg is not None
    gate = dot(x, w[0], *((p["gating_einsum_lora_a"][0], p["gating_einsum_lora_b"][0]) if lora else ()))
    up = dot(x, w[1], *((p["gating_einsum_lora_a"][1], p["gating_einsum_lora_b"][1]) if lora else ()))
    hidden = jax.nn.gelu(gate) * up
    return dot(hidden, p["linear"], *((p["linear_lora_a"], p["linear_lora_b"]) if lora else ()))


def _attention(xs, layer, configs, positions, mask, kv_cache, attention):
    """Shared attention over the experts' concatenated sequences; returns per-expert outputs and (k, v).
    attention: the kernel (`models.attention.ATTENTION`)."""
    attn = layer["attn"]
    dtype = next(x.dtype for x in xs if x is not None)
    qs, ks, vs = [], [], []
    for i, (x, cfg) in enumerate(zip(xs, configs, strict=True)):
        if x is None:
            continue
        qs.append(lora_lib.lora_einsum("BTD,NDH->BTNH", x, attn[expert_name("q_einsum", i)], cfg.lora_attn))
        k, v = lora_lib.lora_einsum("BSD,2KDH->2BSKH", x, attn[expert_name("kv_einsum", i)], cfg.lora_attn)
        ks.append(k)
        vs.append(v)
    q, k, v = (jnp.concatenate(y, axis=1) for y in (qs, ks, vs))
    q = apply_rope(q, positions) * configs[0].head_dim ** -0.5
    k = apply_rope(k, positions)
    if kv_cache is not None:
        k = jnp.concatenate([kv_cache[0], k], axis=1)
        v = jnp.concatenate([kv_cache[1], v], axis=1)
    b, t, n, h = q.shape
    if mask.shape != (b, 1, t, k.shape[1]):
        raise ValueError(f"attention mask has shape {mask.shape}, expected {(b, 1, t, k.shape[1])}.")
    if attention == "einsum":
        kv_heads = configs[0].num_kv_heads
        q = q.reshape(b, t, kv_heads, n // kv_heads, h)
        logits = jnp.einsum("BTKGH,BSKH->BKGTS", q, k, preferred_element_type=jnp.float32)
        logits = jnp.where(mask[:, :, None, :, :], logits, BIG_NEG)
        probs = jax.nn.softmax(logits, axis=-1).astype(dtype)
        encoded = jnp.einsum("BKGTS,BSKH->BTKGH", probs, v).reshape(b, t, n, h)
    else:
        encoded = fused_attention(q, k, v, mask, attention)
    out, start = [], 0
    for i, (x, cfg) in enumerate(zip(xs, configs, strict=True)):
        if x is None:
            out.append(None)
            continue
        end = start + x.shape[1]
        out.append(
            lora_lib.lora_einsum(
                "BTNH,NHD->BTD", encoded[:, start:end], attn[expert_name("attn_vec_einsum", i)], cfg.lora_attn
            )
        )
        start = end
    return out, (k, v)


def _block(xs, layer, configs, positions, mask, adarms_cond, kv_cache, attention):
    xs = [None if x is None else constrain_batch(x) for x in xs]
    pre, gates = [], []
    for i, x in enumerate(xs):
        if x is None:
            pre.append(None)
            gates.append(None)
            continue
        y, gate = rms_norm(x, layer[expert_name("pre_attention_norm", i)], adarms_cond[i])
        pre.append(y)
        gates.append(gate)
    post, kv = _attention(pre, layer, configs, positions, mask, kv_cache, attention)
    xs = [None if x is None else _gated_residual(x, y, g) for x, y, g in zip(xs, post, gates, strict=True)]
    out = []
    for i, (x, cfg) in enumerate(zip(xs, configs, strict=True)):
        if x is None:
            out.append(None)
            continue
        y, gate = rms_norm(x, layer[expert_name("pre_ffw_norm", i)], adarms_cond[i])
        out.append(_gated_residual(x, _feed_forward(y, layer[expert_name("mlp", i)], cfg.lora_ffn), gate))
    return out, kv


class Gemma(nnx.Module):
    """The experts' weights under openpi's names (`embedder`, `layers/...`, `final_norm[_i]`).

    `adarms[i]` makes expert i's norms adaptive (pi0.5's action expert): their params are `Dense_0`
    (zero-initialised, width -> 3 * width) instead of `scale`. `attention`: the attention kernel
    (`models.attention.ATTENTION`; "einsum", openpi's formulation, by default).
    """

    def __init__(
        self,
        configs: tuple[GemmaConfig, ...],
        *,
        vocab_size: int = PALIGEMMA_VOCAB_SIZE,
        adarms: tuple[bool, ...] | None = None,
        embed_dtype: str = "bfloat16",
        remat_policy: str | None = "nothing_saveable",
        attention: str = "einsum",
        rngs: nnx.Rngs,
    ) -> None:
        check_attention(attention)
        first = configs[0]
        for cfg in configs[1:]:
            if (cfg.depth, cfg.num_heads, cfg.num_kv_heads, cfg.head_dim) != (
                first.depth,
                first.num_heads,
                first.num_kv_heads,
                first.head_dim,
            ):
                raise ValueError("All experts must share depth, num_heads, num_kv_heads and head_dim.")
        self.configs = tuple(configs)
        self.adarms = tuple(adarms) if adarms is not None else (False,) * len(configs)
        self.embed_dtype, self.remat_policy, self.attention = jnp.dtype(embed_dtype), remat_policy, attention
        depth = first.depth
        lecun = jax.nn.initializers.lecun_normal
        self.embedder = P.ParamGroup(
            input_embedding=P.init(jax.nn.initializers.normal(), rngs, (vocab_size, first.width))
        )

        def norm(width, adaptive, stacked=True):
            lead = (depth,) if stacked else ()
            if adaptive:
                return P.ParamGroup(
                    Dense_0=P.ParamGroup(kernel=P.zeros((*lead, width, 3 * width)), bias=P.zeros((*lead, 3 * width)))
                )
            return P.ParamGroup(scale=P.zeros((*lead, width)))

        def einsum_params(shape, init, lora):
            group = {"w": P.stacked(init, rngs, depth, shape)}
            if lora is not None:
                a_shape, b_shape = lora_lib.lora_shapes(shape, lora.rank)
                group["lora_a"] = P.stacked(lora.initializer(), rngs, depth, a_shape)
                group["lora_b"] = P.stacked(lora.initializer(), rngs, depth, b_shape)
            return P.ParamGroup(**group)

        attn, layers, final = {}, {}, {}
        for i, cfg in enumerate(configs):
            n, k, d, h = cfg.num_heads, cfg.num_kv_heads, cfg.width, cfg.head_dim
            attn[expert_name("q_einsum", i)] = einsum_params(
                (n, d, h), lecun(in_axis=-2, out_axis=-1, batch_axis=(0,)), cfg.lora_attn
            )
            attn[expert_name("kv_einsum", i)] = einsum_params(
                (2, k, d, h), lecun(in_axis=-2, out_axis=-1, batch_axis=(0, 1)), cfg.lora_attn
            )
            attn[expert_name("attn_vec_einsum", i)] = einsum_params(
                (n, h, d), lecun(in_axis=(-3, -2), out_axis=-1), cfg.lora_attn
            )
            mlp = {
                "gating_einsum": P.stacked(
                    lecun(in_axis=-2, out_axis=-1, batch_axis=(0,)), rngs, depth, (2, d, cfg.mlp_dim)
                ),
                "linear": P.stacked(lecun(in_axis=-2, out_axis=-1), rngs, depth, (cfg.mlp_dim, d)),
            }
            if cfg.lora_ffn is not None:
                r, init = cfg.lora_ffn.rank, cfg.lora_ffn.initializer()
                mlp["gating_einsum_lora_a"] = P.stacked(init, rngs, depth, (2, d, r))
                mlp["gating_einsum_lora_b"] = P.stacked(init, rngs, depth, (2, r, cfg.mlp_dim))
                mlp["linear_lora_a"] = P.stacked(init, rngs, depth, (cfg.mlp_dim, r))
                mlp["linear_lora_b"] = P.stacked(init, rngs, depth, (r, d))
            layers[expert_name("mlp", i)] = P.ParamGroup(**mlp)
            layers[expert_name("pre_attention_norm", i)] = norm(d, self.adarms[i])
            layers[expert_name("pre_ffw_norm", i)] = norm(d, self.adarms[i])
            final[expert_name("final_norm", i)] = norm(d, self.adarms[i], stacked=False)
        self.layers = P.ParamGroup(attn=P.ParamGroup(**attn), **layers)
        for name, group in final.items():
            setattr(self, name, group)

    def embed(self, tokens: jax.Array) -> jax.Array:
        """Token ids [B, T] -> embeddings [B, T, width] x sqrt(width), in the compute dtype."""
        table = self.embedder.input_embedding[...]
        x = table[(tokens,)]
        return (x * jnp.sqrt(table.shape[-1]).astype(x.dtype)).astype(self.embed_dtype)

    def __call__(
        self,
        embedded: list[jax.Array | None],
        positions: jax.Array,
        mask: jax.Array,
        adarms_cond: list[jax.Array | None] | None = None,
        kv_cache: tuple[jax.Array, jax.Array] | None = None,
    ) -> tuple[list[jax.Array | None], tuple[jax.Array, jax.Array]]:
        """embedded: per-expert tokens [B, T_i, width_i] (None skips an expert); positions [B, T];
        mask [B, T, S] (S includes a cached prefix); kv_cache: (k, v) [L, B, S_cache, K, H].
        Returns final-normed per-expert outputs and the (k, v) cache [L, B, S, K, H] (k after RoPE)."""
        p = P.module_arrays(self)
        xs = [None if e is None else e.astype(self.embed_dtype) for e in embedded]
        mask = jnp.asarray(mask)[:, None, :, :]
        conds = list(adarms_cond) if adarms_cond is not None else [None] * len(self.configs)
        configs = self.configs

        def body(carry, layer_and_cache):
            layer, cache = layer_and_cache
            out, kv = _block(carry, layer, configs, positions, mask, conds, cache, self.attention)
            return out, kv

        xs, kv = P.scan_layers(body, xs, p["layers"], kv_cache, policy_name=self.remat_policy)
        outs = [
            None if x is None else rms_norm(x, p[expert_name("final_norm", i)], conds[i])[0] for i, x in enumerate(xs)
        ]
        return outs, kv
