"""Trace-time argument checks: a wrong shape or dtype fails here with the argument's name."""

from collections.abc import Sequence

import jax.numpy as jnp


def check_trailing(name: str, x, trailing: Sequence[int | None], *, min_ndim: int | None = None) -> None:
    """Raises ValueError unless `x.shape` ends with `trailing` (None matches any size)."""
    shape = tuple(jnp.shape(x))
    want = len(trailing) if min_ndim is None else max(min_ndim, len(trailing))
    ok = len(shape) >= want and all(
        t is None or s == t for s, t in zip(shape[len(shape) - len(trailing) :], trailing, strict=True)
    )
    if not ok:
        pattern = "[..., " + ", ".join("*" if t is None else str(t) for t in trailing) + "]"
        raise ValueError(f"`{name}` must have shape {pattern}, got {shape}.")


def check_floating(name: str, x) -> None:
    if not jnp.issubdtype(jnp.result_type(x), jnp.floating):
        raise ValueError(f"`{name}` must be a floating-point array (metres / pixels), got dtype {jnp.result_type(x)}.")


def broadcast_batch(names: Sequence[str], shapes: Sequence[tuple[int, ...]]) -> tuple[int, ...]:
    """Broadcasts leading batch shapes, naming the arguments when they are incompatible."""
    try:
        return tuple(jnp.broadcast_shapes(*shapes))
    except ValueError:
        desc = ", ".join(f"{n} batch {s}" for n, s in zip(names, shapes, strict=True))
        raise ValueError(f"Leading (batch/camera) axes do not broadcast: {desc}.") from None
