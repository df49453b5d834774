"""The model registry (`models/policies.py`): each config's family, and the errors that name what a family takes."""

import jax
import pytest
from flax import nnx

import configs
from pointmap_jax.models import policies
from pointmap_jax.models.pi0 import Pi0, Pi0Config
from pointmap_jax.models.smolvla import SmolVLA, SmolVLAConfig
from pointmap_jax.training.config import WeightsConfig
from pointmap_jax.training.weights import load_initial_weights


def test_each_config_names_its_family():
    assert policies.family(configs.get_config("debug").model).model_type is Pi0
    assert policies.family(configs.get_config("debug_smolvla").model).model_type is SmolVLA
    assert isinstance(configs.get_config("debug").model, Pi0Config)
    assert isinstance(configs.get_config("debug_smolvla").model, SmolVLAConfig)
    with pytest.raises(TypeError, match=r"Pi0Config.*SmolVLAConfig"):
        policies.family(object())


def test_checkpoint_assets_name_their_family():
    assert policies.assets_family({}).name == "pi0"  # written before SmolVLA existed
    assert policies.assets_family({"kind": "smolvla"}).name == "smolvla"
    with pytest.raises(ValueError, match=r"model kind 'act'; this version knows \['pi0', 'smolvla'\]"):
        policies.assets_family({"kind": "act"})


def test_a_weights_format_of_the_other_family_is_refused_by_name():
    config = configs.get_config("debug").model
    model = nnx.eval_shape(lambda: policies.make_model(config, rngs=nnx.Rngs(0)))
    with pytest.raises(ValueError, match=r"weights.kind='lerobot' cannot initialise a pi0 model; it loads \['openpi'"):
        load_initial_weights(model, WeightsConfig(kind="lerobot", path="unused"))
    assert jax.tree.leaves(nnx.state(model))  # nothing was loaded into the abstract model
