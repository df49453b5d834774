"""The policy families behind one interface (pi0 / pi0.5 and SmolVLA): build a model from its config, and
write / rebuild a config into / from a checkpoint's assets. Both families share the Observation, the
`compute_loss(rng, obs, actions)` / `sample_actions(rng, obs, num_steps=, noise=)` methods and the geometry
towers, so training, evaluation and serving take either."""

import jax
from flax import nnx

from pointmap_jax.models.geometry_encoders import GeometryConfig
from pointmap_jax.models.pi0 import Pi0, Pi0Config
from pointmap_jax.models.siglip import SiglipConfig
from pointmap_jax.models.smolvla import SmolVLA, SmolVLAConfig, TextConfig

ModelConfig = Pi0Config | SmolVLAConfig
Model = Pi0 | SmolVLA


def kind(config: ModelConfig) -> str:
    """'pi0' (pi0 and pi0.5) or 'smolvla'."""
    if isinstance(config, SmolVLAConfig):
        return "smolvla"
    if isinstance(config, Pi0Config):
        return "pi0"
    raise TypeError(f"model config must be a Pi0Config or a SmolVLAConfig, got {type(config).__name__}.")


def make_model(config: ModelConfig, *, rngs: nnx.Rngs) -> Model:
    """A randomly initialised model, built inside one jit: every initializer runs in one compiled program
    (built eagerly, each parameter shape compiles its own small XLA programs: ~35 s for the tiny debug model on
    a 2-core CPU against ~21 s here, and one persistent-cache entry instead of hundreds).

    The initializers draw with the classic (non-partitionable) threefry: the program is built unsharded, so
    the partitionable variant's shard-local streams buy nothing here, and it compiles to far more XLA: measured
    on the 2-core CPU, the tiny debug models' init compiles in 4.3-6.3 s against 9.6-10.8 s. (The draws differ
    from the partitionable ones; a seed still gives the same weights on every run.)"""
    cls = SmolVLA if kind(config) == "smolvla" else Pi0
    with jax.threefry_partitionable(False):
        return nnx.jit(lambda r: cls(config, rngs=r))(rngs)


def smolvla_config_from_dict(data: dict, **overrides) -> SmolVLAConfig:
    """A SmolVLAConfig from its `dataclasses.asdict` form (a checkpoint's assets); `overrides` replace fields."""
    fields = dict(data)
    fields["vision"] = SiglipConfig(**fields["vision"])
    fields["text"], fields["expert"] = TextConfig(**fields["text"]), TextConfig(**fields["expert"])
    fields["geometry"] = GeometryConfig(**fields["geometry"])
    fields["image_keys"] = tuple(fields["image_keys"])
    fields.update(overrides)
    return SmolVLAConfig(**fields)
