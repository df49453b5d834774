"""`train.py --wandb` in offline mode: the run holds the config, every logged metric and the camera-view
montage, read back from its transaction log (tests/wandb_offline.py); `--resume` continues the same run id."""

import dataclasses
import pathlib

import numpy as np

import configs
from pointmap_jax.training.tracking import RUN_ID_FILE
from pointmap_jax.training.train_loop import train
from tests import wandb_offline

XDIST_GROUP = "data_import"  # the debug training step on kitchen_debug, compiled once with the import tests
DEBUG_DATA = pathlib.Path(__file__).resolve().parents[2] / "data" / "kitchen_debug"


def _config(tmp_path, steps: int, *, resume: bool = False):
    config = configs.get_config("debug")
    return dataclasses.replace(
        config, exp_name="tracked", num_train_steps=steps, wandb=True, resume=resume,
        data=dataclasses.replace(config.data, path=str(DEBUG_DATA), collect=None),
        checkpoint=dataclasses.replace(config.checkpoint, base_dir=str(tmp_path)),
        logging=dataclasses.replace(config.logging, log_interval=1, wandb_mode="offline"),
    )  # fmt: skip


def test_offline_run_has_the_metrics_and_resume_continues_it(tmp_path):
    config = _config(tmp_path, 2)
    records = train(config)
    (first,) = wandb_offline.run_files(config.run_dir)
    run_id = (config.run_dir / RUN_ID_FILE).read_text().strip()
    assert wandb_offline.run_ids(first) == {run_id}
    rows = wandb_offline.history(first)
    logged = {row["_step"]: row for row in rows if "loss" in row}
    assert sorted(logged) == [1, 2]
    for record in records:
        for key in ("loss", "grad_norm", "learning_rate", "mfu"):
            np.testing.assert_allclose(logged[record["step"]][key], record[key], rtol=1e-6)
    views = [row["camera_views"] for row in rows if "camera_views" in row]
    assert len(views) == 1 and views[0]["_type"] == "image-file" and views[0]["format"] == "png"
    logged_config = wandb_offline.config(first)
    assert logged_config["name"] == "debug" and logged_config["num_train_steps"] == 2
    assert logged_config["model"]["action_horizon"] == config.model.action_horizon

    resumed = train(_config(tmp_path, 3, resume=True))
    files = wandb_offline.run_files(config.run_dir)
    assert len(files) == 2 and wandb_offline.run_ids(files[1]) == {run_id}
    later = {row["_step"]: row for row in wandb_offline.history(files[1]) if "loss" in row}
    assert sorted(later) == [3] and [r["step"] for r in resumed] == [3]
    np.testing.assert_allclose(later[3]["loss"], resumed[0]["loss"], rtol=1e-6)
