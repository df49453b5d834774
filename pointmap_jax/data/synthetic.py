"""A deterministic synthetic source of calibrated RGB-D robot samples (smoke runs and tests).

Each example is a tabletop plane at the kitchen counter height seen by three calibrated cameras (two
jittered third-person views and a wrist view), with a coloured target patch; the end effector sits at a random
position above the counter and the 7-D action points from the EE towards the target (delta position, zero
rotation, gripper closing when near). Depth is exact (analytic ray-plane intersection), so pointmaps of every
view agree. Sample i is a pure function of (seed, i).
"""

import numpy as np

from pointmap_jax import geometry as geo

COUNTER_HEIGHT_M = 0.92
ACTION_DIM = 7
STATE_DIM = 8  # ee_pos (3), ee axis-angle (3), gripper (1), pad (1)


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    t = np.eye(4)
    t[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    t[:3, 3] = eye
    return t


class SyntheticKitchen:
    """`len(ds)` examples; `ds[i]` -> dict with per-camera rgb/depth/intrinsics/cam_to_base, state, ee_pos,
    prompt token ids and an action chunk [horizon, 7]."""

    cameras = ("agentview_left", "agentview_right", "wrist")

    def __init__(self, num_examples: int, *, image_size: int, horizon: int, prompt_len: int, seed: int = 0):
        self.num_examples, self.size, self.horizon, self.prompt_len, self.seed = (
            num_examples, image_size, horizon, prompt_len, seed,
        )  # fmt: skip

    def __len__(self) -> int:
        return self.num_examples

    def __getitem__(self, index: int) -> dict:
        if not 0 <= index < self.num_examples:
            raise IndexError(index)
        rng = np.random.default_rng([self.seed, index])
        target = np.array([rng.uniform(0.4, 0.8), rng.uniform(-0.3, 0.3), COUNTER_HEIGHT_M])
        ee = np.array([rng.uniform(0.3, 0.7), rng.uniform(-0.3, 0.3), rng.uniform(1.0, 1.3)])
        k = geo.intrinsics_from_fovy(60.0, self.size, self.size).astype(np.float64)
        table = np.array([0.6, 0.0, 0.92])
        poses = {
            "agentview_left": _look_at(np.array([-0.5, 0.35, 1.75]) + rng.normal(0, 0.05, 3), table),
            "agentview_right": _look_at(np.array([-0.5, -0.35, 1.75]) + rng.normal(0, 0.05, 3), table),
            "wrist": _look_at(ee + np.array([0.0, 0.0, 0.05]), ee + np.array([0.15, 0.0, -1.0])),
        }  # fmt: skip
        sample = {"cameras": {}}
        v, u = np.mgrid[0 : self.size, 0 : self.size].astype(np.float64)
        for name, cam in poses.items():
            rays = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)], -1) @ cam[:3, :3].T
            depth = (COUNTER_HEIGHT_M - cam[2, 3]) / rays[..., 2]  # z-depth: rays have camera-frame z = 1
            depth = np.where(depth > 0, depth, 0.0)
            hit = cam[:3, 3] + depth[..., None] * rays
            near_target = np.linalg.norm(hit[..., :2] - target[:2], axis=-1) < 0.06
            checker = ((np.floor(hit[..., 0] * 10) + np.floor(hit[..., 1] * 10)) % 2)[..., None]
            rgb = np.where(near_target[..., None], [220, 40, 40], 90 + 60 * checker)
            sample["cameras"][name] = {
                "rgb": rgb.astype(np.uint8),
                "depth": depth.astype(np.float32),
                "intrinsics": k.astype(np.float32),
                "cam_to_base": cam.astype(np.float32),
            }
        delta = target + np.array([0.0, 0.0, 0.05]) - ee
        steps = np.arange(1, self.horizon + 1)[:, None]
        remaining = np.clip(delta[None] - 0.02 * (steps - 1) * delta / max(np.linalg.norm(delta), 1e-6), -1, 1)
        actions = np.zeros((self.horizon, ACTION_DIM), np.float32)
        actions[:, :3] = np.clip(remaining / 0.05, -1, 1) * 0.5
        actions[:, 6] = np.where(np.linalg.norm(remaining, axis=-1) < 0.1, 1.0, -1.0)
        state = np.zeros(STATE_DIM, np.float32)
        state[:3] = ee
        state[6] = -1.0
        sample.update(
            state=state,
            ee_pos=ee.astype(np.float32),
            actions=actions,
            tokenized_prompt=np.concatenate([[2], rng.integers(3, 64, self.prompt_len - 1)]).astype(np.int32),
            tokenized_prompt_mask=(np.arange(self.prompt_len) < self.prompt_len // 2),
        )
        return sample
