"""LeRobot SmolVLA checkpoints (`pretrained_model/`: draccus `config.json` + `model.safetensors`) <-> `SmolVLA`.

Every dimension comes from the tensors' shapes (widths, depths, vocabulary, patch and image size, pixel-shuffle
factor, state / action widths); what shapes cannot tell (attention heads, head_dim, norm epsilons) comes from the
backbone config that `vlm_model_name` names: a folder with SmolVLM's `config.json`, resolved against the
checkpoint's parent folder (LeRobot's fixtures and training outputs lay it out so), or given as `backbone=`;
a known Hugging Face id (`HuggingFaceTB/SmolVLM2-500M-Video-Instruct`) needs no folder. The policy settings
(chunk size, steps, periods, cameras, action width of the loss) come from `config.json`.

The name map (`_name_map`) is the one declarative place that pairs LeRobot's state-dict names ([out, in]
PyTorch weights, one tensor per layer) with this project's paths ([in, out] kernels stacked over layers).
"""

import copy
import dataclasses
import json
import pathlib
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np
from flax import nnx

from pointmap_jax.models import params as P
from pointmap_jax.models import safetensors_io
from pointmap_jax.models.geometry_encoders import GeometryConfig, make_geometry_encoder
from pointmap_jax.models.openpi_io import check_params
from pointmap_jax.models.siglip import SiglipConfig
from pointmap_jax.models.smolvla import SmolVLA, SmolVLAConfig, TextConfig

IMAGE_PREFIX = "observation.images."
VISION = "model.vlm_with_expert.vlm.model.vision_model."
CONNECTOR = "model.vlm_with_expert.vlm.model.connector.modality_projection.proj.weight"
TEXT = "model.vlm_with_expert.vlm.model.text_model."
LM_HEAD = "model.vlm_with_expert.vlm.lm_head.weight"
EXPERT = "model.vlm_with_expert.lm_expert."
PROJECTIONS = ("state_proj", "action_in_proj", "action_out_proj", "action_time_mlp_in", "action_time_mlp_out")
# Backbones LeRobot trains from, for checkpoints whose vlm_model_name is a hub id (their public configs).
KNOWN_BACKBONES = {
    "HuggingFaceTB/SmolVLM2-500M-Video-Instruct": {
        "scale_factor": 4,
        "text_config": {"head_dim": 64, "hidden_size": 960, "intermediate_size": 2560, "num_attention_heads": 15,
                        "num_hidden_layers": 32, "num_key_value_heads": 5, "rms_norm_eps": 1e-5, "vocab_size": 49280},
        "vision_config": {"hidden_size": 768, "image_size": 512, "num_attention_heads": 12, "patch_size": 16},
    },
}  # fmt: skip
_TEXT_PROJ = ("self_attn.q_proj", "self_attn.k_proj", "self_attn.v_proj", "self_attn.o_proj", "mlp.gate_proj",
              "mlp.up_proj", "mlp.down_proj")  # fmt: skip


@dataclasses.dataclass(frozen=True)
class _Entry:
    """One LeRobot tensor: our path, the layer index in our stacked leaf (None: not stacked) and the two
    layout conversions (LeRobot -> ours, ours -> LeRobot)."""

    path: str
    layer: int | None
    to_ours: Callable[[np.ndarray], np.ndarray]
    to_lerobot: Callable[[np.ndarray], np.ndarray]


def _same(x):
    return x


def _t(x):
    return np.ascontiguousarray(np.swapaxes(x, -1, -2))


def _entry(path, layer=None, to_ours=_same, to_lerobot=_same):
    return _Entry(path, layer, to_ours, to_lerobot)


def _name_map(c: SmolVLAConfig) -> dict[str, _Entry]:
    """{LeRobot state-dict name: _Entry} for every tensor of a SmolVLA policy of config `c`."""
    v, heads = c.vision, c.vision.num_heads
    hd = v.width // heads
    out: dict[str, _Entry] = {
        f"{VISION}embeddings.patch_embedding.weight": _entry(
            "vision/embedding/kernel", None, lambda x: x.transpose(2, 3, 1, 0), lambda x: x.transpose(3, 2, 0, 1)
        ),
        f"{VISION}embeddings.patch_embedding.bias": _entry("vision/embedding/bias"),
        f"{VISION}embeddings.position_embedding.weight": _entry(
            "vision/pos_embedding", None, lambda x: x[None], lambda x: x[0]
        ),
        f"{VISION}post_layernorm.weight": _entry("vision/Transformer/encoder_norm/scale"),
        f"{VISION}post_layernorm.bias": _entry("vision/Transformer/encoder_norm/bias"),
        CONNECTOR: _entry("vision/head/kernel", None, _t, _t),
        f"{TEXT}embed_tokens.weight": _entry("vlm/embed_tokens"),
        f"{TEXT}norm.weight": _entry("vlm/norm"),
        LM_HEAD: _entry("vlm/lm_head", None, _t, _t),
        f"{EXPERT}norm.weight": _entry("expert/norm"),
    }
    block = "vision/Transformer/encoderblock/"
    attn = f"{block}MultiHeadDotProductAttention_0/"
    for i in range(v.depth):
        src = f"{VISION}encoder.layers.{i}."
        for torch_name, ours in (("q_proj", "query"), ("k_proj", "key"), ("v_proj", "value")):
            out[f"{src}self_attn.{torch_name}.weight"] = _entry(
                f"{attn}{ours}/kernel", i, lambda x: x.T.reshape(-1, heads, hd), lambda x: x.reshape(x.shape[0], -1).T
            )
            out[f"{src}self_attn.{torch_name}.bias"] = _entry(
                f"{attn}{ours}/bias", i, lambda x: x.reshape(heads, hd), lambda x: x.reshape(-1)
            )
        out[f"{src}self_attn.out_proj.weight"] = _entry(
            f"{attn}out/kernel", i, lambda x: x.T.reshape(heads, hd, -1), lambda x: x.reshape(heads * hd, -1).T
        )
        out[f"{src}self_attn.out_proj.bias"] = _entry(f"{attn}out/bias", i)
        for torch_name, ours in (("layer_norm1", "LayerNorm_0"), ("layer_norm2", "LayerNorm_1")):
            out[f"{src}{torch_name}.weight"] = _entry(f"{block}{ours}/scale", i)
            out[f"{src}{torch_name}.bias"] = _entry(f"{block}{ours}/bias", i)
        for torch_name, ours in (("fc1", "Dense_0"), ("fc2", "Dense_1")):
            out[f"{src}mlp.{torch_name}.weight"] = _entry(f"{block}MlpBlock_0/{ours}/kernel", i, _t, _t)
            out[f"{src}mlp.{torch_name}.bias"] = _entry(f"{block}MlpBlock_0/{ours}/bias", i)
    for i in range(c.text.depth):
        for stream, prefix, group, j in (
            ("vlm", f"{TEXT}layers.{i}.", "layers", i),
            ("expert", f"{EXPERT}layers.{i}.", "cross_layers" if i in c.cross_layers else "self_layers",
             (c.cross_layers if i in c.cross_layers else c.self_layers).index(i)),
        ):  # fmt: skip
            for name in _TEXT_PROJ:
                out[f"{prefix}{name}.weight"] = _entry(f"{stream}/{group}/{name.split('.')[1]}", j, _t, _t)
            for name in ("input_layernorm", "post_attention_layernorm"):
                out[f"{prefix}{name}.weight"] = _entry(f"{stream}/{group}/{name}", j)
    for name in PROJECTIONS:
        out[f"model.{name}.weight"] = _entry(f"{name}/kernel", None, _t, _t)
        out[f"model.{name}.bias"] = _entry(f"{name}/bias")
    return out


def lerobot_shapes(c: SmolVLAConfig) -> dict[str, tuple[int, ...]]:
    """{LeRobot name: PyTorch shape} of a SmolVLA policy of config `c` (without building it)."""
    model = nnx.eval_shape(lambda: SmolVLA(dataclasses.replace(c, geometry=GeometryConfig()), rngs=nnx.Rngs(0)))
    ours = {path: P.param_value(p) for path, p in P.iter_params(model)}
    shapes = {}
    for name, e in _name_map(c).items():
        leaf = ours[e.path]
        one = np.zeros(leaf.shape[1:] if e.layer is not None else leaf.shape, np.float32)
        shapes[name] = tuple(e.to_lerobot(one).shape)
    return shapes


# -- reading -----------------------------------------------------------------------------------------------
def _backbone_config(policy_config: dict, checkpoint: pathlib.Path, backbone) -> dict:
    if backbone is not None:
        path = pathlib.Path(backbone)
        return json.loads((path / "config.json" if path.is_dir() else path).read_text())
    name = policy_config.get("vlm_model_name", "")
    for candidate in (checkpoint.parent / name, checkpoint / name):
        if name and (candidate / "config.json").is_file():
            return json.loads((candidate / "config.json").read_text())
    if name in KNOWN_BACKBONES:
        return KNOWN_BACKBONES[name]
    raise FileNotFoundError(
        f"SmolVLA backbone config {name!r} (config.json's vlm_model_name) not found next to {checkpoint} and not a "
        f"known backbone ({sorted(KNOWN_BACKBONES)}); pass backbone=<folder with SmolVLM's config.json>."
    )


def _shape(tensors: dict, name: str) -> tuple[int, ...]:
    if name not in tensors:
        raise ValueError(f"SmolVLA checkpoint: tensor {name!r} is missing (needed to infer the config).")
    return tuple(tensors[name].shape)


def _count_layers(tensors: dict, prefix: str) -> int:
    ids = {int(k[len(prefix) :].split(".")[0]) for k in tensors if k.startswith(prefix)}
    return max(ids) + 1 if ids else 0


def infer_smolvla_config(policy_config: dict, backbone: dict, tensors: dict, **overrides) -> SmolVLAConfig:
    """SmolVLAConfig from LeRobot's `config.json` dict, the backbone's SmolVLM config dict and the tensors
    ({name: array or anything with .shape}); `overrides` replace fields (dtype, geometry, image_keys...)."""
    pc = policy_config
    for key, supported in (("attention_mode", "cross_attn"), ("add_image_special_tokens", False),
                           ("num_expert_layers", -1), ("empty_cameras", 0), ("prefix_length", -1)):  # fmt: skip
        if key in pc and pc[key] != supported and not (key == "num_expert_layers" and pc[key] == pc["num_vlm_layers"]):
            raise ValueError(f"SmolVLA config.json: {key}={pc[key]!r} is not supported (only {supported!r}).")
    text_cfg, vision_cfg = backbone.get("text_config", {}), backbone.get("vision_config", {})
    if vision_cfg.get("layer_norm_eps", 1e-6) != 1e-6:  # the SigLIP tower's LayerNorm epsilon is fixed
        raise ValueError(f"SmolVLA backbone: vision layer_norm_eps {vision_cfg['layer_norm_eps']} is not supported "
                         "(SmolVLM's is 1e-6).")  # fmt: skip
    width, _, patch, _ = _shape(tensors, f"{VISION}embeddings.patch_embedding.weight")
    n_patches = _shape(tensors, f"{VISION}embeddings.position_embedding.weight")[0]
    grid = round(n_patches**0.5)
    text_width = _shape(tensors, f"{TEXT}embed_tokens.weight")[1]
    shuffle = round((_shape(tensors, CONNECTOR)[1] // width) ** 0.5)
    vision = SiglipConfig(
        width=width, depth=_count_layers(tensors, f"{VISION}encoder.layers."),
        mlp_dim=_shape(tensors, f"{VISION}encoder.layers.0.mlp.fc1.weight")[0],
        num_heads=vision_cfg.get("num_attention_heads", 16), patch_size=patch, image_size=grid * patch,
        pixel_shuffle=shuffle, head_bias=False,
    )  # fmt: skip
    resize = pc.get("resize_imgs_with_padding")
    if resize and tuple(resize) != (vision.image_size, vision.image_size):
        raise ValueError(
            f"SmolVLA config.json: resize_imgs_with_padding {resize} differs from the vision tower's "
            f"{vision.image_size} x {vision.image_size} position grid; the checkpoint is inconsistent."
        )
    heads = text_cfg.get("num_attention_heads")
    kv_heads = text_cfg.get("num_key_value_heads", heads)
    if heads is None:
        raise ValueError("SmolVLA backbone config: text_config.num_attention_heads is missing.")
    head_dim = text_cfg.get("head_dim", text_width // heads)
    eps = text_cfg.get("rms_norm_eps", 1e-6)
    depth = _count_layers(tensors, f"{TEXT}layers.")
    text = TextConfig(text_width, depth, _shape(tensors, f"{TEXT}layers.0.mlp.gate_proj.weight")[0], heads,
                      kv_heads, head_dim, eps)  # fmt: skip
    expert_width = _shape(tensors, f"{EXPERT}norm.weight")[0]
    expert_mlp = _shape(tensors, f"{EXPERT}layers.0.mlp.gate_proj.weight")[0]
    expert_depth = _count_layers(tensors, f"{EXPERT}layers.")
    expert = TextConfig(expert_width, expert_depth, expert_mlp, heads, kv_heads, head_dim, eps)
    image_keys = tuple(
        k[len(IMAGE_PREFIX) :] for k, f in pc.get("input_features", {}).items() if f.get("type") == "VISUAL"
    )
    action = pc.get("output_features", {}).get("action", {}).get("shape")
    fields = dict(
        vision=vision, text=text, expert=expert, vocab_size=_shape(tensors, f"{TEXT}embed_tokens.weight")[0],
        self_attn_every_n_layers=pc.get("self_attn_every_n_layers", 2),
        max_state_dim=_shape(tensors, "model.state_proj.weight")[1],
        max_action_dim=_shape(tensors, "model.action_in_proj.weight")[1],
        loss_action_dim=int(action[0]) if action else None, chunk_size=pc.get("chunk_size", 50),
        num_steps=pc.get("num_steps", 10), min_period=pc.get("min_period", 4e-3), max_period=pc.get("max_period", 4.0),
        tokenizer_max_length=pc.get("tokenizer_max_length", 48),
    )  # fmt: skip
    if image_keys:
        fields["image_keys"] = image_keys
    fields.update(overrides)
    return SmolVLAConfig(**fields)


def load_lerobot_smolvla(
    path: str | pathlib.Path, *, backbone: str | pathlib.Path | None = None, **overrides
) -> tuple[SmolVLA, dict]:
    """A LeRobot `pretrained_model` folder -> (SmolVLA with its weights, LeRobot's config.json dict).

    The tensors are checked against the inferred config's full name list first: a missing, unexpected or
    mis-shaped tensor is an error naming it. `overrides` set SmolVLAConfig fields (e.g. dtype="bfloat16",
    geometry=GeometryConfig(kind="pointmap"): its tower is initialised from the loaded vision tower)."""
    path = pathlib.Path(path).expanduser()
    for name in ("config.json", "model.safetensors"):
        if not (path / name).is_file():
            raise FileNotFoundError(f"{path / name} not found: expected LeRobot's pretrained_model/ folder.")
    policy_config = json.loads((path / "config.json").read_text())
    if policy_config.get("type") != "smolvla":
        raise ValueError(f"{path / 'config.json'}: type {policy_config.get('type')!r} is not 'smolvla'.")
    tensors = safetensors_io.load(path / "model.safetensors")
    config = infer_smolvla_config(policy_config, _backbone_config(policy_config, path, backbone), tensors, **overrides)
    expected = lerobot_shapes(config)
    check_params(expected, {k: tuple(v.shape) for k, v in tensors.items()}, allow_missing=None)
    model = nnx.eval_shape(lambda: SmolVLA(config, rngs=nnx.Rngs(0)))
    targets = dict(P.iter_params(model))
    stacks: dict[str, np.ndarray] = {}
    for name, e in _name_map(config).items():
        value = e.to_ours(np.asarray(tensors[name], np.float32))
        if e.layer is None:
            stacks[e.path] = value
        else:
            stacks.setdefault(e.path, np.zeros(P.param_value(targets[e.path]).shape, np.float32))[e.layer] = value
    for path_, value in stacks.items():
        P.set_param_value(targets[path_], jnp.asarray(value))
    if config.geometry.enabled:  # this project's tower: initialised as configured (a copy of the loaded RGB tower)
        setattr(model, config.geometry.tower_name, make_geometry_encoder(
            config.geometry, config.vision, config.text.width, dtype=config.dtype, remat_policy=config.remat_policy,
            rngs=nnx.Rngs(0)))  # fmt: skip
        if config.geometry.init == "rgb":
            model.init_geometry_from_rgb()
    return model, policy_config


# -- writing -----------------------------------------------------------------------------------------------
# LeRobot 0.6.1's SmolVLAConfig defaults (fields a fresh export writes when it has no source config.json).
_DEFAULT_POLICY_CONFIG = {
    "type": "smolvla", "n_obs_steps": 1, "device": "cpu", "use_amp": False, "use_peft": False, "push_to_hub": False,
    "repo_id": None, "private": None, "tags": None, "license": None, "pretrained_path": None,
    "pretrained_revision": None, "n_action_steps": 50,
    "normalization_mapping": {"VISUAL": "IDENTITY", "STATE": "MEAN_STD", "ACTION": "MEAN_STD"},
    "empty_cameras": 0, "adapt_to_pi_aloha": False, "use_delta_joint_actions_aloha": False, "use_cache": True,
    "freeze_vision_encoder": True, "train_expert_only": True, "train_state_proj": True, "optimizer_lr": 1e-4,
    "optimizer_betas": [0.9, 0.95], "optimizer_eps": 1e-8, "optimizer_weight_decay": 1e-10,
    "optimizer_grad_clip_norm": 10, "scheduler_warmup_steps": 1000, "scheduler_decay_steps": 30000,
    "scheduler_decay_lr": 2.5e-6, "vlm_model_name": "HuggingFaceTB/SmolVLM2-500M-Video-Instruct",
    "load_vlm_weights": False, "add_image_special_tokens": False, "attention_mode": "cross_attn", "prefix_length": -1,
    "pad_language_to": "longest", "num_expert_layers": -1, "rtc_config": None, "compile_model": False,
    "compile_mode": "max-autotune", "expert_width_multiplier": 0.75,
}  # fmt: skip


def lerobot_policy_config(config: SmolVLAConfig, source: dict | None = None, *, state_dim: int | None = None) -> dict:
    """LeRobot's config.json for `config`: the `source` dict (e.g. the loaded checkpoint's) with the model's
    dimensions written over it, or LeRobot's defaults."""
    out = copy.deepcopy(source) if source else copy.deepcopy(_DEFAULT_POLICY_CONFIG)
    features = out.get("input_features") or {}
    size = config.vision.image_size
    images = {
        f"{IMAGE_PREFIX}{k}": features.get(f"{IMAGE_PREFIX}{k}", {"type": "VISUAL", "shape": [3, size, size]})
        for k in config.image_keys
    }
    state = features.get("observation.state", {"type": "STATE", "shape": [state_dim or config.max_state_dim]})
    out["input_features"] = {**images, "observation.state": state}
    action_dim = config.loss_action_dim or config.max_action_dim
    out["output_features"] = {"action": {"type": "ACTION", "shape": [action_dim]}}
    out.update(
        chunk_size=config.chunk_size, max_state_dim=config.max_state_dim, max_action_dim=config.max_action_dim,
        resize_imgs_with_padding=[config.vision.image_size, config.vision.image_size],
        tokenizer_max_length=config.tokenizer_max_length, num_steps=config.num_steps,
        num_vlm_layers=config.text.depth, self_attn_every_n_layers=config.self_attn_every_n_layers,
        expert_width_multiplier=config.expert.width / config.text.width, min_period=config.min_period,
        max_period=config.max_period,
    )  # fmt: skip
    out.setdefault("n_action_steps", config.chunk_size)
    return out


def export_lerobot_smolvla(
    model: SmolVLA, path: str | pathlib.Path, *, policy_config: dict | None = None, dtype=np.float32
) -> pathlib.Path:
    """Writes `model` as LeRobot's `pretrained_model` folder at `path` (config.json + model.safetensors in
    LeRobot's names and layouts; geometry towers are this project's and are not written). `policy_config`: the
    source checkpoint's config.json dict to keep its other settings (normalisation, optimiser, backbone name)."""
    config = model.config
    ours = {p: np.asarray(P.param_value(v), np.float32) for p, v in P.iter_params(model)}
    tensors = {}
    for name, e in _name_map(config).items():
        value = ours[e.path] if e.layer is None else ours[e.path][e.layer]
        tensors[name] = e.to_lerobot(value).astype(dtype)
    path = pathlib.Path(path).expanduser()
    path.mkdir(parents=True, exist_ok=True)
    safetensors_io.save(path / "model.safetensors", tensors, {"format": "pt"})
    (path / "config.json").write_text(json.dumps(lerobot_policy_config(config, policy_config), indent=4) + "\n")
    return path
