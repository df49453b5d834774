"""docs/performance.md is what `python -m benchmarks.report` makes of benchmarks/results/, and every record there
is the newest of its kind (superseded ones live in the archive the report ignores)."""

import json
import pathlib

from benchmarks import report

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_performance_page_matches_the_records():
    best, older = report.newest(report.load(report.RESULTS))
    assert not older, (
        f"superseded records in benchmarks/results: {[r['_path'].name for r in older]}; "
        "run `python -m benchmarks.report --archive`"
    )
    assert (ROOT / "docs" / "performance.md").read_text() == report.render(best), (
        "docs/performance.md is stale: run `python -m benchmarks.report`"
    )


def test_a_newer_record_supersedes_its_variant_only(tmp_path):
    """Two fixed-kitchen expert tables and one varied: the older fixed one is superseded, the varied one is not."""

    def record(utc: str, layouts: str) -> dict:
        run = {"cameras": "fixed", "tasks": 5, "episodes_per_task": 16, "summary": {"tasks": dict.fromkeys("abcde")}}
        return {"benchmark": "eval_bench", "utc": utc, "hardware": {"platform": "cpu"}, "layouts": layouts,
                "spawn_deviation_m": [0.15, 0.05] if layouts == "seen" else [0.0, 0.0], "runs": [run]}  # fmt: skip

    for name, utc, layouts in [("a", "20261201T000000Z", "fixed"), ("b", "20261202T000000Z", "fixed"),
                               ("c", "20261130T000000Z", "seen")]:  # fmt: skip
        (tmp_path / f"{name}.json").write_text(json.dumps(record(utc, layouts)))
    best, older = report.newest(report.load(tmp_path))
    assert [r["_path"].name for r in older] == ["a.json"]
    assert sorted(r["_path"].name for r in best.values()) == ["b.json", "c.json"]
