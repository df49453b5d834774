"""Success accounting: per-task rates, task-weighted category and overall means, the paper's task list."""

import json

import pytest

from pointmap_jax.eval import tables


def test_the_24_tasks_in_5_categories():
    assert len(tables.ALL_TASKS) == 24 and len(set(tables.ALL_TASKS)) == 24
    assert [len(v) for v in tables.CATEGORIES.values()] == [4, 2, 3, 8, 7]
    assert tables.resolve_tasks("drawers") == ("CloseDrawer", "OpenDrawer")
    assert tables.resolve_tasks("OpenDrawer, TurnOnStove") == ("OpenDrawer", "TurnOnStove")
    with pytest.raises(ValueError, match="OpenDraw"):
        tables.resolve_tasks("OpenDraw")


def test_summary_weights_tasks_equally(tmp_path):
    episodes = (
        [{"task": "OpenDrawer", "seed": i, "success": i < 3} for i in range(4)]  # 75%
        + [{"task": "CloseDrawer", "seed": i, "success": True} for i in range(2)]  # 100%
        + [{"task": "TurnOnStove", "seed": i, "success": i == 0} for i in range(10)]  # 10%
    )
    summary = tables.write_results(episodes, tmp_path)
    assert summary["tasks"]["OpenDrawer"] == {"success_rate": 0.75, "episodes": 4}
    assert summary["categories"] == {"Drawers": pytest.approx(0.875), "Turn objects": pytest.approx(0.1)}
    assert summary["average"] == pytest.approx((0.75 + 1.0 + 0.1) / 3)  # not the pooled 9/16
    saved = json.loads((tmp_path / "results.json").read_text())
    assert len(saved["episodes"]) == 16 and saved["summary"]["num_tasks"] == 3
    table = (tmp_path / "results.md").read_text()
    assert "| Drawers / OpenDrawer | 4 | 75.0 |" in table and "**Average (3 tasks)** | | **61.7**" in table
