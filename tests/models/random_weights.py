"""Test models with random weights, built without running their initializers.

`policies.make_model` compiles the model's initializers (~12 s for a tiny pi0.5 on the 2-core CPU) and randomising
its parameters one by one, eagerly, ~20 s more (a small program per shape). Here the structure comes from
`jax.eval_shape` and every weight from numpy (no compile): 0.05 * N(0, 1) everywhere, so that no
zero-initialised head or adaRMS projection hides a path from a gradient check.
"""

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from pointmap_jax.models import policies


def random_params(abstract, seed: int, scale: float = 0.05):
    """A tree like `abstract` (arrays or ShapeDtypeStructs) of scale * N(0, 1) arrays, drawn in numpy (no compile:
    one jitted normal per leaf took ~20 s to compile for a tiny pi0.5)."""
    leaves, tree = jax.tree.flatten(abstract)
    rng = np.random.default_rng(seed)
    return jax.tree.unflatten(
        tree, [jnp.asarray(scale * rng.standard_normal(a.shape, np.float32), a.dtype) for a in leaves]
    )


def random_model(config: policies.ModelConfig, seed: int = 0) -> policies.Model:
    """A model of `config` (pi0 / pi0.5 or SmolVLA) with `random_params` weights."""
    cls = policies.family(config).model_type
    graphdef, abstract = nnx.split(jax.eval_shape(lambda: cls(config, rngs=nnx.Rngs(0))), nnx.Param)
    return nnx.merge(graphdef, random_params(abstract, seed))


def randomize(module: nnx.Module, seed: int) -> None:
    """Replaces every parameter of `module` (a model or one of its towers) in place with `random_params`."""
    nnx.update(module, random_params(nnx.state(module, nnx.Param), seed))
