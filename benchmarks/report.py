"""docs/performance.md from the benchmark records: the newest record of every (benchmark, device, variant), its
headline figures beside the project's goals, the command and the commit that produced it.

    python -m benchmarks.report [--results benchmarks/results] [--out docs/performance.md] [--archive]

A variant separates records that measure different things under one benchmark (model_bench's backbone,
eval_bench's camera protocol and kitchen variation, sim_bench's kitchen family). Older records of the same key
are superseded: `--archive` moves them to `RESULTS/archive/`, which the report never reads. The page is
generated: edit this script, not the page.
"""

import argparse
import datetime
import json
import pathlib
from collections.abc import Callable

RESULTS = pathlib.Path(__file__).resolve().parent / "results"
OUT = pathlib.Path(__file__).resolve().parent.parent / "docs" / "performance.md"


def _device(record: dict) -> str:
    hw = record["hardware"]
    return "2-core CPU" if hw["platform"] == "cpu" else f"{hw['device_kind']} x{hw['device_count']}"


def _variant(record: dict) -> str:
    name = record["benchmark"]
    if name == "model_bench":
        kinds = "/".join(record["kinds"])
        return (f"{record['config']}, attention {record.get('attention', 'einsum')}, geometry {kinds}, latency batch "
                f"{record.get('latency_batch', 1)}")  # fmt: skip
    if name == "eval_bench":
        run = record["runs"][0]
        spawn = record.get("spawn_deviation_m") or [0.0, 0.0]
        layouts = record.get("layouts", "fixed")
        kitchens = "fixed kitchen" if layouts == "fixed" and not any(spawn) else f"layouts {layouts}, spawn {spawn}"
        # a subset of the tasks is its own variant: a later record of other tasks does not supersede it
        tasks = run["summary"]["tasks"]
        named = f" ({', '.join(tasks)})" if len(tasks) <= 4 else ""
        return f"cameras {run['cameras']}, {kitchens}, {run['tasks']} tasks{named} x {run['episodes_per_task']}"
    if name in ("sim_bench", "sim_profile"):
        renderers = record.get("renderers", ["jax"])
        side_by_side = f", renderers {' vs '.join(renderers)}" if renderers != ["jax"] else ""
        return f"family {record.get('family', 'kitchen')}{side_by_side}"
    if name == "train_bench":
        return record["config"]
    if name == "train_loop_bench":  # a ratio against a baseline: each baseline is its own comparison
        interval = record.get("log_interval", 1)
        return f"{record['config']} against {record.get('baseline_commit')}, log interval {interval}"
    return ""


def _pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def _sim(r: dict) -> list[str]:
    out = []
    for row in r["rows"]:
        line = (f"batch {row['batch']}: {row['env_steps_per_s']:,.0f} physics env-steps/s, "
                f"{row['env_steps_per_s_with_rendering']:,.0f} with rendering ({row['cameras']} x "
                f"{row['image_size']} px RGB-D)")  # fmt: skip
        if "cull_speedup" in row:
            line += f", culling {row['cull_speedup']:.2f}x"
        renderers = row.get("renderers", {})
        if len(renderers) > 1:
            parts = []
            for name, rr in renderers.items():
                part = (f"{name} {rr['camera_frames_per_s']:,.0f} frames/s, "
                        f"{rr['env_steps_per_s_with_rendering']:,.0f} env-steps/s with rendering, "
                        f"first call {rr['first_call_s']:.0f} s")  # fmt: skip
                agree = next((v for k, v in rr.items() if k.startswith("agreement_with_")), None)
                if agree:
                    part += (f", geom ids {_pct(agree['geom_id_agreement'])} the same, depth error median "
                             f"{agree['depth_error_median_m'] * 1e3:.2g} mm")  # fmt: skip
                parts.append(part)
            line += "; " + "; ".join(parts)
        out.append(line)
    return out


def _model(r: dict) -> list[str]:
    out = []
    for kind, row in r["kinds"].items():
        lat = row.get("latency", {})
        line = f"{kind}: sample_actions batch {lat.get('batch')} {1e3 * lat['median_s']:.1f} ms" if lat else kind
        train = row.get("train_step")
        if train and "median_s" in train:
            mfu = f", MFU {_pct(train['mfu'])}" if train.get("mfu") is not None else ""
            line += f"; train step batch {train['batch']} {1e3 * train['median_s']:.0f} ms{mfu}"
        elif train:
            line += f"; train step batch {train['batch']}: {train.get('error', 'failed')[:80]}"
        out.append(line)
    return out


def _eval(r: dict) -> list[str]:
    run = r["runs"][0]
    tasks = run["summary"]["tasks"]
    low = sorted(tasks, key=lambda t: tasks[t]["success_rate"])[:3]
    worst = ", ".join(f"{t} {_pct(tasks[t]['success_rate'])}" for t in low)
    return [f"average {_pct(run['summary']['average'])} over {len(tasks)} tasks; lowest: {worst}; wall "
            f"{run['wall_s'][0]:.0f} s (compile included)"]  # fmt: skip


HEADLINES: dict[str, Callable[[dict], list[str]]] = {
    "sim_bench": _sim,
    "model_bench": _model,
    "eval_bench": _eval,
    "train_bench": lambda r: [
        f"batch {r['batch']}: {r['median_step_s']:.3f} s/step, {r['samples_per_s']:.1f} "
        f"samples/s, MFU {_pct(r['mfu'])}, peak memory {r['peak_memory_bytes'] / 2**30:.1f} GiB"
        + (f"; out of memory at {r['out_of_memory_batches']}" if r["out_of_memory_batches"] else "")
    ],
    "robosuite_bench": lambda r: [
        f"kitchen / robosuite rendered env-steps/s: {r['ratio_rendered']:.2f}x (median of "
        f"{len(r['ratio_rendered_per_round'])} rounds)"
    ],
    "serving_bench": lambda r: [
        f"end to end {r['e2e_median_ms']:.1f} ms, model {r['model_median_ms']:.1f} ms ({r['model']})"
    ],
    "loader_bench": lambda r: [
        f"re-render {x['rerender_online']}: {x['samples_per_s']:.1f} samples/s" for x in r["results"]
    ],
    "pointmap_bench": lambda r: [
        f"batch {x['batch']} x {x['cameras']} cameras {x['height']}x{x['width']}: "
        f"{x['fraction_of_copy_bandwidth']:.2f} of copy bandwidth"
        for x in r["rows"]
    ],
    "train_loop_bench": lambda r: [
        f"{r['config']}: {r['speedup']:.3f}x the steps/s of {r['baseline_commit']} (median of {len(r['rounds'])} "
        "alternating rounds)"
    ],
    "sim_profile": lambda r: [f"{x['stage']}: {x['us_per_env_step']:.0f} us/env-step" for x in r["rows"][:4]],
}
GOALS = {
    "sim_bench": "H100, batch 2048: >= 20,000 rendered and >= 40,000 physics env-steps/s",
    "model_bench": "pi0.5 + pointmap: <= 20 ms sample_actions at batch 1; >= 45% MFU training at batch 32",
    "train_bench": "the training loop at batch 32 fits one H100 at >= 45% MFU",
    "eval_bench": "the scripted experts >= 80% on every task, fixed and randomized cameras",
    "robosuite_bench": ">= 5x robosuite's rendered env-steps/s on the same CPU",
}


def load(results: pathlib.Path) -> list[dict]:
    records = []
    for path in sorted(results.glob("*.json")):
        record = json.loads(path.read_text())
        record["_path"] = path
        records.append(record)
    return records


def newest(records: list[dict]) -> tuple[dict[tuple, dict], list[dict]]:
    """(the newest record per (benchmark, device, variant), every older one)."""
    best: dict[tuple, dict] = {}
    for r in sorted(records, key=lambda r: r["utc"]):
        best[(r["benchmark"], _device(r), _variant(r))] = r
    kept = {id(r) for r in best.values()}
    return best, [r for r in records if id(r) not in kept]


def render(best: dict[tuple, dict]) -> str:
    lines = ["# Performance", "",
             "Generated by `python -m benchmarks.report` from `benchmarks/results/` (the newest record of each "
             "benchmark, device and variant; superseded records are in `benchmarks/results/archive/`). Absolute "
             "times count on the GPU machine; CPU records compare ratios measured in one run. Every record holds "
             "its command, commit, hardware and package versions.", ""]  # fmt: skip
    for benchmark in sorted({key[0] for key in best}):
        lines += [f"## {benchmark}", ""]
        if benchmark in GOALS:
            lines += [f"Goal: {GOALS[benchmark]}.", ""]
        lines += ["| device | variant | date (UTC) | commit | figures |", "| --- | --- | --- | --- | --- |"]
        for (_, device, variant), r in sorted((k, v) for k, v in best.items() if k[0] == benchmark):
            date = datetime.datetime.strptime(r["utc"], "%Y%m%dT%H%M%SZ").strftime("%Y-%m-%d %H:%M")
            figures = "<br>".join(HEADLINES.get(benchmark, lambda _: ["(no headline)"])(r))
            lines.append(f"| {device} | {variant or '-'} | {date} | {r.get('commit') or 'not recorded'} | {figures} |")
        lines += ["", "Commands:", ""]
        for (_, device, _), r in sorted((k, v) for k, v in best.items() if k[0] == benchmark):
            lines.append(f"- {device}: `{r['command']}` ({r['_path'].name})")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--results", type=pathlib.Path, default=RESULTS)
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    parser.add_argument("--archive", action="store_true", help="move superseded records to RESULTS/archive/")
    args = parser.parse_args(argv)
    best, older = newest(load(args.results))
    if args.archive and older:
        (args.results / "archive").mkdir(exist_ok=True)
        for r in older:
            r["_path"].rename(args.results / "archive" / r["_path"].name)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(render(best))
    print(f"wrote {args.out}: {len(best)} records, {len(older)} superseded{' (archived)' if args.archive else ''}")


if __name__ == "__main__":
    main()
