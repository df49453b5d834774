"""Shared by the importer and SmolVLA tests: a named config trained for two steps (train.py's loop)."""

import dataclasses
import pathlib

import numpy as np

import configs
from pointmap_jax.training.train_loop import train


def train_two_steps(dataset_root: pathlib.Path | None, tmp_path: pathlib.Path, exp_name: str, *, name: str = "debug",
                    image_size: int | None = None):  # fmt: skip
    """Trains config `name` (default `debug`) for two steps on the dataset at `dataset_root` (the folder holding
    kitchen_demos/; None: the committed demos), checks that both ran with a finite loss and that step 2 was
    saved; returns the config."""
    config = configs.get_config(name)
    data = config.data
    if dataset_root is not None:
        data = dataclasses.replace(data, path=str(dataset_root), collect=None)
    if image_size is not None:
        data = dataclasses.replace(data, image_size=image_size)
    config = dataclasses.replace(
        config, exp_name=exp_name, num_train_steps=2, data=data,
        checkpoint=dataclasses.replace(config.checkpoint, base_dir=str(tmp_path / "ckpt"), save_interval=2),
        logging=dataclasses.replace(config.logging, save_camera_views=False),
    )  # fmt: skip
    records = train(config)
    assert [r["step"] for r in records] == [1, 2] and all(np.isfinite(r["loss"]) for r in records)
    assert (config.run_dir / "2" / "params").is_dir()
    return config
