"""RoboCasa / robomimic HDF5 demonstrations -> the project's dataset format, with metric depth and exact
calibration recovered from each demo's stored MuJoCo model and states.

    python -m pointmap_jax.data.import_robomimic --src demo.hdf5 --out data/robocasa_pnp \\
        [--camera-map agentview_left=robot0_agentview_left,agentview_right=robot0_agentview_right,...]
        [--image-convention opengl] [--action-slice 0:7] [--base-body robot0_base] [--ee-site gripper0_right_grip_site]

The file's layout (robomimic's, which RoboCasa uses): `data/demo_<i>` groups with the attribute `model_file`
(the episode's MJCF), datasets `states` [T, 1 + nq + nv] (robosuite's flattened MjSimState: time, qpos, qvel),
`actions` [T, A] and `obs/<camera>_image` uint8 [T, H, W, 3], `obs/<camera>_depth` float [T, H, W, 1],
`obs/robot0_joint_pos` [T, 7], `obs/robot0_gripper_qpos` [T, 2]; RoboCasa adds the attribute `ep_meta` (JSON
with the instruction under "lang"). Per step the importer loads the model, sets qpos and runs MuJoCo's forward
kinematics, so the wrist camera's pose is exact at every step:

* depth: robosuite stores MuJoCo's z-buffer, normalised to [0, 1] by the near / far planes
  (znear, zfar x the model's extent); it becomes metres as near / (1 - d (1 - near / far)) (the inverse of
  the z-buffer's projection; robosuite's `camera_utils.get_real_depth_map`); the far plane (d = 1, nothing
  hit) and anything beyond `--max-depth-m` (default 10 m, the simulator's camera range: robosuite's skybox
  renders hundreds of metres away) become 0 = invalid. `--depth metres` reads depth that was already converted.
* intrinsics from the camera's fovy and the stored image size (MuJoCo's pinhole, square pixels); extrinsics:
  the camera's OpenCV frame relative to the robot base body (`--base-body`).
* images: robosuite renders bottom row first unless `macros.IMAGE_CONVENTION = "opencv"` was set when the
  data were recorded; the default `--image-convention opengl` flips RGB and depth rows back.
* state: the EE pose is the `--ee-site` site in the base frame; the gripper is the mean finger joint opening.
* action: the first seven dimensions by default (robosuite's OSC_POSE arm (6) + gripper, in [-1, 1]; for
  RoboCasa's PandaOmron these are the arm's, its base and torso dimensions are dropped), or `--action-slice`.

The model XML must load here: its mesh and texture files are looked up where the recording machine had them;
`--asset-root` points `.../models/assets/...` paths at a local robosuite / RoboCasa checkout's assets instead.
"""

import argparse
import json
import logging
import pathlib
import re
import sys

import mujoco
import numpy as np

from pointmap_jax import geometry as geo
from pointmap_jax.data import schema
from pointmap_jax.data.dataset import DatasetWriter
from pointmap_jax.sim.cameras import MAX_DEPTH_M

log = logging.getLogger(__name__)

ROBOCASA_CAMERAS = {"agentview_left": "robot0_agentview_left", "agentview_right": "robot0_agentview_right",
                    "wrist": "robot0_eye_in_hand"}  # fmt: skip
EE_SITES = ("gripper0_right_grip_site", "gripper0_grip_site")  # robosuite >= 1.5, then 1.4


class HDF5FormatError(ValueError):
    """The file does not follow robomimic's layout (the message names the group, dataset or attribute)."""


def _local_assets(xml: str, asset_root: pathlib.Path | None) -> str:
    if asset_root is None:
        return xml
    # robosuite / RoboCasa assets sit under <package>/models/assets/; keep the part after it
    return re.sub(r'file="[^"]*?/models/assets/([^"]*)"', lambda m: f'file="{asset_root / m.group(1)}"', xml)


def load_model(xml: str, where: str, asset_root: pathlib.Path | None = None) -> mujoco.MjModel:
    """The demo's MJCF -> MjModel; a missing asset names the file and the `--asset-root` fix."""
    try:
        return mujoco.MjModel.from_xml_string(_local_assets(xml, asset_root))
    except ValueError as err:
        hint = " (pass --asset-root <robosuite or robocasa>/models/assets)" if "file" in str(err).lower() else ""
        raise HDF5FormatError(f"{where}: the stored model_file does not load: {str(err).strip()[:300]}{hint}") \
            from None  # fmt: skip


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str, where: str, flag: str) -> int:
    index = mujoco.mj_name2id(model, kind, name)
    if index < 0:
        size = {mujoco.mjtObj.mjOBJ_BODY: model.nbody, mujoco.mjtObj.mjOBJ_SITE: model.nsite,
                mujoco.mjtObj.mjOBJ_CAMERA: model.ncam}[kind]  # fmt: skip
        names = [mujoco.mj_id2name(model, kind, i) for i in range(size)]
        raise HDF5FormatError(f"{where}: the model has no {kind.name[6:].lower()} {name!r} ({flag}); it has "
                              f"{names[:40]}")  # fmt: skip
    return index


def z_buffer_to_metres(depth: np.ndarray, model: mujoco.MjModel) -> np.ndarray:
    """robosuite's normalised depth d in [0, 1] -> z-depth in metres (0 where d = 1: the far plane, no surface)."""
    near = model.vis.map.znear * model.stat.extent
    far = model.vis.map.zfar * model.stat.extent
    d = np.asarray(depth, np.float64)
    metres = near / (1.0 - d * (1.0 - near / far))
    return np.where(d >= 1.0, 0.0, metres)


def _dataset(group, key: str, where: str) -> np.ndarray:
    if key not in group:
        raise HDF5FormatError(f"{where}: dataset `{key}` is missing (has {sorted(group.keys())[:40]})")
    try:
        return np.asarray(group[key][()])
    except OSError as err:  # a truncated file fails here, not at open
        raise HDF5FormatError(f"{where}: dataset `{key}` cannot be read ({err}); the file is truncated?") from None


def read_demo(demo, name: str, args) -> tuple[dict, dict]:
    """One `data/demo_<i>` group -> (episode in the record layout, metadata)."""
    where = f"{args.src}:data/{name}"
    if "model_file" not in demo.attrs:
        raise HDF5FormatError(f"{where}: attribute `model_file` (the episode's MJCF) is missing; it is needed to "
                              "recover the cameras' calibration")  # fmt: skip
    model = load_model(demo.attrs["model_file"], where, args.asset_root)
    data = mujoco.MjData(model)
    states = _dataset(demo, "states", where)
    if states.ndim != 2 or states.shape[1] not in (1 + model.nq + model.nv, 1 + model.nq + model.nv + model.na):
        raise HDF5FormatError(f"{where}: `states` {states.shape} is not [T, 1 + nq + nv] = [T, "
                              f"{1 + model.nq + model.nv}] for its model_file")  # fmt: skip
    if "obs" not in demo:
        raise HDF5FormatError(f"{where}: group `obs` is missing")
    obs = demo["obs"]
    steps = states.shape[0]
    base = _id(model, mujoco.mjtObj.mjOBJ_BODY, args.base_body, where, "--base-body")
    site_names = (args.ee_site,) if args.ee_site else EE_SITES
    found = [s for s in site_names if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s) >= 0]
    ee_site = _id(model, mujoco.mjtObj.mjOBJ_SITE, found[0] if found else site_names[0], where, "--ee-site")
    cams = {ours: _id(model, mujoco.mjtObj.mjOBJ_CAMERA, theirs, where, "--camera-map")
            for ours, theirs in args.camera_map.items()}  # fmt: skip

    # world poses per step from MuJoCo's forward kinematics, then one base-frame conversion for all steps
    ids = list(cams.values())
    cam_pos, cam_rot = np.zeros((steps, len(ids), 3)), np.zeros((steps, len(ids), 3, 3))
    base_pos, base_rot = np.zeros((steps, 3)), np.zeros((steps, 3, 3))
    ee_pos, ee_rot = np.zeros((steps, 3)), np.zeros((steps, 3, 3))
    for t in range(steps):
        data.qpos[:] = states[t, 1 : 1 + model.nq]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        cam_pos[t], cam_rot[t] = data.cam_xpos[ids], data.cam_xmat[ids].reshape(-1, 3, 3)
        base_pos[t], base_rot[t] = data.xpos[base], data.xmat[base].reshape(3, 3)
        ee_pos[t] = base_rot[t].T @ (data.site_xpos[ee_site] - data.xpos[base])
        ee_rot[t] = base_rot[t].T @ data.site_xmat[ee_site].reshape(3, 3)
    poses = np.asarray(geo.mujoco_cam_to_base(cam_pos, cam_rot, base_pos[:, None], base_rot[:, None]), np.float32)
    cam_to_base = {cam: poses[:, j] for j, cam in enumerate(cams)}

    flip = (lambda x: x[:, ::-1]) if args.image_convention == "opengl" else (lambda x: x)
    observation = {
        "ee_pos": ee_pos.astype(np.float32), "ee_quat": np.asarray(geo.mat_to_quat(ee_rot), np.float32),
        "joint_pos": _dataset(obs, "robot0_joint_pos", f"{where}/obs").astype(np.float32),
        "gripper": np.abs(_dataset(obs, "robot0_gripper_qpos", f"{where}/obs")).mean(-1, keepdims=True)
        .astype(np.float32),
    }  # fmt: skip
    for cam, theirs in args.camera_map.items():
        cam_where = f"{where}/obs camera {theirs!r} (ours: {cam})"
        rgb = flip(_dataset(obs, f"{theirs}_image", cam_where))
        raw = flip(_dataset(obs, f"{theirs}_depth", cam_where))
        raw = raw[..., 0] if raw.ndim == 4 else raw
        if rgb.shape[:3] != raw.shape or rgb.dtype != np.uint8:
            raise HDF5FormatError(f"{cam_where}: image {rgb.shape} {rgb.dtype} and depth {raw.shape} must be "
                                  "uint8 [T, H, W, 3] and [T, H, W(, 1)]")  # fmt: skip
        if args.depth == "normalized":
            if raw.min() < 0.0 or raw.max() > 1.0:
                raise HDF5FormatError(f"{cam_where}: depth spans [{raw.min():.3g}, {raw.max():.3g}], not robosuite's "
                                      "normalised [0, 1]; pass --depth metres if it is already metric")  # fmt: skip
            metres = z_buffer_to_metres(raw, model)
        else:
            metres = np.where(np.isfinite(raw) & (raw > 0), raw, 0.0)
        metres = np.where(metres <= args.max_depth_m, metres, 0.0)
        schema.check_depth_m(metres, where=cam_where)
        h, w = raw.shape[1:]
        k = geo.intrinsics_from_fovy(float(model.cam_fovy[cams[cam]]), h, w)
        observation[cam] = {"rgb": rgb, "depth": schema.depth_to_mm(metres), "cam_to_base": cam_to_base[cam],
                            "intrinsics": np.broadcast_to(k, (steps, 3, 3)).copy()}  # fmt: skip
    actions = _dataset(demo, "actions", where)
    lo, hi = args.action_slice
    if actions.ndim != 2 or actions.shape[0] != steps or actions.shape[1] < hi:
        raise HDF5FormatError(f"{where}: `actions` {actions.shape} must be [T={steps}, >= {hi}] for --action-slice "
                              f"{lo}:{hi}")  # fmt: skip
    action = actions[:, lo:hi].astype(np.float32)
    if action.shape[1] != schema.ACTION_DIM:
        raise HDF5FormatError(f"--action-slice {lo}:{hi} gives {action.shape[1]} dimensions; the project's action "
                              f"is {schema.ACTION_DIM} (delta EE position, rotation, gripper)")  # fmt: skip
    ep_meta = json.loads(demo.attrs["ep_meta"]) if "ep_meta" in demo.attrs else {}
    instruction = args.instruction or ep_meta.get("lang") or args.env_name
    if not instruction:
        raise HDF5FormatError(f"{where}: no instruction (ep_meta 'lang' or env_args env_name); pass --instruction")
    episode = {"observation": observation, "action": action, "language_instruction": instruction,
               "sim": {"qpos": np.zeros((steps, 0), np.float32), "qvel": np.zeros((steps, 0), np.float32)}}  # fmt: skip
    info = {"source": str(args.src), "source_episode": name, "success": True,
            "scene": {"task": args.env_name or instruction, "layout_id": ep_meta.get("layout_id"),
                      "style_id": ep_meta.get("style_id")},
            "camera": {"jitter": "recorded", "source_cameras": dict(args.camera_map)}}  # fmt: skip
    return episode, info


def _demo_order(name: str) -> tuple[int, str]:
    digits = re.sub(r"\D", "", name)
    return (int(digits) if digits else -1, name)


def import_file(src: str | pathlib.Path, out: str | pathlib.Path, *, camera_map: dict[str, str] | None = None,
                image_convention: str = "opengl", depth: str = "normalized", action_slice: tuple[int, int] = (0, 7),
                base_body: str = "robot0_base", ee_site: str | None = None, asset_root: str | None = None,
                instruction: str | None = None, demos: list[str] | None = None,
                max_depth_m: float = MAX_DEPTH_M) -> pathlib.Path:  # fmt: skip
    """Imports the demos of one robomimic-layout HDF5 file; returns the written dataset's version directory."""
    import h5py

    src = pathlib.Path(src)
    if image_convention not in ("opengl", "opencv"):
        raise ValueError(f"image_convention must be 'opengl' or 'opencv', got {image_convention!r}")
    if depth not in ("normalized", "metres"):
        raise ValueError(f"depth must be 'normalized' or 'metres', got {depth!r}")
    camera_map = {**ROBOCASA_CAMERAS, **(camera_map or {})}
    unknown = sorted(set(camera_map) - set(schema.CAMERAS))
    if unknown:
        raise ValueError(f"--camera-map names {unknown}; the project's cameras are {list(schema.CAMERAS)}")
    try:
        handle = h5py.File(src, "r")
    except OSError as err:
        raise HDF5FormatError(f"{src}: not a readable HDF5 file ({err}); truncated or not HDF5?") from None
    with handle as f:
        if "data" not in f:
            raise HDF5FormatError(f"{src}: group `data` is missing (robomimic layout: data/demo_<i>)")
        env_args = json.loads(f["data"].attrs.get("env_args", "{}"))
        names = sorted((k for k in f["data"] if k.startswith("demo")), key=_demo_order)
        if demos is not None:
            missing = sorted(set(demos) - set(names))
            if missing:
                raise HDF5FormatError(f"{src}: demos {missing} are not in data/ (has {names[:20]})")
            names = [n for n in names if n in demos]
        if not names:
            raise HDF5FormatError(f"{src}: data/ holds no demo_<i> groups")
        args = argparse.Namespace(src=src, camera_map=camera_map, image_convention=image_convention, depth=depth,
                                  action_slice=action_slice, base_body=base_body, ee_site=ee_site,
                                  asset_root=pathlib.Path(asset_root) if asset_root else None,
                                  instruction=instruction, env_name=env_args.get("env_name"),
                                  max_depth_m=max_depth_m)  # fmt: skip
        writer = None
        for name in names:
            episode, info = read_demo(f["data"][name], name, args)
            if writer is None:
                size = episode["observation"][schema.CAMERAS[0]]["rgb"].shape[1:3]
                writer = DatasetWriter(out, image_size=size, action_bound=None)
                done = {m["source_episode"] for m in writer.staged()}  # resume an interrupted import
            if name in done:
                continue
            writer.add_episode(episode, info)
            log.info("imported %s (%d steps)", name, len(episode["action"]))
    return writer.finalize(description=f"Imported from the robomimic-layout HDF5 file {src}.")


def _parse_slice(text: str) -> tuple[int, int]:
    match = re.fullmatch(r"(\d+):(\d+)", text)
    if not match or int(match.group(1)) >= int(match.group(2)):
        raise argparse.ArgumentTypeError(f"--action-slice must be START:STOP with START < STOP, got {text!r}")
    return int(match.group(1)), int(match.group(2))


def main(argv=None) -> int:
    from pointmap_jax.data.import_lerobot import parse_camera_map
    from pointmap_jax.runtime import setup

    setup()
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--src", required=True, help="a robomimic-layout HDF5 file (data/demo_<i>)")
    parser.add_argument("--out", required=True)
    parser.add_argument("--camera-map", help="ours=theirs,... (default: RoboCasa's robot0_agentview_left/right, "
                                             "robot0_eye_in_hand)")  # fmt: skip
    parser.add_argument("--image-convention", default="opengl", choices=("opengl", "opencv"),
                        help="robosuite's macros.IMAGE_CONVENTION when the data were recorded")  # fmt: skip
    parser.add_argument("--depth", default="normalized", choices=("normalized", "metres"))
    parser.add_argument("--max-depth-m", type=float, default=MAX_DEPTH_M, help="farther depth becomes invalid (0)")
    parser.add_argument("--action-slice", type=_parse_slice, default=(0, 7))
    parser.add_argument("--base-body", default="robot0_base")
    parser.add_argument("--ee-site", help=f"default: the first of {list(EE_SITES)} in the model")
    parser.add_argument("--asset-root", help="local models/assets folder for the XML's mesh and texture files")
    parser.add_argument("--instruction", help="overrides the demos' instruction (ep_meta 'lang' / env name)")
    args = parser.parse_args(argv)
    path = import_file(args.src, args.out, camera_map=parse_camera_map(args.camera_map),
                       image_convention=args.image_convention, depth=args.depth, action_slice=args.action_slice,
                       base_body=args.base_body, ee_site=args.ee_site, asset_root=args.asset_root,
                       instruction=args.instruction, max_depth_m=args.max_depth_m)  # fmt: skip
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
