"""The jitted training step: flow-matching loss, gradients over trainable params, AdamW, optional EMA.

The model is split once into (graphdef, params); the train state carries only arrays, so it can be sharded,
donated and checkpointed. Gradient accumulation splits the per-step batch into `accum_steps` microbatches
and sums their gradients in a scan (same result as one large batch, less activation memory).
"""

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax
from flax import nnx, struct

from pointmap_jax.models.observation import Observation
from pointmap_jax.training.optimizer import path_str

_NORM_EXCLUDED = ("bias", "scale", "pos_embedding", "input_embedding")


@struct.dataclass
class TrainState:
    step: jax.Array
    params: nnx.State
    opt_state: optax.OptState
    ema_params: nnx.State | None = None


def init_train_state(params: nnx.State, tx: optax.GradientTransformation, ema: bool) -> TrainState:
    return TrainState(
        step=jnp.zeros((), jnp.int32),
        params=params,
        opt_state=tx.init(params),
        ema_params=jax.tree.map(jnp.copy, params) if ema else None,
    )


def param_norm(params) -> jax.Array:
    """Global L2 norm over weight matrices (openpi excludes biases, scales, embeddings and 1-D leaves)."""
    leaves = [
        leaf
        for keypath, leaf in jax.tree_util.tree_flatten_with_path(params)[0]
        if leaf.ndim > 1 and path_str(keypath).rsplit("/", 1)[-1] not in _NORM_EXCLUDED
    ]
    return optax.tree.norm(leaves)


def _split_microbatches(tree, accum_steps: int):
    def split(x):
        if x.shape[0] % accum_steps:
            raise ValueError(f"batch size {x.shape[0]} is not divisible by accum_steps={accum_steps}.")
        return x.reshape(accum_steps, x.shape[0] // accum_steps, *x.shape[1:])

    return jax.tree.map(split, tree)


def make_train_step(
    graphdef: nnx.GraphDef,
    tx: optax.GradientTransformation,
    *,
    ema_decay: float | None = None,
    accum_steps: int = 1,
    loss_fn: Callable | None = None,
) -> Callable[[TrainState, Observation, jax.Array, jax.Array], tuple[TrainState, dict]]:
    """Returns train_step(state, obs, actions, rng) -> (state, metrics). rng is folded with the step.

    loss_fn(model, rng, obs, actions) -> scalar defaults to the mean flow-matching loss.
    """

    def default_loss(model, rng, obs, actions):
        return jnp.mean(model.compute_loss(rng, obs, actions))

    loss_of = loss_fn or default_loss

    def micro_loss(params, rng, obs, actions):
        return loss_of(nnx.merge(graphdef, params), rng, obs, actions)

    grad_fn = jax.value_and_grad(micro_loss)

    def train_step(state: TrainState, obs: Observation, actions: jax.Array, rng: jax.Array):
        rng = jax.random.fold_in(rng, state.step)
        if accum_steps == 1:
            loss, grads = grad_fn(state.params, rng, obs, actions)
        else:
            micro = _split_microbatches((obs, actions), accum_steps)

            def body(carry, xs):
                loss_sum, grad_sum = carry
                i, (o, a) = xs
                loss_i, grads_i = grad_fn(state.params, jax.random.fold_in(rng, i), o, a)
                return (loss_sum + loss_i, jax.tree.map(jnp.add, grad_sum, grads_i)), None

            zeros = jax.tree.map(jnp.zeros_like, state.params)
            (loss, grads), _ = jax.lax.scan(body, (0.0, zeros), (jnp.arange(accum_steps), micro))
            loss = loss / accum_steps
            grads = jax.tree.map(lambda g: g / accum_steps, grads)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        ema = state.ema_params
        if ema is not None:
            ema = jax.tree.map(lambda e, p: ema_decay * e + (1 - ema_decay) * p, ema, params)
        new_state = dataclasses.replace(state, step=state.step + 1, params=params, opt_state=opt_state, ema_params=ema)
        metrics = {"loss": loss, "grad_norm": optax.tree.norm(grads), "param_norm": param_norm(params)}
        return new_state, metrics

    return train_step
