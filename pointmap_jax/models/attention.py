"""Which kernel computes softmax(q k^T) v in the Gemma experts and the SigLIP towers.

- "einsum" (default): the models' own einsum formulation, openpi's and big_vision's op for op (the parity
  fixtures pin it): logits, mask, softmax and the weighted sum as separate XLA ops.
- "xla": `jax.nn.dot_product_attention`'s XLA implementation (same maths; XLA may fuse it differently).
- "cudnn": `jax.nn.dot_product_attention` on cuDNN's fused flash attention: GPU only, bf16 / fp16 inputs, head
  dim a multiple of 8 and at most 256 on Hopper (Gemma 2B's is 256, So400m's 72), any boolean mask.
"""

import jax
import jax.numpy as jnp

ATTENTION = ("einsum", "xla", "cudnn")


def check_attention(name: str, field: str = "attention") -> None:
    if name not in ATTENTION:
        raise ValueError(f"{field} must be one of {ATTENTION}, got {name!r}.")


def fused_attention(q: jax.Array, k: jax.Array, v: jax.Array, mask: jax.Array | None, implementation: str):
    """q [B, T, N, H] already scaled by 1 / sqrt(H); k, v [B, S, K, H] (N a multiple of K: grouped-query
    attention); mask: bool, True = attend, broadcastable to [B, N, T, S], or None -> [B, T, N, H] in v's dtype."""
    return jax.nn.dot_product_attention(q, k, v, mask=mask, scale=1.0, implementation=implementation)


def make_attn_mask(input_mask: jax.Array, ar_mask: jax.Array) -> jax.Array:
    """big_vision prefix-LM mask [B, T, T]: i attends j iff cumsum(ar)[j] <= cumsum(ar)[i], both valid."""
    ar_mask = jnp.broadcast_to(ar_mask, input_mask.shape)
    cumsum = jnp.cumsum(ar_mask, axis=1)
    attn = cumsum[:, None, :] <= cumsum[:, :, None]
    valid = input_mask[:, None, :] * input_mask[:, :, None]
    return jnp.logical_and(attn, valid)
