"""SmolVLA against LeRobot 0.6.1's own outputs (the shared tiny fixture), the LeRobot checkpoint layout both ways,
the full-size parameter list, and the geometry towers on this backbone."""

import dataclasses
import json
import pathlib
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from pointmap_jax.models import params as P
from pointmap_jax.models import safetensors_io
from pointmap_jax.models.geometry_encoders import GeometryConfig
from pointmap_jax.models.lerobot_io import (
    KNOWN_BACKBONES,
    export_lerobot_smolvla,
    infer_smolvla_config,
    lerobot_shapes,
    load_lerobot_smolvla,
)
from pointmap_jax.models.smolvla import SmolVLA, SmolVLAConfig, time_embedding
from pointmap_jax.tools import smolvla_parity
from tests.conftest import SHARED

FIXTURES = SHARED / "fixtures" / "smolvla"
TINY = FIXTURES / "tiny_smolvla_seed0"
# Arrays whose token axis runs over the prefix: positions behind padded language tokens are garbage in LeRobot
# (fully masked rows average uniformly), so only valid prefix positions are compared. (key: prefix axis)
PREFIX_AXIS = {"kv_cache.keys": 3, "kv_cache.values": 3, "prefix_pass.final_hidden": 1,
               "prefix_pass.vlm_layer_inputs": 2, "train.vlm_layer_inputs": 2}  # fmt: skip


@pytest.fixture(scope="module")
def fixture_dir() -> pathlib.Path:
    if not (TINY / "pretrained_model" / "model.safetensors").is_file():
        pytest.skip(f"SmolVLA fixtures not found at {TINY} (set POINTMAP_SHARED)")
    return TINY


@pytest.fixture(scope="module")
def tiny(fixture_dir):
    model, policy_config = load_lerobot_smolvla(fixture_dir / "pretrained_model")
    return model, policy_config


@pytest.fixture(scope="module")
def parity(tiny, fixture_dir):
    with np.load(fixture_dir / "inputs.npz") as f:
        inputs = dict(f)
    return smolvla_parity.run_parity(tiny[0], inputs)


def _valid(key: str, shape: tuple[int, ...], prefix_valid: np.ndarray) -> np.ndarray:
    if key not in PREFIX_AXIS:
        return np.ones(shape, bool)
    axis = PREFIX_AXIS[key]
    index = [None] * len(shape)
    index[axis - 1], index[axis] = slice(None), slice(None)  # (batch, token) sit on axes (axis - 1, axis)
    return np.broadcast_to(prefix_valid[tuple(index)], shape)


def test_every_output_matches_lerobot_at_valid_positions(parity, fixture_dir):
    with np.load(fixture_dir / "outputs_float32.npz") as f:
        reference = dict(f)
    assert set(smolvla_parity.OUTPUT_KEYS) <= set(parity)
    assert set(reference) == set(parity), sorted(set(reference) ^ set(parity))
    prefix_valid = reference["prefix.pad_masks"]
    assert not prefix_valid.all()  # the fixture pads one prompt: the masking below is exercised
    for key, ref in reference.items():
        got = parity[key]
        assert got.shape == ref.shape, f"{key}: {got.shape} vs {ref.shape}"
        if ref.dtype == bool or np.issubdtype(ref.dtype, np.integer):
            np.testing.assert_array_equal(got, ref, err_msg=key)
            continue
        valid = _valid(key, ref.shape, prefix_valid)
        err = np.abs(got.astype(np.float64) - ref)[valid].max()
        scale = np.abs(ref[valid]).max()
        assert err <= 1e-5 * scale, f"{key}: max error {err:.2e} vs max |ref| {scale:.2e}"


def test_time_embedding_is_float64_exact():
    """LeRobot computes the sinusoid in float64; the two-float product gets there in float32 arithmetic."""
    t = np.asarray([0.001, 0.0731, 0.5, 0.999, 1.0], np.float32)
    fraction = np.linspace(0.0, 1.0, 360)
    period = 4e-3 * (4.0 / 4e-3) ** fraction
    angle = 2 * np.pi * t.astype(np.float64)[:, None] / period[None]
    expect = np.concatenate([np.sin(angle), np.cos(angle)], axis=-1)
    got = np.asarray(time_embedding(jnp.asarray(t), 720, 4e-3, 4.0), np.float64)
    assert np.abs(got - expect).max() < 1e-6


def test_export_then_load_is_exact_and_matches_the_source_file(tiny, fixture_dir, tmp_path):
    model, policy_config = tiny
    out = export_lerobot_smolvla(model, tmp_path / "pretrained_model", policy_config=policy_config)
    source = safetensors_io.load(fixture_dir / "pretrained_model" / "model.safetensors")
    written = safetensors_io.load(out / "model.safetensors")
    assert sorted(written) == sorted(source)
    for name, value in source.items():
        np.testing.assert_array_equal(written[name], value, err_msg=name)
    written_config = json.loads((out / "config.json").read_text())
    assert written_config == policy_config  # nothing of LeRobot's config is lost or changed
    again, _ = load_lerobot_smolvla(out, backbone=fixture_dir / "backbone")
    assert again.config == model.config
    for (path, a), (_, b) in zip(P.iter_params(model), P.iter_params(again), strict=True):
        np.testing.assert_array_equal(np.asarray(P.param_value(a)), np.asarray(P.param_value(b)), err_msg=path)


def _copy_checkpoint(fixture_dir: pathlib.Path, dest: pathlib.Path) -> pathlib.Path:
    shutil.copytree(fixture_dir / "pretrained_model", dest / "pretrained_model")
    shutil.copytree(fixture_dir / "backbone", dest / "backbone")
    return dest / "pretrained_model"


def test_missing_and_misshaped_tensors_are_named(fixture_dir, tmp_path):
    path = _copy_checkpoint(fixture_dir, tmp_path)
    tensors = dict(safetensors_io.load(path / "model.safetensors"))
    gone = "model.vlm_with_expert.lm_expert.layers.1.self_attn.k_proj.weight"
    bad = "model.vlm_with_expert.vlm.model.text_model.layers.2.mlp.up_proj.weight"
    tensors = {k: np.array(v) for k, v in tensors.items() if k != gone}
    tensors[bad] = tensors[bad][:, :-1]
    safetensors_io.save(path / "model.safetensors", tensors)
    with pytest.raises(ValueError) as err:
        load_lerobot_smolvla(path)
    assert "missing (1)" in str(err.value) and gone in str(err.value)
    assert "mis-shaped (1)" in str(err.value) and bad in str(err.value)
    with open(path / "model.safetensors", "r+b") as f:
        f.truncate(1000)
    with pytest.raises(ValueError, match="truncated"):
        load_lerobot_smolvla(path)


def test_a_checkpoint_without_its_backbone_folder_says_how_to_give_it(fixture_dir, tmp_path):
    shutil.copytree(fixture_dir / "pretrained_model", tmp_path / "pretrained_model")
    with pytest.raises(FileNotFoundError, match="backbone="):
        load_lerobot_smolvla(tmp_path / "pretrained_model")
    model, _ = load_lerobot_smolvla(tmp_path / "pretrained_model", backbone=fixture_dir / "backbone")
    assert model.config.text.num_heads == 4 and model.config.text.num_kv_heads == 2


def test_full_size_matches_smolvla_base_exactly():
    """The full-size config's LeRobot names and shapes are exactly smolvla_base's 500 tensors (450,046,176
    parameters); the config inferred back from those shapes is the default one."""
    listing = json.loads((FIXTURES / "smolvla_base_param_shapes.json").read_text())
    expected = {p["name"]: tuple(p["shape"]) for p in listing["parameters"]}
    config = SmolVLAConfig()
    assert lerobot_shapes(config) == expected
    model = nnx.eval_shape(lambda: SmolVLA(config, rngs=nnx.Rngs(0)))
    leaves = [P.param_value(p) for _, p in P.iter_params(model)]
    assert sum(int(np.prod(x.shape)) for x in leaves) == listing["total_parameters"] == 450_046_176
    assert len(expected) == listing["num_parameter_tensors"] == 500  # our leaves stack layers: 500 LeRobot tensors
    shapes = {k: jax.ShapeDtypeStruct(v, jnp.float32) for k, v in expected.items()}
    backbone = KNOWN_BACKBONES["HuggingFaceTB/SmolVLM2-500M-Video-Instruct"]
    inferred = infer_smolvla_config({"chunk_size": 50}, backbone, shapes)
    assert inferred == dataclasses.replace(config, loss_action_dim=None)


@pytest.mark.parametrize("kind", ["pointmap", "plucker_depth"])
def test_geometry_tower_on_smolvla_starts_as_the_vision_tower_and_trains(fixture_dir, kind):
    model, _ = load_lerobot_smolvla(fixture_dir / "pretrained_model", geometry=GeometryConfig(kind=kind))
    tower, vision = dict(P.iter_params(model.geometry_encoder)), dict(P.iter_params(model.vision))
    for path, param in vision.items():
        np.testing.assert_array_equal(np.asarray(P.param_value(tower[path])), np.asarray(P.param_value(param)))
    c = model.config
    rng = np.random.default_rng(0)
    batch, size = 2, 40
    obs = smolvla_parity.Observation(
        images={k: jnp.asarray(rng.uniform(-1, 1, (batch, size, size, 3)), jnp.float32) for k in c.image_keys},
        image_masks={}, state=jnp.asarray(rng.normal(size=(batch, 5)), jnp.float32),
        tokenized_prompt=jnp.ones((batch, 6), jnp.int32), tokenized_prompt_mask=jnp.ones((batch, 6), bool),
        depth={k: jnp.asarray(rng.uniform(0.3, 2.0, (batch, size, size)), jnp.float32) for k in c.image_keys},
        intrinsics={k: jnp.asarray([[30.0, 0, 19.5], [0, 30.0, 19.5], [0, 0, 1]]) * jnp.ones((batch, 1, 1))
                    for k in c.image_keys},
        cam_to_base={k: jnp.broadcast_to(jnp.eye(4), (batch, 4, 4)) for k in c.image_keys},
        ee_pos=jnp.zeros((batch, 3)),
    )  # fmt: skip
    actions = jnp.asarray(rng.normal(size=(batch, c.chunk_size, 4)), jnp.float32)
    graphdef, state = nnx.split(model)

    def loss(state):
        return jnp.mean(nnx.merge(graphdef, state).compute_loss(jax.random.key(0), obs, actions))

    @jax.jit  # one program (run eagerly, the model's ops compiled one by one: most of this test's time)
    def run(state):
        value, grads = jax.value_and_grad(loss)(state)
        return value, grads, nnx.merge(graphdef, state).sample_actions(jax.random.key(1), obs, num_steps=2)

    value, grads, actions_out = run(state)
    assert np.isfinite(float(value))
    tower_grads = nnx.State(grads)[c.geometry.tower_name]
    norms = [float(jnp.linalg.norm(g)) for g in jax.tree.leaves(tower_grads)]
    assert all(np.isfinite(norms)) and max(norms) > 0  # the tower is in the loss
    assert actions_out.shape == (batch, c.chunk_size, c.max_action_dim) and np.isfinite(np.asarray(actions_out)).all()


def test_vlm_freeze_is_lerobots_expert_only_fine_tuning():
    import configs

    trainable = dataclasses.replace(configs.get_config("debug_smolvla_pointmap"), freeze="vlm").trainable()
    assert not trainable("vision/embedding/kernel") and not trainable("vlm/layers/q_proj")
    assert trainable("expert/cross_layers/k_proj") and trainable("state_proj/kernel")
    assert trainable("PointmapTower/head/kernel")  # the new tower trains
    with pytest.raises(ValueError, match="SmolVLA"):
        dataclasses.replace(configs.get_config("debug"), freeze="vlm").trainable()
    with pytest.raises(ValueError, match="'vlm'"):
        dataclasses.replace(configs.get_config("debug_smolvla"), freeze="lora").trainable()


def test_debug_smolvla_trains_on_the_committed_demos(tmp_path):
    """`train.py debug_smolvla` (tiny SmolVLA, RGB only) on data/kitchen_debug; the pointmap variant trains and
    is evaluated in tests/eval/test_eval.py."""
    from tests.data.imported import train_two_steps

    config = train_two_steps(None, tmp_path, "t", name="debug_smolvla", image_size=32)
    assert config.model.loss_action_dim == 7


def test_safetensors_round_trip_keeps_bfloat16_and_metadata(tmp_path):
    """smolvla_base stores its VLM and expert in bfloat16 (the tiny fixture is all float32)."""
    import ml_dtypes

    rng = np.random.default_rng(0)
    tensors = {"a.weight": rng.normal(size=(3, 5)).astype(ml_dtypes.bfloat16), "b.bias": np.arange(4, dtype=np.int64),
               "c": rng.normal(size=(2, 2, 2)).astype(np.float32)}  # fmt: skip
    safetensors_io.save(tmp_path / "m.safetensors", tensors, {"format": "pt"})
    back = safetensors_io.load(tmp_path / "m.safetensors")
    assert sorted(back) == sorted(tensors)
    for name, value in tensors.items():
        assert back[name].dtype == value.dtype and back[name].shape == value.shape
        np.testing.assert_array_equal(back[name].view(np.uint8), value.view(np.uint8))
    header, start = safetensors_io.read_header(tmp_path / "m.safetensors")
    assert header["a.weight"]["dtype"] == "BF16" and start % 8 == 0
