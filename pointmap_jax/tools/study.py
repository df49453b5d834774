"""Run a named study end to end: demos -> norm stats -> every arm trained -> every (policy, protocol) evaluated
-> the report.

    python -m pointmap_jax.tools.study <name> --out DIR [--budget-s S] [--stop-after STAGE] [--dry]

Studies are registered in `configs/studies.py`. Every stage writes its outputs and a record in DIR/stages/; run
the same command again and it skips what is done and resumes what is not (the collector resumes its staged
episodes, training resumes from the last checkpoint, bitwise as if uninterrupted). `--budget-s S` stops cleanly
before S seconds have passed (a checkpoint saved, the stage recorded) so a time-limited job never loses work;
the exit status is then 75 (EX_TEMPFAIL: run again), and 0 once the report is written.

DIR holds `data/` (the demos, `collection.json`, `norm_stats.json`), `checkpoints/`, `eval/` (the episodes of
each (policy, protocol)), `training/` (each arm's metrics), `stages/`, and the report: `results.json` (every
episode and the summary; the same for an interrupted and an uninterrupted run), `results.md` (tables with 95%
Wilson intervals, wall time per stage), `results.png` and `training.png`. Everything but `data/` and
`checkpoints/` is small enough to keep.

`--dry` runs a tiny version of the named study (its tasks, arms, protocols and baselines, with one demo and one
evaluation episode per task, 32 px, two training steps, horizons capped at 10 steps): the check, on any machine,
that a study sized for a GPU will run there.

Evaluation scenes are disjoint from the demos' by construction (`sim.seeds`: separate key streams); the report
records both seed lists and checks it.
"""

import argparse
import dataclasses
import inspect
import json
import logging
import pathlib
import shutil
import sys
import time
import typing

import numpy as np

import configs
from configs import studies as registry
from configs.studies import Study
from pointmap_jax import runtime
from pointmap_jax.eval import tables

log = logging.getLogger(__name__)
EX_TEMPFAIL = 75  # the study stopped inside its budget: run the same command again
STAGES = ("collect", "stats", "train", "eval", "report")
_CHECKPOINT_RESERVE_S = 20.0  # kept back from a training stage's deadline for its last checkpoint
# The camera-shift sweep's protocols in the order of their shift, and their x labels (results_shift.png).
SHIFT_SWEEP = ("fixed", "randomized", "randomized_high", "randomized_extreme", "unseen")
SHIFT_LABELS = {"fixed": "fixed\n0 cm, 0 deg", "randomized": "randomized (low)\n5 cm, 3 deg",
                "randomized_high": "high\n10 cm, 6 deg", "randomized_extreme": "extreme\n15 cm, 9 deg",
                "unseen": "unseen\nleft cam +41 cm"}  # fmt: skip


class OutOfBudget(Exception):
    """The study stopped before a stage (or inside a resumable one) because its budget is spent."""


# -- validation -----------------------------------------------------------------------------------------------
def replace_field(config, path: str, value):
    """`config` with the dotted field `path` (e.g. "schedule.decay_steps") set to `value`."""
    head, _, rest = path.partition(".")
    fields = {f.name for f in dataclasses.fields(config)}
    if head not in fields:
        raise ValueError(
            f"{type(config).__name__} has no field {head!r} (in override {path!r}); fields: {sorted(fields)}"
        )
    if rest:
        return dataclasses.replace(config, **{head: replace_field(getattr(config, head), rest, value)})
    return dataclasses.replace(config, **{head: value})


def validate_study(study: Study) -> None:
    """Every check that can fail before any work, each naming the field and the choices."""
    from pointmap_jax.eval.rollout import BUILTIN_POLICIES, CAMERA_PROTOCOLS

    unknown = [t for t in study.tasks if t not in tables.TASK_CATEGORY]
    if unknown or not study.tasks:
        raise ValueError(f"study {study.name!r}: unknown tasks {unknown}; choose from {list(tables.ALL_TASKS)}.")
    from pointmap_jax.sim.layouts import LAYOUTS

    if study.eval_layouts not in LAYOUTS:
        raise ValueError(f"study {study.name!r}: eval_layouts {study.eval_layouts!r} is not among {list(LAYOUTS)}.")
    for field, values, choices in (
        ("protocols", study.protocols, sorted(CAMERA_PROTOCOLS)),
        ("baseline_protocols", study.baseline_protocols or (), study.protocols),
        ("blind_protocols", study.blind_protocols, study.protocols),
        ("baselines", study.baselines, list(BUILTIN_POLICIES)),
    ):
        bad = [v for v in values if v not in choices]
        if bad:
            raise ValueError(f"study {study.name!r}: {field} {bad} are not among {choices}.")
    if not study.arms:
        raise ValueError(f"study {study.name!r} has no arms; give at least one Arm(name, training config).")
    arm_names = [arm.name for arm in study.arms]
    reserved = set(arm_names) & set(registry.BASELINES)
    blind = [n for n in arm_names if n.endswith(registry.BLIND_SUFFIX)]
    if len(set(arm_names)) != len(arm_names) or reserved or blind:
        raise ValueError(
            f"study {study.name!r}: arm names {arm_names} must be unique, not {list(registry.BASELINES)} and not end "
            f"in {registry.BLIND_SUFFIX!r} (the blind control's names)."
        )
    for arm in study.arms:
        bad = sorted(set(arm.protocols or ()) - set(study.protocols))
        if bad:
            raise ValueError(
                f"study {study.name!r}, arm {arm.name!r}: protocols {bad} are not among {study.protocols}."
            )
        if not arm.name.replace("_", "").replace("-", "").isalnum():
            raise ValueError(f"arm name {arm.name!r}: use letters, digits, '_' and '-' (it names files).")
        try:
            arm_config(study, arm, pathlib.Path("."))
        except ValueError as err:
            raise ValueError(f"study {study.name!r}, arm {arm.name!r}: {err}") from None
    if study.episodes < 1:
        raise ValueError(f"study {study.name!r}: episodes must be >= 1, got {study.episodes}.")


def arm_config(study: Study, arm, out: pathlib.Path):
    """The arm's TrainConfig: its registered config with its overrides, reading the study's demos and writing
    its run directory under OUT/checkpoints."""
    config = configs.get_config(arm.config)  # unknown names raise with the known configs listed
    for path, value in arm.overrides:
        config = replace_field(config, path, value)
    data = dataclasses.replace(
        config.data, kind="rlds", path=str(out / "data"), norm_stats=str(out / "data" / "norm_stats.json"),
        image_size=study.demos.image_size, collect=None,
    )  # fmt: skip
    checkpoint = dataclasses.replace(config.checkpoint, base_dir=str(out / "checkpoints"), enabled=True)
    logging_cfg = dataclasses.replace(config.logging, save_camera_views=True)
    return dataclasses.replace(config, data=data, checkpoint=checkpoint, logging=logging_cfg, exp_name=arm.name,
                               resume=False, overwrite=False)  # fmt: skip


def dry_version(study: Study) -> Study:
    """`study` shrunk to a smoke run: the same tasks, arms (their configs), protocols and baselines, with one demo
    and one evaluation episode per task at 32 px, two training steps at batch 4, horizons capped at 10 steps."""
    tiny_train = (("num_train_steps", 2), ("schedule.decay_steps", 2), ("schedule.warmup_steps", 1),
                  ("batch_size", 4), ("checkpoint.save_interval", 1), ("logging.log_interval", 1))  # fmt: skip
    arms = tuple(dataclasses.replace(arm, overrides=arm.overrides + tiny_train) for arm in study.arms)
    demos = dataclasses.replace(study.demos, episodes_per_task=1, image_size=32)
    return dataclasses.replace(study, name=f"{study.name}_dry", demos=demos, arms=arms, episodes=1, max_steps=10,
                               collect_batch=len(study.tasks))  # fmt: skip


# -- stage records ---------------------------------------------------------------------------------------------
class Stages:
    """DIR/stages/<stage>.json: {"stage", "done", "wall_s" (summed over runs), "runs": [{"wall_s", "done"}], ...}."""

    def __init__(self, out: pathlib.Path) -> None:
        self.dir = out / "stages"
        self.dir.mkdir(parents=True, exist_ok=True)

    def _path(self, stage: str) -> pathlib.Path:
        return self.dir / (stage.replace("/", "__") + ".json")

    def get(self, stage: str) -> dict:
        path = self._path(stage)
        return json.loads(path.read_text()) if path.exists() else {"stage": stage, "done": False, "wall_s": 0.0,
                                                                      "runs": []}  # fmt: skip

    def done(self, stage: str) -> bool:
        return self.get(stage)["done"]

    def record(self, stage: str, wall_s: float, done: bool, **info) -> dict:
        rec = self.get(stage)
        rec["runs"].append({"wall_s": round(wall_s, 3), "done": done})
        rec.update(done=done, wall_s=round(rec["wall_s"] + wall_s, 3), **info)
        tmp = self._path(stage).with_suffix(".tmp")
        tmp.write_text(json.dumps(rec, indent=1))
        tmp.replace(self._path(stage))  # atomic: a kill never leaves half a record
        return rec

    def all(self) -> list[dict]:
        return [json.loads(p.read_text()) for p in sorted(self.dir.glob("*.json"))]


class Budget:
    def __init__(self, budget_s: float | None) -> None:
        self.deadline = None if budget_s is None else time.monotonic() + budget_s

    def left(self) -> float:
        return float("inf") if self.deadline is None else self.deadline - time.monotonic()

    def check(self, stage: str, needs_s: float = 0.0) -> None:
        if self.left() <= needs_s:
            raise OutOfBudget(f"stopped before {stage}: {max(self.left(), 0):.0f} s of the budget left, "
                              f"{needs_s:.0f} s needed")  # fmt: skip


# -- stages ---------------------------------------------------------------------------------------------------
def _collect(study: Study, out: pathlib.Path, stages: Stages, budget: Budget, progress: bool) -> None:
    if stages.done("collect"):
        return
    from pointmap_jax.sim.collect import OutOfTime, collect

    budget.check("collect")
    recipe, start = study.demos, time.monotonic()
    try:
        summary = collect(
            list(recipe.tasks), recipe.episodes_per_task, recipe.camera_jitter, out / "data",
            image_size=recipe.image_size, batch=study.collect_batch, seed=recipe.seed,
            rerender_views=recipe.rerender_views, progress=progress, deadline=budget.deadline, layouts=recipe.layouts,
            spawn_deviation_m=recipe.spawn_deviation_m,
        )  # fmt: skip
    except OutOfTime as err:
        stages.record("collect", time.monotonic() - start, False)
        raise OutOfBudget(str(err)) from None
    stages.record("collect", time.monotonic() - start, True, episodes=summary["num_episodes"],
                  steps=summary["num_steps"], bytes=summary["bytes"], short=summary["short"])  # fmt: skip


def _stats(out: pathlib.Path, stages: Stages, budget: Budget) -> None:
    if stages.done("stats"):
        return
    from pointmap_jax.data import normalize as norm
    from pointmap_jax.data.dataset import DemoDataset
    from pointmap_jax.data.stats import check_outliers, dataset_stats

    budget.check("stats")
    start = time.monotonic()
    dataset = DemoDataset(out / "data", horizon=1)
    state, actions = dataset.index["state"], dataset.index["action"]
    stats = dataset_stats(state, actions)
    problems = norm.check_stats(stats)
    problems += check_outliers(state, stats["state"], "state") + check_outliers(actions, stats["actions"], "actions")
    norm.save_norm_stats(stats, out / "data" / "norm_stats.json")
    for problem in problems:
        log.warning("norm stats: %s", problem)
    stages.record("stats", time.monotonic() - start, True, problems=problems)


def _latest_step(run_dir: pathlib.Path) -> int | None:
    steps = [int(p.name) for p in run_dir.iterdir() if p.name.isdigit()] if run_dir.is_dir() else []
    return max(steps, default=None)


def _train(study: Study, arm, out: pathlib.Path, stages: Stages, budget: Budget) -> None:
    stage = f"train/{arm.name}"
    if stages.done(stage):
        return
    from pointmap_jax.training.train_loop import train

    budget.check(stage, needs_s=_CHECKPOINT_RESERVE_S)
    config = arm_config(study, arm, out)
    latest = _latest_step(config.run_dir)
    if latest is None and config.run_dir.exists():
        shutil.rmtree(config.run_dir)  # a run killed before its first checkpoint: start it again
    config = dataclasses.replace(config, resume=latest is not None)
    start = time.monotonic()
    deadline = None if budget.deadline is None else budget.deadline - _CHECKPOINT_RESERVE_S
    log.info("%s: training %s from step %d", stage, arm.config, latest or 0)
    train(config, deadline=deadline)
    reached = _latest_step(config.run_dir)
    done = reached == config.num_train_steps
    (out / "training").mkdir(exist_ok=True)
    if (metrics := config.run_dir / "metrics.jsonl").exists():  # absent when it stopped before its first log step
        shutil.copy(metrics, out / "training" / f"{arm.name}.jsonl")
    checkpoint = str(config.run_dir.relative_to(out) / str(reached))
    stages.record(stage, time.monotonic() - start, done, config=arm.config, step=reached,
                  num_train_steps=config.num_train_steps, checkpoint=checkpoint)  # fmt: skip
    if not done:
        raise OutOfBudget(f"{stage} stopped at step {reached} of {config.num_train_steps} (checkpoint saved)")


def _eval_units(study: Study) -> list[tuple[str, str]]:
    """(policy, protocol) pairs in the order they run: the baselines, then the arms protocol by protocol, each
    protocol's blind controls after its arms (a study cut short still compares every arm, and its blind self, on
    the protocols it reached)."""
    units = [(b, p) for b in study.baselines for p in (study.baseline_protocols or study.protocols)]
    for p in study.protocols:
        units += [(arm.name, p) for arm in study.arms if p in (arm.protocols or study.protocols)]
        if p in study.blind_protocols:
            units += [(arm.name + registry.BLIND_SUFFIX, p) for arm in study.arms if arm.blind]
    return units


def policy_names(study: Study) -> list[str]:
    """The report's rows: the arms, their blind controls, the baselines."""
    blind = [arm.name + registry.BLIND_SUFFIX for arm in study.arms if arm.blind] if study.blind_protocols else []
    return [arm.name for arm in study.arms] + blind + list(study.baselines)


def _evaluate(study: Study, policy_name: str, protocol: str, out: pathlib.Path, stages: Stages, budget: Budget,
              progress: bool) -> None:  # fmt: skip
    stage = f"eval/{policy_name}/{protocol}"
    if stages.done(stage):
        return
    from pointmap_jax.eval import rollout
    from pointmap_jax.eval.cli import load_policy

    # an evaluation is not resumable inside: start it only if one like it (builtin or model) fits what is left
    model = policy_name not in registry.BASELINES
    like = [r["wall_s"] for r in stages.all() if r["stage"].startswith("eval/") and r["done"]
            and (r["stage"].split("/")[1] in registry.BASELINES) != model]  # fmt: skip
    budget.check(stage, needs_s=max(like, default=0.0))
    start = time.monotonic()
    prompt_fn = None
    blind = model and policy_name.endswith(registry.BLIND_SUFFIX)
    if model:
        arm_name = policy_name.removesuffix(registry.BLIND_SUFFIX) if blind else policy_name
        arm = next(a for a in study.arms if a.name == arm_name)
        checkpoint = out / stages.get(f"train/{arm.name}")["checkpoint"]
        policy, prompt_fn = load_policy(str(checkpoint))
        policy.reseed(study.eval_seed)  # the same noise whether or not this process evaluated something before
    else:
        policy = policy_name
    config = rollout.EvalConfig(
        tasks=study.tasks, episodes=study.episodes, cameras=protocol, execute_steps=study.execute_steps,
        seed=study.eval_seed, image_size=study.demos.image_size, max_steps=study.max_steps, style=study.eval_style,
        instances=study.eval_instances, ablate="images" if blind else "none", layouts=study.eval_layouts,
        spawn_deviation_m=study.demos.spawn_deviation_m,
    )  # fmt: skip
    episodes = rollout.evaluate(config, policy, progress=progress, prompt_fn=prompt_fn)
    for ep in episodes:
        ep.update(policy=policy_name, protocol=protocol)
    path = out / "eval" / f"{policy_name}__{protocol}.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(episodes))
    rate = float(np.mean([ep["success"] for ep in episodes]))
    stages.record(stage, time.monotonic() - start, True, success_rate=rate, episodes=len(episodes))
    log.info("%s: %.1f%% of %d episodes", stage, 100 * rate, len(episodes))


# -- report ---------------------------------------------------------------------------------------------------
def _rate(successes: int, trials: int) -> dict:
    lo, hi = tables.wilson_interval(successes, trials)
    return {"success_rate": successes / trials if trials else float("nan"), "successes": successes,
            "episodes": trials, "ci95": [lo, hi]}  # fmt: skip


def summarize(episodes: list[dict], tasks: typing.Sequence[str]) -> dict:
    """Per task and category, and the average over tasks (each task weighs the same, as in the paper), each
    with its 95% Wilson interval (for the average, over the pooled episodes; equal episodes per task make the
    pooled rate the task mean)."""
    per_task = {t: [bool(e["success"]) for e in episodes if e["task"] == t] for t in tasks}
    task_rates = {t: _rate(sum(v), len(v)) for t, v in per_task.items() if v}
    categories = {}
    for category, names in tables.CATEGORIES.items():
        runs = [s for t in names if t in task_rates for s in per_task[t]]
        if runs:
            categories[category] = _rate(sum(runs), len(runs))
            categories[category]["success_rate"] = float(np.mean([task_rates[t]["success_rate"] for t in names
                                                                  if t in task_rates]))  # fmt: skip
    pooled = [s for v in per_task.values() for s in v]
    average = _rate(sum(pooled), len(pooled))
    average["success_rate"] = float(np.mean([r["success_rate"] for r in task_rates.values()]))
    return {"tasks": task_rates, "categories": categories, "average": average}


def _scene_check(out: pathlib.Path, episodes: list[dict]) -> dict:
    """The demos' and the evaluation's episode seeds, and how many reset keys they share (must be 0); the demo
    side is None when DIR/data is absent."""
    import jax

    from pointmap_jax.data.dataset import DemoDataset
    from pointmap_jax.sim import seeds

    eval_seeds = sorted({tuple(e["seed"]) for e in episodes})
    if not (out / "data").exists():  # a study's results copied without its demos (e.g. from a GPU machine)
        return {"demo_seeds": None, "eval_seeds": [list(s) for s in eval_seeds], "shared_reset_keys": None}
    demo_seeds = sorted({tuple(e["seed"]) for e in DemoDataset(out / "data", horizon=1).episodes})

    def key_data(seed) -> tuple:
        stream, s, task_index, index = seed
        return tuple(np.asarray(jax.random.key_data(seeds.episode_key(stream, s, seeds.TASK_ORDER[task_index], index))))

    shared = {key_data(s) for s in demo_seeds} & {key_data(s) for s in eval_seeds}
    return {"demo_seeds": [list(s) for s in demo_seeds], "eval_seeds": [list(s) for s in eval_seeds],
            "shared_reset_keys": len(shared)}  # fmt: skip


def _training_curves(study: Study, out: pathlib.Path) -> dict:
    curves = {}
    for arm in study.arms:
        path = out / "training" / f"{arm.name}.jsonl"
        rows = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
        curves[arm.name] = rows
    return curves


def _cell(rate: dict) -> str:
    lo, hi = rate["ci95"]
    return f"{100 * rate['success_rate']:.1f} [{100 * lo:.0f}, {100 * hi:.0f}]"


def write_report(study: Study, out: pathlib.Path, stages: Stages | None = None) -> dict:
    """results.json / .md / .png and training.png from DIR/eval and DIR/training; returns results.json's dict."""
    from pointmap_jax.eval import plots

    episodes = []
    for policy, protocol in _eval_units(study):
        path = out / "eval" / f"{policy}__{protocol}.json"
        if path.exists():
            episodes += json.loads(path.read_text())
    policies = policy_names(study)
    summary: dict[str, dict] = {}
    for policy in policies:
        for protocol in study.protocols:
            eps = [e for e in episodes if e["policy"] == policy and e["protocol"] == protocol]
            if eps:
                summary.setdefault(policy, {})[protocol] = summarize(eps, study.tasks)
    curves = _training_curves(study, out)
    training = {
        name: {"config": arm.config, "steps": rows[-1]["step"], "final_loss": rows[-1]["loss"]}
        for arm in study.arms if (rows := curves[name := arm.name])
    }  # fmt: skip
    results = {
        "study": study.name, "spec": dataclasses.asdict(study), "tasks": list(study.tasks),
        "protocols": list(study.protocols), "policies": policies, "summary": summary, "training": training,
        "scenes": _scene_check(out, episodes), "vision": vision_check(study, summary), "episodes": episodes,
    }  # fmt: skip
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "results.md").write_text(_markdown(study, results, (stages or Stages(out)).all()))
    bars = {(policy, protocol): tuple(100 * x for x in (s["average"]["success_rate"], *s["average"]["ci95"]))
            for policy, by_protocol in summary.items() for protocol, s in by_protocol.items()}  # fmt: skip
    plots.grouped_bars(out / "results.png", list(study.protocols), policies, bars,
                       title=f"{study.name}: success over {len(study.tasks)} tasks x {study.episodes} episodes "
                       "(95% Wilson intervals)")  # fmt: skip
    sweep = [p for p in SHIFT_SWEEP if p in study.protocols]
    if len(sweep) > 1:
        series = {policy: [bars.get((policy, p)) for p in sweep] for policy in policies
                  if any((policy, p) in bars for p in sweep) and policy not in ("zero", "random")}  # fmt: skip
        controls = [p for p in series if sum(cell is not None for cell in series[p]) == 1]
        for policy in controls:
            # measured under one protocol: the controls that read no camera (the blind arms, the state-only arm,
            # the expert), whose number stands for every step of the sweep
            measured = next(cell for cell in series[policy] if cell is not None)
            series[policy] = [measured] * len(sweep)
        plots.sweep_chart(out / "results_shift.png", [SHIFT_LABELS[p] for p in sweep], series,
                          title=f"{study.name}: success against the camera shift (95% Wilson intervals)",
                          x_label="third-person camera shift (per-axis std of position / rotation; unseen: one "
                          "held-out placement)", dashed=controls)  # fmt: skip
    losses = {name: ([r["step"] for r in rows], [r["loss"] for r in rows]) for name, rows in curves.items()}
    plots.line_chart(out / "training.png", losses, title=f"{study.name}: training loss", x_label="step",
                     y_label="flow-matching loss", log_y=True)  # fmt: skip
    return results


def vision_check(study: Study, summary: dict) -> dict:
    """Per arm and blind protocol: the arm's average success, its blind self's, their ratio and a verdict in
    words: `uses its cameras` when the arm's 95% interval lies above the blind one's, `not using its cameras`
    when it does no better than blind, else `inconclusive` (the intervals overlap)."""
    out: dict[str, dict] = {}
    for arm in study.arms:
        for protocol in study.blind_protocols:
            seen = summary.get(arm.name, {}).get(protocol)
            blind = summary.get(arm.name + registry.BLIND_SUFFIX, {}).get(protocol)
            if seen is None or blind is None:
                continue
            a, b = seen["average"], blind["average"]
            if a["success_rate"] <= b["success_rate"]:
                verdict = "not using its cameras: it does no better than its blind self"
            elif a["ci95"][0] > b["ci95"][1]:
                verdict = "uses its cameras: its interval lies above its blind self's"
            else:
                verdict = "inconclusive: better than its blind self, but the intervals overlap"
            ratio = a["success_rate"] / b["success_rate"] if b["success_rate"] > 0 else None
            out.setdefault(arm.name, {})[protocol] = {"success_rate": a["success_rate"], "blind": b["success_rate"],
                                                      "ratio": ratio, "verdict": verdict}  # fmt: skip
    return out


def _markdown(study: Study, results: dict, stage_records: list[dict]) -> str:
    summary, scenes = results["summary"], results["scenes"]
    head = f"| policy | {' | '.join(study.protocols)} |\n| --- |" + " ---: |" * len(study.protocols)
    lines = [
        f"# Study `{study.name}`", "",
        inspect.cleandoc(registry.describe(study.name)).split("\n\n")[0] if study.name in registry.names() else "",
        "",
        f"Success rate (%) averaged over {len(study.tasks)} tasks x {study.episodes} episodes, with the 95% Wilson "
        "interval over the pooled episodes in brackets. Baselines: the scripted expert (privileged state, the "
        "ceiling), zero actions and uniform random actions (the floor); they read no camera.", "", head,
    ]  # fmt: skip
    for policy in results["policies"]:
        cells = [_cell(summary[policy][p]["average"]) if p in summary.get(policy, {}) else "-" for p in study.protocols]
        lines.append(f"| {policy} | {' | '.join(cells)} |")
    lines += ["", "Per task (%):", "", f"| task | policy | {' | '.join(study.protocols)} |",
              "| --- | --- |" + " ---: |" * len(study.protocols)]  # fmt: skip
    for task in study.tasks:
        for policy in results["policies"]:
            cells = [_cell(summary[policy][p]["tasks"][task]) if task in summary.get(policy, {}).get(p, {}).get(
                "tasks", {}) else "-" for p in study.protocols]  # fmt: skip
            lines.append(f"| {task} | {policy} | {' | '.join(cells)} |")
    categories = sorted({c for by_p in summary.values() for s in by_p.values() for c in s["categories"]})
    if len(categories) > 1:
        lines += ["", "Per category (%):", "", f"| category | policy | {' | '.join(study.protocols)} |",
                  "| --- | --- |" + " ---: |" * len(study.protocols)]  # fmt: skip
        for category in categories:
            for policy in results["policies"]:
                cells = [_cell(summary[policy][p]["categories"][category]) if category in summary.get(policy, {}).get(
                    p, {}).get("categories", {}) else "-" for p in study.protocols]  # fmt: skip
                lines.append(f"| {category} | {policy} | {' | '.join(cells)} |")
    if results["vision"]:
        lines += ["", "Vision check (each arm against its blind self: the same checkpoint fed constant zero images "
                  "and depth while the scene runs as usual):", ""]  # fmt: skip
        for arm, by_protocol in results["vision"].items():
            for protocol, v in by_protocol.items():
                ratio = "" if v["ratio"] is None else f", {v['ratio']:.1f}x"
                lines.append(f"- `{arm}`, {protocol} cameras: {100 * v['success_rate']:.1f}% against "
                             f"{100 * v['blind']:.1f}% blind{ratio}: {v['verdict']}.")  # fmt: skip
    lines += ["", "Training:", "", "| arm | config | steps | final loss |", "| --- | --- | ---: | ---: |"]
    for name, t in results["training"].items():
        lines.append(f"| {name} | `{t['config']}` | {t['steps']} | {t['final_loss']:.4f} |")
    checked = scenes["demo_seeds"] is not None
    demos = f"{len(scenes['demo_seeds'])} demos (collection key stream)" if checked else "the demos (not in DIR/data)"
    shared = scenes["shared_reset_keys"] if checked else "not checked"
    lines += ["", f"Scenes: {demos} and {len(scenes['eval_seeds'])} evaluation scenes (evaluation key stream, "
              f"held-out styles `{study.eval_style}` and object instances `{study.eval_instances}`); shared reset "
              f"keys: {shared}.", "", "Wall time per stage:", "", "| stage | wall (s) | runs |",
              "| --- | ---: | ---: |"]  # fmt: skip
    order = ["collect", "stats", *[f"train/{a.name}" for a in study.arms],
             *[f"eval/{p}/{q}" for p, q in _eval_units(study)], "report"]  # fmt: skip
    stage_records = sorted(stage_records, key=lambda r: order.index(r["stage"]) if r["stage"] in order else len(order))
    for rec in stage_records:
        lines.append(f"| {rec['stage']} | {rec['wall_s']:.1f} | {len(rec['runs'])} |")
    total = sum(rec["wall_s"] for rec in stage_records)
    lines += [f"| **total** | **{total:.1f}** | |", ""]
    return "\n".join(lines)


def _device() -> str:
    import jax

    return f"{jax.default_backend()}: {jax.devices()[0].device_kind} x {jax.device_count()}"


# -- driver ---------------------------------------------------------------------------------------------------
def run_study(study: Study, out: str | pathlib.Path, *, budget_s: float | None = None, stop_after: str | None = None,
              progress: bool = True) -> bool:  # fmt: skip
    """Runs (or resumes) every stage not yet done; True once the report is written, False when it stopped at
    `stop_after` (a stage name in STAGES) or at its budget."""
    validate_study(study)
    if stop_after is not None and stop_after not in STAGES:
        raise ValueError(f"stop_after must be one of {list(STAGES)}, got {stop_after!r}")
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec_path = out / "study.json"
    spec = json.loads(json.dumps(dataclasses.asdict(study)))
    if spec_path.exists() and json.loads(spec_path.read_text()) != spec:
        raise ValueError(f"{out} holds a different study ({spec_path}); use another --out or delete it.")
    spec_path.write_text(json.dumps(spec, indent=1))
    stages, budget = Stages(out), Budget(budget_s)
    log.info("study %s in %s on %s", study.name, out, _device())
    try:
        _collect(study, out, stages, budget, progress)
        if stop_after == "collect":
            return False
        _stats(out, stages, budget)
        if stop_after == "stats":
            return False
        for arm in study.arms:
            _train(study, arm, out, stages, budget)
        if stop_after == "train":
            return False
        for policy_name, protocol in _eval_units(study):
            _evaluate(study, policy_name, protocol, out, stages, budget, progress)
        if stop_after == "eval":
            return False
        start = time.monotonic()
        write_report(study, out, stages)
        stages.record("report", time.monotonic() - start, True)
        write_report(study, out, stages)  # again, so its table holds the report stage's own time
    except OutOfBudget as err:
        log.warning("%s; run the same command again to continue", err)
        return False
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("study", help=f"a registered study: {', '.join(registry.names())}")
    parser.add_argument("--out", required=True, help="the study's directory (created; reused to resume)")
    parser.add_argument("--budget-s", type=float, default=None, help="stop cleanly before this many seconds")
    parser.add_argument("--stop-after", choices=STAGES, default=None, help="stop after this stage")
    parser.add_argument("--dry", action="store_true", help="a tiny version of the study (a smoke run)")
    args = parser.parse_args(argv)
    runtime.setup()
    try:
        study = registry.get_study(args.study)
    except ValueError as err:
        raise SystemExit(str(err)) from None
    if args.dry:
        study = dry_version(study)
    complete = run_study(study, args.out, budget_s=args.budget_s, stop_after=args.stop_after)
    if complete:
        print((pathlib.Path(args.out) / "results.md").read_text())
        return 0
    return EX_TEMPFAIL if args.stop_after is None else 0


if __name__ == "__main__":
    sys.exit(main())
