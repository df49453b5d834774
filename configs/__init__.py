"""Named training configs: one registry, `get_config(name)`, `python train.py <name> [--field=value ...]`.

Each config is a function whose docstring states the command, the hardware it was sized for, the expected
time and the expected result (where known). Edit a copy of one of these to start a new experiment.
"""

import dataclasses

from configs.registry import Registry
from pointmap_jax.models.gemma import GemmaConfig, gemma_variant
from pointmap_jax.models.geometry_encoders import GeometryConfig
from pointmap_jax.models.pi0 import Pi0Config
from pointmap_jax.models.siglip import SiglipConfig, decode_variant
from pointmap_jax.models.smolvla import SmolVLAConfig, TextConfig, expert_mlp_dim
from pointmap_jax.training.config import (
    CheckpointConfig,
    CollectRecipe,
    DataConfig,
    LoggingConfig,
    ShardingConfig,
    TrainConfig,
    WeightsConfig,
)
from pointmap_jax.training.optimizer import ScheduleConfig

_REGISTRY: Registry[TrainConfig] = Registry("config", "configs")
register, names, describe, get_config = _REGISTRY.register, _REGISTRY.names, _REGISTRY.describe, _REGISTRY.get


# -- model building blocks ----------------------------------------------------------------------------------
# openpi's "dummy" widths; SigLIP on 64 px images in 16 x 16 patches (16 tokens per camera): debug runs and tests.
TINY_MODEL = Pi0Config(
    pi05=True, action_dim=8, action_horizon=10, max_token_len=24, vocab_size=1024, dtype="float32",
    paligemma=gemma_variant("dummy"), action_expert=gemma_variant("dummy"),
    siglip=decode_variant("dummy/16", image_size=64),
)  # fmt: skip
# Models trained from scratch on kitchen demos with the word-hash prompt tokenizer (no PaliGemma tokenizer here)
# read the robot state as pi0 does, one continuous token (state_proj): pi0.5's 256-bin state tokens are
# independent embeddings that a model trained from scratch on a few demos never learns to interpolate between
# (measured on the CPU micro-study's drawer data: the discrete-state micro model fitted the demos, loss 0.03, and
# succeeded in none of 20 held-out closed-loop episodes; the same model with a state token in 11 of 20).
# Small: SigLIP S/16 on 128 px images (64 tokens per camera), 512-wide 8-layer prefix, 256-wide expert: 61M
# parameters (+22M for a geometry tower) for fast research-fidelity studies on one GPU.
SMALL_MODEL = Pi0Config(
    pi05=False, action_dim=8, action_horizon=50, max_token_len=32, vocab_size=1024,
    paligemma=GemmaConfig(512, 8, 2048, 8, 1, 64), action_expert=GemmaConfig(256, 8, 1024, 8, 1, 64),
    siglip=decode_variant("S/16", image_size=128),
)  # fmt: skip
# Micro: ~1M parameters that a 2-core CPU trains in minutes on 64 px demos (SigLIP 8 x 8 patches: 64 tokens per
# camera at 64 px instead of 256 at 224 px; the images are not upscaled). The CPU micro-study's model.
MICRO_MODEL = Pi0Config(
    pi05=False, action_dim=8, action_horizon=16, max_token_len=24, vocab_size=1024, dtype="float32",
    paligemma=GemmaConfig(128, 4, 256, 4, 1, 32), action_expert=GemmaConfig(64, 4, 128, 4, 1, 32),
    siglip=SiglipConfig(64, 2, 128, 2, patch_size=8, image_size=64), remat_policy=None,
)  # fmt: skip
PI05 = Pi0Config(pi05=True, action_horizon=50)
# 50 expert demos each of the two drawer tasks at 64 px (collected by the recipe when missing).
KITCHEN_DRAWERS_MICRO = DataConfig(
    kind="rlds", path="data/kitchen_drawers_micro", image_size=64, loader_threads=2, augment=True,
    collect=CollectRecipe(("CloseDrawer", "OpenDrawer"), episodes_per_task=50, camera_jitter="low", image_size=64),
)  # fmt: skip
KITCHEN_H50 = DataConfig(
    kind="rlds", path="data/kitchen_h50", image_size=128, norm_stats="data/kitchen_h50/norm_stats.json",
    augment=True,
)  # fmt: skip
# 2 expert demos each of two kitchen tasks at 64 px (104 steps, 2.2 MB; committed, and re-collected by the
# recipe when missing: ~1 min on 2 CPU cores).
KITCHEN_DEBUG = DataConfig(
    kind="rlds", path="data/kitchen_debug", image_size=64,
    collect=CollectRecipe(("CloseDrawer", "TurnOnStove"), episodes_per_task=2, camera_jitter="low", image_size=64),
)  # fmt: skip
POINTMAP_EE = GeometryConfig("pointmap", frame="ee", fusion="add", init="rgb")
# SmolVLA at the LeRobot fixture's tiny sizes on 64 px images (4 x 4 patches, pixel shuffle 4: 16 tokens per
# camera), for debug runs and tests; the full size is SmolVLAConfig() (smolvla_base, 450M parameters).
TINY_SMOLVLA = SmolVLAConfig(
    vision=SiglipConfig(32, 2, 64, 4, patch_size=4, image_size=64, pixel_shuffle=4, head_bias=False),
    text=TextConfig(64, 4, 128, 4, 2, 16), expert=TextConfig(48, 4, expert_mlp_dim(48), 4, 2, 16), vocab_size=1024,
    max_state_dim=8, max_action_dim=8, loss_action_dim=7, chunk_size=10, tokenizer_max_length=24,
)  # fmt: skip
# The paper's SmolVLA runs: smolvla_base's dimensions, the kitchen's 7-D actions in the loss, bf16 compute,
# 128 px cameras resized with padding to the tower's 512 px.
KITCHEN_SMOLVLA = SmolVLAConfig(loss_action_dim=7, dtype="bfloat16")


def _kitchen(name: str, geometry: GeometryConfig, weights: WeightsConfig, steps: int, **overrides) -> TrainConfig:
    """The paper's kitchen recipe: AdamW peak 1e-4, cosine with 5% warmup, bf16, batch 64, chunk 50."""
    return TrainConfig(
        name=name,
        model=dataclasses.replace(PI05, geometry=geometry),
        data=KITCHEN_H50,
        weights=weights,
        schedule=ScheduleConfig(peak_lr=1e-4, warmup_fraction=0.05, decay_steps=steps, decay_lr=1e-5),
        batch_size=64,
        num_train_steps=steps,
        **overrides,
    )


def _paper_pi05(name: str, geometry: GeometryConfig, **overrides) -> TrainConfig:
    """The main results: openpi pi0.5 init, 20k steps."""
    return _kitchen(name, geometry, WeightsConfig("openpi", "data/openpi/pi05_base"), 20_000, **overrides)


def _controlled(name: str, geometry: GeometryConfig) -> TrainConfig:
    """The controlled studies: base PaliGemma init, action expert from scratch, 30k steps."""
    return _kitchen(name, geometry, WeightsConfig("paligemma", "data/paligemma/pt_224.npz"), 30_000)


def _smolvla(name: str, geometry: GeometryConfig) -> TrainConfig:
    """The paper's SmolVLA recipe: AdamW 1e-4, cosine with 5% warmup, bf16, batch 64, 60k steps, chunk 50
    (evaluated executing 25: `eval.py --execute-steps 25`), from LeRobot's smolvla_base at
    data/lerobot/smolvla_base/pretrained_model, fine-tuned as LeRobot does (vision tower and VLM frozen). The
    checkpoint is declared: training stops naming the path when it is missing (`--weights.kind none --freeze
    none` trains from scratch instead)."""
    return TrainConfig(
        name=name, model=dataclasses.replace(KITCHEN_SMOLVLA, geometry=geometry), data=KITCHEN_H50,
        weights=WeightsConfig("lerobot", "data/lerobot/smolvla_base/pretrained_model"),
        schedule=ScheduleConfig(peak_lr=1e-4, warmup_fraction=0.05, decay_steps=60_000, decay_lr=2.5e-6),
        batch_size=64, num_train_steps=60_000, freeze="vlm",
    )  # fmt: skip


# -- registry -----------------------------------------------------------------------------------------------
@register
def debug() -> TrainConfig:
    """Tiny pi0.5 on the small kitchen demo set (data/kitchen_debug); the README's main job.

    Command: `python train.py debug --exp-name smoke` (then `--resume`). Hardware: 2-core CPU.
    Expected: ~1 min of compile + steps; loss falls from ~2 to below ~1.5; writes checkpoints at steps 5 and 10.
    """
    return TrainConfig(
        name="debug",
        model=TINY_MODEL,
        data=KITCHEN_DEBUG,
        schedule=ScheduleConfig(peak_lr=3e-3, warmup_steps=2, decay_steps=10, decay_lr=3e-4),
        checkpoint=CheckpointConfig(save_interval=5, keep_period=None, max_to_keep=2),
        logging=LoggingConfig(log_interval=1),
        batch_size=8,
        num_train_steps=10,
    )


def _with_ee_pointmap(base: TrainConfig, name: str) -> TrainConfig:
    """`base` with the EE-frame pointmap tower and geometry-consistent on-device augmentation."""
    return dataclasses.replace(
        base, name=name, model=dataclasses.replace(base.model, geometry=POINTMAP_EE),
        data=dataclasses.replace(base.data, augment=True),
    )  # fmt: skip


@register
def debug_pointmap() -> TrainConfig:
    """`debug` with the EE-frame pointmap tower (init from the RGB tower, element-wise add) and on-device
    augmentation (crop / roll / colour, geometry-consistent).

    Command: `python train.py debug_pointmap --exp-name smoke`. Hardware: 2-core CPU. Expected: ~1.5 min.
    """
    return _with_ee_pointmap(debug(), "debug_pointmap")


@register
def debug_smolvla() -> TrainConfig:
    """`debug` with a tiny SmolVLA (the LeRobot fixture's sizes) instead of pi0.5.

    Command: `python train.py debug_smolvla --exp-name smoke`. Hardware: 2-core CPU. Expected: ~1 min.
    """
    return dataclasses.replace(debug(), name="debug_smolvla", model=TINY_SMOLVLA)


@register
def debug_smolvla_pointmap() -> TrainConfig:
    """`debug_smolvla` with the EE-frame pointmap tower (a copy of the vision tower and its connector, added to
    the image tokens) and geometry-consistent augmentation.

    Command: `python train.py debug_smolvla_pointmap --exp-name smoke`. Hardware: 2-core CPU. Expected: ~1.5 min.
    """
    return _with_ee_pointmap(debug_smolvla(), "debug_smolvla_pointmap")


@register
def smolvla_kitchen_rgb() -> TrainConfig:
    """SmolVLA RGB baseline on the 24 kitchen tasks (H50, low jitter), the paper's SmolVLA recipe.

    Command: `python train.py smolvla_kitchen_rgb --exp-name run1`. Hardware: 1 H100 80 GB. Paper: 37.2% average
    success (randomized cameras 35.9%).
    """
    return _smolvla("smolvla_kitchen_rgb", GeometryConfig())


@register
def smolvla_kitchen_pointmap() -> TrainConfig:
    """SmolVLA + EE pointmap tower (element-wise add), the paper's SmolVLA recipe.

    Command: `python train.py smolvla_kitchen_pointmap --exp-name run1`. Hardware: 1 H100 80 GB. Paper: 41.4%
    average success (randomized cameras 38.3%).
    """
    return _smolvla("smolvla_kitchen_pointmap", POINTMAP_EE)


@register
def pi05_kitchen_rgb() -> TrainConfig:
    """pi0.5 RGB baseline, the paper's recipe on the 24 kitchen tasks (H50, low jitter).

    Command: `python train.py pi05_kitchen_rgb --exp-name run1` (needs data/openpi/pi05_base and the
    kitchen_h50 dataset). Hardware: 1 H100 80 GB (or FSDP over several). Paper: 55.3% average success.
    """
    return _paper_pi05("pi05_kitchen_rgb", GeometryConfig())


@register
def pi05_kitchen_pointmap() -> TrainConfig:
    """pi0.5 + EE-frame pointmap tower (the paper's method), same recipe as pi05_kitchen_rgb.

    Command: `python train.py pi05_kitchen_pointmap --exp-name run1`. Hardware: 1 H100 80 GB (or FSDP).
    Paper: 62.9% average success (Doors 90.0, Drawers 90.0, Coffee 58.0, PnP 52.8, Turn 53.4).
    """
    return _paper_pi05("pi05_kitchen_pointmap", POINTMAP_EE)


@register
def pi05_kitchen_pointmap_rerender() -> TrainConfig:
    """pi05_kitchen_pointmap with online viewpoint augmentation: half the samples of every batch are rendered
    again from their stored simulator state with third-person cameras drawn at `high` jitter (twice the spread
    of the demos' `low` jitter); the wrist camera is kept.

    Command: `python train.py pi05_kitchen_pointmap_rerender --exp-name run1`. Hardware: 1 H100 80 GB; the
    re-rendering runs on the same device from the loader's threads. Not a paper setting: no expected result.
    """
    config = _paper_pi05("pi05_kitchen_pointmap_rerender", POINTMAP_EE)
    return dataclasses.replace(
        config, data=dataclasses.replace(config.data, rerender_online=0.5, rerender_jitter="high")
    )


@register
def pi05_kitchen_ocvla() -> TrainConfig:
    """OC-VLA baseline: RGB pi0.5 with delta actions expressed in the left third-person camera's frame.

    Command: `python train.py pi05_kitchen_ocvla --exp-name run1`. Hardware: 1 H100. Paper: 56.3%.
    """
    config = _paper_pi05("pi05_kitchen_ocvla", GeometryConfig())
    return dataclasses.replace(config, data=dataclasses.replace(config.data, action_frame="camera"))


@register
def paligemma_kitchen_rgb() -> TrainConfig:
    """RGB only. Paper: 27.9%.

    Controlled study (base PaliGemma init, action expert from scratch, 30k steps, batch 64).
    Command: `python train.py paligemma_kitchen_rgb --exp-name run1`
    (needs data/paligemma/pt_224.npz and kitchen_h50). Hardware: 1 H100 80 GB.
    """
    return _controlled("paligemma_kitchen_rgb", GeometryConfig())


@register
def paligemma_kitchen_plucker() -> TrainConfig:
    """RGB + Plücker rays (KYC). Paper: 28.7%.

    Controlled study (base PaliGemma init, action expert from scratch, 30k steps, batch 64).
    Command: `python train.py paligemma_kitchen_plucker --exp-name run1`
    (needs data/paligemma/pt_224.npz and kitchen_h50). Hardware: 1 H100 80 GB.
    """
    return _controlled("paligemma_kitchen_plucker", GeometryConfig("plucker"))


@register
def paligemma_kitchen_plucker_depth() -> TrainConfig:
    """RGB + Plücker rays + depth. Paper: 31.6%.

    Controlled study (base PaliGemma init, action expert from scratch, 30k steps, batch 64).
    Command: `python train.py paligemma_kitchen_plucker_depth --exp-name run1`
    (needs data/paligemma/pt_224.npz and kitchen_h50). Hardware: 1 H100 80 GB.
    """
    return _controlled("paligemma_kitchen_plucker_depth", GeometryConfig("plucker_depth"))


@register
def paligemma_kitchen_pointmap_base() -> TrainConfig:
    """Base-frame pointmap. Paper: 34.7%.

    Controlled study (base PaliGemma init, action expert from scratch, 30k steps, batch 64).
    Command: `python train.py paligemma_kitchen_pointmap_base --exp-name run1`
    (needs data/paligemma/pt_224.npz and kitchen_h50). Hardware: 1 H100 80 GB.
    """
    return _controlled("paligemma_kitchen_pointmap_base", GeometryConfig("pointmap", frame="base"))


@register
def paligemma_kitchen_pointmap_ee() -> TrainConfig:
    """EE-frame pointmap (the paper's method). Paper: 36.9% fixed, 36.6% randomised cameras.

    Controlled study (base PaliGemma init, action expert from scratch, 30k steps, batch 64).
    Command: `python train.py paligemma_kitchen_pointmap_ee --exp-name run1`
    (needs data/paligemma/pt_224.npz and kitchen_h50). Hardware: 1 H100 80 GB.
    """
    return _controlled("paligemma_kitchen_pointmap_ee", POINTMAP_EE)


@register
def paligemma_kitchen_pointmap_concat() -> TrainConfig:
    """EE-frame pointmap tokens concatenated instead of added. Paper: 30.7%.

    Controlled study (base PaliGemma init, action expert from scratch, 30k steps, batch 64).
    Command: `python train.py paligemma_kitchen_pointmap_concat --exp-name run1`
    (needs data/paligemma/pt_224.npz and kitchen_h50). Hardware: 1 H100 80 GB.
    """
    return _controlled("paligemma_kitchen_pointmap_concat", GeometryConfig("pointmap", fusion="concat"))


@register
def paligemma_kitchen_pointcloud_mlp() -> TrainConfig:
    """Point cloud through an MLP encoder, concatenated. Paper: 24.2%.

    Controlled study (base PaliGemma init, action expert from scratch, 30k steps, batch 64).
    Command: `python train.py paligemma_kitchen_pointcloud_mlp --exp-name run1`
    (needs data/paligemma/pt_224.npz and kitchen_h50). Hardware: 1 H100 80 GB.
    """
    return _controlled("paligemma_kitchen_pointcloud_mlp", GeometryConfig("pointcloud", fusion="concat"))


def _small(name: str, geometry: GeometryConfig) -> TrainConfig:
    return TrainConfig(
        name=name, model=dataclasses.replace(SMALL_MODEL, geometry=geometry), data=KITCHEN_H50,
        schedule=ScheduleConfig(peak_lr=3e-4, warmup_fraction=0.05, decay_steps=5_000, decay_lr=3e-5),
        sharding=ShardingConfig(), batch_size=64, num_train_steps=5_000,
    )  # fmt: skip


@register
def small_kitchen_rgb() -> TrainConfig:
    """RGB input.

    Small pi0-style model from scratch (61M parameters, +22M for a geometry tower; 128 px, SigLIP S/16, continuous
    state token) for fast research-fidelity studies (the GPU study `python -m pointmap_jax.tools.study
    gpu_doors_drawers`).
    Command: `python train.py small_kitchen_rgb --exp-name run1` (needs kitchen_h50). Hardware: 1 H100.
    """
    return _small("small_kitchen_rgb", GeometryConfig())


@register
def small_kitchen_pointmap() -> TrainConfig:
    """EE-frame pointmap tower (initialised from the RGB tower, tokens added).

    Small pi0-style model from scratch (61M parameters, +22M for a geometry tower; 128 px, SigLIP S/16, continuous
    state token) for fast research-fidelity studies (the GPU study `python -m pointmap_jax.tools.study
    gpu_doors_drawers`).
    Command: `python train.py small_kitchen_pointmap --exp-name run1` (needs kitchen_h50). Hardware: 1 H100.
    """
    return _small("small_kitchen_pointmap", POINTMAP_EE)


def _micro(name: str, geometry: GeometryConfig) -> TrainConfig:
    return TrainConfig(
        name=name, model=dataclasses.replace(MICRO_MODEL, geometry=geometry), data=KITCHEN_DRAWERS_MICRO,
        schedule=ScheduleConfig(peak_lr=1e-3, warmup_fraction=0.05, decay_steps=1_500, decay_lr=1e-4),
        checkpoint=CheckpointConfig(save_interval=500, keep_period=None, max_to_keep=1),
        logging=LoggingConfig(log_interval=50), batch_size=32, num_train_steps=1_500,
    )  # fmt: skip


@register
def micro_kitchen_rgb() -> TrainConfig:
    """RGB input.

    Micro pi0-style model (~1M parameters, 64 px, SigLIP 8 x 8 patches, continuous state token) from scratch on
    the two drawer tasks: the CPU studies' arm (`python -m pointmap_jax.tools.study cpu_drawers_varied`).
    Command: `python train.py micro_kitchen_rgb --exp-name run1`
    (collects data/kitchen_drawers_micro first when missing).
    Hardware: 2-core CPU, about 1.2 s per step at batch 32.
    """
    return _micro("micro_kitchen_rgb", GeometryConfig())


@register
def micro_kitchen_pointmap() -> TrainConfig:
    """EE-frame pointmap tower (initialised from the RGB tower, tokens added).

    Micro pi0-style model (~1M parameters, 64 px, SigLIP 8 x 8 patches, continuous state token) from scratch on
    the two drawer tasks: the CPU studies' arm (`python -m pointmap_jax.tools.study cpu_drawers_varied`).
    Command: `python train.py micro_kitchen_pointmap --exp-name run1`
    (collects data/kitchen_drawers_micro first when missing).
    Hardware: 2-core CPU, about 1.2 s per step at batch 32.
    """
    return _micro("micro_kitchen_pointmap", POINTMAP_EE)


@register
def micro_kitchen_state_only() -> TrainConfig:
    """State-only baseline of the CPU micro-study: `micro_kitchen_rgb` with every camera off (`data.cameras_off`:
    each image slot reaches the model as a missing camera, so it reads only the robot state and the prompt). What
    proprioception alone achieves on the same demos: a vision arm that does no better is not using its cameras.
    Command: `python train.py micro_kitchen_state_only --exp-name run1`. Hardware: 2-core CPU, as the RGB arm."""
    config = get_config("micro_kitchen_rgb")
    return dataclasses.replace(config, name="micro_kitchen_state_only",
                               data=dataclasses.replace(config.data, cameras_off=True))  # fmt: skip


@register
def small_kitchen_state_only() -> TrainConfig:
    """State-only baseline of the GPU study: `small_kitchen_rgb` with every camera off (`data.cameras_off`).
    Command: `python train.py small_kitchen_state_only --exp-name run1` (needs kitchen_h50). Hardware: 1 H100."""
    config = get_config("small_kitchen_rgb")
    return dataclasses.replace(config, name="small_kitchen_state_only",
                               data=dataclasses.replace(config.data, cameras_off=True))  # fmt: skip
