"""The fused attention kernels (`Pi0Config.attention`) against the models' einsum formulation (openpi's, which the
parity fixtures pin): same weights, same inputs, same loss and sampled actions (and on the GPU, cuDNN's gradients)."""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

import configs
from pointmap_jax.models.observation import Observation
from pointmap_jax.models.pi0 import Pi0, Pi0Config
from tests.models.random_weights import random_model

# Tiny pi0.5: the SigLIP tower and the two-expert Gemma (a padded prompt and a missing camera in the prefix mask,
# the KV cache in sampling) go through the kernel; the pointmap tower is the same SigLIP code (its setting is
# checked below)
TINY = dataclasses.replace(configs.TINY_MODEL, remat_policy=None)
SIZE = TINY.siglip.image_size


def _obs(batch: int, seed: int = 0) -> Observation:
    rng = np.random.default_rng(seed)
    slots = TINY.image_keys
    k = np.array([[60.0, 0, (SIZE - 1) / 2], [0, 60.0, (SIZE - 1) / 2], [0, 0, 1]], np.float32)
    cam = np.eye(4, dtype=np.float32)
    cam[:3, 3] = (-0.5, 0.2, 1.2)
    return Observation(
        images={s: jnp.asarray(rng.uniform(-1, 1, (batch, SIZE, SIZE, 3)), jnp.float32) for s in slots},
        image_masks={s: jnp.asarray([True] * (batch - 1) + [False]) for s in slots},  # a missing camera too
        depth={s: jnp.asarray(rng.uniform(0.3, 2.0, (batch, SIZE, SIZE)), jnp.float32) for s in slots},
        intrinsics=dict.fromkeys(slots, jnp.asarray(np.broadcast_to(k, (batch, 3, 3)))),
        cam_to_base=dict.fromkeys(slots, jnp.asarray(np.broadcast_to(cam, (batch, 4, 4)))),
        ee_pos=jnp.asarray(rng.uniform(-0.3, 0.3, (batch, 3)), jnp.float32),
        state=jnp.asarray(rng.uniform(-1, 1, (batch, TINY.action_dim)), jnp.float32),
        tokenized_prompt=jnp.asarray(rng.integers(3, TINY.vocab_size, (batch, TINY.max_token_len)), jnp.int32),
        tokenized_prompt_mask=jnp.asarray(np.arange(TINY.max_token_len)[None].repeat(batch, 0) < 12),
    )


def _outputs(config: Pi0Config, obs: Observation) -> tuple:
    graphdef, params = nnx.split(random_model(config, 7), nnx.Param)
    actions = jax.random.normal(jax.random.key(1), (obs.batch_size, config.action_horizon, config.action_dim))
    noise = jax.random.normal(jax.random.key(2), actions.shape)

    @jax.jit
    def run(params):
        model = nnx.merge(graphdef, params)
        loss = model.compute_loss(jax.random.key(3), obs, actions)
        return loss, model.sample_actions(jax.random.key(4), obs, num_steps=2, noise=noise)

    return jax.device_get(run(params))


def test_xla_kernel_matches_the_einsum_formulation():
    """Forward only on the CPU (the XLA kernel's gradient is autodiff of plain ops); the GPU test below covers
    cuDNN's own backward kernel through the training loss's gradient."""
    obs = _obs(batch=2)
    loss, sampled = _outputs(TINY, obs)
    fused_loss, fused_sampled = _outputs(dataclasses.replace(TINY, attention="xla"), obs)
    np.testing.assert_allclose(fused_loss, loss, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(fused_sampled, sampled, rtol=1e-4, atol=1e-5)


def test_every_tower_gets_the_kernel():
    config = dataclasses.replace(TINY, geometry=configs.POINTMAP_EE, attention="xla")
    model = jax.eval_shape(lambda: Pi0(config, rngs=nnx.Rngs(0)))
    towers = (model.PaliGemma.img, model.PaliGemma.llm, getattr(model, config.geometry.tower_name))
    assert [t.attention for t in towers] == ["xla"] * 3


def test_unknown_attention_kernel_is_rejected():
    with pytest.raises(ValueError, match=r"Pi0Config\.attention must be one of"):
        Pi0Config(attention="flash")


@pytest.mark.gpu
@pytest.mark.skipif(os.environ.get("POINTMAP_TEST_GPU") != "1", reason="cuDNN attention needs the GPU machine")
def test_cudnn_kernel_matches_the_einsum_formulation_in_bf16():
    config = dataclasses.replace(TINY, dtype="bfloat16")
    obs = _obs(batch=2)

    def loss_and_grads(config):
        graphdef, params = nnx.split(random_model(config, 7), nnx.Param)
        actions = jax.random.normal(jax.random.key(1), (2, config.action_horizon, config.action_dim))

        def loss(p):
            return jnp.mean(nnx.merge(graphdef, p).compute_loss(jax.random.key(3), obs, actions))

        return jax.device_get(jax.jit(jax.value_and_grad(loss))(params))

    cudnn = dataclasses.replace(config, attention="cudnn")
    (loss, sampled), (cudnn_loss, cudnn_sampled) = _outputs(config, obs), _outputs(cudnn, obs)
    np.testing.assert_allclose(cudnn_loss, loss, rtol=2e-2, atol=2e-2)
    np.testing.assert_allclose(cudnn_sampled, sampled, atol=5e-2)
    (value, grads), (cudnn_value, cudnn_grads) = loss_and_grads(config), loss_and_grads(cudnn)
    np.testing.assert_allclose(cudnn_value, value, rtol=2e-2)
    for g, cg in zip(jax.tree.leaves(grads), jax.tree.leaves(cudnn_grads), strict=True):
        scale = np.abs(np.asarray(g, np.float32)).max() + 1e-12
        np.testing.assert_allclose(np.asarray(cg, np.float32) / scale, np.asarray(g, np.float32) / scale, atol=5e-2)
