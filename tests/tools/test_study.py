"""`python -m pointmap_jax.tools.study`: a tiny study end to end on the CPU, stopped after training and resumed,
gives the same results.json as an uninterrupted run; the report renders; bad study specs are explained."""

import dataclasses
import json
import shutil

import numpy as np
import pytest
from PIL import Image

from configs import studies
from configs.studies import Arm, Study
from pointmap_jax.eval import tables
from pointmap_jax.tools import study as runner
from pointmap_jax.training.config import CollectRecipe

_TRAIN = (("num_train_steps", 4), ("schedule.decay_steps", 4), ("batch_size", 8), ("checkpoint.save_interval", 2),
          ("logging.log_interval", 1))  # fmt: skip
# Collection and evaluation exactly as tests/sim/test_collect.py and tests/eval/test_eval.py run them (tasks, image
# size, batch, chunk length; the horizon cap is not compiled in), in their xdist group: their compiled kitchen
# programs are reused, and this test compiles little besides the micro model.
XDIST_GROUP = "kitchen_small"
TINY = Study(
    name="tiny",
    demos=CollectRecipe(("CloseDrawer", "TurnOnMicrowave"), episodes_per_task=1, camera_jitter="low", image_size=32),
    arms=(Arm("rgb", "micro_kitchen_rgb", _TRAIN),), protocols=("fixed", "unseen"), episodes=1, execute_steps=25,
    baselines=("zero", "expert"), baseline_protocols=("fixed",), collect_batch=2, max_steps=10,
)  # fmt: skip


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "full"
    assert runner.run_study(TINY, out, progress=False)
    return out


def test_study_runs_end_to_end_and_reports(uninterrupted):
    out = uninterrupted
    results = json.loads((out / "results.json").read_text())
    assert results["policies"] == ["rgb", "rgb_blind", "zero", "expert"]
    assert results["tasks"] == ["CloseDrawer", "TurnOnMicrowave"]
    # every (policy, protocol) unit: 1 episode per task; the baselines and the blind control only where the study
    # runs them
    units = {(e["policy"], e["protocol"]) for e in results["episodes"]}
    assert units == {
        ("rgb", "fixed"),
        ("rgb", "unseen"),
        ("rgb_blind", "fixed"),
        ("zero", "fixed"),
        ("expert", "fixed"),
    }
    assert len(results["episodes"]) == 10 and all(0 < e["steps"] <= 10 for e in results["episodes"])
    assert {e["ablate"] for e in results["episodes"] if e["policy"] == "rgb_blind"} == {"images"}
    assert {e["ablate"] for e in results["episodes"] if e["policy"] == "rgb"} == {"none"}
    # the vision check compares the arm with its blind self, in words
    vision = results["vision"]["rgb"]["fixed"]
    rgb, blind = (results["summary"][p]["fixed"]["average"]["success_rate"] for p in ("rgb", "rgb_blind"))
    assert (vision["success_rate"], vision["blind"]) == (rgb, blind) and vision["verdict"]
    zero, expert = results["summary"]["zero"]["fixed"]["average"], results["summary"]["expert"]["fixed"]["average"]
    assert zero["success_rate"] == 0.0 and zero["ci95"] == pytest.approx(list(tables.wilson_interval(0, 2)))
    assert expert["episodes"] == 2 and set(results["summary"]["expert"]["fixed"]["tasks"]) == set(TINY.tasks)
    # evaluation scenes come from their own key stream: none is a demo's
    scenes = results["scenes"]
    assert len(scenes["demo_seeds"]) == 2 and {tuple(s[:1]) for s in scenes["demo_seeds"]} == {("collect",)}
    assert len(scenes["eval_seeds"]) == 2 and {tuple(s[:1]) for s in scenes["eval_seeds"]} == {("eval",)}
    assert scenes["shared_reset_keys"] == 0
    assert results["training"]["rgb"]["steps"] == 4
    table = (out / "results.md").read_text()
    assert "| zero | 0.0 [0, 66] | - |" in table and "| train/rgb |" in table and "| **total** |" in table
    assert "Vision check" in table and "`rgb`, fixed cameras" in table
    for name in ("results.png", "training.png", "results_shift.png"):
        image = np.asarray(Image.open(out / name).convert("L"))
        assert image.shape[0] > 300 and image.min() < 50  # drawn, not blank
    kept = sum(p.stat().st_size for p in out.rglob("*") if p.is_file() and not {"data", "checkpoints"} & set(p.parts))
    assert kept < 16 * 2**20


def test_report_from_results_copied_without_the_demos(uninterrupted, tmp_path):
    """A study's small outputs copied off the machine that ran it (no DIR/data): the report is written again, with
    the same tables, and says the demo side of the scene check was not checked."""
    copy = tmp_path / "copied"
    shutil.copytree(uninterrupted, copy, ignore=shutil.ignore_patterns("data", "checkpoints"))
    results = runner.write_report(TINY, copy)
    want = json.loads((uninterrupted / "results.json").read_text())
    assert results["summary"] == want["summary"] and results["vision"] == want["vision"]
    assert results["scenes"]["demo_seeds"] is None and results["scenes"]["shared_reset_keys"] is None
    assert results["scenes"]["eval_seeds"] == want["scenes"]["eval_seeds"]
    assert "shared reset keys: not checked." in (copy / "results.md").read_text()


def test_stopped_after_training_and_resumed_gives_the_same_results(uninterrupted, tmp_path):
    out = tmp_path / "resumed"
    assert not runner.run_study(TINY, out, stop_after="train", progress=False)
    assert not (out / "results.json").exists() and (out / "stages" / "train__rgb.json").exists()
    collect_record = json.loads((out / "stages" / "collect.json").read_text())
    assert runner.run_study(TINY, out, progress=False)  # a new call: skips collect, stats and train
    assert json.loads((out / "stages" / "collect.json").read_text()) == collect_record
    got, want = (json.loads((d / "results.json").read_text()) for d in (out, uninterrupted))
    assert got == want


def test_wilson_interval_matches_the_quadratic_it_solves():
    """The interval's ends are the roots p of (k/n - p)^2 = z^2 p (1 - p) / n."""
    z = 1.959963984540054
    for k, n in [(0, 10), (5, 10), (10, 10), (37, 50), (1, 3)]:
        a, b, c = 1 + z * z / n, -(2 * k / n + z * z / n), (k / n) ** 2
        roots = np.sort(np.roots([a, b, c]).real)
        np.testing.assert_allclose(tables.wilson_interval(k, n), roots, atol=1e-9)


def test_bad_specs_are_explained(tmp_path):
    with pytest.raises(ValueError, match=r"Unknown study 'cpu_drawer'.*Did you mean 'cpu_drawers'"):
        studies.get_study("cpu_drawer")
    with pytest.raises(SystemExit, match=r"Known studies: .*cpu_drawers"):
        runner.main(["no_such_study", "--out", str(tmp_path)])
    with pytest.raises(ValueError, match=r"arm 'x'.*Unknown config 'micro_kitchen_rbg'.*micro_kitchen_rgb"):
        runner.validate_study(dataclasses.replace(TINY, arms=(Arm("x", "micro_kitchen_rbg"),)))
    with pytest.raises(ValueError, match=r"has no field 'num_steps'.*num_train_steps"):
        runner.validate_study(dataclasses.replace(TINY, arms=(Arm("x", "micro_kitchen_rgb", (("num_steps", 1),)),)))
    with pytest.raises(ValueError, match=r"protocols \['moving'\] are not among"):
        runner.validate_study(dataclasses.replace(TINY, protocols=("fixed", "moving")))
    with pytest.raises(ValueError, match="unknown tasks"):
        runner.validate_study(dataclasses.replace(TINY, demos=dataclasses.replace(TINY.demos, tasks=("OpenDraw",))))
    with pytest.raises(ValueError, match="must be unique"):
        runner.validate_study(dataclasses.replace(TINY, arms=(Arm("zero", "micro_kitchen_rgb"),)))
    runner.run_study(TINY, tmp_path / "a", stop_after="collect", progress=False)
    with pytest.raises(ValueError, match="holds a different study"):
        runner.run_study(dataclasses.replace(TINY, episodes=3), tmp_path / "a", progress=False)


def test_every_registered_study_is_valid_and_documented():
    for name in studies.names():
        study = studies.get_study(name)
        runner.validate_study(study)
        doc = studies.describe(name)
        assert f"tools.study {name}" in doc and "Hardware" in doc, name
