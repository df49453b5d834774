"""Orbax checkpoints of a run: `<run_dir>/<step>/{params, train_state, assets}`.

- `params`: the inference weights (EMA if enabled) in openpi's released layout ({"params": pure dict}), so
  `models.openpi_io.load_openpi_params` and openpi's `restore_params` read `<step>` or `<step>/params`.
- `train_state`: every array of the TrainState (step, params, optimizer state, EMA), keyed by leaf index;
  restored onto the abstract state's shardings (any mesh).
- `assets`: JSON (`assets/metadata`): normalisation stats (openpi's schema), geometry conventions, the
  resolved config, and the train state's leaf paths (checked on restore).
Saves are asynchronous; orbax writes each step into a temporary directory and renames it when complete, so
a process killed mid-save leaves the previous step as the latest loadable one.
"""

import dataclasses
import json
import pathlib
import shutil

import jax
import orbax.checkpoint as ocp

from pointmap_jax.data.normalize import NormStats
from pointmap_jax.models import openpi_io, policies
from pointmap_jax.training.config import CheckpointConfig, TrainConfig
from pointmap_jax.training.optimizer import path_str
from pointmap_jax.training.train_step import TrainState


def build_assets(config: TrainConfig, stats: dict[str, NormStats], weights: dict | None = None) -> dict:
    """What inference needs besides the weights: stats, conventions, model sequence settings, the config."""
    return {
        "norm_stats": {k: v.to_json() for k, v in stats.items()},
        "norm_stats_quantile": config.model.pi05,
        "geometry": config.model.geometry.assets(),
        "camera_slots": [list(x) for x in config.data.camera_slots],
        "model": {
            "kind": policies.family(config.model).name,
            "action_horizon": config.model.action_horizon,
            "max_token_len": config.model.max_token_len,
            "discrete_state_input": config.model.discrete_state_input,
            "image_keys": list(config.model.image_keys),
            **policies.family(config.model).config_assets(config.model),
        },
        "data": {
            "image_size": config.data.image_size,
            "action_frame": config.data.action_frame,
            "action_frame_camera": config.data.action_frame_camera,
            "cameras_off": config.data.cameras_off,
        },
        # how prompts were tokenized: serving must tokenize (and put the state into the prompt) the same way
        "tokenizer": {"kind": "paligemma"}
        if config.data.tokenizer is not None
        else {"kind": "word_hash", "vocab_size": config.model.vocab_size},
        "config": json.loads(json.dumps(dataclasses.asdict(config), default=str)),
        "weights": weights or {},
    }


def prepare_run_dir(run_dir: pathlib.Path, *, resume: bool, overwrite: bool) -> bool:
    """Creates or validates the run directory; returns True when training should resume from it."""
    if resume and overwrite:
        raise ValueError("--resume and --overwrite are mutually exclusive.")
    run_dir = pathlib.Path(run_dir)
    has_steps = run_dir.is_dir() and any(p.name.isdigit() for p in run_dir.iterdir())
    if run_dir.exists() and overwrite:
        shutil.rmtree(run_dir)
        has_steps = False
    elif has_steps and not resume:
        raise FileExistsError(
            f"Run directory {run_dir} already has checkpoints. Pass --resume to continue it, --overwrite to "
            "start over, or choose another --exp-name."
        )
    elif resume and not has_steps:
        raise FileNotFoundError(f"--resume: no checkpoint in {run_dir} to resume from.")
    run_dir.mkdir(parents=True, exist_ok=True)
    return resume


def _leaf_paths(state: TrainState) -> list[str]:
    return [path_str(k) for k, _ in jax.tree_util.tree_flatten_with_path(state)[0]]


class Checkpointer:
    def __init__(self, run_dir: pathlib.Path, cfg: CheckpointConfig) -> None:
        self.run_dir = pathlib.Path(run_dir).resolve()
        self.manager = ocp.CheckpointManager(
            self.run_dir,
            options=ocp.CheckpointManagerOptions(
                max_to_keep=cfg.max_to_keep,
                keep_period=cfg.keep_period,
                enable_async_checkpointing=cfg.async_save,
                create=True,
            ),
        )

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def save(self, step: int, state: TrainState, assets: dict) -> None:
        inference = state.ema_params if state.ema_params is not None else state.params
        flat = {path_str(k): v for k, v in jax.tree_util.tree_flatten_with_path(inference)[0]}
        params = {"params": openpi_io.unflatten(flat)}
        leaves = jax.tree.leaves(state)
        train_state = {f"{i:05d}": leaf for i, leaf in enumerate(leaves)}
        assets = {**assets, "train_state_paths": _leaf_paths(state)}
        self.manager.save(
            step,
            args=ocp.args.Composite(
                params=ocp.args.PyTreeSave(params),
                train_state=ocp.args.StandardSave(train_state),
                assets=ocp.args.JsonSave(assets),
            ),
        )

    def restore(self, abstract_state: TrainState, step: int | None = None) -> tuple[TrainState, dict]:
        """Restores onto `abstract_state` (ShapeDtypeStructs with shardings) -> (state, assets)."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"No checkpoint in {self.run_dir}.")
        assets = self.manager.restore(step, args=ocp.args.Composite(assets=ocp.args.JsonRestore())).assets
        expected = _leaf_paths(abstract_state)
        if assets.get("train_state_paths") != expected:
            saved = set(assets.get("train_state_paths", []))
            raise ValueError(
                f"Checkpoint {self.run_dir / str(step)} was written by a different model/optimizer config: "
                f"{len(set(expected) - saved)} state leaves missing, {len(saved - set(expected))} unexpected."
            )
        leaves, treedef = jax.tree.flatten(abstract_state)
        target = {f"{i:05d}": leaf for i, leaf in enumerate(leaves)}
        restored = self.manager.restore(step, args=ocp.args.Composite(train_state=ocp.args.StandardRestore(target)))
        values = [restored.train_state[f"{i:05d}"] for i in range(len(leaves))]
        return jax.tree.unflatten(treedef, values), assets

    def wait(self) -> None:
        self.manager.wait_until_finished()

    def close(self) -> None:
        self.manager.wait_until_finished()
        self.manager.close()


def read_assets(step_dir: str | pathlib.Path) -> dict:
    """The assets JSON of a checkpoint step directory (`<step>/assets/metadata`)."""
    path = pathlib.Path(step_dir) / "assets" / "metadata"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: {step_dir} is not a pointmap_jax checkpoint step directory.")
    return json.loads(path.read_text())
