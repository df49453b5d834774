"""Full-size parameter trees via jax.eval_shape (no allocation), LoRA leaves, freeze filters, config inference."""

import json
import math
import re

import pytest
from flax import nnx

from pointmap_jax.models import openpi_io
from pointmap_jax.models import params as P
from pointmap_jax.models.pi0 import Pi0, Pi0Config


def _abstract_shapes(config: Pi0Config) -> dict[str, tuple[int, ...]]:
    model = nnx.eval_shape(lambda: Pi0(config, rngs=nnx.Rngs(0)))
    return {path: tuple(P.param_value(p).shape) for path, p in P.iter_params(model)}


@pytest.mark.parametrize(("name", "pi05", "total"), [("pi0", False, 3_238_048_528), ("pi05", True, 3_353_433_872)])
def test_full_size_tree_matches_openpi(openpi_fixtures, name, pi05, total):
    ref = json.loads((openpi_fixtures / f"openpi_param_shapes_{name}.json").read_text())
    shapes = _abstract_shapes(Pi0Config(pi05=pi05))
    assert sorted(shapes) == sorted(ref["params"])
    for path, info in ref["params"].items():
        assert shapes[path] == tuple(info["shape"]), path
    count = sum(math.prod(s) for s in shapes.values())
    assert count == total == ref["total_params"]
    assert len(shapes) == ref["num_leaves"]


def test_lora_variants_have_openpi_leaves():
    config = Pi0Config.from_variants(
        paligemma_variant="gemma_2b_lora", action_expert_variant="gemma_300m_lora", pi05=True
    )
    shapes = _abstract_shapes(config)
    root = "PaliGemma/llm/layers/"
    expected = {  # spec §2.3, gemma_2b_lora (r = 16) and gemma_300m_lora (r = 32)
        "attn/q_einsum/lora_a": (18, 8, 2048, 16),
        "attn/q_einsum/lora_b": (18, 8, 16, 256),
        "attn/kv_einsum/lora_a": (18, 2, 1, 2048, 16),
        "attn/kv_einsum/lora_b": (18, 2, 1, 16, 256),
        "attn/attn_vec_einsum/lora_a": (18, 8, 256, 16),
        "attn/attn_vec_einsum/lora_b": (18, 8, 16, 2048),
        "mlp/gating_einsum_lora_a": (18, 2, 2048, 16),
        "mlp/gating_einsum_lora_b": (18, 2, 16, 16384),
        "mlp/linear_lora_a": (18, 16384, 16),
        "mlp/linear_lora_b": (18, 16, 2048),
        "attn/q_einsum_1/lora_a": (18, 8, 1024, 32),
        "attn/q_einsum_1/lora_b": (18, 8, 32, 256),
        "attn/attn_vec_einsum_1/lora_b": (18, 8, 32, 1024),
        "mlp_1/gating_einsum_lora_b": (18, 2, 32, 4096),
        "mlp_1/linear_lora_a": (18, 4096, 32),
    }
    for path, shape in expected.items():
        assert shapes[root + path] == shape, path
    lora_leaves = [p for p in shapes if "lora" in p]
    assert len(lora_leaves) == 2 * 2 * (3 + 2)  # 2 experts x (3 einsums + 2 ffn weights) x (a, b)


def test_pi05_lora_freeze_filter_selects_openpi_leaves(openpi_fixtures):
    ref = json.loads((openpi_fixtures / "openpi_param_shapes_pi05.json").read_text())["params"]
    config = Pi0Config.from_variants(
        paligemma_variant="gemma_2b_lora", action_expert_variant="gemma_300m_lora", pi05=True
    )
    frozen = config.freeze_filter()
    shapes = _abstract_shapes(config)
    # openpi: every Gemma weight (both experts) is frozen, every LoRA factor and everything else trains
    expected_frozen = {p for p in ref if p.startswith("PaliGemma/llm/")}
    assert {p for p in shapes if frozen(p)} == expected_frozen
    assert not any(frozen(p) for p in shapes if "lora" in p or p.startswith("PaliGemma/img/"))


def test_pi0_paligemma_lora_freezes_nine_llm_leaves():
    config = Pi0Config.from_variants(paligemma_variant="gemma_2b_lora")
    frozen = config.freeze_filter()
    selected = sorted(p for p in _abstract_shapes(config) if frozen(p))
    assert len(selected) == 9  # openpi's pi0_test: embedder, q/kv/attn_vec, gating/linear, 2 norms, final norm
    assert all(re.fullmatch(r"PaliGemma/llm/.*", p) and "_1" not in p and "lora" not in p for p in selected)
    assert not any(Pi0Config().freeze_filter()(p) for p in selected)


@pytest.mark.parametrize(
    "config",
    [
        Pi0Config(),
        Pi0Config(pi05=True, action_dim=7),
        Pi0Config.from_variants(paligemma_variant="gemma_2b_lora", action_expert_variant="gemma_300m_lora", pi05=True),
        Pi0Config.from_variants(
            paligemma_variant="dummy", action_expert_variant="dummy_expert_w32", siglip_variant="dummy/14"
        ),
    ],
    ids=["pi0", "pi05_dim7", "pi05_lora", "tiny_mixed"],
)
def test_infer_config_recovers_every_dimension(config):
    model = nnx.eval_shape(lambda: Pi0(config, rngs=nnx.Rngs(0)))
    inferred = openpi_io.infer_config(openpi_io.model_params(model))
    assert inferred == config
