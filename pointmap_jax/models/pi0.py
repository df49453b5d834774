"""pi0 / pi0.5: PaliGemma (SigLIP + Gemma 2B) prefix, Gemma 300M action expert, flow matching.

Time convention (openpi's): t = 1 is noise, t = 0 is data; x_t = t * noise + (1 - t) * actions and the
network predicts u_t = noise - actions. Sampling integrates Euler steps from t = 1 with dt = -1 / num_steps,
accumulating t in float32, over a prefix KV cache filled once.
"""

import dataclasses
import re
from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import nnx

from pointmap_jax.models import params as P
from pointmap_jax.models.attention import check_attention, make_attn_mask
from pointmap_jax.models.base import BaseModel
from pointmap_jax.models.flow_matching import check_dtype, integrate, noisy_actions
from pointmap_jax.models.gemma import PALIGEMMA_VOCAB_SIZE, Gemma, GemmaConfig, gemma_variant
from pointmap_jax.models.geometry_encoders import GeometryConfig, GeometryFusion, make_geometry_encoder
from pointmap_jax.models.observation import IMAGE_KEYS, Observation, preprocess_observation
from pointmap_jax.models.siglip import SigLIP, SiglipConfig, decode_variant


@dataclasses.dataclass(frozen=True)
class Pi0Config:
    """pi0 (`pi05=False`) or pi0.5 (`pi05=True`). Dimensions are explicit; `from_variants` decodes names.

    dtype is the compute dtype (params are float32). max_token_len defaults to 200 (pi0.5) / 48 (pi0);
    discrete_state_input (pi0.5 puts the discretised state into the prompt) defaults to pi05.
    """

    pi05: bool = False
    action_dim: int = 32
    action_horizon: int = 50
    max_token_len: int | None = None
    paligemma: GemmaConfig = gemma_variant("gemma_2b")
    action_expert: GemmaConfig = gemma_variant("gemma_300m")
    siglip: SiglipConfig = decode_variant("So400m/14")
    vocab_size: int = PALIGEMMA_VOCAB_SIZE
    dtype: str = "bfloat16"
    remat_policy: str | None = "nothing_saveable"
    attention: str = "einsum"  # the attention kernel of every tower and the LLM: `models.attention.ATTENTION`
    discrete_state_input: bool | None = None
    image_keys: tuple[str, ...] = IMAGE_KEYS
    geometry: GeometryConfig = GeometryConfig()

    def __post_init__(self) -> None:
        if self.max_token_len is None:
            object.__setattr__(self, "max_token_len", 200 if self.pi05 else 48)
        if self.discrete_state_input is None:
            object.__setattr__(self, "discrete_state_input", self.pi05)
        check_dtype("Pi0Config", self.dtype)
        check_attention(self.attention, "Pi0Config.attention")

    @property
    def image_resolution(self) -> tuple[int, int]:
        """(H, W) every image slot is resized to (with padding) before the towers: the SigLIP tower's
        `image_size` (224 for openpi checkpoints; smaller for models trained from scratch on small images)."""
        return (self.siglip.image_size, self.siglip.image_size)

    def freeze_filter(self) -> Callable[[str], bool]:
        """openpi's LoRA freeze rule as a predicate on '/'-joined parameter paths (True = frozen).

        LoRA on the PaliGemma expert freezes `.*llm.*` (minus the action expert `.*llm.*_1.*` unless it is
        LoRA too); LoRA on the expert alone freezes `.*llm.*_1.*`; LoRA factors (`.*lora.*`) always train.
        SigLIP and the projections are never frozen by this rule (as in openpi).
        """
        rules: list[Callable[[str], bool]] = []
        llm, expert, lora = (re.compile(r) for r in (r".*llm.*", r".*llm.*_1.*", r".*lora.*"))
        pali_lora = self.paligemma.lora_attn is not None or self.paligemma.lora_ffn is not None
        expert_lora = self.action_expert.lora_attn is not None or self.action_expert.lora_ffn is not None
        if pali_lora:
            rules.append(lambda p: bool(llm.fullmatch(p)))
            if not expert_lora:
                rules.append(lambda p: not expert.fullmatch(p))
        elif expert_lora:
            rules.append(lambda p: bool(expert.fullmatch(p)))
        if not rules:
            return lambda _: False
        rules.append(lambda p: not lora.fullmatch(p))
        return lambda path: all(rule(path) for rule in rules)

    @classmethod
    def from_variants(
        cls,
        *,
        paligemma_variant: str = "gemma_2b",
        action_expert_variant: str = "gemma_300m",
        siglip_variant: str = "So400m/14",
        **kwargs,
    ) -> "Pi0Config":
        """openpi-style construction by variant names, e.g. ('dummy', 'dummy', 'dummy/14') for tests."""
        return cls(
            paligemma=gemma_variant(paligemma_variant),
            action_expert=gemma_variant(action_expert_variant),
            siglip=decode_variant(siglip_variant),
            **kwargs,
        )


def posemb_sincos(pos: jax.Array, dim: int, min_period: float, max_period: float) -> jax.Array:
    """Sine-cosine embedding [B, dim] of scalars pos [B], openpi's op order (sensitive at 4e-3 periods)."""
    if dim % 2:
        raise ValueError(f"embedding dim must be even, got {dim}")
    fraction = jnp.linspace(0.0, 1.0, dim // 2)
    period = min_period * (max_period / min_period) ** fraction
    angle = jnp.einsum("i,j->ij", pos, 1.0 / period * 2 * jnp.pi, precision=jax.lax.Precision.HIGHEST)
    return jnp.concatenate([jnp.sin(angle), jnp.cos(angle)], axis=-1)


class Pi0(GeometryFusion, BaseModel):
    """pi0 / pi0.5 with openpi's parameter tree: `PaliGemma/{img,llm}`, `action_in_proj`, `action_out_proj`,
    and `time_mlp_{in,out}` (pi0.5) or `state_proj`, `action_time_mlp_{in,out}` (pi0)."""

    image_pad = "centre"  # openpi's resize_with_pad

    def __init__(self, config: Pi0Config, *, rngs: nnx.Rngs) -> None:
        self.config = config
        img = SigLIP(
            config.siglip,
            config.paligemma.width,
            dtype=config.dtype,
            remat_policy=config.remat_policy,
            attention=config.attention,
            rngs=rngs,
        )
        llm = Gemma(
            (config.paligemma, config.action_expert),
            vocab_size=config.vocab_size,
            adarms=(False, config.pi05),
            embed_dtype=config.dtype,
            remat_policy=config.remat_policy,
            attention=config.attention,
            rngs=rngs,
        )
        self.PaliGemma = P.ParamGroup(img=img, llm=llm)
        width = config.action_expert.width
        self.action_in_proj = nnx.Linear(config.action_dim, width, rngs=rngs)
        if config.pi05:
            self.time_mlp_in = nnx.Linear(width, width, rngs=rngs)
            self.time_mlp_out = nnx.Linear(width, width, rngs=rngs)
        else:
            self.state_proj = nnx.Linear(config.action_dim, width, rngs=rngs)
            self.action_time_mlp_in = nnx.Linear(2 * width, width, rngs=rngs)
            self.action_time_mlp_out = nnx.Linear(width, width, rngs=rngs)
        self.action_out_proj = nnx.Linear(width, config.action_dim, rngs=rngs)
        geometry = config.geometry
        if geometry.enabled:
            encoder = make_geometry_encoder(
                geometry, config.siglip, config.paligemma.width, dtype=config.dtype,
                remat_policy=config.remat_policy, attention=config.attention, rngs=rngs,
            )  # fmt: skip
            setattr(self, geometry.tower_name, encoder)
            if geometry.init == "rgb":
                self.init_geometry_from_rgb()

    @property
    def rgb_tower(self) -> SigLIP:
        return self.PaliGemma.img

    # -- prefix: images + prompt -------------------------------------------------------------------------
    def embed_images(self, obs: Observation) -> list[jax.Array]:
        """Per image slot, the SigLIP tokens [B, 256, width] (one batched tower call over all slots)."""
        keys = self.config.image_keys
        stacked = jnp.concatenate([obs.images[k] for k in keys], axis=0)
        tokens = self.PaliGemma.img(stacked)
        return list(jnp.split(tokens, len(keys), axis=0))

    def embed_prefix(
        self, obs: Observation, geometry_key: jax.Array | None = None
    ) -> tuple[jax.Array, jax.Array, jax.Array]:
        """-> tokens [B, S, width], input mask [B, S], ar mask [S] (all False: bidirectional prefix)."""
        tokens, masks = [], []
        for key, blocks in zip(self.config.image_keys, self.embed_cameras(obs, geometry_key), strict=True):
            for block in blocks:
                tokens.append(block)
                masks.append(jnp.repeat(obs.image_masks[key][:, None], block.shape[1], axis=1))
        if obs.tokenized_prompt is not None:
            tokens.append(self.PaliGemma.llm.embed(obs.tokenized_prompt))
            masks.append(obs.tokenized_prompt_mask)
        tokens = jnp.concatenate(tokens, axis=1)
        return tokens, jnp.concatenate(masks, axis=1), jnp.zeros(tokens.shape[1], bool)

    # -- suffix: (state), noisy actions, time ------------------------------------------------------------
    def embed_suffix(
        self, obs: Observation, noisy_actions: jax.Array, timestep: jax.Array
    ) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array | None]:
        """-> tokens [B, S', width_e], input mask [B, S'], ar mask [S'], adaRMS conditioning [B, width_e] | None."""
        horizon = noisy_actions.shape[1]
        tokens, ar = [], []
        if not self.config.pi05:
            tokens.append(self.state_proj(obs.state)[:, None, :])
            ar.append(True)
        action_tokens = self.action_in_proj(noisy_actions)
        time_emb = posemb_sincos(timestep, self.action_in_proj.out_features, min_period=4e-3, max_period=4.0)
        if self.config.pi05:
            cond = nnx.swish(self.time_mlp_out(nnx.swish(self.time_mlp_in(time_emb))))
            tokens.append(action_tokens)
        else:
            time_tokens = jnp.repeat(time_emb[:, None, :], horizon, axis=1)
            x = self.action_time_mlp_in(jnp.concatenate([action_tokens, time_tokens], axis=-1))
            tokens.append(self.action_time_mlp_out(nnx.swish(x)))
            cond = None
        ar += [True] + [False] * (horizon - 1)
        tokens = jnp.concatenate(tokens, axis=1)
        return tokens, jnp.ones(tokens.shape[:2], bool), jnp.asarray(ar), cond

    # -- training ----------------------------------------------------------------------------------------
    def joint_forward(
        self, obs: Observation, x_t: jax.Array, time: jax.Array, geometry_key: jax.Array | None = None
    ) -> tuple[jax.Array, jax.Array]:
        """One joint prefix+suffix pass -> (final-normed prefix output [B, S, width], v_t [B, H, action_dim])."""
        prefix_tokens, prefix_mask, prefix_ar = self.embed_prefix(obs, geometry_key)
        suffix_tokens, suffix_mask, suffix_ar, cond = self.embed_suffix(obs, x_t, time)
        input_mask = jnp.concatenate([prefix_mask, suffix_mask], axis=1)
        attn_mask = make_attn_mask(input_mask, jnp.concatenate([prefix_ar, suffix_ar]))
        positions = jnp.cumsum(input_mask, axis=1) - 1
        (prefix_out, suffix_out), _ = self.PaliGemma.llm(
            [prefix_tokens, suffix_tokens], positions, attn_mask, adarms_cond=[None, cond]
        )
        return prefix_out, self.action_out_proj(suffix_out[:, -x_t.shape[1] :])

    def velocity(
        self, obs: Observation, x_t: jax.Array, time: jax.Array, geometry_key: jax.Array | None = None
    ) -> jax.Array:
        """Predicted velocity v_t [B, H, action_dim] at (x_t, t)."""
        return self.joint_forward(obs, x_t, time, geometry_key)[1]

    def compute_loss(
        self,
        rng: jax.Array,
        obs: Observation,
        actions: jax.Array,
        *,
        noise: jax.Array | None = None,
        time: jax.Array | None = None,
    ) -> jax.Array:
        """Flow-matching loss per element [B, H]. noise [B, H, D] and time [B] may be given explicitly;
        otherwise noise ~ N(0, I) and t ~ Beta(1.5, 1) * 0.999 + 0.001 from rng (openpi's recipe)."""
        obs = preprocess_observation(obs, self.config.image_keys, self.config.image_resolution)
        geometry_rng, x_t, u_t, time = noisy_actions(rng, actions, noise=noise, time=time)
        v_t = self.velocity(obs, x_t, time, geometry_rng)
        return jnp.mean(jnp.square(v_t - u_t), axis=-1)

    # -- inference ---------------------------------------------------------------------------------------
    def prefill(
        self, obs: Observation, geometry_key: jax.Array | None = None
    ) -> tuple[tuple[jax.Array, jax.Array], jax.Array]:
        """Runs the prefix through the LLM expert once -> (kv_cache (k, v) [L, B, S, K, H], prefix mask [B, S])."""
        prefix_tokens, prefix_mask, prefix_ar = self.embed_prefix(obs, geometry_key)
        positions = jnp.cumsum(prefix_mask, axis=1) - 1
        _, kv_cache = self.PaliGemma.llm([prefix_tokens, None], positions, make_attn_mask(prefix_mask, prefix_ar))
        return kv_cache, prefix_mask

    def sample_actions(
        self, rng: jax.Array, obs: Observation, *, num_steps: int = 10, noise: jax.Array | None = None
    ) -> jax.Array:
        """Euler integration of the flow from noise (t = 1) to actions (t = 0): [B, H, action_dim]."""
        obs = preprocess_observation(obs, self.config.image_keys, self.config.image_resolution)
        batch = obs.batch_size
        if noise is None:
            noise = jax.random.normal(rng, (batch, self.config.action_horizon, self.config.action_dim))
        kv_cache, prefix_mask = self.prefill(obs, None if rng is None else jax.random.fold_in(rng, 1))

        def velocity(x_t, time):
            suffix_tokens, suffix_mask, suffix_ar, cond = self.embed_suffix(obs, x_t, jnp.broadcast_to(time, batch))
            suffix_attn = make_attn_mask(suffix_mask, suffix_ar)
            prefix_attn = jnp.repeat(prefix_mask[:, None, :], suffix_tokens.shape[1], axis=1)
            full_mask = jnp.concatenate([prefix_attn, suffix_attn], axis=-1)
            positions = jnp.sum(prefix_mask, axis=-1)[:, None] + jnp.cumsum(suffix_mask, axis=-1) - 1
            (_, suffix_out), _ = self.PaliGemma.llm(
                [None, suffix_tokens], positions, full_mask, adarms_cond=[None, cond], kv_cache=kv_cache
            )
            return self.action_out_proj(suffix_out[:, -x_t.shape[1] :])

        return integrate(velocity, noise, num_steps, times="accumulated")  # openpi's float32 time accumulation
