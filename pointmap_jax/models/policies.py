"""The policy families behind one interface (pi0 / pi0.5 and SmolVLA): the model registry. Build a model from
its config, and write / rebuild a config into / from a checkpoint's assets. Both families share the
Observation, the `compute_loss(rng, obs, actions)` / `sample_actions(rng, obs, num_steps=, noise=)` methods and
the geometry towers (`GeometryFusion`), so training, evaluation and serving take either; what differs between
the families (their weights formats, freeze rules, RGB tower, how a checkpoint rebuilds the config, analytic
FLOPs) is a `Family` here, and the code outside asks it instead of branching on the family."""

import dataclasses
from collections.abc import Callable

import jax
from flax import nnx

from pointmap_jax.models import flops, openpi_io
from pointmap_jax.models.base import BaseModel
from pointmap_jax.models.geometry_encoders import GeometryConfig
from pointmap_jax.models.pi0 import Pi0, Pi0Config
from pointmap_jax.models.siglip import SiglipConfig
from pointmap_jax.models.smolvla import SmolVLA, SmolVLAConfig, TextConfig

ModelConfig = Pi0Config | SmolVLAConfig  # each a `base.BaseModelConfig`
Model = BaseModel


@dataclasses.dataclass(frozen=True)
class Family:
    """What one model family needs from the rest of the code.

    `name`: the checkpoint assets' `model.kind`. `weights_kinds`: the `WeightsConfig.kind`s that can initialise
    it. `freeze_rules`: `TrainConfig.freeze` names of the family's own rules -> (config -> predicate on
    '/'-joined parameter paths, True = frozen). `rgb_tower`: the RGB SigLIP's parameter path prefix.
    `config_assets(config)`: what a checkpoint's assets must hold beyond the parameter shapes to rebuild the
    config; `config_from_assets(params, model_assets, geometry, overrides)` rebuilds it (`overrides`: dtype,
    attention). `train_step_flops(config, batch)`: analytic FLOPs of one training step (None: not counted)."""

    name: str
    config_type: type
    model_type: type
    weights_kinds: tuple[str, ...]
    freeze_rules: dict[str, Callable]
    rgb_tower: str
    config_assets: Callable[[ModelConfig], dict]
    config_from_assets: Callable[..., ModelConfig]
    train_step_flops: Callable[[ModelConfig, int], int] | None
    overrides: tuple[str, ...]  # the config fields a checkpoint's user may override when loading it


def smolvla_config_from_dict(data: dict, **overrides) -> SmolVLAConfig:
    """A SmolVLAConfig from its `dataclasses.asdict` form (a checkpoint's assets); `overrides` replace fields."""
    fields = dict(data)
    fields["vision"] = SiglipConfig(**fields["vision"])
    fields["text"], fields["expert"] = TextConfig(**fields["text"]), TextConfig(**fields["expert"])
    fields["geometry"] = GeometryConfig(**fields["geometry"])
    fields["image_keys"] = tuple(fields["image_keys"])
    fields.update(overrides)
    return SmolVLAConfig(**fields)


def _pi0_from_assets(params, model_assets: dict, geometry: GeometryConfig, overrides: dict) -> Pi0Config:
    # pi0's dimensions are all in its parameter shapes; the sequence settings are in the assets
    return openpi_io.infer_config(
        params, action_horizon=model_assets["action_horizon"], max_token_len=model_assets["max_token_len"],
        discrete_state_input=model_assets["discrete_state_input"], image_keys=tuple(model_assets["image_keys"]),
        geometry=geometry, **overrides,
    )  # fmt: skip


def _smolvla_from_assets(params, model_assets: dict, geometry: GeometryConfig, overrides: dict) -> SmolVLAConfig:
    # SmolVLA's heads and layer pattern are not in its parameter shapes: the assets hold the whole config
    return smolvla_config_from_dict(model_assets["smolvla"], geometry=geometry, **overrides)


FAMILIES = {
    "pi0": Family(
        name="pi0", config_type=Pi0Config, model_type=Pi0, weights_kinds=("openpi", "paligemma"),
        freeze_rules={"lora": Pi0Config.freeze_filter}, rgb_tower="PaliGemma/img/",
        config_assets=lambda config: {}, config_from_assets=_pi0_from_assets,
        train_step_flops=flops.train_step_flops, overrides=("dtype", "attention"),
    ),
    "smolvla": Family(
        name="smolvla", config_type=SmolVLAConfig, model_type=SmolVLA, weights_kinds=("lerobot",),
        freeze_rules={"vlm": lambda config: lambda path: path.startswith(("vision/", "vlm/"))}, rgb_tower="vision/",
        config_assets=lambda config: {"smolvla": dataclasses.asdict(config)},
        config_from_assets=_smolvla_from_assets, train_step_flops=None, overrides=("dtype",),
    ),
}  # fmt: skip


def family(config: ModelConfig) -> Family:
    """The family of a model config (pi0 and pi0.5 are both 'pi0')."""
    for fam in FAMILIES.values():
        if isinstance(config, fam.config_type):
            return fam
    raise TypeError(f"model config must be one of {[f.config_type.__name__ for f in FAMILIES.values()]}, "
                    f"got {type(config).__name__}.")  # fmt: skip


def assets_family(model_assets: dict) -> Family:
    """The family a checkpoint's `assets["model"]` names (checkpoints written before SmolVLA have no kind: pi0)."""
    name = model_assets.get("kind", "pi0")
    if name not in FAMILIES:
        raise ValueError(f"checkpoint assets name model kind {name!r}; this version knows {sorted(FAMILIES)}.")
    return FAMILIES[name]


def make_model(config: ModelConfig, *, rngs: nnx.Rngs) -> Model:
    """A randomly initialised model, built inside one jit: every initializer runs in one compiled program
    (built eagerly, each parameter shape compiles its own small XLA programs: ~35 s for the tiny debug model on
    a 2-core CPU against ~21 s here, and one persistent-cache entry instead of hundreds).

    The initializers draw with the classic (non-partitionable) threefry: the program is built unsharded, so
    the partitionable variant's shard-local streams buy nothing here, and it compiles to far more XLA: measured
    on the 2-core CPU, the tiny debug models' init compiles in 4.3-6.3 s against 9.6-10.8 s. (The draws differ
    from the partitionable ones; a seed still gives the same weights on every run.)"""
    cls = family(config).model_type
    with jax.threefry_partitionable(False):
        return nnx.jit(lambda r: cls(config, rngs=r))(rngs)
