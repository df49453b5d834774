"""openpi / big_vision checkpoints: load, infer the config, load into a model, export.

Parameter paths. This project's NNX attribute tree mirrors openpi's pure-dict paths one to one
(`PaliGemma/llm/layers/attn/q_einsum/w`, ..., see `params.py`), so the mapping between the two is the
identity on every leaf. What differs between sources is only how a file spells those paths; `LAYOUTS`
below is the one declarative place for that. New subtrees of this project (geometry towers) have no
openpi counterpart and are initialised as configured (`allow_missing`).
"""

import dataclasses
import logging
import math
import pathlib
import re
from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from pointmap_jax.models import params as P
from pointmap_jax.models.gemma import GemmaConfig
from pointmap_jax.models.lora import LoRAConfig
from pointmap_jax.models.pi0 import Pi0Config
from pointmap_jax.models.siglip import SiglipConfig
from pointmap_jax.paths import flatten, unflatten

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class Layout:
    """How a file spells a parameter path P: `prefix + P + suffix`."""

    prefix: str
    suffix: str = ""


LAYOUTS = {
    # openpi released checkpoints (`<ckpt>/params`): PyTree {"params": pure dict}.
    "released": Layout("params/"),
    # openpi training checkpoints (`<ckpt>/<step>/params`): an nnx.State, every leaf path ends in `value`.
    "training": Layout("params/", "/value"),
    # big_vision PaliGemma `pt_224.npz`: keys `params/img/...`, `params/llm/...` = our `PaliGemma/...`.
    "paligemma_npz": Layout("params/"),
}
PALIGEMMA_NPZ_ROOT = "PaliGemma/"


# -- reading -----------------------------------------------------------------------------------------------
def resolve_params_dir(path: str | pathlib.Path) -> pathlib.Path:
    """The orbax `params` directory, given it or the directory holding it (a step or checkpoint dir)."""
    path = pathlib.Path(path).expanduser().resolve()
    if (path / "params").is_dir():
        path = path / "params"
    if not (path / "_METADATA").exists():
        raise FileNotFoundError(
            f"No orbax params checkpoint at {path}: expected a `params/` directory (with `_METADATA`) or the "
            "directory holding it, e.g. `.../pi05_base` or `.../checkpoints/<config>/<exp>/<step>`."
        )
    return path


def _orbax_tree_metadata(handler, path: pathlib.Path):
    metadata = handler.metadata(path)
    # orbax >= 0.12 wraps the tree in a TreeMetadata; 0.11 (openpi's) returns the tree itself.
    return metadata.tree if hasattr(metadata, "tree") else metadata


def load_openpi_params(path: str | pathlib.Path, dtype=None) -> dict:
    """Reads an openpi params checkpoint (released or training layout) -> nested numpy dict (openpi names).

    `path` may be the orbax `params` directory or the directory that holds it. With `dtype`, every leaf is cast.
    """
    import orbax.checkpoint as ocp

    params_dir = resolve_params_dir(path)
    # The item handler, not a Checkpointer: a Checkpointer also reads the step's `_CHECKPOINT_METADATA`, which
    # item directories of a CheckpointManager step (openpi's and our training layouts) do not have, and warns.
    handler = ocp.PyTreeCheckpointHandler()
    tree = _orbax_tree_metadata(handler, params_dir)
    restore_args = jax.tree.map(lambda _: ocp.ArrayRestoreArgs(restore_type=np.ndarray), tree)
    restored = handler.restore(params_dir, args=ocp.args.PyTreeRestore(item=tree, restore_args=restore_args))
    flat = flatten(restored)
    layout = LAYOUTS["training"] if flat and all(k.endswith("/value") for k in flat) else LAYOUTS["released"]
    out = {}
    for key, value in flat.items():
        if not (key.startswith(layout.prefix) and key.endswith(layout.suffix)):
            raise ValueError(f"Unexpected key {key!r} in {params_dir}: not an openpi params checkpoint.")
        name = key[len(layout.prefix) : len(key) - len(layout.suffix)]
        out[name] = np.asarray(value, dtype=dtype) if dtype is not None else np.asarray(value)
    return unflatten(out)


def load_paligemma_npz(path: str | pathlib.Path) -> dict:
    """big_vision PaliGemma weights (`pt_224.npz`) -> nested dict under `PaliGemma/{img,llm}` (openpi names).

    Everything not in the file (the action expert `_1` weights, projections, new towers) keeps its init when
    loaded with `load_into_model(..., allow_missing='.*')`.
    """
    layout = LAYOUTS["paligemma_npz"]
    with np.load(path, allow_pickle=False) as npz:
        flat = {
            PALIGEMMA_NPZ_ROOT + key[len(layout.prefix) :]: npz[key]
            for key in npz.files
            if key.startswith(layout.prefix)
        }
    if not flat:
        raise ValueError(f"{path} has no `params/...` arrays: not a big_vision PaliGemma checkpoint.")
    return unflatten(flat)


# -- config inference --------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class _Shape:
    shape: tuple[int, ...]


def _gemma_config(flat: Mapping[str, np.ndarray], suffix: str) -> GemmaConfig:
    root = "PaliGemma/llm/layers/"
    depth, heads, width, head_dim = flat[f"{root}attn/q_einsum{suffix}/w"].shape
    kv_heads = flat[f"{root}attn/kv_einsum{suffix}/w"].shape[2]
    mlp_dim = flat[f"{root}mlp{suffix}/gating_einsum"].shape[-1]
    # openpi's LoRA configs all use alpha = rank (scaling 1); the rank is in the shapes, alpha is not.
    attn_lora = flat.get(f"{root}attn/q_einsum{suffix}/lora_a")
    ffn_lora = flat.get(f"{root}mlp{suffix}/gating_einsum_lora_a")
    return GemmaConfig(
        width=width,
        depth=depth,
        mlp_dim=mlp_dim,
        num_heads=heads,
        num_kv_heads=kv_heads,
        head_dim=head_dim,
        lora_attn=None if attn_lora is None else LoRAConfig(attn_lora.shape[-1], float(attn_lora.shape[-1])),
        lora_ffn=None if ffn_lora is None else LoRAConfig(ffn_lora.shape[-1], float(ffn_lora.shape[-1])),
    )


def infer_config(params: Mapping, **overrides) -> Pi0Config:
    """Pi0Config with every dimension derived from parameter shapes (nested or flat dict, arrays or
    ShapeDtypeStructs): vocab, Gemma widths/depth/heads/head_dim/MLP dims, LoRA ranks, SigLIP dims and patch,
    pi0 vs pi0.5, action_dim. Sequence settings (action_horizon, max_token_len, dtype) come from `overrides`."""
    flat = flatten(params) if any(isinstance(v, Mapping) for v in params.values()) else dict(params)
    flat = {k: _Shape(tuple(v.shape)) for k, v in flat.items()}
    try:
        vocab_size = flat["PaliGemma/llm/embedder/input_embedding"].shape[0]
        img = "PaliGemma/img/"
        patch, _, _, width = flat[f"{img}embedding/kernel"].shape
        tokens = flat[f"{img}pos_embedding"].shape[1]
        block = f"{img}Transformer/encoderblock/"
        depth = flat[f"{block}LayerNorm_0/scale"].shape[0]
        mlp_dim = flat[f"{block}MlpBlock_0/Dense_0/kernel"].shape[-1]
        heads = flat[f"{block}MultiHeadDotProductAttention_0/query/kernel"].shape[2]
        action_dim = flat["action_in_proj/kernel"].shape[0]
        paligemma, expert = _gemma_config(flat, ""), _gemma_config(flat, "_1")
    except KeyError as err:
        raise ValueError(f"Cannot infer a Pi0Config: parameter {err.args[0]!r} is missing.") from None
    siglip = SiglipConfig(width, depth, mlp_dim, heads, patch_size=patch, image_size=math.isqrt(tokens) * patch)
    return Pi0Config(
        pi05="time_mlp_in/kernel" in flat,
        action_dim=action_dim,
        paligemma=paligemma,
        action_expert=expert,
        siglip=siglip,
        vocab_size=vocab_size,
        **overrides,
    )


# -- model <-> params --------------------------------------------------------------------------------------
def model_params(model: nnx.Module) -> dict[str, jax.Array]:
    """{openpi path: array} of every parameter of `model` (the identity mapping of the module docstring)."""
    return {path: P.param_value(param) for path, param in P.iter_params(model)}


def check_params(
    expected: Mapping[str, tuple[int, ...]],
    given: Mapping[str, tuple[int, ...]],
    *,
    allow_missing: str | None,
) -> None:
    """Raises ValueError listing missing, unexpected and mis-shaped paths (paths matching the
    `allow_missing` regex may be absent)."""
    pattern = re.compile(allow_missing) if allow_missing else None
    missing = [k for k in expected if k not in given and not (pattern and pattern.fullmatch(k))]
    unexpected = [k for k in given if k not in expected]
    misshaped = [
        f"{k}: checkpoint {given[k]} vs model {expected[k]}"
        for k in given
        if k in expected and tuple(given[k]) != tuple(expected[k])
    ]
    if missing or unexpected or misshaped:
        lines = []
        for title, items in (("missing", missing), ("unexpected", unexpected), ("mis-shaped", misshaped)):
            if items:
                lines.append(f"  {title} ({len(items)}):\n" + "\n".join(f"    {x}" for x in items))
        raise ValueError(
            "Checkpoint does not match the model:\n" + "\n".join(lines) + "\nCheck the config (variants, "
            "action_dim) or pass allow_missing for subtrees that should keep their initialisation."
        )


def load_into_model(model: nnx.Module, params: Mapping, *, allow_missing: str | None = None, dtype=None) -> list[str]:
    """Copies `params` (nested or flat, openpi names) into `model` in place after checking structure and
    shapes. Only paths matching `allow_missing` may be absent (they keep their init). Returns those paths."""
    flat = flatten(params) if any(isinstance(v, Mapping) for v in params.values()) else dict(params)
    targets = dict(P.iter_params(model))
    check_params(
        {k: tuple(P.param_value(p).shape) for k, p in targets.items()},
        {k: tuple(np.shape(v)) for k, v in flat.items()},
        allow_missing=allow_missing,
    )
    for path, value in flat.items():
        target = targets[path]
        P.set_param_value(target, jnp.asarray(value, dtype=dtype or P.param_value(target).dtype))
    kept = [k for k in targets if k not in flat]
    if kept:
        log.info(
            "kept initialisation for %d parameters (%s)",
            len(kept),
            ", ".join(sorted({k.split("/")[0] for k in kept})),
        )
    return kept


# -- writing -----------------------------------------------------------------------------------------------
def export_openpi_params(params_or_model: nnx.Module | Mapping, path: str | pathlib.Path) -> pathlib.Path:
    """Writes an orbax PyTree checkpoint in openpi's released layout ({"params": pure dict}) at `path`
    (the `params` directory itself), readable by openpi's `restore_params` and by `load_openpi_params`."""
    import orbax.checkpoint as ocp

    if isinstance(params_or_model, nnx.Module):
        flat = model_params(params_or_model)
    else:
        flat = (
            flatten(params_or_model)
            if any(isinstance(v, Mapping) for v in params_or_model.values())
            else dict(params_or_model)
        )
    tree = {"params": unflatten({k: np.asarray(v) for k, v in flat.items()})}
    path = pathlib.Path(path).expanduser().resolve()
    checkpointer = ocp.PyTreeCheckpointer()
    checkpointer.save(path, tree)
    return path
