"""The interface every policy family implements (pi0 / pi0.5 in `pi0.py`, SmolVLA in `smolvla.py`): what
training, evaluation and serving call. The family-specific facts outside the model (weights formats, freeze
rules, checkpoint assets) are in the model registry, `policies.py`."""

import abc
from typing import Protocol

import jax
from flax import nnx

from pointmap_jax.models.geometry_encoders import GeometryConfig
from pointmap_jax.models.observation import Observation


class BaseModelConfig(Protocol):
    """What the code outside a model reads from its config."""

    geometry: GeometryConfig  # the geometry tower (pointmap, Plucker, ...) and its fusion
    dtype: str  # compute dtype, 'bfloat16' or 'float32' (parameters are float32)

    @property
    def action_dim(self) -> int: ...  # the model's action (and state) width; data is zero-padded to it

    @property
    def action_horizon(self) -> int: ...  # actions per chunk

    @property
    def max_token_len(self) -> int: ...  # prompt tokens

    @property
    def image_keys(self) -> tuple[str, ...]: ...  # the image slots, in token order

    @property
    def image_resolution(self) -> tuple[int, int]: ...  # (H, W) the RGB tower sees


class BaseModel(nnx.Module, abc.ABC):
    """A flow-matching VLA policy on `Observation`s (images in [-1, 1] per slot, optional depth and calibration,
    state, tokenized prompt)."""

    config: BaseModelConfig

    @abc.abstractmethod
    def compute_loss(self, rng: jax.Array, obs: Observation, actions: jax.Array, *, noise=None, time=None) -> jax.Array:
        """Flow-matching loss per chunk step [B, H] for actions [B, H, A] (`flow_matching.noisy_actions`)."""

    @abc.abstractmethod
    def sample_actions(
        self, rng: jax.Array, obs: Observation, *, num_steps: int | None = None, noise: jax.Array | None = None
    ) -> jax.Array:
        """An action chunk [B, H, action_dim] integrated from noise (`flow_matching.integrate`)."""
