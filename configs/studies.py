"""Named studies: the learning result end to end, `python -m pointmap_jax.tools.study <name> --out DIR`.

A study is a task set, a demo recipe, a list of arms (registered training configs with overrides), the camera
protocols and episodes of the evaluation, and the baselines evaluated on the same episodes (the scripted expert
as the ceiling, the zero and random policies as the floor). Each study's docstring states its command, the
hardware it was sized for, the expected wall time and, once measured, its result. Copy one to start another.
"""

import dataclasses
from typing import Any

from configs.registry import Registry
from pointmap_jax.training.config import CollectRecipe

BASELINES = ("expert", "zero", "random")
BLIND_SUFFIX = "_blind"  # `<arm>_blind`: the arm's checkpoint evaluated with constant zero images and depth


@dataclasses.dataclass(frozen=True)
class Arm:
    """One trained policy: `config` (a registered training config) with `overrides`, pairs of a dotted
    TrainConfig field and its value (`("num_train_steps", 2000)`, `("schedule.decay_steps", 2000)`). The study
    itself sets the data paths, the image size and the run directory. `protocols`: the camera protocols this arm is
    evaluated under (None: the study's; a policy that reads no camera needs one); `blind`: whether it also gets
    the blind control."""

    name: str
    config: str
    overrides: tuple[tuple[str, Any], ...] = ()
    protocols: tuple[str, ...] | None = None
    blind: bool = True


@dataclasses.dataclass(frozen=True)
class Study:
    """demos: the collection recipe (its tasks are the study's tasks; seed = the collection stream's seed).
    protocols: camera protocols of the evaluation (`fixed`, `randomized`, `unseen`). episodes: evaluation
    episodes per task and protocol, from the evaluation key stream (seed `eval_seed`), in the held-out kitchen
    styles and object instances (`eval_style`, `eval_instances`) as RoboCasa evaluates. baseline_protocols: the
    protocols the baselines run under (None: all; they read no camera, so one protocol already gives their
    numbers, and the others check that). max_steps caps every task's horizon. eval_layouts: the kitchens of the
    evaluation ("fixed", or the held-out varied layouts "unseen" for demos collected with `layouts="seen"`); the
    evaluation's robot placement deviates as the demos' (`demos.spawn_deviation_m`). blind_protocols: every arm is
    also evaluated blind (`<arm>_blind`: constant zero images and depth, the scene as usual) under these."""

    name: str
    demos: CollectRecipe
    arms: tuple[Arm, ...]
    protocols: tuple[str, ...] = ("fixed", "randomized", "unseen")
    episodes: int = 50
    execute_steps: int = 25
    eval_seed: int = 0
    eval_style: str = "unseen"
    eval_instances: str = "B"
    baselines: tuple[str, ...] = BASELINES
    baseline_protocols: tuple[str, ...] | None = None
    collect_batch: int = 32
    max_steps: int | None = None
    eval_layouts: str = "fixed"
    blind_protocols: tuple[str, ...] = ("fixed",)

    @property
    def tasks(self) -> tuple[str, ...]:
        return self.demos.tasks


_REGISTRY: Registry[Study] = Registry("study", "studies")
register, names, describe, get_study = _REGISTRY.register, _REGISTRY.names, _REGISTRY.describe, _REGISTRY.get


def _steps(steps: int, batch: int) -> tuple[tuple[str, Any], ...]:
    """Overrides for a run of `steps` steps at `batch` whose cosine schedule ends with it."""
    return (("num_train_steps", steps), ("schedule.decay_steps", steps), ("batch_size", batch))


def _reseeded(study: Study, seed: int) -> Study:
    """`study` with every arm trained from `seed` instead of its config's, named `<study>_seed<seed>`: the same
    demos, evaluation scenes and policy noise, so two such runs differ only by the training seed."""
    arms = tuple(dataclasses.replace(arm, overrides=(*arm.overrides, ("seed", seed))) for arm in study.arms)
    return dataclasses.replace(study, name=f"{study.name}_seed{seed}", arms=arms)


@register
def cpu_drawers() -> Study:
    """CPU micro-study: RGB vs EE-pointmap micro policies on CloseDrawer and OpenDrawer, trained from scratch on 50
    demos per task (64 px, `low` camera jitter), evaluated on 20 held-out scenes per task (unseen palettes) with
    fixed and randomized cameras, against the expert, zero and random policies. The project's standing end-to-end
    regression check (a benchmark, not a CI test).

    Command: `python -m pointmap_jax.tools.study cpu_drawers --out runs/cpu_drawers`. Hardware: 2-core CPU; about
    45 minutes for all stages. Sizing: the drawer demos are short (about 40 control steps) and their scenes differ
    mainly by the arm's init noise, the drawer's opening and the palette, so a 1M-parameter model at 64 px (64
    tokens per camera with 8 x 8 patches, no upscaling to 224 px; about 1 s per step at batch 32 on the CPU)
    learns them in under a thousand steps, given the robot state as a continuous token (pi0-style: with pi0.5's
    discrete state tokens the same model fitted the demos and failed closed-loop). Each predicted chunk of 16
    actions is executed whole (re-planning after 4 or 8 steps switched between the chunks' modes: the RGB arm
    opened the drawer in 6 of the 20 held-out scenes at 4 and at 8 executed steps, in 10 at 16); horizons are
    capped at 160 steps (3x the longest demo).

    Result (2026-12-17, 2-core CPU, 56 min; results/studies/cpu_drawers): success at fixed / randomized cameras,
    95% Wilson intervals over 40 episodes: RGB 70.0% [55, 82] / 70.0% [55, 82]; EE pointmap 62.5% [47, 76] /
    57.5% [42, 71]; expert 100% [91, 100]; zero 0% [0, 9]; random 2.5% [0, 13]. Per task (fixed): CloseDrawer
    RGB 90%, pointmap 100%; OpenDrawer RGB 50%, pointmap 25%.
    """
    arms = tuple(Arm(kind, f"micro_kitchen_{kind}", _steps(800, 32)) for kind in ("rgb", "pointmap"))
    return Study(
        name="cpu_drawers",
        demos=CollectRecipe(("CloseDrawer", "OpenDrawer"), episodes_per_task=50, camera_jitter="low", image_size=64),
        arms=arms, protocols=("fixed", "randomized"), episodes=20, execute_steps=16, baseline_protocols=("fixed",),
        collect_batch=50, max_steps=160,
    )  # fmt: skip


@register
def gpu_doors_drawers() -> Study:
    """GPU study: RGB vs EE-pointmap small policies (61M parameters, from scratch) on the 6 Doors + Drawers tasks
    in kitchens that vary (10 training layouts, RoboCasa365's spawn deviation; see `cpu_drawers_varied`), trained on
    50 demos per task (128 px, `low` camera jitter), evaluated in the 2 held-out layouts and palettes along the
    camera-shift sweep (fixed, `low`, twice and three times `low`, the held-out `unseen` placement), 30 held-out
    scenes per task and protocol, each arm against its blind self, a state-only arm on the same demos, and the
    expert, zero and random policies (these read no camera, so they run once, with fixed cameras).

    Command: `python -m pointmap_jax.tools.study gpu_doors_drawers --out runs/gpu_doors_drawers --budget-s 540`,
    repeated until it exits 0 (each call stops cleanly inside its budget; the next resumes; `scripts/gpu_run.sh`
    does this as its study stage). Hardware: one H100 80 GB or H200; about 40 minutes of GPU time in five calls on
    one warm machine (measured on an H200, 2026-12-21: collection 548 s, one arm's training 331 s, one evaluation
    unit about 57 s). `--dry` runs a tiny version of it on any machine.
    """
    gpu = (("data.loader_threads", 16),)
    arms = (
        Arm("rgb", "small_kitchen_rgb", _steps(1_500, 64) + gpu),
        Arm("pointmap", "small_kitchen_pointmap", _steps(1_500, 64) + gpu),
        Arm("state_only", "small_kitchen_state_only", _steps(500, 64) + gpu, protocols=("fixed",), blind=False),
    )
    tasks = ("CloseDoubleDoor", "CloseSingleDoor", "OpenDoubleDoor", "OpenSingleDoor", "CloseDrawer", "OpenDrawer")
    demos = CollectRecipe(tasks, episodes_per_task=50, camera_jitter="low", image_size=128, layouts="seen",
                          spawn_deviation_m=(0.15, 0.05))  # fmt: skip
    return Study(
        name="gpu_doors_drawers", demos=demos, arms=arms,
        protocols=("fixed", "randomized", "randomized_high", "randomized_extreme", "unseen"), episodes=30,
        execute_steps=25, baseline_protocols=("fixed",), collect_batch=300, eval_layouts="unseen",
        blind_protocols=("fixed",),
    )  # fmt: skip


@register
def cpu_drawers_varied() -> Study:
    """CPU study where the policy must look: RGB vs EE-pointmap micro policies (1M parameters, pi0-style, from
    scratch) on CloseDrawer and OpenDrawer in kitchens that vary as RoboCasa's do (10 training layouts: drawer
    widths 0.425-0.7 m, module widths, door widths; RoboCasa365's spawn deviation, the robot +-0.15 m along the
    counter and +-0.05 m towards it), so the drawer's place relative to the robot changes from episode to
    episode and proprioception alone does not find it. Evaluated in the 2 held-out layouts and palettes along the
    camera-shift sweep (fixed, the paper's `low` randomization of 5 cm / 3 deg, twice and three times that, the
    held-out `unseen` placement), each arm against its blind self (constant zero images and depth), with the
    expert, zero and random policies as ceiling and floor. (A state-only arm, `micro_kitchen_state_only`, is
    the other control; it is left out here to keep the study within its hour on the CPU.)

    Command: `python -m pointmap_jax.tools.study cpu_drawers_varied --out runs/cpu_drawers_varied`. Hardware:
    2-core CPU, 99 minutes measured with other jobs sharing the cores (about an hour estimated alone).
    Sizing: 50 demos per task at 64 px with `low` camera jitter,
    800 steps at batch 32 per arm (as `cpu_drawers`, which learns the drawers in that many), 16 held-out scenes
    per task and protocol, each 16-action chunk executed whole, horizons capped at 120 steps (twice the longest
    demo).

    Result (2026-12-21, results/studies/cpu_drawers_varied): average success at fixed / low / high / extreme /
    unseen cameras, 32 episodes each: RGB 53.1 / 56.2 / 56.2 / 59.4 / 53.1%, EE pointmap 71.9 / 71.9 / 65.6 /
    53.1 / 68.8%; blind (fixed): RGB 50.0%, EE pointmap 0.0%; expert 100%, zero 0%, random 3.1%.
    """
    demos = CollectRecipe(("CloseDrawer", "OpenDrawer"), episodes_per_task=50, camera_jitter="low", image_size=64,
                          layouts="seen", spawn_deviation_m=(0.15, 0.05))  # fmt: skip
    arms = (
        Arm("rgb", "micro_kitchen_rgb", _steps(800, 32)),
        Arm("pointmap", "micro_kitchen_pointmap", _steps(800, 32)),
    )
    return Study(
        name="cpu_drawers_varied", demos=demos, arms=arms,
        protocols=("fixed", "randomized", "randomized_high", "randomized_extreme", "unseen"), episodes=16,
        execute_steps=16, baseline_protocols=("fixed",), collect_batch=50, max_steps=120, eval_layouts="unseen",
        blind_protocols=("fixed",),
    )  # fmt: skip


@register
def gpu_drawers_varied() -> Study:
    """`cpu_drawers_varied` on a GPU with the arms trained longer at twice the batch (3,000 steps at batch 64,
    about 47 passes over the demos against the CPU study's 6): does the micro RGB policy learn to look at its
    cameras given the steps the CPU cannot afford? The same demos (recipe and seed), model and evaluation (the 2
    held-out layouts and palettes along the camera-shift sweep, each arm against its blind self), with 30
    held-out scenes per task and protocol instead of 16.

    Command: `python -m pointmap_jax.tools.study gpu_drawers_varied --out runs/gpu_drawers_varied --budget-s 540`,
    repeated until it exits 0 (`scripts/gpu_run.sh` runs it before `gpu_doors_drawers`). Hardware: one H100 80 GB
    or H200; 832 s of stages on one H100 in two calls (collection 128 s, each arm's training about 277 s).
    Measured (H100, 25c6a66, results/studies/gpu_drawers_varied): RGB 81.7% at fixed cameras against 75.0% blind,
    EE pointmap 76.7% against 0.0%. `--dry` runs a tiny version of it on any machine.
    """
    base, gpu = cpu_drawers_varied(), (("data.loader_threads", 16),)
    arms = tuple(dataclasses.replace(arm, overrides=_steps(3_000, 64) + gpu) for arm in base.arms)
    return dataclasses.replace(base, name="gpu_drawers_varied", arms=arms, episodes=30)


@register
def gpu_drawers_varied_seed43() -> Study:
    """`gpu_drawers_varied` with both arms trained from a second seed (43 instead of the configs' 42: another
    initialisation and another order of the demo batches), on the same demos and evaluated on the same scenes with
    the same policy noise, so the two runs' difference is the arms' spread between training seeds.

    Command: `python -m pointmap_jax.tools.study gpu_drawers_varied_seed43 --out runs/gpu_drawers_varied_seed43
    --budget-s 540`, repeated until it exits 0 (`scripts/gpu_run.sh` runs it after `gpu_drawers_varied`).
    Hardware: one H100 80 GB or H200; about 830 s of stages, as `gpu_drawers_varied`.

    Result (one H100, 9eee57b, 779 s of stages; results/studies/gpu_drawers_varied_seed43): RGB 75.0% at fixed
    cameras against 71.7% blind (seed 42: 81.7 / 75.0), EE pointmap 66.7% against 0.0% (seed 42: 76.7 / 0.0);
    neither arm loses more than 3.4 points at `low`, and the seeds disagree beyond it (docs/studies.md).
    """
    return _reseeded(gpu_drawers_varied(), 43)


@register
def gpu_drawers_varied_seed44() -> Study:
    """`gpu_drawers_varied` with both arms trained from a third seed (44), on the same demos and evaluated on the
    same scenes with the same policy noise as seeds 42 and 43: with three seeds, an arm's spread between training
    seeds is measured rather than guessed from two.

    Command: `python -m pointmap_jax.tools.study gpu_drawers_varied_seed44 --out runs/gpu_drawers_varied_seed44
    --budget-s 540`, repeated until it exits 0 (`scripts/gpu_run.sh` runs it after the seed-43 study).
    Hardware: one H100 80 GB or H200; 830-1,230 s of stages, as `gpu_drawers_varied`.

    Result (one H100, 80dd0c3, 1,225 s of stages in three calls; results/studies/gpu_drawers_varied_seed44): RGB
    80.0% at fixed cameras against 73.3% blind, EE pointmap 71.7% against 0.0%; pooled over seeds 42-44, RGB 78.9%
    -> 75.6% at `low`, the pointmap arm 71.7% -> 73.3% at `low` and 65.0% at `extreme` (docs/studies.md).
    """
    return _reseeded(gpu_drawers_varied(), 44)


@register
def gpu_drawers_varied_seed45() -> Study:
    """`gpu_drawers_varied` with both arms trained from a fourth seed (45), on the same demos and evaluated on the
    same scenes with the same policy noise as seeds 42-44: the pooled comparison over four training seeds.

    Command: `python -m pointmap_jax.tools.study gpu_drawers_varied_seed45 --out runs/gpu_drawers_varied_seed45
    --budget-s 540`, repeated until it exits 0 (`scripts/gpu_run.sh` runs it after the seed-44 study).
    Hardware: one H100 80 GB or H200; 830-1,280 s of stages, as `gpu_drawers_varied`.

    Result (one H200, 5df628e, 1,278 s of stages in three calls; results/studies/gpu_drawers_varied_seed45): RGB
    78.3% at fixed cameras against 81.7% blind, EE pointmap 73.3% against 0.0%; pooled over seeds 42-45, RGB 78.8%
    -> 76.7% at `low`, the pointmap arm 72.1% -> 73.8% at `low` and 67.1% at `extreme` (docs/studies.md).
    """
    return _reseeded(gpu_drawers_varied(), 45)
