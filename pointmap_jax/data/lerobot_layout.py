"""The LeRobot v3.0 dataset layout, as the importer and exporter read and write it.

    ROOT/meta/info.json                       codebase_version "v3.0", fps, features, data_path, video_path, ...
    ROOT/meta/stats.json                      per-feature min / max / mean / std / count
    ROOT/meta/tasks.parquet                   one row per task: the task string (index) and its task_index
    ROOT/meta/episodes/chunk-*/file-*.parquet one row per episode: episode_index, tasks, length,
                                              dataset_from_index / dataset_to_index (rows of the data files),
                                              data/chunk_index, data/file_index, and per video feature
                                              videos/<key>/{chunk_index, file_index, from_timestamp, to_timestamp}
    ROOT/data/chunk-*/file-*.parquet          one row per frame: the non-video features, timestamp, frame_index,
                                              episode_index, index (global frame), task_index
    ROOT/videos/<key>/chunk-*/file-*.<ext>    many episodes per file; an episode's frames start at its
                                              from_timestamp

Depth is a video feature whose `info` has `video.is_depth_map: true`. The project writes (and reads) it
lossless as FFV1 `gray16le` with `video.depth_unit` ("mm"; the PointmapVLA RoboCasa set stores 1e-4 m, metres x
10000); 0 is invalid in both. Calibration is per frame: `observation.intrinsics.<camera>` [4] (fx, fy, cx, cy
for the stored image size) and `observation.cam_to_base.<camera>` [16] (the row-major 4 x 4 OpenCV camera ->
robot base transform).
"""

import json
import pathlib

import numpy as np

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mkv"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DEPTH_UNITS_M = {"m": 1.0, "mm": 1e-3, "0.1mm": 1e-4, "1e-4m": 1e-4, "um": 1e-6}
FRAME_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


class LeRobotFormatError(ValueError):
    """A LeRobot dataset that cannot be converted; the message names the file or feature and the fix."""


def rgb_key(camera: str) -> str:
    return f"observation.images.{camera}"


def depth_key(camera: str) -> str:
    return f"observation.depth.{camera}"


def intrinsics_key(camera: str) -> str:
    return f"observation.intrinsics.{camera}"


def cam_to_base_key(camera: str) -> str:
    return f"observation.cam_to_base.{camera}"


def intrinsics_vector(k: np.ndarray, where: str) -> np.ndarray:
    """K [..., 3, 3] -> [..., 4] (fx, fy, cx, cy); only zero-skew pinhole matrices have this form."""
    k = np.asarray(k, np.float32)
    if np.any(k[..., 0, 1] != 0) or np.any(k[..., 1, 0] != 0) or np.any(k[..., 2, :] != np.float32([0, 0, 1])):
        raise LeRobotFormatError(f"{where}: intrinsics with skew or a non-[0, 0, 1] last row cannot be written as "
                                 "(fx, fy, cx, cy)")  # fmt: skip
    return np.stack([k[..., 0, 0], k[..., 1, 1], k[..., 0, 2], k[..., 1, 2]], axis=-1)


def intrinsics_matrix(v: np.ndarray, where: str) -> np.ndarray:
    """[..., 4] (fx, fy, cx, cy), [..., 9] or [..., 3, 3] -> K [..., 3, 3] float32."""
    v = np.asarray(v, np.float32)
    if v.shape[-2:] == (3, 3):
        return v
    if v.shape[-1] == 9:
        return v.reshape(*v.shape[:-1], 3, 3)
    if v.shape[-1] != 4:
        raise LeRobotFormatError(f"{where}: intrinsics must be (fx, fy, cx, cy) [4], [9] or [3, 3]; got {v.shape[1:]}")
    k = np.zeros((*v.shape[:-1], 3, 3), np.float32)
    k[..., 0, 0], k[..., 1, 1], k[..., 0, 2], k[..., 1, 2], k[..., 2, 2] = v[..., 0], v[..., 1], v[..., 2], v[..., 3], 1
    return k


def pose_matrix(v: np.ndarray, where: str) -> np.ndarray:
    """[..., 16] row-major or [..., 4, 4] -> [..., 4, 4] float32."""
    v = np.asarray(v, np.float32)
    if v.shape[-2:] == (4, 4):
        return v
    if v.shape[-1] != 16:
        raise LeRobotFormatError(f"{where}: extrinsics must be a row-major 4 x 4 [16] or [4, 4]; got {v.shape[1:]}")
    return v.reshape(*v.shape[:-1], 4, 4)


def read_info(root: pathlib.Path) -> dict:
    path = root / "meta" / "info.json"
    if not path.is_file():
        raise LeRobotFormatError(f"{path} not found: {root} is not a LeRobot dataset (meta/info.json).")
    info = json.loads(path.read_text())
    version = info.get("codebase_version")
    if version != CODEBASE_VERSION:
        raise LeRobotFormatError(
            f"{path}: codebase_version {version!r}; this importer reads LeRobot v3.0 datasets. Convert older ones "
            "with LeRobot's `lerobot.datasets.v30.convert_dataset_v21_to_v30` first."
        )
    for field in ("fps", "features", "data_path"):
        if field not in info:
            raise LeRobotFormatError(f"{path}: the field {field!r} is missing.")
    return info


def read_table(paths: list[pathlib.Path], what: str) -> dict[str, list]:
    """Parquet files -> {column: values} (concatenated in path order)."""
    import pyarrow.parquet as pq

    if not paths:
        raise LeRobotFormatError(f"no {what} parquet files found")
    columns: dict[str, list] = {}
    for path in paths:
        try:
            table = pq.read_table(path)
        except Exception as err:  # pyarrow raises several types for truncated or foreign files
            raise LeRobotFormatError(f"{path} is not a readable parquet file ({err}); truncated?") from None
        for name in table.column_names:
            columns.setdefault(name, []).extend(table.column(name).to_pylist())
    return columns


def write_table(path: pathlib.Path, columns: dict[str, list]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(columns), path)


def feature_stats(values: np.ndarray) -> dict:
    """LeRobot's per-feature stats over frames [N, ...] (per dimension)."""
    values = np.asarray(values, np.float64)
    return {
        "min": values.min(0).tolist(), "max": values.max(0).tolist(), "mean": values.mean(0).tolist(),
        "std": values.std(0).tolist(), "count": [int(values.shape[0])],
    }  # fmt: skip
