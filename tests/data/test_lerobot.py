"""LeRobot v3.0: our demos -> LeRobot -> ours is bit-exact in depth and calibration; a set written here by an
independent writer (pyarrow + the ffmpeg binary, PointmapVLA's conventions: depth in metres x 10000, (fx, fy,
cx, cy) intrinsics, other key names) imports with the right values; malformed sets are refused by name; and
train.py trains on an import."""

import json
import pathlib
import subprocess

import imageio_ffmpeg
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pointmap_jax.data import schema
from pointmap_jax.data.dataset import DemoDataset
from pointmap_jax.data.export_lerobot import export
from pointmap_jax.data.import_lerobot import import_dataset
from pointmap_jax.data.lerobot_layout import LeRobotFormatError
from tests.data.imported import train_two_steps

XDIST_GROUP = "data_import"  # with test_robomimic: the two train.py runs share one compiled training step
DEBUG_DATA = pathlib.Path(__file__).resolve().parents[2] / "data" / "kitchen_debug"


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> pathlib.Path:
    return export(DEBUG_DATA, tmp_path_factory.mktemp("lerobot") / "set", rgb_codec="ffv1")


def test_round_trip_is_exact(exported, tmp_path):
    info = json.loads((exported / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["features"]["observation.depth.wrist"]["info"][
        "video.is_depth_map"]  # fmt: skip
    back = DemoDataset(import_dataset(exported, tmp_path / "back"), horizon=1)
    ours = DemoDataset(DEBUG_DATA, horizon=1)
    assert len(back) == len(ours) and [e["num_steps"] for e in back.episodes] == [e["num_steps"] for e in ours.episodes]
    assert [e["seed"] for e in back.episodes] == [e["seed"] for e in ours.episodes]  # episode metadata travels
    for i in range(0, len(ours), 7):
        a, b = ours.record(i), back.record(i)
        for cam in schema.CAMERAS:
            for field in ("rgb", "depth", "intrinsics", "cam_to_base"):  # FFV1 RGB: exact too
                np.testing.assert_array_equal(b["observation"][cam][field], a["observation"][cam][field])
        np.testing.assert_array_equal(b["action"], a["action"])
        np.testing.assert_array_equal(b["sim"]["qpos"], a["sim"]["qpos"])
    np.testing.assert_array_equal(back.index["state"], ours.index["state"])


def _write_video(path: pathlib.Path, frames: np.ndarray, *, depth: bool) -> None:
    """An independent writer: the ffmpeg binary fed raw frames (FFV1 gray16le depth, H.264 yuv420p RGB)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames.shape[1:3]
    codec = ["-c:v", "ffv1", "-pix_fmt", "gray16le"] if depth else ["-c:v", "libx264", "-pix_fmt", "yuv420p"]
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt",
           "gray16le" if depth else "rgb24", "-s", f"{w}x{h}", "-r", "10", "-i", "-", *codec, str(path)]  # fmt: skip
    subprocess.run(cmd, input=np.ascontiguousarray(frames).tobytes(), check=True)


def _pointmapvla_style(root: pathlib.Path, *, steps=(5, 4), h=24, w=32) -> dict:
    """A two-episode LeRobot v3.0 set in PointmapVLA's conventions, written without the project's code."""
    rng = np.random.default_rng(0)
    total = sum(steps)
    truth = {"depth_raw": {}, "k": {}, "pose": {}}
    features = {
        "action": {"dtype": "float32", "shape": [7]}, "observation.ee_pos": {"dtype": "float32", "shape": [3]},
        "observation.ee_quat": {"dtype": "float32", "shape": [4]},
        "observation.joint_pos": {"dtype": "float32", "shape": [7]},
        "observation.gripper": {"dtype": "float32", "shape": [1]},
    }  # fmt: skip
    columns = {
        "action": rng.uniform(-1, 1, (total, 7)), "observation.ee_pos": rng.uniform(-0.5, 0.5, (total, 3)),
        "observation.ee_quat": np.tile([1.0, 0, 0, 0], (total, 1)),
        "observation.joint_pos": rng.normal(0, 1, (total, 7)),
        "observation.gripper": rng.uniform(0, 0.08, (total, 1)),
    }  # fmt: skip
    video_info = {"video.height": h, "video.width": w, "video.fps": 10}
    for cam in ("left", "right", "wrist"):
        raw = rng.integers(3000, 40000, (total, h, w)).astype(np.uint16)  # 0.3 - 4 m in units of 0.1 mm
        raw[:, 0, :5] = 0  # holes
        truth["depth_raw"][cam] = raw
        _write_video(root / f"videos/observation.images.{cam}_depth/chunk-000/file-000.mkv", raw, depth=True)
        _write_video(root / f"videos/observation.images.{cam}/chunk-000/file-000.mkv",
                     rng.integers(0, 255, (total, h, w, 3)).astype(np.uint8), depth=False)  # fmt: skip
        k = np.tile([[30.0, 31.0, (w - 1) / 2, (h - 1) / 2]], (total, 1)) + rng.uniform(0, 1, (total, 1))
        pose = np.tile(np.eye(4), (total, 1, 1))
        pose[:, :3, 3] = rng.uniform(-1, 1, (total, 3))
        truth["k"][cam], truth["pose"][cam] = k.astype(np.float32), pose.astype(np.float32)
        columns[f"observation.{cam}.intrinsics"] = k
        columns[f"observation.{cam}.extrinsics"] = pose.reshape(total, 16)
        features[f"observation.{cam}.intrinsics"] = {"dtype": "float32", "shape": [4]}
        features[f"observation.{cam}.extrinsics"] = {"dtype": "float32", "shape": [16]}
        features[f"observation.images.{cam}"] = {"dtype": "video", "shape": [h, w, 3],
                                                  "info": {**video_info, "video.codec": "h264"}}  # fmt: skip
        features[f"observation.images.{cam}_depth"] = {"dtype": "video", "shape": [h, w, 1], "info": {
            **video_info, "video.codec": "ffv1", "video.pix_fmt": "gray16le", "video.is_depth_map": True,
            "video.depth_unit": "0.1mm"}}  # fmt: skip
    frame_cols = {k: pa.array([np.asarray(r, np.float32) for r in v]) for k, v in columns.items()}
    episode_index = np.repeat(np.arange(len(steps)), steps)
    frame_cols.update(index=pa.array(np.arange(total)), episode_index=pa.array(episode_index),
                      frame_index=pa.array(np.concatenate([np.arange(n) for n in steps])),
                      timestamp=pa.array(np.arange(total) / 10.0),
                      task_index=pa.array(np.zeros(total, np.int64)))  # fmt: skip
    (root / "data/chunk-000").mkdir(parents=True)
    pq.write_table(pa.table(frame_cols), root / "data/chunk-000/file-000.parquet")
    starts = np.cumsum([0, *steps])
    ep = {"episode_index": list(range(len(steps))), "tasks": [["open the drawer"]] * len(steps), "length": list(steps),
          "dataset_from_index": starts[:-1].tolist(), "dataset_to_index": starts[1:].tolist()}  # fmt: skip
    for cam in ("left", "right", "wrist"):
        for key in (f"observation.images.{cam}", f"observation.images.{cam}_depth"):
            ep[f"videos/{key}/chunk_index"], ep[f"videos/{key}/file_index"] = [0] * len(steps), [0] * len(steps)
            ep[f"videos/{key}/from_timestamp"] = (starts[:-1] / 10.0).tolist()
    (root / "meta/episodes/chunk-000").mkdir(parents=True)
    pq.write_table(pa.table(ep), root / "meta/episodes/chunk-000/file-000.parquet")
    info = {"codebase_version": "v3.0", "fps": 10, "features": features,
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mkv"}  # fmt: skip
    (root / "meta/info.json").write_text(json.dumps(info))
    return truth


CAMERA_MAP = {"agentview_left": "left", "agentview_right": "right", "wrist": "wrist"}


def test_an_independently_written_set_imports_with_its_values(tmp_path):
    truth = _pointmapvla_style(tmp_path / "src")
    ds = DemoDataset(import_dataset(tmp_path / "src", tmp_path / "out", camera_map=CAMERA_MAP), horizon=1)
    assert [e["num_steps"] for e in ds.episodes] == [5, 4] and ds.episodes[0][
        "language_instruction"
    ] == "open the drawer"
    for i in (0, 6):
        rec = ds.record(i)
        for ours, theirs in CAMERA_MAP.items():
            # metres x 10000 -> millimetres, rounded; holes stay 0
            mm = np.round(truth["depth_raw"][theirs][i].astype(np.float64) * 1e-4 / 1e-3).astype(np.uint16)
            np.testing.assert_array_equal(rec["observation"][ours]["depth"], mm)
            fx, fy, cx, cy = truth["k"][theirs][i]
            np.testing.assert_array_equal(
                rec["observation"][ours]["intrinsics"], np.float32([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
            )
            np.testing.assert_array_equal(rec["observation"][ours]["cam_to_base"], truth["pose"][theirs][i])


def test_malformed_sets_are_refused_by_name(tmp_path):
    src = tmp_path / "src"
    _pointmapvla_style(src)
    out = iter(tmp_path / f"out{i}" for i in range(10))
    with pytest.raises(LeRobotFormatError, match=r"camera 'top': no RGB video feature 'observation\.images\.top'"):
        import_dataset(src, next(out), camera_map={**CAMERA_MAP, "wrist": "top"})
    info_path = src / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    broken = json.loads(json.dumps(info))
    del broken["features"]["observation.right.intrinsics"]
    info_path.write_text(json.dumps(broken))
    with pytest.raises(LeRobotFormatError, match="no feature naming camera 'right' and 'intrinsic'"):
        import_dataset(src, next(out), camera_map=CAMERA_MAP)
    broken = json.loads(json.dumps(info))
    del broken["features"]["observation.images.left_depth"]["info"]["video.depth_unit"]
    info_path.write_text(json.dumps(broken))
    with pytest.raises(LeRobotFormatError, match=r"depth unit None is unknown; pass --depth-unit"):
        import_dataset(src, next(out), camera_map=CAMERA_MAP)
    broken = json.loads(json.dumps(info))
    broken["features"]["observation.images.wrist_depth"]["info"].update(
        {"video.codec": "av1", "video.pix_fmt": "yuv420p12le"}
    )
    info_path.write_text(json.dumps(broken))
    with pytest.raises(LeRobotFormatError, match=r"not lossless.*--allow-lossy-depth"):
        import_dataset(src, next(out), camera_map=CAMERA_MAP)
    info_path.write_text(json.dumps(info))
    video = src / "videos/observation.images.right_depth/chunk-000/file-000.mkv"
    video.write_bytes(video.read_bytes()[: video.stat().st_size // 3])  # truncated
    with pytest.raises(ValueError, match=r"right_depth.*(truncated|could not be decoded)"):
        import_dataset(src, next(out), camera_map=CAMERA_MAP)
    info_path.write_text(json.dumps({**info, "codebase_version": "v2.1"}))
    with pytest.raises(LeRobotFormatError, match="convert_dataset_v21_to_v30"):
        import_dataset(src, next(out), camera_map=CAMERA_MAP)


def test_train_py_trains_on_an_imported_set(exported, tmp_path):
    train_two_steps(import_dataset(exported, tmp_path / "imported").parents[1], tmp_path, "lerobot")
