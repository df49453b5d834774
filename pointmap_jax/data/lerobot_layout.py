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

Depth is a video feature whose `info` has `is_depth_map: true` (LeRobot >= 0.7; `video.is_depth_map` in
earlier writers). Two encodings: linear 16-bit units (FFV1 `gray16le`, with `depth_unit` / `video.depth_unit`:
the project writes millimetres, the PointmapVLA RoboCasa set 1e-4 m = metres x 10000; 0 is invalid in both),
and LeRobot's own 12-bit codes (`gray12le`, by default HEVC Main 12 lossless): q = round(4095 x n) with
n = (log(d + shift) - log(d_min + shift)) / (log(d_max + shift) - log(d_min + shift)) (or linear in d when
`video.use_log` is false), parameters in `video.depth_min` / `video.depth_max` / `video.shift` (metres,
defaults 0.01 / 10 / 3.5). LeRobot's reader decodes every depth video as 12-bit codes; code 0 (where
invalid depth lands) reads back as d_min.

Calibration is per frame: `observation.intrinsics.<camera>` [4] (fx, fy, cx, cy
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


DEPTH_QMAX = 4095  # 12-bit codes
LEROBOT_DEPTH_DEFAULTS = {"depth_min": 0.01, "depth_max": 10.0, "shift": 3.5, "use_log": True}  # LeRobot 0.7
DEPTH_12BIT_PIX_FMTS = ("gray12le", "gray12be", "yuv420p12le", "yuv444p12le")


class LeRobotFormatError(ValueError):
    """A LeRobot dataset that cannot be converted; the message names the file or feature and the fix."""


def is_depth_feature(feature: dict) -> bool:
    """A feature flagged as a depth map, in LeRobot's canonical place or a legacy one."""
    info = feature.get("info") or {}
    legacy = feature.get("video_info") or {}
    return bool(info.get("is_depth_map") or info.get("video.is_depth_map") or legacy.get("video.is_depth_map"))


def depth_quantization(info: dict) -> dict:
    """The 12-bit quantiser's parameters of a depth video's info (LeRobot's defaults where unset)."""
    values = {k: info.get(f"video.{k}") for k in LEROBOT_DEPTH_DEFAULTS}
    return {k: v if values[k] is None else values[k] for k, v in LEROBOT_DEPTH_DEFAULTS.items()}


def _code_scale(q: dict) -> tuple[float, float]:
    if q["use_log"]:
        lo, hi = np.log(q["depth_min"] + q["shift"]), np.log(q["depth_max"] + q["shift"])
    else:
        lo, hi = q["depth_min"], q["depth_max"]
    return lo, (hi - lo) / DEPTH_QMAX


def quantize_depth(depth_m: np.ndarray, q: dict) -> np.ndarray:
    """Metres (0 = invalid) -> 12-bit codes uint16 in LeRobot's scheme (invalid and nearer than d_min -> 0)."""
    d = np.asarray(depth_m, np.float64)
    lo, step = _code_scale(q)
    x = np.log(np.maximum(d, 0.0) + q["shift"]) if q["use_log"] else d
    return np.clip(np.rint((x - lo) / step), 0, DEPTH_QMAX).astype(np.uint16)


def dequantize_depth(codes: np.ndarray, q: dict) -> np.ndarray:
    """12-bit codes -> metres float64; code 0 (invalid depth and anything nearer than d_min) -> 0 = invalid."""
    c = np.asarray(codes, np.float64)
    lo, step = _code_scale(q)
    d = np.exp(c * step + lo) - q["shift"] if q["use_log"] else c * step + lo
    return np.where(c > 0, np.clip(d, q["depth_min"], q["depth_max"]), 0.0)


def depth_step_m(depth_m, q: dict):
    """One code's width in metres at `depth_m` (float or array; the quantisation error bound is half of it)."""
    _, step = _code_scale(q)
    d = np.asarray(depth_m, np.float64)
    width = (d + q["shift"]) * step if q["use_log"] else np.full_like(d, step)
    return float(width) if width.ndim == 0 else width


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
