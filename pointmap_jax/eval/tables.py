"""Success accounting in the paper's layout: per task, per category, and the 24-task average.

Categories and task names are the paper's (§6, RoboCasa's 24 atomic tasks). The category score is the mean of
its tasks' success rates and the overall score the mean over tasks (each task weighs the same, as in the
paper's tables), not the pooled episode mean.
"""

import json
import math
import pathlib
from collections.abc import Iterable, Mapping

CATEGORIES: dict[str, tuple[str, ...]] = {
    "Doors": ("CloseDoubleDoor", "CloseSingleDoor", "OpenDoubleDoor", "OpenSingleDoor"),
    "Drawers": ("CloseDrawer", "OpenDrawer"),
    "Coffee": ("CoffeePressButton", "CoffeeServeMug", "CoffeeSetupMug"),
    "Pick-and-place": (
        "PnPCounterToCabinet", "PnPCabinetToCounter", "PnPCounterToSink", "PnPSinkToCounter",
        "PnPCounterToMicrowave", "PnPMicrowaveToCounter", "PnPCounterToStove", "PnPStoveToCounter",
    ),
    "Turn objects": (
        "TurnOffMicrowave", "TurnOffSinkFaucet", "TurnOffStove", "TurnOnMicrowave", "TurnOnSinkFaucet",
        "TurnOnStove", "TurnSinkSpout",
    ),
}  # fmt: skip
TASK_CATEGORY = {task: category for category, tasks in CATEGORIES.items() for task in tasks}
ALL_TASKS = tuple(TASK_CATEGORY)


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval (95% by default) of a success probability from `successes` of `trials`
    Bernoulli episodes; unlike the normal approximation it stays inside [0, 1] and is not empty at 0% or 100%."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def resolve_tasks(spec: str) -> tuple[str, ...]:
    """'all', a category name ('Doors', 'pick-and-place', ...) or comma-separated task names -> task names."""
    if spec == "all":
        return ALL_TASKS
    by_lower = {c.lower(): c for c in CATEGORIES}
    if spec.lower() in by_lower:
        return CATEGORIES[by_lower[spec.lower()]]
    tasks = tuple(t.strip() for t in spec.split(",") if t.strip())
    unknown = [t for t in tasks if t not in TASK_CATEGORY]
    if unknown or not tasks:
        raise ValueError(f"Unknown tasks {unknown}; use 'all', a category ({list(CATEGORIES)}) or task names.")
    return tasks


def summarize(episodes: Iterable[Mapping]) -> dict:
    """episodes: dicts with at least `task` and `success` -> {"tasks": {task: {success_rate, episodes}},
    "categories": {category: success_rate over its evaluated tasks}, "average": mean over evaluated tasks}."""
    per_task: dict[str, list[bool]] = {}
    for ep in episodes:
        if ep["task"] not in TASK_CATEGORY:
            raise ValueError(f"episode of unknown task {ep['task']!r}")
        per_task.setdefault(ep["task"], []).append(bool(ep["success"]))
    tasks = {t: {"success_rate": sum(v) / len(v), "episodes": len(v)} for t, v in per_task.items()}
    categories = {}
    for category, names in CATEGORIES.items():
        rates = [tasks[t]["success_rate"] for t in names if t in tasks]
        if rates:
            categories[category] = sum(rates) / len(rates)
    average = sum(t["success_rate"] for t in tasks.values()) / len(tasks) if tasks else float("nan")
    return {"tasks": tasks, "categories": categories, "average": average, "num_tasks": len(tasks)}


def markdown_table(summary: dict, title: str = "Success rate (%)") -> str:
    """Per task grouped by category, then per category, then the average, as in the paper."""
    lines = [f"| {title} | episodes | success |", "| --- | ---: | ---: |"]
    for category, names in CATEGORIES.items():
        for task in names:
            if task in summary["tasks"]:
                t = summary["tasks"][task]
                lines.append(f"| {category} / {task} | {t['episodes']} | {100 * t['success_rate']:.1f} |")
    for category, rate in summary["categories"].items():
        lines.append(f"| **{category}** | | **{100 * rate:.1f}** |")
    n = summary["num_tasks"]
    lines.append(f"| **Average ({n} task{'s' if n != 1 else ''})** | | **{100 * summary['average']:.1f}** |")
    return "\n".join(lines)


def write_results(episodes: list[dict], out_dir: str | pathlib.Path) -> dict:
    """Writes `results.json` ({"episodes": [...], "summary": {...}}) and `results.md`; returns the summary."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(episodes)
    (out / "results.json").write_text(json.dumps({"episodes": episodes, "summary": summary}, indent=2))
    (out / "results.md").write_text(markdown_table(summary) + "\n")
    return summary
