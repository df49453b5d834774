"""On-device augmentation keeps RGB, depth and calibration consistent: every augmented pixel lifts (with the
augmented K and cam_to_base) to the source pixel it was sampled from: same depth, bilinear colour."""

import jax
import numpy as np
import pytest

from pointmap_jax import geometry as geo
from pointmap_jax.data.augment import AugmentConfig, augment_batch
from pointmap_jax.data.synthetic import SyntheticKitchen

SIZE = 64


@pytest.fixture(scope="module")
def augmented():
    ds = SyntheticKitchen(4, image_size=SIZE, horizon=2, prompt_len=4, seed=3)
    samples = [ds[i] for i in range(4)]
    batch = {}
    for slot, cam in (("base_0_rgb", "agentview_left"), ("left_wrist_0_rgb", "wrist")):
        for field, key in (
            ("rgb", "image"),
            ("depth", "depth"),
            ("intrinsics", "intrinsics"),
            ("cam_to_base", "cam_to_base"),
        ):
            batch[f"{key}/{slot}"] = np.stack([s["cameras"][cam][field] for s in samples])
    batch["image/base_0_rgb"][:, :4] = 0  # paint a band black and punch depth holes under it
    batch["depth/base_0_rgb"][:, :4] = 0.0
    no_colour = AugmentConfig(brightness=0.0, contrast=0.0, saturation=0.0)
    out = jax.jit(lambda k, b: augment_batch(k, b, no_colour))(jax.random.key(0), batch)
    return batch, jax.device_get(out)


def _bilinear(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """float64 bilinear sample of image [H, W, C] at pixel coordinates (u, v), clamped at the border."""
    h, w = image.shape[:2]
    u, v = np.clip(u, 0, w - 1), np.clip(v, 0, h - 1)
    u0, v0 = np.minimum(np.floor(u).astype(int), w - 2), np.minimum(np.floor(v).astype(int), h - 2)
    a, b = (u - u0)[..., None], (v - v0)[..., None]
    img = image.astype(np.float64)
    return ((1 - a) * (1 - b) * img[v0, u0] + a * (1 - b) * img[v0, u0 + 1] + (1 - a) * b * img[v0 + 1, u0]
            + a * b * img[v0 + 1, u0 + 1])  # fmt: skip


def test_augmented_pixels_lift_onto_the_scene(augmented):
    """Lift each augmented pixel with the augmented (depth, K', cam_to_base'), project it into the original
    camera (float64): it lands on the source pixel whose depth it carries and whose colour it interpolates."""
    batch, out = augmented
    for i in range(4):
        depth = out["depth/base_0_rgb"][i]
        points, valid = geo.pointmap(depth, out["intrinsics/base_0_rgb"][i], out["cam_to_base/base_0_rgb"][i],
                                     frame="base")  # fmt: skip
        points, valid = np.asarray(points, np.float64), np.asarray(valid)
        assert 0.6 < valid.mean() < 1.0  # a 5% crop, a small roll and the band of holes
        pose = batch["cam_to_base/base_0_rgb"][i].astype(np.float64)
        k = batch["intrinsics/base_0_rgb"][i].astype(np.float64)
        cam = (points[valid] - pose[:3, 3]) @ pose[:3, :3]  # base -> original camera
        uv = cam @ k.T
        u, v = uv[:, 0] / uv[:, 2], uv[:, 1] / uv[:, 2]
        src = batch["depth/base_0_rgb"][i][np.round(v).astype(int), np.round(u).astype(int)]
        exact = np.abs(u - np.round(u) - 0.5) > 1e-3  # away from rounding ties
        exact &= np.abs(v - np.round(v) - 0.5) > 1e-3
        np.testing.assert_array_equal(depth[valid][exact], src[exact])
        want = _bilinear(batch["image/base_0_rgb"][i], u, v)
        assert np.abs(out["image/base_0_rgb"][i][valid].astype(float) - want).max() <= 1.0 + 1e-6


def test_holes_stay_holes_and_depth_is_never_blended(augmented):
    batch, out = augmented
    original = set(np.unique(batch["depth/base_0_rgb"]))
    assert set(np.unique(out["depth/base_0_rgb"])) <= original | {0.0}
    black = out["image/base_0_rgb"].sum(-1) == 0
    assert (out["depth/base_0_rgb"][black] == 0).mean() > 0.95


def test_wrist_camera_gets_no_geometric_augmentation(augmented):
    batch, out = augmented
    for field in ("image", "depth", "intrinsics", "cam_to_base"):
        np.testing.assert_array_equal(out[f"{field}/left_wrist_0_rgb"], batch[f"{field}/left_wrist_0_rgb"])
    assert not np.array_equal(out["intrinsics/base_0_rgb"], batch["intrinsics/base_0_rgb"])


def test_colour_jitter_changes_colours_only():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (2, 8, 8, 3), dtype=np.uint8)
    batch = {"image/left_wrist_0_rgb": image}
    out = augment_batch(jax.random.key(1), batch)["image/left_wrist_0_rgb"]
    assert out.dtype == np.uint8 and out.shape == image.shape and not np.array_equal(out, image)
    # no geometry: the brightness order of pixels within a channel is mostly preserved
    corr = np.corrcoef(np.asarray(out, float).ravel(), image.astype(float).ravel())[0, 1]
    assert corr > 0.5
