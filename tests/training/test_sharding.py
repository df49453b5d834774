"""Mesh and rule-based sharding: golden per-parameter shardings of the full-size model, and a sharded
8-device step that computes what the 1-device step computes."""

import dataclasses
import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

import configs
from pointmap_jax.data.loader import Loader
from pointmap_jax.models.observation import Observation
from pointmap_jax.models.pi0 import Pi0
from pointmap_jax.training import sharding
from pointmap_jax.training.config import ShardingConfig
from pointmap_jax.training.optimizer import make_optimizer, path_str
from pointmap_jax.training.train_loop import make_dataset
from pointmap_jax.training.train_step import init_train_state, make_train_step
from tests.models.random_weights import random_model

GOLDEN = pathlib.Path(__file__).parent / "golden" / "pi05_kitchen_pointmap_fsdp8.json"


def _param_specs(config, mesh) -> dict[str, str]:
    with jax.set_mesh(mesh):
        abstract = nnx.eval_shape(lambda: Pi0(config.model, rngs=nnx.Rngs(0)))
        _, params = nnx.split(abstract, nnx.Param)
        shardings = sharding.tree_shardings(params, mesh, config.sharding)
    flat = jax.tree_util.tree_flatten_with_path(shardings)[0]
    return {path_str(k): str(tuple(s.spec)) for k, s in flat}


def _golden_specs() -> dict[str, str]:
    config = configs.get_config("pi05_kitchen_pointmap")
    config = dataclasses.replace(config, sharding=ShardingConfig(fsdp_devices=8))
    return _param_specs(config, sharding.make_mesh(config.sharding))


def test_full_size_pointmap_shardings_match_golden():
    specs = _golden_specs()
    golden = json.loads(GOLDEN.read_text())["specs"]
    assert specs == golden, "shardings changed; if intended, regenerate the golden file (see its 'about')"
    # large weights are sharded over fsdp, small / 1-D ones replicated
    assert specs["PaliGemma/llm/embedder/input_embedding"] == "('fsdp', None)"
    assert specs["PointmapTower/pos_embedding"] == "()" and specs["time_mlp_in/bias"] == "()"


def test_rules_first_match_wins_and_size_threshold():
    mesh = sharding.make_mesh(ShardingConfig(fsdp_devices=4))
    big, small, odd = ((1024, 2048), (8, 8), (1023, 2047))
    tree = {
        "a": {"big": jax.ShapeDtypeStruct(big, jnp.float32)},
        "b": {"big": jax.ShapeDtypeStruct(big, jnp.float32)},
        "c": {"small": jax.ShapeDtypeStruct(small, jnp.float32), "odd": jax.ShapeDtypeStruct(odd, jnp.float32)},
    }
    cfg = ShardingConfig(fsdp_devices=4, rules=((r"^a/", "replicate"), (r".*", "fsdp")))
    specs = {
        path_str(k): tuple(s.spec)
        for k, s in jax.tree_util.tree_flatten_with_path(sharding.tree_shardings(tree, mesh, cfg))[0]
    }
    assert specs == {"a/big": (), "b/big": (None, "fsdp"), "c/small": (), "c/odd": ()}
    with pytest.raises(ValueError, match="fsdp_devices=3 must divide"):
        sharding.make_mesh(ShardingConfig(fsdp_devices=3))


def _first_losses(fsdp_devices: int, devices) -> list[float]:
    config = configs.get_config("debug")
    config = dataclasses.replace(config, sharding=ShardingConfig(fsdp_devices=fsdp_devices, min_size_mbytes=0.0))
    mesh = sharding.make_mesh(config.sharding, devices)
    dataset, stats = make_dataset(config)
    loader = Loader(dataset, global_batch=8, seed=0, camera_slots=config.data.camera_slots, stats=stats,
                    quantile=True, action_dim=config.model.action_dim)  # fmt: skip
    with jax.set_mesh(mesh):
        graphdef, params = nnx.split(random_model(config.model), nnx.Param)  # the same weights for both meshes
        tx = make_optimizer(config.optimizer, config.schedule)
        state = init_train_state(params, tx, ema=False)
        shardings = sharding.tree_shardings(state, mesh, config.sharding)
        state = jax.device_put(state, shardings)
        step_fn = make_train_step(graphdef, tx)

        def step(state, batch, rng):
            obs = Observation.from_dict({k: v for k, v in batch.items() if k != "actions"})
            return step_fn(state, obs, batch["actions"], rng)

        repl = sharding.replicated(mesh)
        step = jax.jit(
            step, in_shardings=(shardings, sharding.batch_sharding(mesh), repl), out_shardings=(shardings, repl)
        )
        losses = []
        for i in range(2):
            state, info = step(state, sharding.put_batch(loader.batch(i), mesh), jax.random.key(0))
            losses.append(float(info["loss"]))
        if fsdp_devices > 1:  # parameters really are split across devices
            emb = jax.tree.leaves(state.params["PaliGemma"]["llm"]["embedder"]["input_embedding"])[0]
            assert not emb.sharding.is_fully_replicated
    return losses


def test_eight_device_fsdp_step_matches_one_device():
    assert jax.device_count() == 8
    one = _first_losses(1, jax.devices()[:1])
    eight = _first_losses(2, jax.devices())
    np.testing.assert_allclose(eight, one, rtol=2e-5)


if __name__ == "__main__":  # regenerate the golden file (8 fake CPU devices)
    GOLDEN.parent.mkdir(exist_ok=True)
    about = (
        "Per-parameter PartitionSpecs of pi05_kitchen_pointmap (full size, jax.eval_shape) on an 8-device mesh "
        "(data=1, fsdp=8), default rules. Regenerate: JAX_PLATFORMS=cpu "
        "XLA_FLAGS=--xla_force_host_platform_device_count=8 python -m tests.training.test_sharding"
    )
    GOLDEN.write_text(json.dumps({"about": about, "specs": _golden_specs()}, indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}")
