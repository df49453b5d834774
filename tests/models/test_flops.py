"""The analytic FLOP formula against XLA's own cost analysis of compiled passes."""

import jax
import jax.numpy as jnp
import pytest

from pointmap_jax.models import flops
from pointmap_jax.models.attention import make_attn_mask
from pointmap_jax.models.gemma import GemmaConfig
from pointmap_jax.models.observation import IMAGE_KEYS, Observation
from pointmap_jax.models.pi0 import Pi0Config
from pointmap_jax.models.siglip import SiglipConfig
from tests.models.random_weights import random_model


def _config(pi05: bool) -> Pi0Config:
    # Wide enough that matmuls dominate XLA's count (which also includes elementwise ops); depth 1 because
    # XLA's cost analysis counts a scanned (while-loop) body once, whatever its trip count.
    return Pi0Config(
        pi05=pi05, action_dim=16, action_horizon=16, max_token_len=32, dtype="float32", remat_policy=None,
        paligemma=GemmaConfig(256, 1, 1024, 4, 1, 64), action_expert=GemmaConfig(128, 1, 512, 4, 1, 64),
        siglip=SiglipConfig(128, 1, 512, 2, patch_size=32), vocab_size=512,
    )  # fmt: skip


def _obs(config: Pi0Config, batch: int) -> Observation:
    img = jnp.zeros((batch, 224, 224, 3))
    return Observation(
        images=dict.fromkeys(IMAGE_KEYS, img),
        image_masks={k: jnp.ones(batch, bool) for k in IMAGE_KEYS},
        state=jnp.zeros((batch, config.action_dim)),
        tokenized_prompt=jnp.zeros((batch, config.max_token_len), jnp.int32),
        tokenized_prompt_mask=jnp.ones((batch, config.max_token_len), bool),
    )


def _xla_flops(fn, *args) -> float:
    cost = jax.jit(fn).lower(*args).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return float(cost["flops"])


def _close(ours: int, xla: float) -> bool:
    return 0.97 < ours / xla <= 1.0  # XLA also counts the (few) elementwise FLOPs


@pytest.mark.parametrize("pi05", [False, True])
def test_forward_flops_match_xla_cost_analysis(pi05):
    config = _config(pi05)
    model = random_model(config)
    batch = 2
    x_t = jnp.zeros((batch, config.action_horizon, config.action_dim))
    # both outputs returned so that XLA cannot drop the prefix's last-layer work (the scanned model can't)
    xla = _xla_flops(model.joint_forward, _obs(config, batch), x_t, jnp.full((batch,), 0.5))
    ours = flops.forward_flops(config, batch)
    assert _close(ours, xla), (ours, xla)
    assert flops.train_step_flops(config, batch) == 3 * ours


def test_sample_flops_compose_prefill_and_cached_steps():
    config = _config(True)
    model = random_model(config)
    obs = _obs(config, 1)
    llm = model.PaliGemma.llm
    vision = _xla_flops(model.embed_images, obs)
    tokens, mask, ar = jax.jit(model.embed_prefix)(obs)  # (eagerly, every op would compile on its own)
    positions = jnp.cumsum(mask, axis=1) - 1
    prefill = _xla_flops(lambda t: llm([t, None], positions, make_attn_mask(mask, ar)), tokens)
    _, kv = jax.jit(lambda t: llm([t, None], positions, make_attn_mask(mask, ar)))(tokens)
    horizon = config.action_horizon
    suffix = jnp.zeros((1, horizon, config.action_expert.width))
    full_mask = jnp.ones((1, horizon, tokens.shape[1] + horizon), bool)
    step_pos = tokens.shape[1] + jnp.arange(horizon)[None]
    cond = jnp.zeros((1, config.action_expert.width))
    step = _xla_flops(lambda s: llm([None, s], step_pos, full_mask, adarms_cond=[None, cond], kv_cache=kv), suffix)
    pre, suf = flops.prefix_len(config), flops.suffix_len(config)
    assert _close(flops.siglip_flops(config.siglip, config.paligemma.width, 3), vision)
    assert _close(flops.gemma_flops((config.paligemma, config.action_expert), (pre, 0), pre), prefill)
    assert _close(flops.gemma_flops((config.paligemma, config.action_expert), (0, suf), pre + suf, (False, True)), step)
    total = flops.sample_flops(config, 1, num_steps=10)
    assert _close(total, vision + prefill + 10 * step)
