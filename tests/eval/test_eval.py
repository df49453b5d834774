"""`python eval.py` end to end on CPU: success accounting against policies whose outcome is known (the scripted
expert succeeds, the zero-action policy fails), and a tiny trained checkpoint from `train.py debug_pointmap`
evaluated through the serving transforms."""

import json

import pytest

from pointmap_jax.eval import cli

TASKS = "CloseDrawer,TurnOnMicrowave"
COMMON = ["--tasks", TASKS, "--episodes", "2", "--image-size", "32", "--max-steps", "50", "--execute-steps", "25"]


def _run(tmp_path, *args):
    out = tmp_path / "out"
    summary = cli.main([*args, *COMMON, "--out", str(out)])
    results = json.loads((out / "results.json").read_text())
    return summary, results, (out / "results.md").read_text()


def test_expert_succeeds_and_zero_action_fails(tmp_path):
    summary, results, table = _run(tmp_path / "expert", "--policy", "expert")
    assert summary["tasks"]["CloseDrawer"]["success_rate"] == 1.0
    assert summary["tasks"]["TurnOnMicrowave"]["success_rate"] == 1.0
    assert len(results["episodes"]) == 4 and all(ep["success"] for ep in results["episodes"])
    for ep in results["episodes"]:
        assert 0 < ep["steps"] <= 50 and ep["cameras"] == "fixed" and len(ep["seed"]) == 3
        assert set(ep["camera_poses"]) == {"agentview_left", "agentview_right"}
    assert "| Drawers / CloseDrawer | 2 | 100.0 |" in table
    summary, results, _ = _run(tmp_path / "zero", "--policy", "zero")
    assert summary["average"] == 0.0 and all(ep["steps"] == 50 for ep in results["episodes"])


def test_trained_checkpoint_is_evaluated(tmp_path, debug_checkpoint):
    summary, results, _ = _run(tmp_path, "debug_pointmap", "--checkpoint", str(debug_checkpoint))
    assert summary["num_tasks"] == 2 and len(results["episodes"]) == 4
    assert all(0 < ep["steps"] <= 50 for ep in results["episodes"])


def test_arguments_are_checked():
    with pytest.raises(SystemExit):
        cli.parse_args(["--tasks", "all"])  # neither a checkpoint nor a policy
    with pytest.raises(ValueError, match="Unknown tasks"):
        cli.main(["--policy", "zero", "--tasks", "OpenDraw"])
