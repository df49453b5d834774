"""SmolVLA (LeRobot's 450M VLA) in pure NNX: SmolVLM's vision tower + pixel-shuffle connector, the first layers
of its SmolLM2 text model as the prefix stream, and a narrower action expert that alternates joint
self-attention with cross-attention to the VLM's keys and values. Flow matching as in pi0.

Numerics follow LeRobot 0.6.1 (docs/models.md, "SmolVLA's layout"):
- prefix = [per camera 64 image tokens, language tokens, one state token], image and language embeddings
  x sqrt(text width); the state token is its own causal block (images and language cannot see it);
- action tokens are causal among themselves (every suffix "ar" entry is 1);
- split-half RoPE with base 10000 (the backbone's rope_theta is not used); positions = cumsum(valid) - 1;
- expert layer i is self-attention over [prefix ; suffix] when i % self_attn_every_n_layers == 0, otherwise
  cross-attention: expert queries (RoPE positions re-based to 0) over the expert's own projections of the
  VLM's post-RoPE keys and values of that layer;
- Llama RMSNorm `w * x / rms(x)` (eps 1e-5) and SwiGLU MLPs; attention logits and softmax in float32 with
  masked logits at float32's minimum;
- the layers run as a `lax.scan` over groups of self_attn_every_n_layers (one self-attention layer, then the
  cross-attention ones), rematerialised with `remat_policy`, as Gemma's and SigLIP's layers are;
- time: t = 1 is noise, t = 0 data; x_t = t noise + (1 - t) actions, target noise - actions; sampling takes
  Euler steps of dt = -1/num_steps from t = 1 over a prefix KV cache.

Parameters live at this module's own paths (`vision/...` in the SigLIP layout of `siglip.py`, `vlm/...`,
`expert/...`, the projections); `lerobot_io.py` maps them to and from LeRobot's state-dict names.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from pointmap_jax.models import params as P
from pointmap_jax.models.attention import make_attn_mask
from pointmap_jax.models.base import BaseModel
from pointmap_jax.models.flow_matching import check_dtype, integrate, noisy_actions
from pointmap_jax.models.gemma import apply_rope
from pointmap_jax.models.geometry_encoders import GeometryConfig, GeometryFusion, make_geometry_encoder
from pointmap_jax.models.observation import IMAGE_KEYS, Observation, preprocess_observation
from pointmap_jax.models.siglip import SigLIP, SiglipConfig

F32_MIN = float(np.finfo(np.float32).min)  # LeRobot's masked-logit value


@dataclasses.dataclass(frozen=True)
class TextConfig:
    """A stack of Llama decoder layers (the VLM's text model or the action expert)."""

    width: int
    depth: int
    mlp_dim: int
    num_heads: int
    num_kv_heads: int
    head_dim: int
    rms_eps: float = 1e-5


def expert_mlp_dim(width: int, multiplier: int = 4, multiple_of: int = 256) -> int:
    """LeRobot's `get_intermediate_size`: int(2 w / 3) * 4, rounded up to a multiple of 256 (720 -> 2048)."""
    hidden = int(multiplier * int(2 * width / 3))
    return multiple_of * ((hidden + multiple_of - 1) // multiple_of)


@dataclasses.dataclass(frozen=True)
class SmolVLAConfig:
    """SmolVLA's dimensions (defaults: `lerobot/smolvla_base`, SmolVLM2-500M with 16 of its 32 text layers).

    `max_state_dim` / `max_action_dim` are the padded widths the model sees; `loss_action_dim` is the robot's
    real action width, the only dimensions the loss averages (LeRobot's `output_features`; None: all).
    `dtype` is the compute dtype (parameters are float32).
    """

    vision: SiglipConfig = SiglipConfig(768, 12, 3072, 12, patch_size=16, image_size=512, pixel_shuffle=4,
                                        head_bias=False)  # fmt: skip
    text: TextConfig = TextConfig(960, 16, 2560, 15, 5, 64)
    expert: TextConfig = TextConfig(720, 16, expert_mlp_dim(720), 15, 5, 64)  # 0.75 x 960 wide, MLP 2048
    vocab_size: int = 49_280
    self_attn_every_n_layers: int = 2
    max_state_dim: int = 32
    max_action_dim: int = 32
    loss_action_dim: int | None = None
    chunk_size: int = 50
    num_steps: int = 10
    min_period: float = 4e-3
    max_period: float = 4.0
    tokenizer_max_length: int = 48
    image_keys: tuple[str, ...] = IMAGE_KEYS
    dtype: str = "float32"
    remat_policy: str | None = None
    geometry: GeometryConfig = GeometryConfig()

    def __post_init__(self) -> None:
        check_dtype("SmolVLAConfig", self.dtype)
        if self.expert.depth != self.text.depth:
            raise ValueError(
                f"SmolVLAConfig: expert.depth {self.expert.depth} != text.depth {self.text.depth}; only one expert "
                "layer per kept VLM layer (LeRobot's num_expert_layers=-1) is supported."
            )
        if self.expert.head_dim != self.text.head_dim or self.expert.num_kv_heads != self.text.num_kv_heads:
            raise ValueError("SmolVLAConfig: the expert must share the VLM's head_dim and num_kv_heads.")
        if self.self_attn_every_n_layers < 1:
            raise ValueError("SmolVLAConfig.self_attn_every_n_layers must be >= 1 (1: every layer self-attention).")
        if self.text.depth % self.self_attn_every_n_layers:
            n = self.self_attn_every_n_layers
            raise ValueError(f"SmolVLAConfig: text.depth {self.text.depth} must be a multiple of "
                             f"self_attn_every_n_layers {n} (one scanned group of layers).")  # fmt: skip
        if self.loss_action_dim is not None and not 0 < self.loss_action_dim <= self.max_action_dim:
            raise ValueError(f"SmolVLAConfig.loss_action_dim must be in 1..{self.max_action_dim}.")

    # The names the training, evaluation and serving pipeline reads from every model config.
    @property
    def action_dim(self) -> int:
        return self.max_action_dim

    @property
    def action_horizon(self) -> int:
        return self.chunk_size

    @property
    def max_token_len(self) -> int:
        return self.tokenizer_max_length

    @property
    def image_resolution(self) -> tuple[int, int]:
        return (self.vision.image_size, self.vision.image_size)

    # SmolVLA reads the state as one continuous token and normalises with mean / std (LeRobot's MEAN_STD), as
    # pi0 does (pi0.5's quantile normalisation and discretised state prompt do not apply).
    pi05 = False
    discrete_state_input = False

    @property
    def cross_layers(self) -> tuple[int, ...]:
        """Expert layers that cross-attend to the VLM (the others are joint self-attention)."""
        return tuple(i for i in range(self.text.depth) if i % self.self_attn_every_n_layers)

    @property
    def self_layers(self) -> tuple[int, ...]:
        return tuple(i for i in range(self.text.depth) if i not in self.cross_layers)


# -- building blocks --------------------------------------------------------------------------------------------
def rms_norm(x: jax.Array, weight: jax.Array, eps: float) -> jax.Array:
    """Llama RMSNorm: statistics in float32, `weight * normed` in x's dtype."""
    xf = x.astype(jnp.float32)
    normed = xf * jax.lax.rsqrt(jnp.mean(jnp.square(xf), axis=-1, keepdims=True) + eps)
    return weight.astype(x.dtype) * normed.astype(x.dtype)


def _dot(x: jax.Array, kernel: jax.Array) -> jax.Array:
    return jnp.einsum("...i,io->...o", x, kernel.astype(x.dtype))


def _mlp(x: jax.Array, p: dict) -> jax.Array:
    """SwiGLU: down(silu(gate(x)) * up(x))."""
    return _dot(jax.nn.silu(_dot(x, p["gate_proj"])) * _dot(x, p["up_proj"]), p["down_proj"])


def _heads(x: jax.Array, heads: int, head_dim: int) -> jax.Array:
    return x.reshape(*x.shape[:-1], heads, head_dim)


def attend(q: jax.Array, k: jax.Array, v: jax.Array, mask: jax.Array) -> jax.Array:
    """Grouped-query attention: q [B, T, H, D], k / v [B, S, K, D] (query head h reads KV head h // (H / K)),
    mask [B, T, S] -> [B, T, H * D]. Logits and softmax in float32; probabilities cast to v's dtype."""
    b, t, h, d = q.shape
    kv = k.shape[2]
    q = q.reshape(b, t, kv, h // kv, d)
    logits = jnp.einsum("btkgd,bskd->bkgts", q, k, preferred_element_type=jnp.float32) * d**-0.5
    logits = jnp.where(mask[:, None, None], logits, F32_MIN)
    probs = jax.nn.softmax(logits, axis=-1).astype(v.dtype)
    return jnp.einsum("bkgts,bskd->btkgd", probs, v).reshape(b, t, h * d)


def _two_product(a: jax.Array, b: float) -> tuple[jax.Array, jax.Array]:
    """(p, e) with p + e = a * b exactly (float32 a and b; Dekker's split, no FMA needed)."""

    def split(x):
        c = 4097.0 * x
        hi = c - (c - x)
        return hi, x - hi

    b = jnp.float32(b)
    p = a * b
    a_hi, a_lo = split(a)
    b_hi, b_lo = split(b)
    return p, ((a_hi * b_hi - p) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo


def time_embedding(t: jax.Array, dim: int, min_period: float, max_period: float) -> jax.Array:
    """[B, dim] = [sin(2 pi t / period), cos(2 pi t / period)] over dim / 2 periods geometric from min_period to
    max_period, as LeRobot computes it in float64 on the CPU, here in float32 arithmetic: the turns t / period
    (up to 250 at 4 ms) are formed exactly in two floats and only their fraction is turned into an angle (a
    plain float32 product is off by ~5e-5 at the shortest periods). t [B] float32."""
    fraction = np.linspace(0.0, 1.0, dim // 2)
    inv_period = 1.0 / (min_period * (max_period / min_period) ** fraction)  # float64 constants
    hi = inv_period.astype(np.float32)
    lo = (inv_period - hi.astype(np.float64)).astype(np.float32)
    t = jnp.asarray(t, jnp.float32)[:, None]
    p, e = _two_product(t, hi[None, :])
    turns = (p - jnp.round(p)) + (e + t * lo[None, :])
    angle = 2.0 * math.pi * turns
    return jnp.concatenate([jnp.sin(angle), jnp.cos(angle)], axis=-1)


def _layers(cfg: TextConfig, depth: int, rngs: nnx.Rngs, *, kv_in: int | None = None) -> P.ParamGroup:
    """`depth` stacked Llama decoder layers [depth, in, out] (kv_in: input width of k/v, default cfg.width)."""
    lecun = jax.nn.initializers.lecun_normal()
    w, kv_w, q_w = cfg.width, cfg.num_kv_heads * cfg.head_dim, cfg.num_heads * cfg.head_dim
    kv_in = kv_in or w
    return P.ParamGroup(
        q_proj=P.stacked(lecun, rngs, depth, (w, q_w)),
        k_proj=P.stacked(lecun, rngs, depth, (kv_in, kv_w)),
        v_proj=P.stacked(lecun, rngs, depth, (kv_in, kv_w)),
        o_proj=P.stacked(lecun, rngs, depth, (q_w, w)),
        gate_proj=P.stacked(lecun, rngs, depth, (w, cfg.mlp_dim)),
        up_proj=P.stacked(lecun, rngs, depth, (w, cfg.mlp_dim)),
        down_proj=P.stacked(lecun, rngs, depth, (cfg.mlp_dim, w)),
        input_layernorm=P.ones((depth, w)),
        post_attention_layernorm=P.ones((depth, w)),
    )


class SmolVLA(GeometryFusion, BaseModel):
    """SmolVLA with the `Pi0` interface: `compute_loss(rng, obs, actions)`, `sample_actions(rng, obs)`, geometry
    towers from `config.geometry` (a copy of the vision tower and its connector, fused into the image tokens)."""

    image_pad = "top_left"  # LeRobot's resize_with_pad (bilinear without antialiasing, padding top and left)

    def __init__(self, config: SmolVLAConfig, *, rngs: nnx.Rngs) -> None:
        self.config = c = config
        lecun = jax.nn.initializers.lecun_normal()
        self.vision = SigLIP(c.vision, c.text.width, dtype=c.dtype, remat_policy=c.remat_policy, rngs=rngs)
        embed_init = jax.nn.initializers.normal(1 / c.text.width**0.5)
        self.vlm = P.ParamGroup(
            embed_tokens=P.init(embed_init, rngs, (c.vocab_size, c.text.width)),
            layers=_layers(c.text, c.text.depth, rngs),
            norm=P.ones((c.text.width,)),
            lm_head=P.init(lecun, rngs, (c.text.width, c.vocab_size)),  # unused by the policy, kept for export
        )
        kv_w = c.text.num_kv_heads * c.text.head_dim
        self.expert = P.ParamGroup(
            self_layers=_layers(c.expert, len(c.self_layers), rngs),
            cross_layers=_layers(c.expert, len(c.cross_layers), rngs, kv_in=kv_w),
            norm=P.ones((c.expert.width,)),
        )
        ew = c.expert.width
        self.state_proj = nnx.Linear(c.max_state_dim, c.text.width, rngs=rngs)
        self.action_in_proj = nnx.Linear(c.max_action_dim, ew, rngs=rngs)
        self.action_out_proj = nnx.Linear(ew, c.max_action_dim, rngs=rngs)
        self.action_time_mlp_in = nnx.Linear(2 * ew, ew, rngs=rngs)
        self.action_time_mlp_out = nnx.Linear(ew, ew, rngs=rngs)
        if c.geometry.enabled:
            encoder = make_geometry_encoder(c.geometry, c.vision, c.text.width, dtype=c.dtype,
                                            remat_policy=c.remat_policy, rngs=rngs)  # fmt: skip
            setattr(self, c.geometry.tower_name, encoder)
            if c.geometry.init == "rgb":
                self.init_geometry_from_rgb()

    @property
    def rgb_tower(self) -> SigLIP:
        return self.vision

    @property
    def dtype(self):
        return jnp.dtype(self.config.dtype)

    # -- prefix ------------------------------------------------------------------------------------------------
    def embed_images(self, obs: Observation) -> list[jax.Array]:
        """Per image slot, the connector's tokens [B, 64, text width] (one batched tower call over all slots)."""
        keys = self.config.image_keys
        tokens = self.vision(jnp.concatenate([obs.images[k] for k in keys], axis=0))
        return list(jnp.split(tokens, len(keys), axis=0))

    def _state(self, obs: Observation) -> jax.Array:
        """State [B, max_state_dim] (zeros appended, LeRobot's pad_vector)."""
        state = obs.state
        if state.shape[-1] > self.config.max_state_dim:
            raise ValueError(f"state has {state.shape[-1]} dims, more than max_state_dim {self.config.max_state_dim}.")
        return jnp.pad(state, ((0, 0), (0, self.config.max_state_dim - state.shape[-1])))

    def embed_prefix(
        self, obs: Observation, geometry_key: jax.Array | None = None
    ) -> tuple[jax.Array, jax.Array, jax.Array]:
        """-> tokens [B, P, text width], pad mask [B, P], ar mask [P] (1 only for the state token)."""
        scale = math.sqrt(self.config.text.width)
        tokens, masks = [], []
        for key, blocks in zip(self.config.image_keys, self.embed_cameras(obs, geometry_key), strict=True):
            for block in blocks:
                tokens.append(block * jnp.asarray(scale, block.dtype))
                masks.append(jnp.repeat(obs.image_masks[key][:, None], block.shape[1], axis=1))
        if obs.tokenized_prompt is not None:
            lang = P.param_value(self.vlm.embed_tokens)[obs.tokenized_prompt].astype(self.dtype)
            tokens.append(lang * jnp.asarray(scale, self.dtype))
            masks.append(obs.tokenized_prompt_mask)
        tokens.append(self.state_proj(self._state(obs))[:, None, :].astype(self.dtype))
        masks.append(jnp.ones((obs.batch_size, 1), bool))
        tokens = jnp.concatenate(tokens, axis=1)
        ar = jnp.zeros(tokens.shape[1], bool).at[-1].set(True)
        return tokens, jnp.concatenate(masks, axis=1), ar

    # -- suffix ------------------------------------------------------------------------------------------------
    def embed_suffix(self, x_t: jax.Array, time: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """x_t [B, H, max_action_dim], time [B] -> tokens [B, H, expert width], pad mask [B, H], ar mask [H] (all 1:
        causal action tokens)."""
        c = self.config
        action = self.action_in_proj(x_t)
        time_emb = time_embedding(time, c.expert.width, c.min_period, c.max_period).astype(action.dtype)
        time_emb = jnp.broadcast_to(time_emb[:, None, :], action.shape)
        tokens = self.action_time_mlp_out(nnx.silu(self.action_time_mlp_in(jnp.concatenate([action, time_emb], -1))))
        horizon = x_t.shape[1]
        return tokens.astype(self.dtype), jnp.ones(x_t.shape[:2], bool), jnp.ones(horizon, bool)

    # -- the interleaved transformer -------------------------------------------------------------------------
    def transformer(
        self,
        prefix: jax.Array | None,
        suffix: jax.Array | None,
        positions: jax.Array,
        mask: jax.Array,
        kv_cache: tuple[jax.Array, jax.Array] | None = None,
        *,
        layer_inputs: bool = False,
    ) -> dict:
        """One pass of the VLM (prefix, [B, P, text width]) and / or expert (suffix, [B, S, expert width]) streams.

        positions [B, P + S] (or [B, S] with a cache), mask [B, T, P + S] over the present queries. Without a
        prefix the cache ((keys, values) [L, B, P, K, D], post-RoPE keys) stands in for the VLM's keys and
        values. Returns {"prefix", "suffix"} (after each stream's final norm, or None), "kv_cache" (with a
        prefix) and, with layer_inputs, each stream's residual input per layer [L, ...]."""
        c = self.config
        vlm, exp = P.module_arrays(self.vlm)["layers"], P.module_arrays(self.expert)
        n_prefix = prefix.shape[1] if prefix is not None else kv_cache[0].shape[2]
        pos_p, pos_s = positions[:, : positions.shape[1] - (suffix.shape[1] if suffix is not None else 0)], None
        if suffix is not None:
            pos_s = positions[:, -suffix.shape[1] :]
        hd, kvh = c.text.head_dim, c.text.num_kv_heads

        def layer(prefix, suffix, vl, el, cross, cache):
            """One VLM layer and its expert layer (`cross`: cross-attention, else joint self-attention); `cache`:
            the layer's cached (keys, values) when there is no prefix. -> (prefix, suffix, (k, v) or None)."""
            if prefix is not None:
                h = rms_norm(prefix, vl["input_layernorm"], c.text.rms_eps)
                q_p = apply_rope(_heads(_dot(h, vl["q_proj"]), c.text.num_heads, hd), pos_p)
                k_p = apply_rope(_heads(_dot(h, vl["k_proj"]), kvh, hd), pos_p)
                v_p = _heads(_dot(h, vl["v_proj"]), kvh, hd)
            else:
                k_p, v_p = cache
            att_p = att_s = None
            if suffix is not None:
                h_s = rms_norm(suffix, el["input_layernorm"], c.expert.rms_eps)
                q_s = _heads(_dot(h_s, el["q_proj"]), c.expert.num_heads, hd)
                if cross:
                    q_s = apply_rope(q_s, pos_s - jnp.min(pos_s, axis=1, keepdims=True))
                    k_s = _heads(_dot(k_p.reshape(*k_p.shape[:2], -1), el["k_proj"]), kvh, hd)
                    v_s = _heads(_dot(v_p.reshape(*v_p.shape[:2], -1), el["v_proj"]), kvh, hd)
                    att_s = attend(q_s, k_s, v_s, mask[:, -suffix.shape[1] :, :n_prefix])
                    if prefix is not None:
                        att_p = attend(q_p, k_p, v_p, mask[:, :n_prefix, :n_prefix])
                else:
                    q_s = apply_rope(q_s, pos_s)
                    k_s = apply_rope(_heads(_dot(h_s, el["k_proj"]), kvh, hd), pos_s)
                    v_s = _heads(_dot(h_s, el["v_proj"]), kvh, hd)
                    k_all = jnp.concatenate([k_p.astype(k_s.dtype), k_s], axis=1)
                    v_all = jnp.concatenate([v_p.astype(v_s.dtype), v_s], axis=1)
                    if prefix is not None:
                        att = attend(jnp.concatenate([q_p, q_s.astype(q_p.dtype)], axis=1), k_all, v_all, mask)
                        att_p, att_s = att[:, :n_prefix], att[:, n_prefix:]
                    else:
                        att_s = attend(q_s, k_all, v_all, mask)
            elif prefix is not None:
                att_p = attend(q_p, k_p, v_p, mask)
            if prefix is not None:
                prefix = prefix + _dot(att_p.astype(prefix.dtype), vl["o_proj"])
                prefix = prefix + _mlp(rms_norm(prefix, vl["post_attention_layernorm"], c.text.rms_eps), vl)
            if suffix is not None:
                suffix = suffix + _dot(att_s.astype(suffix.dtype), el["o_proj"])
                suffix = suffix + _mlp(rms_norm(suffix, el["post_attention_layernorm"], c.expert.rms_eps), el)
            return prefix, suffix, ((k_p, v_p) if prefix is not None else None)

        # The layers repeat in groups of n = self_attn_every_n_layers: one joint self-attention layer, then n - 1
        # cross-attention ones. One group is the scanned (and, with remat_policy, rematerialised) body.
        n = c.self_attn_every_n_layers
        groups = c.text.depth // n
        group = lambda tree, k: jax.tree.map(lambda x: x.reshape(groups, k, *x.shape[1:]), tree)
        xs = {"vlm": group(vlm, n), "self": exp["self_layers"]}
        if n > 1:
            xs["cross"] = group(exp["cross_layers"], n - 1)
        if kv_cache is not None:
            xs["cache"] = group(kv_cache, n)

        def body(carry, inputs):
            (prefix, suffix), xs = carry, inputs[0]
            caches, traces = [], []
            for j in range(n):
                traces.append((prefix, suffix))
                vl = jax.tree.map(lambda x, j=j: x[j], xs["vlm"])
                el = xs["self"] if j == 0 else jax.tree.map(lambda x, j=j: x[j - 1], xs["cross"])
                cache = None if kv_cache is None else jax.tree.map(lambda x, j=j: x[j], xs["cache"])
                prefix, suffix, kv = layer(prefix, suffix, vl, el, j > 0, cache)
                caches.append(kv)
            stack = lambda items: jax.tree.map(lambda *x: jnp.stack(x), *items)
            out = {"traces": stack(traces) if layer_inputs else None, "cache": stack(caches)}
            return (prefix, suffix), out

        has_prefix = prefix is not None
        (prefix, suffix), ys = P.scan_layers(body, (prefix, suffix), xs, policy_name=c.remat_policy)
        flat = lambda tree: jax.tree.map(lambda x: x.reshape(c.text.depth, *x.shape[2:]), tree)
        out = {
            "prefix": None if prefix is None else rms_norm(prefix, P.param_value(self.vlm.norm), c.text.rms_eps),
            "suffix": None if suffix is None else rms_norm(suffix, exp["norm"], c.expert.rms_eps),
        }
        if has_prefix:
            out["kv_cache"] = flat(ys["cache"])
        if layer_inputs:
            trace_p, trace_s = flat(ys["traces"]) if ys["traces"] is not None else (None, None)
            out["prefix_layer_inputs"], out["suffix_layer_inputs"] = trace_p, trace_s
        return out

    # -- training ----------------------------------------------------------------------------------------------
    def _actions(self, actions: jax.Array) -> jax.Array:
        width = self.config.max_action_dim
        if actions.shape[-1] > width:
            raise ValueError(f"actions have {actions.shape[-1]} dims, more than max_action_dim {width}.")
        return jnp.pad(actions, ((0, 0), (0, 0), (0, width - actions.shape[-1])))

    def joint_forward(
        self, obs: Observation, x_t: jax.Array, time: jax.Array, geometry_key: jax.Array | None = None, **kwargs
    ) -> dict:
        """The training pass over [prefix ; suffix] -> transformer outputs plus "v_t" [B, H, max_action_dim]."""
        prefix, prefix_mask, prefix_ar = self.embed_prefix(obs, geometry_key)
        suffix, suffix_mask, suffix_ar = self.embed_suffix(x_t, time)
        pad = jnp.concatenate([prefix_mask, suffix_mask], axis=1)
        mask = make_attn_mask(pad, jnp.concatenate([prefix_ar, suffix_ar]))
        out = self.transformer(prefix, suffix, jnp.cumsum(pad, axis=1) - 1, mask, **kwargs)
        out["v_t"] = self.action_out_proj(out["suffix"][:, -x_t.shape[1] :].astype(jnp.float32))
        return out

    def flow_losses(self, rng: jax.Array, obs: Observation, actions: jax.Array, *, noise=None, time=None) -> jax.Array:
        """Squared velocity errors [B, H, max_action_dim] (LeRobot's VLAFlowMatching.forward). actions
        [B, H, A <= max_action_dim] are zero-padded; noise [B, H, max_action_dim] and time [B] may be given,
        else noise ~ N(0, I) and t ~ Beta(1.5, 1) * 0.999 + 0.001."""
        obs = preprocess_observation(obs, self.config.image_keys, self.config.image_resolution, "top_left", False)
        actions = self._actions(actions)
        geometry_rng, x_t, u_t, time = noisy_actions(rng, actions, noise=noise, time=time)
        v_t = self.joint_forward(obs, x_t, time, geometry_rng)["v_t"]
        return jnp.square(u_t - v_t)

    def compute_loss(self, rng: jax.Array, obs: Observation, actions: jax.Array, *, noise=None, time=None):
        """Loss per step [B, H]: the mean over the real action dims (`loss_action_dim`, LeRobot's truncation)."""
        losses = self.flow_losses(rng, obs, actions, noise=noise, time=time)
        return jnp.mean(losses[..., : self.config.loss_action_dim], axis=-1)

    # -- inference ---------------------------------------------------------------------------------------------
    def prefill(self, obs: Observation, geometry_key: jax.Array | None = None) -> tuple[tuple, jax.Array]:
        """The prefix through the VLM once -> (kv_cache (keys, values) [L, B, P, K, D], prefix pad mask [B, P])."""
        prefix, prefix_mask, prefix_ar = self.embed_prefix(obs, geometry_key)
        mask = make_attn_mask(prefix_mask, prefix_ar)
        out = self.transformer(prefix, None, jnp.cumsum(prefix_mask, axis=1) - 1, mask)
        return out["kv_cache"], prefix_mask

    def denoise_step(self, kv_cache, prefix_mask: jax.Array, x_t: jax.Array, time: jax.Array, **kwargs):
        """Velocity [B, H, max_action_dim] at (x_t, time [B]) over the cached prefix (with layer_inputs=True:
        (velocity, the expert's residual input per layer [L, B, H, expert width]))."""
        suffix, suffix_mask, suffix_ar = self.embed_suffix(x_t, time)
        horizon = suffix.shape[1]
        prefix_part = jnp.repeat(prefix_mask[:, None, :], horizon, axis=1)
        mask = jnp.concatenate([prefix_part, make_attn_mask(suffix_mask, suffix_ar)], axis=-1)
        positions = jnp.sum(prefix_mask, axis=-1, keepdims=True) + jnp.cumsum(suffix_mask, axis=1) - 1
        out = self.transformer(None, suffix, positions, mask, kv_cache, **kwargs)
        v_t = self.action_out_proj(out["suffix"].astype(jnp.float32))
        return (v_t, out["suffix_layer_inputs"]) if kwargs.get("layer_inputs") else v_t

    def sample_actions(
        self, rng: jax.Array | None, obs: Observation, *, num_steps: int | None = None, noise: jax.Array | None = None
    ) -> jax.Array:
        """Euler integration from noise (t = 1) to actions (t = 0): [B, chunk_size, max_action_dim]."""
        c = self.config
        obs = preprocess_observation(obs, c.image_keys, c.image_resolution, "top_left", False)
        num_steps = num_steps or c.num_steps
        if noise is None:
            noise = jax.random.normal(rng, (obs.batch_size, c.chunk_size, c.max_action_dim))
        kv_cache, prefix_mask = self.prefill(obs, None if rng is None else jax.random.fold_in(rng, 1))

        def velocity(x_t, time):
            return self.denoise_step(kv_cache, prefix_mask, x_t, jnp.broadcast_to(time, (obs.batch_size,)))

        # LeRobot's times, each formed in float64 and rounded once
        return integrate(velocity, noise.astype(jnp.float32), num_steps, times="exact")
