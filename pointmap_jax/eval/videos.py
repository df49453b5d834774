"""Evaluation videos: an episode's cameras side by side over the EE-frame pointmap shown as colours, as mp4.

Frames are rendered after the rollout from the recorded simulator states (`sim.rerender.render_episode`), so
recording costs the batched rollout nothing but the qpos it keeps. Layout per frame: top row RGB of
agentview_left | agentview_right | wrist; bottom row their pointmaps (robot-centric, re-centred on the end
effector, normalised to [-1, 1] per axis and mapped x, y, z -> R, G, B; holes black).
"""

import pathlib

import numpy as np

from pointmap_jax import geometry as geo
from pointmap_jax.data import schema
from pointmap_jax.sim.env import KitchenEnv
from pointmap_jax.sim.rerender import render_episode

FPS = 20  # the control rate


def pointmap_colours(depth_m, intrinsics, cam_to_base, ee_pos) -> np.ndarray:
    """uint8 [..., H, W, 3] colour image of the EE-frame pointmap (the model's geometry input); depth [..., H, W]
    metres, intrinsics [..., 3, 3], cam_to_base [..., 4, 4], ee_pos [..., 3] (base frame)."""
    points, valid = geo.pointmap(depth_m, intrinsics, cam_to_base, ee_pos=ee_pos, frame="ee")
    normalised = np.asarray(geo.normalize_pointmap(points, valid))
    colours = np.clip((normalised + 1.0) * 127.5, 0, 255).astype(np.uint8)
    return np.where(np.asarray(valid)[..., None], colours, 0)


def episode_frames(env: KitchenEnv, scene: dict, qpos: np.ndarray, camera_poses: np.ndarray) -> np.ndarray:
    """uint8 [T, 2H, 3W, 3] frames of an episode from its qpos [T, nq] and third-person poses [2, 4, 4]."""
    obs = render_episode(env, scene, qpos, np.zeros((qpos.shape[0], env.mj_model.nv), np.float32), camera_poses)
    top = np.concatenate([obs[c]["rgb"] for c in env.cameras], axis=2)
    bottom = np.concatenate([
        pointmap_colours(schema.depth_to_m(obs[c]["depth"]), obs[c]["intrinsics"], obs[c]["cam_to_base"], obs["ee_pos"])
        for c in env.cameras
    ], axis=2)  # fmt: skip
    return np.concatenate([top, bottom], axis=1)


def write_mp4(path: str | pathlib.Path, frames: np.ndarray, fps: int = FPS) -> pathlib.Path:
    """Writes uint8 frames [T, H, W, 3] as an H.264 mp4 (ffmpeg from imageio-ffmpeg)."""
    import imageio_ffmpeg

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames.shape[1:3]
    pad_h, pad_w = h % 2, w % 2  # yuv420p needs even sides
    frames = np.pad(frames, ((0, 0), (0, pad_h), (0, pad_w), (0, 0)))
    writer = imageio_ffmpeg.write_frames(str(path), (w + pad_w, h + pad_h), fps=fps, macro_block_size=1,
                                         quality=8, output_params=["-pix_fmt", "yuv420p"])  # fmt: skip
    writer.send(None)
    for frame in frames:
        writer.send(np.ascontiguousarray(frame))
    writer.close()
    return path
