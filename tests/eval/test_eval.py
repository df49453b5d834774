"""`python eval.py` end to end on CPU: success accounting against policies whose outcome is known (the scripted
expert succeeds, the zero-action policy fails), and a tiny trained checkpoint from `train.py debug_pointmap`
evaluated through the serving transforms."""

import json

import imageio_ffmpeg
import jax.numpy as jnp
import numpy as np
import pytest

from pointmap_jax.eval import cli, rollout
from pointmap_jax.sim import seeds
from pointmap_jax.sim.kitchen import MAX_CONTACT_POINTS
from tests import wandb_offline

# The tiny study (tests/tools/test_study.py) evaluates the same tasks, size, batch and chunk length: in one
# worker the evaluation programs compile once. One episode per task (a batch of 2) keeps the rollouts short.
XDIST_GROUP = "kitchen_small"
TASKS = "CloseDrawer,TurnOnMicrowave"
COMMON = ["--tasks", TASKS, "--episodes", "1", "--image-size", "32", "--max-steps", "50", "--execute-steps", "25"]


def _run(tmp_path, *args):
    out = tmp_path / "out"
    summary = cli.main([*args, *COMMON, "--out", str(out)])
    results = json.loads((out / "results.json").read_text())
    return summary, results, (out / "results.md").read_text()


def test_expert_succeeds_and_zero_action_fails(tmp_path):
    summary, results, table = _run(tmp_path / "expert", "--policy", "expert", "--videos", "1", "--wandb",
                                   "--wandb-mode", "offline")  # fmt: skip
    assert summary["tasks"]["CloseDrawer"]["success_rate"] == 1.0
    assert summary["tasks"]["TurnOnMicrowave"]["success_rate"] == 1.0
    assert len(results["episodes"]) == 2 and all(ep["success"] for ep in results["episodes"])
    for ep in results["episodes"]:
        assert 0 < ep["steps"] <= 50 and ep["cameras"] == "fixed" and ep["seed"][0] == "eval"
        assert set(ep["camera_poses"]) == {"agentview_left", "agentview_right"}
        # the fixtures kitchen keeps MAX_CONTACT_POINTS[False] contacts per condim group; the experts never fill one
        assert 0 < ep["contact_headroom"] <= MAX_CONTACT_POINTS[False]
    assert "| Drawers / CloseDrawer | 1 | 100.0 |" in table
    _check_video(results["episodes"])
    _check_wandb(tmp_path / "expert" / "out")
    summary, results, _ = _run(tmp_path / "zero", "--policy", "zero")
    assert summary["average"] == 0.0 and all(ep["steps"] == 50 for ep in results["episodes"])


def _check_wandb(out):
    """--wandb (offline): one eval run with the success table, a video per task and the average in its summary."""
    (path,) = wandb_offline.run_files(out)
    rows = wandb_offline.history(path)
    (table,) = [row["success"] for row in rows if "success" in row]
    assert table["_type"] == "table-file" and table["nrows"] == 2 and table["ncols"] == 4
    videos = {key.removeprefix("videos/"): row[key] for row in rows for key in row if key.startswith("videos/")}
    assert sorted(videos) == sorted(TASKS.split(",")) and all(v["_type"] == "video-file" for v in videos.values())
    assert wandb_offline.summary(path)["average_success"] == 1.0
    assert wandb_offline.config(path)["policy"] == "expert"


def _check_video(episodes):
    """One mp4 per task (episode 0): a frame per step plus the first, cameras side by side over their pointmaps,
    the first frame's RGB row showing what the env observed at reset (up to H.264 loss)."""
    videos = [ep for ep in episodes if "video" in ep]
    assert sorted(ep["task"] for ep in videos) == sorted(TASKS.split(",")) and all(ep["seed"][3] == 0 for ep in videos)
    tasks = TASKS.split(",")
    env = rollout._env(tuple(tasks), 32, "unseen", "B")
    # The evaluation's own batch (every task's episode, in its order) through its own compiled reset and
    # observe (cached per env and shape): a batch of one would compile both again, for longer than the rollout.
    keys = jnp.concatenate([seeds.episode_keys("eval", 0, task, range(1)) for task in tasks])
    task_ids = jnp.asarray([env.tasks.index(task) for task in tasks], jnp.int32)
    obs = rollout._batched_observe(env)(rollout.batched_reset(env)(keys, task_ids, jnp.zeros(2)))
    for ep in videos:
        reader = imageio_ffmpeg.read_frames(ep["video"])
        meta = next(reader)
        frames = [np.frombuffer(f, np.uint8).reshape(64, 96, 3) for f in reader]
        assert meta["size"] == (96, 64) and len(frames) == ep["steps"] + 1
        i = tasks.index(ep["task"])  # the task's episode 0
        top = np.concatenate([np.asarray(obs["images"][c][i]) for c in env.cameras], axis=1)
        assert np.abs(frames[0][:32].astype(float) - top).mean() < 12
        assert frames[0][32:].max() > 0  # the pointmap row is drawn


def test_trained_checkpoint_is_evaluated(tmp_path, debug_checkpoint):
    summary, results, _ = _run(tmp_path, "debug_pointmap", "--checkpoint", str(debug_checkpoint))
    assert summary["num_tasks"] == 2 and len(results["episodes"]) == 2
    assert all(0 < ep["steps"] <= 50 for ep in results["episodes"])


def test_smolvla_pointmap_checkpoint_trains_and_is_evaluated(tmp_path):
    """`train.py debug_smolvla_pointmap` trains on the committed demos; eval.py (through the serving Policy, which
    rebuilds SmolVLA from the checkpoint's assets) runs its checkpoint. (`debug_smolvla`, RGB only, trains in
    tests/models/test_smolvla.py, on the other worker.)"""
    from tests.data.imported import train_two_steps

    config = train_two_steps(None, tmp_path, "t", name="debug_smolvla_pointmap", image_size=32)
    summary, results, _ = _run(tmp_path, "debug_smolvla_pointmap", "--checkpoint", str(config.run_dir / "2"))
    assert summary["num_tasks"] == 2 and len(results["episodes"]) == 2
    assert all(0 < ep["steps"] <= 50 for ep in results["episodes"])


def test_arguments_are_checked():
    with pytest.raises(SystemExit):
        cli.parse_args(["--tasks", "all"])  # neither a checkpoint nor a policy
    with pytest.raises(ValueError, match="Unknown tasks"):
        cli.main(["--policy", "zero", "--tasks", "OpenDraw"])
