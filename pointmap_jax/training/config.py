"""TrainConfig: the complete, frozen description of a training run (model, data, optimisation, sharding,
checkpointing, logging). Named instances live in the `configs` package registry."""

import dataclasses
import pathlib
from typing import Literal

from pointmap_jax.models import policies
from pointmap_jax.models.pi0 import Pi0Config
from pointmap_jax.models.policies import ModelConfig
from pointmap_jax.training.optimizer import OptimizerConfig, ScheduleConfig

KITCHEN_CAMERA_SLOTS = (
    ("base_0_rgb", "agentview_left"),
    ("left_wrist_0_rgb", "wrist"),
    ("right_wrist_0_rgb", "agentview_right"),
)


@dataclasses.dataclass(frozen=True)
class CollectRecipe:
    """How to produce a missing kitchen dataset with the demo collector (`python -m pointmap_jax.sim.collect`)."""

    tasks: tuple[str, ...]
    episodes_per_task: int
    camera_jitter: str = "low"
    image_size: int = 128
    rerender_views: int = 0  # extra copies of every demo re-rendered from freshly jittered third-person cameras
    seed: int = 0
    layouts: str = "fixed"  # kitchen layouts of the demos: "fixed" or the varied training layouts "seen" (sim.layouts)
    spawn_deviation_m: tuple[float, float] = (0.0, 0.0)  # robot placement deviation (sim.env.make_env)


@dataclasses.dataclass(frozen=True)
class DataConfig:
    """Where training samples come from and how cameras map to the model's image slots.

    kind="rlds": a demonstration dataset (TFDS array_record, `pointmap_jax.data.dataset`) at `path`; when it is
    missing and `collect` is set, the kitchen demo collector produces it there first. kind="synthetic": a
    deterministic in-memory generator of calibrated RGB-D scenes with a learnable action signal (benchmarks).
    `tokenizer`: PaliGemma's SentencePiece model for the instructions (None: `WordHashTokenizer`, for debug
    runs). `augment`: openpi-style RGB augmentation with geometry-consistent depth crops, on device.
    `rerender_online`: the probability that a training sample's third-person cameras are rendered again from its
    stored simulator state with poses freshly drawn at `rerender_jitter` (viewpoint augmentation, simulated
    kitchen data only; `sim.rerender.OnlineRerender`); `collect.rerender_views` does the same once, offline.
    `cameras_off`: the state-only baseline: every image slot reaches the model as a missing camera (zero image,
    mask False, so no camera token is attended to), in training and in serving; the model reads the robot state
    and the prompt alone.
    """

    kind: Literal["synthetic", "rlds"] = "synthetic"
    path: str | None = None
    camera_slots: tuple[tuple[str, str | None], ...] = KITCHEN_CAMERA_SLOTS
    image_size: int = 96
    num_examples: int = 256
    norm_stats: str | None = None
    action_frame: Literal["base", "camera"] = "base"
    action_frame_camera: str = "agentview_left"
    collect: CollectRecipe | None = None
    tokenizer: str | None = None
    augment: bool = False
    rerender_online: float = 0.0
    rerender_jitter: str = "low"
    cameras_off: bool = False
    loader_threads: int = 8  # grain read threads (decoding PNG / zlib records)
    seed: int = 0


@dataclasses.dataclass(frozen=True)
class WeightsConfig:
    """Initial weights: none (random), an openpi checkpoint (`params` dir or the dir holding it), a
    big_vision PaliGemma npz, or (SmolVLA) a LeRobot `pretrained_model` folder. New geometry subtrees are filled
    as GeometryConfig.init says."""

    kind: Literal["none", "openpi", "paligemma", "lerobot"] = "none"
    path: str | None = None


@dataclasses.dataclass(frozen=True)
class ShardingConfig:
    """Mesh (data, fsdp) over all devices; parameter/optimizer rules are ordered (regex, rule) pairs, the
    first regex that `re.search`es a leaf's '/'-path wins. Rules: "fsdp" (shard the largest axis divisible
    by the fsdp size, if the array is >= min_size_mbytes and >= 2-D) or "replicate"."""

    fsdp_devices: int = 1
    rules: tuple[tuple[str, str], ...] = ((r".*", "fsdp"),)
    min_size_mbytes: float = 4.0


@dataclasses.dataclass(frozen=True)
class CheckpointConfig:
    """enabled=False runs without writing checkpoints (benchmarks); such a run cannot be resumed."""

    enabled: bool = True
    base_dir: str = "checkpoints"
    save_interval: int = 1_000
    keep_period: int | None = 5_000
    max_to_keep: int = 1
    async_save: bool = True


@dataclasses.dataclass(frozen=True)
class LoggingConfig:
    log_interval: int = 100
    save_camera_views: bool = True
    # Weights & Biases (with TrainConfig.wandb): project, entity, and mode ("online" / "offline"; None = WANDB_MODE)
    wandb_project: str = "pointmap_jax"
    wandb_entity: str | None = None
    wandb_mode: str | None = None


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    name: str
    model: ModelConfig = Pi0Config()
    data: DataConfig = DataConfig()
    weights: WeightsConfig = WeightsConfig()
    optimizer: OptimizerConfig = OptimizerConfig()
    schedule: ScheduleConfig = ScheduleConfig()
    sharding: ShardingConfig = ShardingConfig()
    checkpoint: CheckpointConfig = CheckpointConfig()
    logging: LoggingConfig = LoggingConfig()
    exp_name: str | None = None
    batch_size: int = 32
    num_train_steps: int = 30_000
    accum_steps: int = 1
    ema_decay: float | None = None
    # "vlm" (SmolVLA): LeRobot's default fine-tuning, the vision tower and the VLM frozen (freeze_vision_encoder,
    # train_expert_only); the expert, the projections and any geometry tower train.
    freeze: Literal["none", "lora", "rgb_tower", "new_subtrees", "vlm"] = "none"
    seed: int = 42
    resume: bool = False
    overwrite: bool = False
    wandb: bool = False  # log to Weights & Biases too (training/tracking.py); metrics.jsonl is always written
    peak_tflops_per_device: float = 989.0

    @property
    def run_dir(self) -> pathlib.Path:
        if not self.exp_name:
            raise ValueError("--exp-name is required: it names the run directory under checkpoint.base_dir.")
        return pathlib.Path(self.checkpoint.base_dir) / self.name / self.exp_name

    def trainable(self):
        """Predicate on '/'-joined parameter paths: True for parameters the optimizer updates."""
        geometry_root = self.model.geometry.tower_name
        if self.freeze == "none":
            return lambda path: True
        family = policies.family(self.model)
        if self.freeze in ("lora", "vlm"):  # the families' own rules: openpi's LoRA rule, SmolVLA's expert-only
            if self.freeze not in family.freeze_rules:
                owner = next(f for f in policies.FAMILIES.values() if self.freeze in f.freeze_rules)
                raise ValueError(f"freeze={self.freeze!r} is the {owner.model_type.__name__} family's rule; a "
                                 f"{family.model_type.__name__} model takes {sorted(family.freeze_rules)} (or none, "
                                 "rgb_tower, new_subtrees).")  # fmt: skip
            frozen = family.freeze_rules[self.freeze](self.model)
            return lambda path: not frozen(path)
        if self.freeze == "rgb_tower":
            return lambda path: not path.startswith(family.rgb_tower)
        if geometry_root is None:
            raise ValueError("freeze='new_subtrees' needs a geometry tower (model.geometry.kind != 'none').")
        return lambda path: path.startswith(geometry_root + "/")
