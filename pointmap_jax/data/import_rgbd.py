"""Real-robot RGB-D recordings -> the demonstration dataset format (the same one the kitchen collector writes).

    python -m pointmap_jax.data.import_rgbd --src recordings/ --out data/franka_real [--depth-scale-m 0.001]

Input: one sub-folder per episode (sorted by name), each holding

    meta.json                 {"language_instruction": str,
                               "intrinsics": {camera: [[fx, s, cx], [0, fy, cy], [0, 0, 1]]},  (pixels, OpenCV)
                               "cam_to_base": {camera: 4x4}}   (optional: static cameras, e.g. hand-eye results)
    steps.npz                 ee_pos [T, 3] (m, base frame), ee_quat [T, 4] (wxyz), joint_pos [T, 7] (rad),
                              gripper [T, 1] (finger opening, m), action [T, 7] (the robot's own action space),
                              cam_to_base_<camera> [T, 4, 4] (per-frame extrinsics; required for moving cameras
                              such as the wrist camera, whose pose is the EE pose times the hand-eye transform)
    <camera>/rgb/NNNNNN.png   8-bit RGB, one per step
    <camera>/depth/NNNNNN.png 16-bit depth aligned to the RGB image, in units of --depth-scale-m (RealSense
                              tools write millimetres: 0.001), 0 = no measurement

for the cameras agentview_left, agentview_right and wrist. Conventions: cam_to_base maps OpenCV camera
coordinates (x right, y down, z forward) to the robot base frame; depth is z-depth along the optical axis.
Depth is stored as uint16 millimetres; invalid (0) stays 0 and becomes a hole in the pointmap, never a point
at the camera. Every step is validated like simulated data (except the action range); the first bad step
stops the import with its episode, step and field.
"""

import argparse
import json
import pathlib
import sys

import numpy as np

from pointmap_jax.data import schema
from pointmap_jax.data.dataset import DatasetWriter


def _read_png(path: pathlib.Path, *, depth: bool) -> np.ndarray:
    from PIL import Image

    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing (one image per step is required).")
    with Image.open(path) as im:
        if depth:
            if im.mode not in ("I;16", "I;16B", "I"):
                raise ValueError(f"{path}: depth must be a 16-bit single-channel PNG, got mode {im.mode!r}.")
            return np.asarray(im).astype(np.uint16)
        return np.asarray(im.convert("RGB"))


def _depth_mm(raw: np.ndarray, scale_m: float, where: str) -> np.ndarray:
    metres = raw.astype(np.float64) * scale_m
    schema.check_depth_m(metres, where=where)
    return schema.depth_to_mm(metres)  # 0 stays exactly 0


def read_episode(folder: pathlib.Path, depth_scale_m: float) -> tuple[dict, dict]:
    """One episode folder -> (episode in the record layout, metadata)."""
    meta = json.loads((folder / "meta.json").read_text())
    with np.load(folder / "steps.npz") as z:
        arrays = {k: z[k] for k in z.files}
    for key in ("ee_pos", "ee_quat", "joint_pos", "gripper", "action"):
        if key not in arrays:
            raise KeyError(f"{folder / 'steps.npz'} has no `{key}` array (see the module docstring for the layout).")
    steps = arrays["action"].shape[0]
    observation = {k: arrays[k].astype(np.float32) for k in ("ee_pos", "ee_quat", "joint_pos", "gripper")}
    for cam in schema.CAMERAS:
        if not (folder / cam).is_dir():
            raise FileNotFoundError(f"{folder}: camera folder `{cam}/` is missing (expected {list(schema.CAMERAS)}).")
        if cam not in meta.get("intrinsics", {}):
            raise KeyError(f"{folder / 'meta.json'}: `intrinsics.{cam}` is missing.")
        if f"cam_to_base_{cam}" in arrays:
            pose = arrays[f"cam_to_base_{cam}"].astype(np.float32)
        elif cam in meta.get("cam_to_base", {}):
            pose = np.broadcast_to(np.asarray(meta["cam_to_base"][cam], np.float32), (steps, 4, 4)).copy()
        else:
            raise KeyError(
                f"{folder}: no extrinsics for `{cam}` (steps.npz `cam_to_base_{cam}` or meta.json `cam_to_base`)."
            )
        rgb = np.stack([_read_png(folder / cam / "rgb" / f"{t:06d}.png", depth=False) for t in range(steps)])
        depth = np.stack([
            _depth_mm(_read_png(folder / cam / "depth" / f"{t:06d}.png", depth=True), depth_scale_m,
                      f"{folder.name} step {t} camera {cam}")
            for t in range(steps)
        ])  # fmt: skip
        if depth.shape != rgb.shape[:3]:
            raise ValueError(
                f"{folder}: `{cam}` depth {depth.shape[1:]} and RGB {rgb.shape[1:3]} differ; align depth to colour."
            )
        k = np.broadcast_to(np.asarray(meta["intrinsics"][cam], np.float32), (steps, 3, 3)).copy()
        observation[cam] = {"rgb": rgb, "depth": depth, "intrinsics": k, "cam_to_base": pose}
    episode = {
        "observation": observation, "action": arrays["action"].astype(np.float32),
        "language_instruction": meta["language_instruction"],
        "sim": {"qpos": np.zeros((steps, 0), np.float32), "qvel": np.zeros((steps, 0), np.float32)},
    }  # fmt: skip
    info = {"source": str(folder), "success": bool(meta.get("success", True)),
            "scene": {"task": meta.get("task", "real")},
            "camera": {"jitter": "real"}, "depth_scale_m": depth_scale_m}  # fmt: skip
    return episode, info


def import_folder(src: str | pathlib.Path, out: str | pathlib.Path, *, depth_scale_m: float = 0.001) -> pathlib.Path:
    """Imports every episode folder under `src` into a dataset at `out`; returns its version directory."""
    folders = sorted(p for p in pathlib.Path(src).iterdir() if (p / "meta.json").is_file())
    if not folders:
        raise FileNotFoundError(f"No episode folders (with meta.json) under {src}.")
    writer = None
    done = set()
    for folder in folders:
        episode, info = read_episode(folder, depth_scale_m)
        if writer is None:
            size = episode["observation"][schema.CAMERAS[0]]["rgb"].shape[1:3]
            writer = DatasetWriter(out, image_size=size, action_bound=None)
            done = {m["source"] for m in writer.staged()}  # resume an interrupted import
        if str(folder) not in done:
            writer.add_episode(episode, info)
    return writer.finalize(description=f"Real-robot RGB-D demonstrations imported from {src}.")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--src", required=True, help="folder of episode folders (layout in the module docstring)")
    parser.add_argument("--out", required=True)
    parser.add_argument(
        "--depth-scale-m", type=float, default=0.001, help="metres per depth PNG unit (RealSense: 0.001)"
    )
    args = parser.parse_args(argv)
    print(f"wrote {import_folder(args.src, args.out, depth_scale_m=args.depth_scale_m)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
