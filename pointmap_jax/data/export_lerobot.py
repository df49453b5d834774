"""The project's demonstrations -> a LeRobot v3.0 dataset, so LeRobot users can train on them.

    python -m pointmap_jax.data.export_lerobot --src data/kitchen_h50 --out data/kitchen_h50_lerobot \
        [--rgb-codec h264] [--depth-format lossless|lerobot]

Per camera: RGB as `observation.images.<camera>` (H.264 at crf 0 in 4:4:4 by default, or lossless FFV1 with
`--rgb-codec ffv1`), depth as `observation.depth.<camera>` (FFV1 gray16le, millimetres, 0 = invalid: bit-exact;
or, with `--depth-format lerobot`, LeRobot's own 12-bit log codes in lossless HEVC, which LeRobot's reader reads),
and the per-frame calibration as `observation.intrinsics.<camera>` (fx, fy, cx, cy) and
`observation.cam_to_base.<camera>` (row-major 4 x 4). Also `observation.state` (the policy state),
`observation.ee_pos`, `observation.ee_quat` (wxyz), `observation.joint_pos`, `observation.gripper`, `action`,
and the simulator state `observation.sim.qpos` / `.qvel` when the demos have one. The layout is in
`lerobot_layout.py`; `meta/stats.json` holds LeRobot's per-feature statistics.
"""

import argparse
import json
import pathlib
import sys

import numpy as np

from pointmap_jax.data import lerobot_layout as lr
from pointmap_jax.data import schema
from pointmap_jax.data.dataset import DemoDataset
from pointmap_jax.data.video import VideoWriter

FPS = 20  # the kitchen's control rate
_LOW_DIM = {"observation.ee_pos": 3, "observation.ee_quat": 4, "observation.joint_pos": 7, "observation.gripper": 1}


def _video_feature(h: int, w: int, *, depth: bool, codec: str, depth_format: str = "lossless") -> dict:
    pix_fmt = {"lossless": "gray16le", "lerobot": "gray12le"}[depth_format] if depth else (
        "yuv444p" if codec == "h264" else "bgr0")  # fmt: skip
    info = {
        "video.height": h, "video.width": w, "video.codec": codec, "video.pix_fmt": pix_fmt, "video.fps": FPS,
        "video.channels": 1 if depth else 3, "has_audio": False, "is_depth_map": depth,
    }  # fmt: skip
    if depth:
        info["video.is_depth_map"] = True  # readers of LeRobot < 0.7
        if depth_format == "lossless":
            info.update({"depth_unit": "mm", "video.depth_unit": "mm"})
        else:
            info.update({"depth_unit": "m", **{f"video.{k}": v for k, v in lr.LEROBOT_DEPTH_DEFAULTS.items()}})
    return {"dtype": "video", "shape": [h, w, 1 if depth else 3], "names": ["height", "width", "channels"],
            "info": info}  # fmt: skip


def _vector(n: int, names=None) -> dict:
    return {"dtype": "float32", "shape": [n], "names": names or [f"d{i}" for i in range(n)]}


def export(src: str | pathlib.Path, out: str | pathlib.Path, *, rgb_codec: str = "h264",
           depth_format: str = "lossless") -> pathlib.Path:  # fmt: skip
    """Writes the dataset at `src` (written by the collector or an importer) as LeRobot v3.0 at `out`.

    depth_format: "lossless" (FFV1 gray16le millimetres: exact through our importer and readers of PointmapVLA's
    layout; LeRobot 0.7's own reader refuses the FFV1 codec) or "lerobot" (LeRobot's own depth encoding: 12-bit
    log codes at its default range in lossless HEVC, .mp4; about 1.5 mm steps at 1 m, and invalid depth reads
    back as 1 cm in LeRobot's reader, as 0 in ours). LeRobot's reader needs `rgb_codec="h264"` too."""
    if depth_format not in ("lossless", "lerobot"):
        raise ValueError(f"depth_format must be 'lossless' or 'lerobot', got {depth_format!r}")
    if depth_format == "lerobot" and rgb_codec != "h264":
        raise ValueError("depth_format='lerobot' is for LeRobot's own reader, which refuses FFV1: use rgb_codec='h264'")
    depth_codec = "ffv1" if depth_format == "lossless" else "hevc"
    video_path = lr.VIDEO_PATH if depth_format == "lossless" else lr.VIDEO_PATH.replace(".mkv", ".mp4")
    out = pathlib.Path(out)
    if (out / "meta" / "info.json").exists():
        raise FileExistsError(f"{out} already holds a LeRobot dataset; choose another --out or delete it.")
    ds = DemoDataset(src, horizon=1)
    h, w = ds.image_size
    tasks = sorted({e["language_instruction"] for e in ds.episodes})
    videos = {}
    for cam in schema.CAMERAS:
        for key, depth, codec in ((lr.rgb_key(cam), False, rgb_codec), (lr.depth_key(cam), True, depth_codec)):
            path = out / video_path.format(video_key=key, chunk_index=0, file_index=0)
            pix_fmt = "gray12le" if depth_format == "lerobot" else "gray16le"
            videos[key] = VideoWriter(path, (h, w), FPS, depth=depth, codec=codec, depth_pix_fmt=pix_fmt)
    frames: dict[str, list] = {}
    episode_rows: dict[str, list] = {}
    nq = nv = None
    index = 0
    for e, ep in enumerate(ds.episodes):
        steps = [ds.record(ep["first_record"] + t) for t in range(ep["num_steps"])]
        obs = [s["observation"] for s in steps]
        rows = {
            "observation.state": ds.index["state"][ep["first_record"] : ep["first_record"] + ep["num_steps"]],
            "action": np.stack([s["action"] for s in steps]),
            **{key: np.stack([o[key.split(".")[1]] for o in obs]) for key in _LOW_DIM},
        }  # fmt: skip
        for cam in schema.CAMERAS:
            where = f"episode {e} camera {cam}"
            rows[lr.intrinsics_key(cam)] = lr.intrinsics_vector(np.stack([o[cam]["intrinsics"] for o in obs]), where)
            rows[lr.cam_to_base_key(cam)] = np.stack([o[cam]["cam_to_base"] for o in obs]).reshape(-1, 16)
            videos[lr.rgb_key(cam)].write(np.stack([o[cam]["rgb"] for o in obs]))
            depth = np.stack([o[cam]["depth"] for o in obs])
            if depth_format == "lerobot":
                depth = lr.quantize_depth(schema.depth_to_m(depth), lr.LEROBOT_DEPTH_DEFAULTS)
            videos[lr.depth_key(cam)].write(depth)
        qpos, qvel = (np.stack([np.asarray(s["sim"][k], np.float32) for s in steps]) for k in ("qpos", "qvel"))
        if qpos.shape[1]:
            rows["observation.sim.qpos"], rows["observation.sim.qvel"] = qpos, qvel
            nq, nv = qpos.shape[1], qvel.shape[1]
        n = ep["num_steps"]
        rows.update(
            timestamp=np.arange(n, dtype=np.float32) / FPS, frame_index=np.arange(n), episode_index=np.full(n, e),
            index=index + np.arange(n), task_index=np.full(n, tasks.index(ep["language_instruction"])),
        )  # fmt: skip
        for key, value in rows.items():
            frames.setdefault(key, []).append(np.asarray(value))
        row = {
            "episode_index": e, "tasks": [ep["language_instruction"]], "length": n, "data/chunk_index": 0,
            "data/file_index": 0, "dataset_from_index": index, "dataset_to_index": index + n,
            "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
            "pointmap_jax/metadata": json.dumps({k: v for k, v in ep.items() if k not in ("first_record",)}),
        }  # fmt: skip
        for key in videos:
            row[f"videos/{key}/chunk_index"], row[f"videos/{key}/file_index"] = 0, 0
            row[f"videos/{key}/from_timestamp"], row[f"videos/{key}/to_timestamp"] = index / FPS, (index + n) / FPS
        for key, value in row.items():
            episode_rows.setdefault(key, []).append(value)
        index += n
    for writer in videos.values():
        writer.close()
    columns = {key: np.concatenate(values) for key, values in frames.items()}
    # LeRobot stores a shape-[1] feature as a scalar column, wider ones as lists
    table = {k: list(v) if v.ndim > 1 and v.shape[1] > 1 else v.reshape(len(v)) for k, v in columns.items()}
    lr.write_table(out / lr.DATA_PATH.format(chunk_index=0, file_index=0), table)
    lr.write_table(out / lr.EPISODES_PATH.format(chunk_index=0, file_index=0), episode_rows)
    lr.write_table(out / "meta" / "tasks.parquet", {"task": tasks, "task_index": list(range(len(tasks)))})
    features = {
        "observation.state": _vector(schema.STATE_DIM), "action": _vector(schema.ACTION_DIM),
        **{key: _vector(n) for key, n in _LOW_DIM.items()},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        **{k: {"dtype": "int64", "shape": [1], "names": None} for k in lr.FRAME_COLUMNS[1:]},
    }  # fmt: skip
    for cam in schema.CAMERAS:
        features[lr.rgb_key(cam)] = _video_feature(h, w, depth=False, codec=rgb_codec)
        features[lr.depth_key(cam)] = _video_feature(h, w, depth=True, codec=depth_codec, depth_format=depth_format)
        features[lr.intrinsics_key(cam)] = _vector(4, ["fx", "fy", "cx", "cy"])
        features[lr.cam_to_base_key(cam)] = _vector(16, [f"r{i}c{j}" for i in range(4) for j in range(4)])
    if nq is not None:
        features["observation.sim.qpos"], features["observation.sim.qvel"] = _vector(nq), _vector(nv)
    info = {
        "codebase_version": lr.CODEBASE_VERSION, "robot_type": "panda", "total_episodes": len(ds.episodes),
        "total_frames": index, "total_tasks": len(tasks), "chunks_size": 1000, "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200, "fps": FPS, "splits": {"train": f"0:{len(ds.episodes)}"},
        "data_path": lr.DATA_PATH, "video_path": video_path, "features": features,
    }  # fmt: skip
    (out / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    stats = {key: lr.feature_stats(value) for key, value in columns.items() if key not in lr.FRAME_COLUMNS}
    (out / "meta" / "stats.json").write_text(json.dumps(stats, indent=1))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--src", required=True, help="a dataset written by the collector or an importer")
    parser.add_argument("--out", required=True, help="the LeRobot dataset root to create")
    parser.add_argument("--rgb-codec", default="h264", choices=("h264", "ffv1"),
                        help="h264: crf 0 in 4:4:4 (decoders everywhere); ffv1: bit-exact RGB")  # fmt: skip
    parser.add_argument("--depth-format", default="lossless", choices=("lossless", "lerobot"),
                        help="lossless 16-bit mm (exact) or LeRobot's 12-bit log codes")  # fmt: skip
    args = parser.parse_args(argv)
    print(f"wrote {export(args.src, args.out, rgb_codec=args.rgb_codec, depth_format=args.depth_format)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
