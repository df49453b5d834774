"""Shared by the importer tests: train.py's debug config for two steps on an imported dataset."""

import dataclasses
import pathlib

import numpy as np

import configs
from pointmap_jax.training.train_loop import train


def train_two_steps(dataset_root: pathlib.Path, tmp_path: pathlib.Path, exp_name: str) -> None:
    """Trains `debug` on the dataset at `dataset_root` (the folder holding kitchen_demos/) and checks that both
    steps ran with a finite loss."""
    config = configs.get_config("debug")
    config = dataclasses.replace(
        config, exp_name=exp_name, num_train_steps=2,
        data=dataclasses.replace(config.data, path=str(dataset_root), collect=None),
        checkpoint=dataclasses.replace(config.checkpoint, base_dir=str(tmp_path / "ckpt")),
        logging=dataclasses.replace(config.logging, save_camera_views=False),
    )  # fmt: skip
    records = train(config)
    assert [r["step"] for r in records] == [1, 2] and all(np.isfinite(r["loss"]) for r in records)
