"""`train.py debug` end to end: checkpoints, bitwise resume, failure handling, config CLI."""

import dataclasses
import json
import re
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

import configs
from pointmap_jax.data.loader import Loader
from pointmap_jax.models import openpi_io
from pointmap_jax.training import cli, train_loop
from pointmap_jax.training.checkpoints import read_assets
from pointmap_jax.training.config import DataConfig
from pointmap_jax.training.train_loop import TrainingError, _online_rerender, make_dataset, train


def _debug(tmp_path, **overrides):
    config = configs.get_config("debug")
    defaults = {
        "exp_name": "t",
        "checkpoint": dataclasses.replace(config.checkpoint, base_dir=str(tmp_path)),
        "logging": dataclasses.replace(config.logging, save_camera_views=False),
    }
    return dataclasses.replace(config, **{**defaults, **overrides})


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    base = tmp_path_factory.mktemp("full")
    records = train(
        _debug(base, logging=dataclasses.replace(configs.get_config("debug").logging, save_camera_views=True))
    )
    return base, records


def test_debug_trains_and_writes_checkpoints(uninterrupted):
    base, records = uninterrupted
    run = base / "debug" / "t"
    assert [r["step"] for r in records] == list(range(1, 11))
    assert records[-1]["loss"] < records[0]["loss"]
    assert all(np.isfinite(r["grad_norm"]) and r["samples_per_s"] > 0 for r in records)
    assert sorted(p.name for p in run.iterdir() if p.name.isdigit()) == ["10", "5"]
    assert (run / "camera_views.png").is_file() and (run / "metrics.jsonl").read_text().count("\n") == 10
    assets = read_assets(run / "10")
    assert set(assets["norm_stats"]) == {"state", "actions"} and assets["geometry"]["kind"] == "none"
    # the inference params are in openpi's released layout and load with the openpi reader
    params = openpi_io.flatten(openpi_io.load_openpi_params(run / "10"))
    assert "PaliGemma/llm/layers/attn/q_einsum/w" in params and "time_mlp_in/kernel" in params


def test_export_writes_openpi_layout(uninterrupted, tmp_path):
    from pointmap_jax.tools.export import export

    base, _ = uninterrupted
    out = export(base / "debug" / "t" / "10", tmp_path / "exported")
    stats = json.loads((out / "assets" / "kitchen" / "norm_stats.json").read_text())
    assert set(stats["norm_stats"]["actions"]) == {"mean", "std", "q01", "q99"}
    got = openpi_io.flatten(openpi_io.load_openpi_params(out))
    want = openpi_io.flatten(openpi_io.load_openpi_params(base / "debug" / "t" / "10"))
    assert sorted(got) == sorted(want) and all(np.array_equal(got[k], want[k]) for k in want)


def test_resume_is_bitwise_identical(uninterrupted, tmp_path):
    base, records = uninterrupted
    run = tmp_path / "debug" / "t"
    shutil.copytree(base / "debug" / "t", run)
    shutil.rmtree(run / "10")
    (run / "metrics.jsonl").unlink()
    resumed = train(_debug(tmp_path, resume=True))
    assert [r["step"] for r in resumed] == list(range(6, 11))
    for a, b in zip(resumed, records[5:], strict=True):
        assert a["loss"] == b["loss"] and a["grad_norm"] == b["grad_norm"], (a, b)
    got = openpi_io.flatten(openpi_io.load_openpi_params(run / "10"))
    want = openpi_io.flatten(openpi_io.load_openpi_params(base / "debug" / "t" / "10"))
    assert all(np.array_equal(got[k], want[k]) for k in want)


def test_deadline_stops_early_with_a_checkpoint_that_resumes_bitwise(uninterrupted, tmp_path):
    """A deadline already past stops the run after its first step with a checkpoint of it (the study's budget);
    resuming finishes with exactly the uninterrupted run's weights."""
    base, records = uninterrupted
    stopped = train(_debug(tmp_path), deadline=time.monotonic())
    run = tmp_path / "debug" / "t"
    assert [r["step"] for r in stopped] == [1] and sorted(p.name for p in run.iterdir() if p.name.isdigit()) == ["1"]
    assert stopped[0]["loss"] == records[0]["loss"]
    train(_debug(tmp_path, resume=True))
    got = openpi_io.flatten(openpi_io.load_openpi_params(run / "10"))
    want = openpi_io.flatten(openpi_io.load_openpi_params(base / "debug" / "t" / "10"))
    assert all(np.array_equal(got[k], want[k]) for k in want)


def test_existing_run_needs_resume_or_overwrite(uninterrupted):
    base, _ = uninterrupted
    with pytest.raises(FileExistsError, match="--resume"):
        train(_debug(base))
    with pytest.raises(ValueError, match="mutually exclusive"):
        train(_debug(base, resume=True, overwrite=True))


def test_non_finite_loss_stops_naming_the_step(tmp_path, monkeypatch):
    """The third step's batch carries inf actions, so its loss is the first non-finite one: read every step or
    only every 5 (steps 1-5 in one transfer), the error names step 3. (The fault is in the data the loader
    yields, so the run compiles `debug`'s own step, which the other tests of this module compile: a diverging
    learning rate would be a constant of another program.)"""
    iterate = Loader.iterate

    def corrupted(self, start_step, end_step, **kwargs):
        for step, batch in enumerate(iterate(self, start_step, end_step, **kwargs), start_step):
            yield {**batch, "actions": np.full_like(batch["actions"], np.inf)} if step == 2 else batch

    monkeypatch.setattr(Loader, "iterate", corrupted)
    debug = configs.get_config("debug")
    for interval in (1, 5):
        config = _debug(
            tmp_path / str(interval),
            logging=dataclasses.replace(debug.logging, save_camera_views=False, log_interval=interval),
        )
        with pytest.raises(TrainingError, match=r"Non-finite .* at step \d+") as error:
            train(config)
        assert re.search(r"at step (\d+)", str(error.value)).group(1) == "3", str(error.value)


def test_metrics_are_read_at_log_intervals_and_checkpoints_only(tmp_path, monkeypatch):
    """No per-step host sync: with logs every 4 steps and checkpoints every 5, the 10 steps' metrics reach the
    host in four transfers, after steps 4, 5, 8 and 10, and every step is still checked and logged on time."""
    reads = []
    read = train_loop.read_metrics
    monkeypatch.setattr(train_loop, "read_metrics", lambda infos: reads.append(len(infos)) or read(infos))
    debug = configs.get_config("debug")
    records = train(_debug(tmp_path, logging=dataclasses.replace(debug.logging, save_camera_views=False,
                                                                 log_interval=4)))  # fmt: skip
    assert reads == [4, 1, 3, 2]
    assert [r["step"] for r in records] == [4, 8, 10]


def test_errors_before_compilation(tmp_path):
    with pytest.raises(ValueError, match="not divisible by the 8 devices"):
        train(_debug(tmp_path, batch_size=6))
    kitchen = configs.get_config("pi05_kitchen_pointmap")
    with pytest.raises(FileNotFoundError, match="Dataset not found"):
        train(
            dataclasses.replace(
                kitchen, exp_name="x", data=dataclasses.replace(kitchen.data, path=str(tmp_path / "no"))
            )
        )
    with pytest.raises(FileNotFoundError, match="Normalisation stats"):
        train(
            _debug(
                tmp_path,
                data=dataclasses.replace(configs.get_config("debug").data, norm_stats=str(tmp_path / "n.json")),
            )
        )
    with pytest.raises(ValueError, match="--exp-name"):
        train(dataclasses.replace(_debug(tmp_path), exp_name=None))


def test_cli_overrides_and_errors():
    config = cli.parse(["debug", "--exp-name", "e", "--batch-size", "16", "--model.geometry.kind", "pointmap"])
    assert config.exp_name == "e" and config.batch_size == 16 and config.model.geometry.kind == "pointmap"
    with pytest.raises(SystemExit, match="Did you mean 'debug'"):
        cli.parse(["debgu"])
    with pytest.raises(SystemExit):
        cli.parse(["debug", "--no-such-field", "1"])


def test_every_config_builds_and_documents_itself():
    for name in configs.names():
        config = configs.get_config(name)
        doc = configs.describe(name)
        assert config.name == name and f"train.py {name}" in doc and "Hardware" in doc, name
    pm = configs.get_config("pi05_kitchen_pointmap")
    assert pm.schedule.peak_lr == 1e-4 and pm.schedule.resolved_warmup() == 1000 and pm.batch_size == 64
    assert pm.num_train_steps == 20_000 and pm.model.action_horizon == 50 and pm.model.dtype == "bfloat16"
    assert pm.model.geometry.kind == "pointmap" and pm.model.geometry.frame == "ee"


def test_train_py_runs_as_a_script(tmp_path):
    out = subprocess.run(
        [sys.executable, "train.py", "debug", "--exp-name", "cli", "--num-train-steps", "2",
         "--checkpoint.base-dir", str(tmp_path), "--logging.no-save-camera-views"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert (tmp_path / "debug" / "cli" / "2" / "params").is_dir(), out.stderr[-2000:]
    lines = (tmp_path / "debug" / "cli" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["step"] for x in lines] == [1, 2]
    # stderr is not a terminal here, as in a log file: one plain line per logged step, no progress-bar redraws
    assert "\r" not in out.stderr and "step 1/2 loss" in out.stderr and "step 2/2 loss" in out.stderr, out.stderr
    assert "warp" not in out.stdout + out.stderr


def test_online_rerendering_comes_from_the_data_config(tmp_path):
    debug = configs.get_config("debug")
    config = _debug(tmp_path, data=dataclasses.replace(debug.data, rerender_online=0.25, rerender_jitter="high"))
    dataset, _ = make_dataset(config)
    rerender = _online_rerender(config, dataset)
    assert (rerender.probability, rerender.jitter, rerender.seed) == (0.25, "high", config.seed)
    assert _online_rerender(_debug(tmp_path), dataset) is None
    with pytest.raises(ValueError, match=r"needs data\.kind='rlds'"):
        train(_debug(tmp_path, data=DataConfig(kind="synthetic", rerender_online=0.5)))
    with pytest.raises(ValueError, match=r"probability in \[0, 1\]"):
        train(_debug(tmp_path, data=dataclasses.replace(debug.data, rerender_online=2.0)))
