"""SharedJit: closures that trace to the same computation share one compiled program; any difference separates them."""

import gc

import jax
import jax.numpy as jnp
import numpy as np

from pointmap_jax import shared_jit
from pointmap_jax.shared_jit import SharedJit, jaxpr_digest


def _program(table: np.ndarray):
    """x [5] -> x mod 3 + table + sum(sin x), through an inner jitted function called twice."""
    inner = jax.jit(lambda v: jnp.remainder(v, 3))

    def fn(x):
        return inner(x) + inner(x + 1) + jnp.asarray(table) + jnp.sin(x).sum()

    return fn


def test_digest_ignores_names_and_sharing_and_sees_values_dtypes_and_ops():
    x = jnp.linspace(0.0, 4.0, 5)
    base = jax.jit(_program(np.arange(5.0))).trace(x).jaxpr
    # the inner function as two jit objects: two sub-jaxprs where `base` has one, printed differently
    twice = [jax.jit(lambda v: jnp.remainder(v, 3)) for _ in range(2)]
    table = np.arange(5.0)
    split = jax.jit(lambda x: twice[0](x) + twice[1](x + 1) + jnp.asarray(table) + jnp.sin(x).sum()).trace(x).jaxpr
    assert str(split) != str(base)
    assert jaxpr_digest(split) == jaxpr_digest(base) == jaxpr_digest(jax.jit(_program(np.arange(5.0))).trace(x).jaxpr)
    other_value = jax.jit(_program(np.arange(5.0) + 1e-6)).trace(x).jaxpr
    other_dtype = jax.jit(_program(np.arange(5.0))).trace(jnp.zeros(5, jnp.int32)).jaxpr
    other_op = jax.jit(lambda x: twice[0](x) + twice[1](x + 2) + jnp.asarray(table) + jnp.sin(x).sum())
    digests = {jaxpr_digest(j) for j in (base, other_value, other_dtype, other_op.trace(x).jaxpr)}
    assert len(digests) == 4


def test_equal_closures_share_one_program_and_compute_as_jit():
    x = jnp.linspace(-2.0, 2.0, 5)
    a, b = SharedJit(_program(np.arange(5.0))), SharedJit(_program(np.arange(5.0)))
    c = SharedJit(_program(np.arange(5.0) * 2))
    want = jax.jit(_program(np.arange(5.0)))(x)
    np.testing.assert_array_equal(np.asarray(a(x)), np.asarray(want))
    np.testing.assert_array_equal(np.asarray(b(x)), np.asarray(want))
    np.testing.assert_array_equal(np.asarray(c(x)), np.asarray(jax.jit(_program(np.arange(5.0) * 2))(x)))
    (route_a,), (route_b,), (route_c,) = a._route.values(), b._route.values(), c._route.values()
    assert route_a is route_b is a.jitted and route_c is c.jitted
    assert b.jitted._cache_size() == 0  # b never compiled: a's executable served it
    # another argument shape is another trace and program, routed on its own
    ints = jnp.arange(5, dtype=jnp.int32)
    np.testing.assert_array_equal(np.asarray(b(ints)), np.asarray(jax.jit(_program(np.arange(5.0)))(ints)))
    assert len(b._route) == 2


def test_a_released_program_is_forgotten():
    x = jnp.ones(5)
    first = SharedJit(_program(np.full(5, 7.0)))
    first(x)
    (digest,) = [k for k, v in shared_jit._BY_DIGEST.items() if v is first.jitted]
    del first
    gc.collect()
    assert digest not in shared_jit._BY_DIGEST  # nothing held it: its kitchen (here, its table) can be freed
    second = SharedJit(_program(np.full(5, 7.0)))
    second(x)
    assert shared_jit._BY_DIGEST[digest] is second.jitted
