"""AdamW with global-norm clipping and a warmup-cosine schedule (openpi's recipe), with freeze masks."""

import dataclasses
from collections.abc import Callable

import jax
import optax


@dataclasses.dataclass(frozen=True)
class ScheduleConfig:
    """Linear warmup from peak_lr / (warmup_steps + 1) to peak_lr, then cosine decay to decay_lr.

    decay_steps counts from step 0 (warmup included), as optax.warmup_cosine_decay_schedule does.
    warmup_fraction, if set, overrides warmup_steps as a fraction of decay_steps (the paper: 5%).
    """

    peak_lr: float = 2.5e-5
    warmup_steps: int = 1_000
    decay_steps: int = 30_000
    decay_lr: float = 2.5e-6
    warmup_fraction: float | None = None

    def resolved_warmup(self) -> int:
        if self.warmup_fraction is not None:
            return max(1, round(self.warmup_fraction * self.decay_steps))
        return self.warmup_steps

    def create(self) -> optax.Schedule:
        warmup = self.resolved_warmup()
        return optax.warmup_cosine_decay_schedule(
            init_value=self.peak_lr / (warmup + 1),
            peak_value=self.peak_lr,
            warmup_steps=warmup,
            decay_steps=self.decay_steps,
            end_value=self.decay_lr,
        )


@dataclasses.dataclass(frozen=True)
class OptimizerConfig:
    """openpi's AdamW defaults: b1 0.9, b2 0.95, eps 1e-8, weight decay 1e-10, clip global norm 1.0."""

    b1: float = 0.9
    b2: float = 0.95
    eps: float = 1e-8
    weight_decay: float = 1e-10
    clip_gradient_norm: float = 1.0


def make_optimizer(
    opt: OptimizerConfig, schedule: ScheduleConfig, trainable: Callable[[str], bool] | None = None, params=None
) -> optax.GradientTransformation:
    """AdamW over the trainable parameters. `trainable(path) -> bool` with `params` (a pytree whose leaves
    are addressed by '/'-joined paths) freezes the rest: their updates are zero and they carry no moments."""
    tx = optax.chain(
        optax.clip_by_global_norm(opt.clip_gradient_norm),
        optax.adamw(schedule.create(), b1=opt.b1, b2=opt.b2, eps=opt.eps, weight_decay=opt.weight_decay),
    )
    if trainable is None:
        return tx
    labels = jax.tree_util.tree_map_with_path(lambda p, _: "train" if trainable(path_str(p)) else "frozen", params)
    return optax.multi_transform({"train": tx, "frozen": optax.set_to_zero()}, labels)


def path_str(keypath) -> str:
    """'/'-joined parameter path of a jax key path (drops the `value` component of nnx.State leaves)."""
    names = []
    for key in keypath:
        name = getattr(key, "key", getattr(key, "name", getattr(key, "idx", key)))
        names.append(str(name))
    if names and names[-1] == "value":
        names.pop()
    return "/".join(names)
