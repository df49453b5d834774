"""The flow-matching recipe both model families train and sample with (openpi's pi0 and LeRobot's SmolVLA share
it): x_t = t * noise + (1 - t) * actions, the target velocity u_t = noise - actions, noise ~ N(0, I) and
t ~ Beta(1.5, 1) * 0.999 + 0.001; sampling integrates dx/dt = v from t = 1 (noise) to 0 (actions) with Euler
steps. The families differ in how the steps' times are formed (`integrate`'s `times`), which their parity with
openpi and LeRobot depends on. Also the config check of the compute dtype."""

from collections.abc import Callable
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

COMPUTE_DTYPES = ("bfloat16", "float32")


def check_dtype(config_name: str, dtype: str) -> None:
    """A compute dtype the models run in (parameters stay float32)."""
    if dtype not in COMPUTE_DTYPES:
        raise ValueError(f"{config_name}.dtype must be 'bfloat16' or 'float32', got {dtype!r}.")


def noisy_actions(
    rng: jax.Array, actions: jax.Array, *, noise: jax.Array | None = None, time: jax.Array | None = None
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """(geometry_rng, x_t [B, H, D], u_t [B, H, D], time [B]) for action chunks [B, H, D]. `noise` [B, H, D] and
    `time` [B] may be given; else drawn from `rng` (split into the geometry tower's key, the noise's, the
    time's, in that order)."""
    geometry_rng, noise_rng, time_rng = jax.random.split(rng, 3)
    if noise is None:
        noise = jax.random.normal(noise_rng, actions.shape)
    if time is None:
        time = jax.random.beta(time_rng, 1.5, 1.0, actions.shape[:-2]) * 0.999 + 0.001
    t = time[..., None, None]
    return geometry_rng, t * noise + (1 - t) * actions, noise - actions, time


def euler_times(num_steps: int) -> np.ndarray:
    """[num_steps] float32 times t_k = 1 - k / num_steps, formed in float64 and rounded once (as LeRobot's Python
    loop does: accumulating or multiplying in float32 moves t by 1e-7, which the 4 ms periods amplify)."""
    return np.asarray([1.0 + k * (-1.0 / num_steps) for k in range(num_steps)], np.float32)


def integrate(
    velocity: Callable[[jax.Array, jax.Array], jax.Array],
    noise: jax.Array,
    num_steps: int,
    times: Literal["accumulated", "exact"],
) -> jax.Array:
    """x_0 from x_1 = `noise` by `num_steps` Euler steps x <- x + dt * velocity(x, t), dt = -1 / num_steps (t a
    float32 scalar). `times`: "accumulated" (openpi: t starts at 1 and adds dt in float32 while t >= -dt / 2)
    or "exact" (LeRobot: `euler_times`)."""
    dt = -1.0 / num_steps
    if times == "accumulated":

        def step(carry):
            x_t, time = carry
            return x_t + dt * velocity(x_t, time), time + dt

        x_0, _ = jax.lax.while_loop(lambda carry: carry[1] >= -dt / 2, step, (noise, jnp.float32(1.0)))
        return x_0
    if times != "exact":
        raise ValueError(f"times must be 'accumulated' or 'exact', got {times!r}.")
    schedule = jnp.asarray(euler_times(num_steps))
    return jax.lax.fori_loop(0, num_steps, lambda k, x_t: x_t + dt * velocity(x_t, schedule[k]), noise)
