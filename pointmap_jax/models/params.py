"""Parameter containers whose attribute tree mirrors openpi's pure-dict parameter paths.

Every NNX module in `models/` stores its weights as `nnx.Param`s at exactly the path openpi uses
(e.g. `PaliGemma/llm/layers/attn/q_einsum/w`), so loading and exporting openpi checkpoints is a rename-free
walk. Layer-stacked leaves carry the layer axis first, as openpi's `nn.scan` does; the forward passes scan
over those stacked arrays with `jax.lax.scan`.
"""

from collections.abc import Callable, Iterator

import jax
import jax.numpy as jnp
from flax import nnx

Initializer = Callable[..., jax.Array]


class ParamGroup(nnx.Module):
    """A named group of parameters and sub-groups (one linen submodule of openpi's tree)."""

    def __init__(self, **children: "ParamGroup | jax.Array") -> None:
        for name, child in children.items():
            setattr(self, name, child if isinstance(child, nnx.Module) else nnx.Param(child))


def param_value(param: nnx.Variable):
    """The array held by a Variable (also a ShapeDtypeStruct in an abstract, eval_shape'd model)."""
    return param.get_value() if hasattr(param, "get_value") else param.value


def set_param_value(param: nnx.Variable, value) -> None:
    """Replaces the array held by a Variable (shape and dtype may change)."""
    if hasattr(param, "set_value"):
        param.set_value(value)
    else:  # flax < 0.12
        param.value = value


def module_arrays(module: nnx.Module) -> dict:
    """Nested dict {attribute: array | dict} of a module's parameters (direct and in sub-modules)."""
    out = {}
    for name, value in vars(module).items():
        if isinstance(value, nnx.Param):
            out[name] = param_value(value)
        elif isinstance(value, nnx.Module):
            sub = module_arrays(value)
            if sub:
                out[name] = sub
    return out


def iter_params(module: nnx.Module, prefix: str = "") -> Iterator[tuple[str, nnx.Param]]:
    """Yields ('/'-joined path, nnx.Param) for every parameter under `module`, in attribute order."""
    for name, value in vars(module).items():
        path = f"{prefix}{name}"
        if isinstance(value, nnx.Param):
            yield path, value
        elif isinstance(value, nnx.Module):
            yield from iter_params(value, path + "/")


def init(initializer: Initializer, rngs: nnx.Rngs, shape: tuple[int, ...]) -> jax.Array:
    """A float32 parameter array from `initializer` (params are float32; compute dtype is separate)."""
    return initializer(rngs.params(), shape, jnp.float32)


def zeros(shape: tuple[int, ...]) -> jax.Array:
    return jnp.zeros(shape, jnp.float32)


def ones(shape: tuple[int, ...]) -> jax.Array:
    return jnp.ones(shape, jnp.float32)


def stacked(initializer: Initializer, rngs: nnx.Rngs, depth: int, shape: tuple[int, ...]) -> jax.Array:
    """`depth` independent draws stacked on a leading layer axis: [depth, *shape]."""
    keys = jax.random.split(rngs.params(), depth)
    return jax.vmap(lambda k: initializer(k, shape, jnp.float32))(keys)


def remat_policy(name: str | None):
    """A `jax.checkpoint_policies` entry by name; None or 'none' disables rematerialisation."""
    if name in (None, "none"):
        return None
    policy = getattr(jax.checkpoint_policies, name, None)
    if policy is None:
        raise ValueError(f"Unknown remat policy {name!r}; use a name from jax.checkpoint_policies or 'none'.")
    return policy


def scan_layers(body: Callable, carry, stacked_params, xs=None, *, policy_name: str | None):
    """lax.scan of `body(carry, (layer_params, x)) -> (carry, y)` over stacked layers, rematerialised."""
    policy = remat_policy(policy_name)
    if policy_name not in (None, "none"):
        body = jax.checkpoint(body, policy=policy, prevent_cse=False)
    return jax.lax.scan(body, carry, (stacked_params, xs))
