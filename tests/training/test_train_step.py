"""The generic train step on a small regression model: accumulation, EMA, freezing, metrics."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx

from pointmap_jax.training.optimizer import OptimizerConfig, ScheduleConfig, make_optimizer
from pointmap_jax.training.train_step import init_train_state, make_train_step, param_norm


class _Regressor(nnx.Module):
    def __init__(self, rngs):
        self.body = nnx.Linear(4, 8, rngs=rngs)
        self.head = nnx.Linear(8, 2, rngs=rngs)


def _loss(model, rng, obs, actions):
    return jnp.mean(jnp.square(model.head(jnp.tanh(model.body(obs))) - actions))


def _setup(trainable=None, ema=False):
    graphdef, params = nnx.split(_Regressor(nnx.Rngs(0)), nnx.Param)
    tx = make_optimizer(
        OptimizerConfig(), ScheduleConfig(peak_lr=1e-2, warmup_steps=1, decay_steps=10), trainable, params
    )
    return graphdef, tx, init_train_state(params, tx, ema=ema)


def _data():
    rng = np.random.default_rng(0)
    return jnp.asarray(rng.normal(size=(8, 4)), jnp.float32), jnp.asarray(rng.normal(size=(8, 2)), jnp.float32)


def test_gradient_accumulation_equals_the_full_batch():
    graphdef, tx, state = _setup()
    obs, actions = _data()
    full = jax.jit(make_train_step(graphdef, tx, loss_fn=_loss))
    accum = jax.jit(make_train_step(graphdef, tx, loss_fn=_loss, accum_steps=4))
    s1, m1 = full(state, obs, actions, jax.random.key(0))
    s2, m2 = accum(state, obs, actions, jax.random.key(0))
    np.testing.assert_allclose(float(m1["loss"]), float(m2["loss"]), rtol=1e-6)
    np.testing.assert_allclose(float(m1["grad_norm"]), float(m2["grad_norm"]), rtol=1e-5)
    for a, b in zip(jax.tree.leaves(s1.params), jax.tree.leaves(s2.params), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-6)
    assert int(s1.step) == int(s2.step) == 1


def test_ema_follows_the_update_rule():
    graphdef, tx, state = _setup(ema=True)
    step = jax.jit(make_train_step(graphdef, tx, loss_fn=_loss, ema_decay=0.9))
    obs, actions = _data()
    new, _ = step(state, obs, actions, jax.random.key(0))
    for e0, p1, e1 in zip(jax.tree.leaves(state.ema_params), jax.tree.leaves(new.params),
                          jax.tree.leaves(new.ema_params), strict=True):  # fmt: skip
        np.testing.assert_allclose(np.asarray(e1), 0.9 * np.asarray(e0) + 0.1 * np.asarray(p1), atol=1e-7)


def test_frozen_parameters_do_not_move():
    graphdef, tx, state = _setup(trainable=lambda path: path.startswith("head/"))
    step = jax.jit(make_train_step(graphdef, tx, loss_fn=_loss))
    obs, actions = _data()
    new, _ = step(state, obs, actions, jax.random.key(0))
    np.testing.assert_array_equal(
        np.asarray(new.params["body"]["kernel"][...]), np.asarray(state.params["body"]["kernel"][...])
    )
    assert not np.array_equal(
        np.asarray(new.params["head"]["kernel"][...]), np.asarray(state.params["head"]["kernel"][...])
    )


def test_param_norm_excludes_biases():
    _, _, state = _setup()
    kernels = [state.params["body"]["kernel"][...], state.params["head"]["kernel"][...]]
    np.testing.assert_allclose(float(param_norm(state.params)), float(optax.global_norm(kernels)), rtol=1e-6)
