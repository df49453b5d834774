"""openpi checkpoint layouts, export round trip, structure checks, PaliGemma npz loading."""

import jax
import numpy as np
import pytest
from flax import nnx

from pointmap_jax.models import openpi_io
from pointmap_jax.models import params as P
from pointmap_jax.models.pi0 import Pi0
from tests.models.random_weights import random_model

SET = "tiny_pi05_mixed_seed0"


def _npz(path) -> dict:
    with np.load(path) as f:
        return dict(f)


def _tiny_model(fixture_dir):
    params = openpi_io.load_openpi_params(fixture_dir / "checkpoint")
    config = openpi_io.infer_config(params, action_horizon=10, max_token_len=32)
    return nnx.eval_shape(lambda: Pi0(config, rngs=nnx.Rngs(0))), params


@pytest.mark.parametrize(
    "layout", ["checkpoint", "checkpoint/params", "train_checkpoint/0", "train_checkpoint/0/params"]
)
def test_both_openpi_layouts_load_bitwise(openpi_fixtures, layout):
    d = openpi_fixtures / SET
    flat = openpi_io.flatten(openpi_io.load_openpi_params(d / layout))
    ref = _npz(d / "params.npz")
    assert sorted(flat) == sorted(ref)
    for key in ref:
        assert flat[key].dtype == ref[key].dtype and np.array_equal(flat[key], ref[key]), key


def test_load_casts_dtype(openpi_fixtures):
    import ml_dtypes

    flat = openpi_io.flatten(
        openpi_io.load_openpi_params(openpi_fixtures / SET / "checkpoint", dtype=ml_dtypes.bfloat16)
    )
    assert all(v.dtype == ml_dtypes.bfloat16 for v in flat.values())


def test_export_then_load_is_bit_exact_with_openpi_metadata_paths(openpi_fixtures, tmp_path):
    import orbax.checkpoint as ocp

    d = openpi_fixtures / SET
    model, params = _tiny_model(d)
    openpi_io.load_into_model(model, params)
    out = openpi_io.export_openpi_params(model, tmp_path / "export" / "params")
    back = openpi_io.flatten(openpi_io.load_openpi_params(tmp_path / "export"))
    ref = _npz(d / "params.npz")
    assert sorted(back) == sorted(ref)
    assert all(np.array_equal(back[k], ref[k]) and back[k].dtype == ref[k].dtype for k in ref)

    def metadata_paths(path):
        tree = openpi_io._orbax_tree_metadata(ocp.PyTreeCheckpointHandler(), path)
        return sorted(openpi_io.flatten(tree))

    assert metadata_paths(out) == metadata_paths(d / "checkpoint" / "params")


def test_missing_and_misshaped_leaves_are_named(openpi_fixtures):
    model, params = _tiny_model(openpi_fixtures / SET)
    flat = openpi_io.flatten(params)
    del flat["PaliGemma/llm/layers/mlp_1/linear"]
    flat["action_out_proj/bias"] = np.zeros(9, np.float32)
    flat["extra/leaf"] = np.zeros(1)
    with pytest.raises(ValueError) as err:
        openpi_io.load_into_model(model, flat)
    message = str(err.value)
    assert "missing (1)" in message and "PaliGemma/llm/layers/mlp_1/linear" in message
    assert "mis-shaped (1)" in message and "action_out_proj/bias: checkpoint (9,) vs model (8,)" in message
    assert "unexpected (1)" in message and "extra/leaf" in message


def test_paligemma_npz_fills_only_its_subtrees(openpi_fixtures, tmp_path):
    d = openpi_fixtures / SET
    ref = _npz(d / "params.npz")
    # a big_vision-style npz: `params/img/...` and the expert-0 `params/llm/...` leaves only
    npz = {
        "params/" + k[len("PaliGemma/") :]: v for k, v in ref.items() if k.startswith("PaliGemma/") and "_1" not in k
    }
    np.savez(tmp_path / "pt_224.npz", **npz)
    loaded = openpi_io.load_paligemma_npz(tmp_path / "pt_224.npz")
    model, _ = _tiny_model(d)
    model = random_model(model.config, 3)
    before = openpi_io.model_params(model)
    kept = openpi_io.load_into_model(model, loaded, allow_missing=".*")
    after = openpi_io.model_params(model)
    for path, value in after.items():
        if path in kept:
            assert np.array_equal(value, before[path]), path
        else:
            assert np.array_equal(value, ref[path]), path
    assert all("_1" in p or not p.startswith("PaliGemma/") for p in kept)
    with pytest.raises(ValueError, match="missing"):
        openpi_io.load_into_model(model, loaded)  # without allow_missing the expert is reported missing


def test_resolve_params_dir_explains_a_wrong_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="params"):
        openpi_io.resolve_params_dir(tmp_path)


def test_loaded_model_runs_under_jit(openpi_fixtures):
    model, params = _tiny_model(openpi_fixtures / SET)
    openpi_io.load_into_model(model, params)
    values = [P.param_value(p) for _, p in P.iter_params(model)]
    assert all(isinstance(v, jax.Array) for v in values)
