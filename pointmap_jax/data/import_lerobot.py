"""A LeRobot v3.0 dataset with depth and calibration -> the project's dataset format.

    python -m pointmap_jax.data.import_lerobot --src DIR --out DIR \\
        [--camera-map agentview_left=left,agentview_right=right,wrist=wrist] [--depth-unit mm] [--allow-lossy-depth]

Cameras: each of the project's three (agentview_left, agentview_right, wrist) is mapped to a source camera name
(default: the same name). For source camera X the importer reads the RGB video feature `observation.images.X`,
and finds its depth (a video feature flagged `is_depth_map` or `video.is_depth_map`, e.g. `observation.depth.X` or
`observation.images.X_depth`), its intrinsics (a frame feature naming X and "intrinsic": (fx, fy, cx, cy) for the
stored image size, [9] or [3, 3]) and its extrinsics (naming X and "cam_to_base" or "extrinsic": the row-major
4 x 4 OpenCV camera -> robot base transform, [16] or [4, 4]); `--extrinsics base_to_cam` and `--camera-axes
opengl` convert the other conventions. What cannot be found or converted stops the import naming the feature.

Linear 16-bit depth (FFV1 / raw gray16le) imports exactly: its unit comes from the feature's `depth_unit` /
`video.depth_unit` or `--depth-unit` (mm, 0.1mm = PointmapVLA's metres x 10000, m); 0 stays invalid. LeRobot's
own 12-bit depth codes (gray12le, its default) are dequantised with the feature's `video.depth_min` /
`depth_max` / `shift` / `use_log` (code 0 becomes invalid); being quantised, they, like depth in any lossy
codec, are refused unless `--allow-lossy-depth`, which warns with the step size. The robot state is
read from `observation.ee_pos` / `observation.ee_quat` (wxyz) / `observation.joint_pos` / `observation.gripper`
(EE-frame pointmaps need the EE position), the 7-D action from `action`.
"""

import argparse
import json
import logging
import pathlib
import sys

import numpy as np

from pointmap_jax import geometry as geo
from pointmap_jax.data import lerobot_layout as lr
from pointmap_jax.data import schema
from pointmap_jax.data.dataset import DatasetWriter
from pointmap_jax.data.video import LOSSLESS_CODECS, decode

log = logging.getLogger(__name__)
LOW_DIM = {"ee_pos": 3, "ee_quat": 4, "joint_pos": 7, "gripper": 1}


def _naming(keys: list[str], camera: str) -> list[str]:
    """The keys that name `camera`: as a dotted component (`observation.depth.X`, `observation.X.intrinsics`) if
    any does, else as an underscore-separated part of the last component (`observation.images.X_depth`)."""
    exact = [k for k in keys if camera in k.split(".")]
    return exact or [k for k in keys if camera in k.split(".")[-1].split("_")]


def _find(features: dict, camera: str, words: tuple[str, ...], where: str, *, video: bool) -> str:
    """The one frame feature (video=False) or video feature naming `camera` and one of `words`."""
    keys = [k for k, f in features.items() if any(w in k for w in words) and (f.get("dtype") == "video") == video]
    hits = _naming(keys, camera)
    if len(hits) != 1:
        found = "no feature" if not hits else f"several features ({hits})"
        raise lr.LeRobotFormatError(
            f"{where}: {found} naming camera {camera!r} and {' or '.join(map(repr, words))}; the dataset's "
            f"features: {sorted(features)}. Map the camera with --camera-map or add its calibration."
        )
    return hits[0]


def _camera_layout(info: dict, camera: str, args) -> dict:
    features = info["features"]
    rgb = lr.rgb_key(camera)
    if rgb not in features:
        videos = sorted(k for k, f in features.items() if f.get("dtype") == "video")
        raise lr.LeRobotFormatError(f"camera {camera!r}: no RGB video feature {rgb!r}; the dataset's videos: {videos}. "
                                    "Pass --camera-map ours=theirs.")  # fmt: skip
    depth_keys = _naming([k for k, f in features.items() if f.get("dtype") == "video" and lr.is_depth_feature(f)],
                         camera)  # fmt: skip
    if len(depth_keys) != 1:
        raise lr.LeRobotFormatError(f"camera {camera!r}: {'no' if not depth_keys else 'several'} depth video "
                                    f"feature (is_depth_map) naming it: {depth_keys}")  # fmt: skip
    depth_info = features[depth_keys[0]].get("info", {})
    codec, pix_fmt = depth_info.get("video.codec"), depth_info.get("video.pix_fmt")
    if pix_fmt in lr.DEPTH_12BIT_PIX_FMTS:  # LeRobot's own 12-bit depth codes: lossy by quantisation
        quantization = lr.depth_quantization(depth_info)
        if not args.allow_lossy_depth:
            raise lr.LeRobotFormatError(
                f"{depth_keys[0]}: depth is LeRobot's 12-bit quantised depth ({pix_fmt}; steps of "
                f"{1e3 * lr.depth_step_m(1.0, quantization):.1f} mm at 1 m, invalid pixels read as "
                f"{quantization['depth_min']} m), not lossless. Pass --allow-lossy-depth to import it anyway."
            )  # fmt: skip
        log.warning("%s: importing 12-bit quantised depth (%s, %s): %.1f mm steps at 1 m, %.1f mm at 3 m",
                    depth_keys[0], pix_fmt, quantization, 1e3 * lr.depth_step_m(1.0, quantization),
                    1e3 * lr.depth_step_m(3.0, quantization))  # fmt: skip
        depth = {"quantization": quantization, "pix_fmt": "gray12le"}
    else:
        unit = args.depth_unit or depth_info.get("video.depth_unit") or depth_info.get("depth_unit")
        if unit not in lr.DEPTH_UNITS_M:
            raise lr.LeRobotFormatError(f"{depth_keys[0]}: depth unit {unit!r} is unknown; pass --depth-unit one of "
                                        f"{sorted(lr.DEPTH_UNITS_M)} (PointmapVLA: 0.1mm)")  # fmt: skip
        lossless = codec in LOSSLESS_CODECS and pix_fmt in ("gray16le", "gray16be", "gray16")
        if not lossless:
            if not args.allow_lossy_depth:
                raise lr.LeRobotFormatError(
                    f"{depth_keys[0]}: depth is stored as {codec} {pix_fmt}, which is not lossless: pointmaps built "
                    "from it carry the codec's errors. Pass --allow-lossy-depth to import it anyway."
                )
            log.warning("%s: importing lossy depth (%s %s) as linear %s", depth_keys[0], codec, pix_fmt, unit)
        depth = {"scale_m": lr.DEPTH_UNITS_M[unit], "pix_fmt": "gray16le"}
    where = f"camera {camera!r}"
    return {
        "rgb": rgb, "depth": depth_keys[0], "depth_decoding": depth,
        "intrinsics": _find(features, camera, ("intrinsic",), where, video=False),
        "extrinsics": _find(features, camera, ("cam_to_base", "extrinsic"), where, video=False),
    }  # fmt: skip


def _video_path(root: pathlib.Path, info: dict, key: str, chunk: int, file: int) -> pathlib.Path:
    template = info.get("video_path") or lr.VIDEO_PATH
    path = root / template.format(video_key=key, chunk_index=chunk, file_index=file)
    if not path.exists():  # the depth of some sets lives in .mkv next to .mp4 RGB under one template
        for ext in (".mkv", ".mp4"):
            if path.with_suffix(ext).exists():
                return path.with_suffix(ext)
    return path


def _cam_to_base(raw: np.ndarray, args, where: str) -> np.ndarray:
    pose = lr.pose_matrix(raw, where).astype(np.float64)
    if args.extrinsics == "base_to_cam":
        pose = np.linalg.inv(pose)
    if args.camera_axes == "opengl":  # -z forward, +y up (MuJoCo, OpenGL) -> OpenCV
        pose[..., :3, :3] = np.asarray(geo.opencv_from_mujoco_rotation(pose[..., :3, :3]), np.float64)
    return pose.astype(np.float32)


def import_dataset(src: str | pathlib.Path, out: str | pathlib.Path, *, camera_map: dict[str, str] | None = None,
                   depth_unit: str | None = None, allow_lossy_depth: bool = False, extrinsics: str = "cam_to_base",
                   camera_axes: str = "opencv") -> pathlib.Path:  # fmt: skip
    """Converts the LeRobot v3.0 dataset at `src`; returns the written dataset's version directory."""
    args = argparse.Namespace(depth_unit=depth_unit, allow_lossy_depth=allow_lossy_depth, extrinsics=extrinsics,
                              camera_axes=camera_axes)  # fmt: skip
    root = pathlib.Path(src)
    info = lr.read_info(root)
    features, fps = info["features"], float(info["fps"])
    camera_map = {cam: (camera_map or {}).get(cam, cam) for cam in schema.CAMERAS}
    unknown = sorted(set(camera_map) - set(schema.CAMERAS))
    if unknown:
        raise ValueError(f"--camera-map names {unknown}; the project's cameras are {list(schema.CAMERAS)}")
    layout = {cam: _camera_layout(info, theirs, args) for cam, theirs in camera_map.items()}
    for name, n in LOW_DIM.items():
        if f"observation.{name}" not in features:
            raise lr.LeRobotFormatError(f"feature 'observation.{name}' [{n}] is missing (the EE pose, joints and "
                                        "gripper in the base frame are needed)")  # fmt: skip
    if features.get("action", {}).get("shape") != [schema.ACTION_DIM]:
        raise lr.LeRobotFormatError(f"feature 'action' must be [{schema.ACTION_DIM}] (delta EE position, rotation, "
                                    f"gripper), got {features.get('action', {}).get('shape')}")  # fmt: skip
    episodes = lr.read_table(sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet")), "meta/episodes")
    data_files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    frames = lr.read_table(data_files, "data")
    index = np.asarray(frames["index"])
    order = {int(i): row for row, i in enumerate(index)}
    video_info = features[layout[schema.CAMERAS[0]]["rgb"]].get("info", {})
    if "video.height" not in video_info:
        raise lr.LeRobotFormatError(f"{layout[schema.CAMERAS[0]]['rgb']}: info lacks video.height / video.width")
    h, w = int(video_info["video.height"]), int(video_info["video.width"])
    writer = DatasetWriter(out, image_size=(h, w), action_bound=None)
    done = {m["source_episode"] for m in writer.staged()}  # resume an interrupted import
    for e, episode_index in enumerate(episodes["episode_index"]):
        if episode_index in done:
            continue
        start, stop = episodes["dataset_from_index"][e], episodes["dataset_to_index"][e]
        try:
            rows = [order[i] for i in range(start, stop)]
        except KeyError as err:
            raise lr.LeRobotFormatError(f"episode {episode_index}: frame {err} is missing from data/ (truncated?)") \
                from None  # fmt: skip

        def column(key, rows=rows):  # [T, *feature shape]: LeRobot stores shape-[1] features as scalars
            return np.asarray([frames[key][r] for r in rows], np.float32).reshape(len(rows), *features[key]["shape"])

        observation = {name: column(f"observation.{name}") for name in LOW_DIM}
        for cam, spec in layout.items():
            where = f"episode {episode_index} camera {cam}"
            images = {}
            for kind in ("rgb", "depth"):
                key = spec[kind]
                path = _video_path(root, info, key, episodes[f"videos/{key}/chunk_index"][e],
                                   episodes[f"videos/{key}/file_index"][e])  # fmt: skip
                first = round(episodes[f"videos/{key}/from_timestamp"][e] * fps)
                images[kind] = decode(path, depth=kind == "depth", size=(h, w), first=first, count=len(rows),
                                      depth_pix_fmt=spec["depth_decoding"]["pix_fmt"])  # fmt: skip
            decoding = spec["depth_decoding"]
            if "quantization" in decoding:
                metres = lr.dequantize_depth(images["depth"], decoding["quantization"])
            else:
                metres = images["depth"].astype(np.float64) * decoding["scale_m"]
            schema.check_depth_m(metres, where=where)
            observation[cam] = {
                "rgb": images["rgb"], "depth": schema.depth_to_mm(metres),
                "intrinsics": lr.intrinsics_matrix(column(spec["intrinsics"]), where),
                "cam_to_base": _cam_to_base(column(spec["extrinsics"]), args, where),
            }  # fmt: skip
        tasks = episodes["tasks"][e]
        instruction = tasks[0] if isinstance(tasks, list) else str(tasks)
        sim = {"qpos": np.zeros((len(rows), 0), np.float32), "qvel": np.zeros((len(rows), 0), np.float32)}
        if "observation.sim.qpos" in features:
            sim = {"qpos": column("observation.sim.qpos"), "qvel": column("observation.sim.qvel")}
        episode = {"observation": observation, "action": column("action"), "language_instruction": instruction,
                   "sim": sim}  # fmt: skip
        meta = json.loads(episodes["pointmap_jax/metadata"][e]) if "pointmap_jax/metadata" in episodes else {}
        meta.update(source=str(root), source_episode=int(episode_index), success=meta.get("success", True),
                    scene=meta.get("scene", {"task": instruction}),
                    camera=meta.get("camera", {"jitter": "unknown"}))  # fmt: skip
        meta.pop("episode_id", None)
        writer.add_episode(episode, meta)
    return writer.finalize(description=f"Imported from the LeRobot v3.0 dataset {root}.")


def parse_camera_map(text: str | None) -> dict[str, str]:
    if not text:
        return {}
    pairs = [p.split("=", 1) for p in text.split(",") if p.strip()]
    if any(len(p) != 2 for p in pairs):
        raise SystemExit(f"--camera-map must be ours=theirs pairs separated by commas, got {text!r}")
    return {a.strip(): b.strip() for a, b in pairs}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--src", required=True, help="the LeRobot v3.0 dataset root (meta/info.json)")
    parser.add_argument("--out", required=True)
    parser.add_argument("--camera-map", help="ours=theirs,... for agentview_left, agentview_right, wrist")
    parser.add_argument("--depth-unit", choices=sorted(lr.DEPTH_UNITS_M), help="overrides video.depth_unit")
    parser.add_argument("--allow-lossy-depth", action="store_true", help="import depth from a lossy codec (warns)")
    parser.add_argument("--extrinsics", default="cam_to_base", choices=("cam_to_base", "base_to_cam"))
    parser.add_argument("--camera-axes", default="opencv", choices=("opencv", "opengl"))
    args = parser.parse_args(argv)
    path = import_dataset(args.src, args.out, camera_map=parse_camera_map(args.camera_map), depth_unit=args.depth_unit,
                          allow_lossy_depth=args.allow_lossy_depth, extrinsics=args.extrinsics,
                          camera_axes=args.camera_axes)  # fmt: skip
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
