"""LeRobot's own code against ours, both ways: LeRobot's reader reads our `--depth-format lerobot` export, and
our importer reads a set written by LeRobot's writer with its default depth encoding (12-bit log codes in
lossless HEVC). LeRobot needs PyTorch and its CUDA libraries (several GB), so it lives in its own environment,
not the test one: these tests run when POINTMAP_LEROBOT_PYTHON names a Python that has `lerobot[dataset]`
(e.g. `uv venv /tmp/lerobot && uv pip install --python /tmp/lerobot/bin/python 'lerobot[dataset]'`), and are
skipped otherwise. tests/data/lerobot_side.py is that Python's half."""

import os
import pathlib
import subprocess

import numpy as np
import pytest

from pointmap_jax.data import lerobot_layout as lr
from pointmap_jax.data import schema
from pointmap_jax.data.dataset import DemoDataset
from pointmap_jax.data.export_lerobot import export
from pointmap_jax.data.import_lerobot import import_dataset

LEROBOT_PYTHON = os.environ.get("POINTMAP_LEROBOT_PYTHON")
SIDE = pathlib.Path(__file__).with_name("lerobot_side.py")
DEBUG_DATA = pathlib.Path(__file__).resolve().parents[2] / "data" / "kitchen_debug"
LOW_DIM = ("ee_pos", "ee_quat", "joint_pos", "gripper")

pytestmark = pytest.mark.skipif(not LEROBOT_PYTHON, reason="set POINTMAP_LEROBOT_PYTHON to a Python with lerobot")


def _lerobot(command: str, root: pathlib.Path, arrays: pathlib.Path) -> None:
    proc = subprocess.run([LEROBOT_PYTHON, str(SIDE), command, str(root), str(arrays)], capture_output=True,
                          text=True, env={**os.environ, "HF_HUB_OFFLINE": "1"}, timeout=900)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]


def _ours() -> dict:
    """kitchen_debug's frames in lerobot_side.py's layout."""
    ds = DemoDataset(DEBUG_DATA, horizon=1)
    records = [ds.record(i) for i in range(len(ds))]
    episode_index = np.concatenate([np.full(e["num_steps"], i) for i, e in enumerate(ds.episodes)])
    out = {"state": ds.index["state"], "action": np.stack([r["action"] for r in records]),
           "episode_index": episode_index}  # fmt: skip
    out.update({name: np.stack([r["observation"][name] for r in records]) for name in LOW_DIM})
    for cam in schema.CAMERAS:
        frames = [r["observation"][cam] for r in records]
        out[f"rgb_{cam}"] = np.stack([f["rgb"] for f in frames])
        out[f"depth_{cam}"] = np.stack([schema.depth_to_m(f["depth"]) for f in frames])
        out[f"intrinsics_{cam}"] = lr.intrinsics_vector(np.stack([f["intrinsics"] for f in frames]), cam)
        out[f"cam_to_base_{cam}"] = np.stack([f["cam_to_base"] for f in frames]).reshape(-1, 16)
    return out


def _depth_close(got_m: np.ndarray, want_m: np.ndarray, *, invalid_reads_as: float) -> None:
    """Within half a 12-bit code of LeRobot's default quantiser (+ 0.5 mm of our millimetre rounding); depth
    nearer than its d_min (1 cm: the fingertips in front of the wrist camera) shares code 0 with invalid."""
    q = lr.LEROBOT_DEPTH_DEFAULTS
    valid = want_m >= q["depth_min"]
    tolerance = 0.5 * lr.depth_step_m(want_m[valid], q) + 5e-4 + 1e-6
    assert (np.abs(got_m[valid] - want_m[valid]) <= tolerance).all()
    np.testing.assert_allclose(got_m[~valid], invalid_reads_as, atol=1e-6)


def test_lerobot_reads_our_export(tmp_path):
    root = export(DEBUG_DATA, tmp_path / "export", depth_format="lerobot")
    _lerobot("read", root, tmp_path / "read.npz")
    theirs, ours = dict(np.load(tmp_path / "read.npz")), _ours()
    for key in ("state", "action", "episode_index", *LOW_DIM):
        np.testing.assert_array_equal(theirs[key].reshape(ours[key].shape), ours[key], err_msg=key)
    for cam in schema.CAMERAS:
        np.testing.assert_array_equal(theirs[f"intrinsics_{cam}"], ours[f"intrinsics_{cam}"])
        np.testing.assert_array_equal(theirs[f"cam_to_base_{cam}"], ours[f"cam_to_base_{cam}"])
        rgb_err = np.abs(theirs[f"rgb_{cam}"].astype(int) - ours[f"rgb_{cam}"])
        assert rgb_err.max() <= 3, (cam, rgb_err.max())  # H.264 crf 0 in 4:4:4, converted to RGB
        invalid = lr.LEROBOT_DEPTH_DEFAULTS["depth_min"]  # LeRobot's reader: code 0 is d_min
        _depth_close(theirs[f"depth_{cam}"], ours[f"depth_{cam}"], invalid_reads_as=invalid)


def test_we_import_a_set_lerobot_wrote(tmp_path):
    """Our importer reads what LeRobot's own reader reads from a set LeRobot's own writer made."""
    ours = _ours()
    np.savez(tmp_path / "ours.npz", task="close the drawer", **ours)
    _lerobot("write", tmp_path / "written", tmp_path / "ours.npz")
    _lerobot("read", tmp_path / "written", tmp_path / "read.npz")
    theirs = dict(np.load(tmp_path / "read.npz"))
    with pytest.raises(lr.LeRobotFormatError, match=r"12-bit quantised depth.*--allow-lossy-depth"):
        import_dataset(tmp_path / "written", tmp_path / "refused")
    back = DemoDataset(import_dataset(tmp_path / "written", tmp_path / "imported", allow_lossy_depth=True), horizon=1)
    assert len(back) == len(ours["action"])
    records = [back.record(i) for i in range(len(back))]
    np.testing.assert_array_equal(np.stack([r["action"] for r in records]), ours["action"])
    for name in LOW_DIM:
        np.testing.assert_array_equal(np.stack([r["observation"][name] for r in records]), ours[name])
    d_min = lr.LEROBOT_DEPTH_DEFAULTS["depth_min"]
    for cam in schema.CAMERAS:
        frames = [r["observation"][cam] for r in records]
        intrinsics = lr.intrinsics_vector(np.stack([f["intrinsics"] for f in frames]), cam)
        np.testing.assert_array_equal(intrinsics, ours[f"intrinsics_{cam}"])
        np.testing.assert_array_equal(np.stack([f["cam_to_base"] for f in frames]).reshape(-1, 16),
                                      ours[f"cam_to_base_{cam}"])  # fmt: skip
        depth = np.stack([schema.depth_to_m(f["depth"]) for f in frames])
        theirs_m = theirs[f"depth_{cam}"]
        at_d_min = np.isclose(theirs_m, d_min, atol=1e-6)  # LeRobot's reading of code 0: ours is invalid there
        assert (depth[at_d_min] == 0).all()
        np.testing.assert_allclose(depth[~at_d_min], theirs_m[~at_d_min], atol=5e-4 + 1e-6)  # our mm rounding
        assert np.median(np.abs(depth - ours[f"depth_{cam}"])[ours[f"depth_{cam}"] > d_min]) < 1e-3
        np.testing.assert_array_equal(np.stack([f["rgb"] for f in frames]), theirs[f"rgb_{cam}"])
