"""Real-robot folders (RGB PNG, 16-bit depth PNG, intrinsics, per-frame extrinsics, EE poses, actions) import
into the dataset format; invalid (zero) depth stays invalid; missing pieces are named."""

import json

import numpy as np
import pytest
from PIL import Image

from pointmap_jax import geometry as geo
from pointmap_jax.data import schema
from pointmap_jax.data.dataset import DemoDataset
from pointmap_jax.data.import_rgbd import import_folder

H, W, T = 6, 8, 3


def _write_episode(folder, rng, *, depth_scale=1.0):
    folder.mkdir(parents=True)
    k = [[60.0, 0.0, W / 2], [0.0, 60.0, H / 2], [0.0, 0.0, 1.0]]
    static = np.eye(4)
    static[:3, 3] = [-0.5, 0.3, 0.6]
    meta = {"language_instruction": "put the cup in the sink", "task": "real_pnp",
            "intrinsics": {c: k for c in schema.CAMERAS},
            "cam_to_base": {c: static.tolist() for c in ("agentview_left", "agentview_right")}}  # fmt: skip
    (folder / "meta.json").write_text(json.dumps(meta))
    wrist = np.tile(np.eye(4, dtype=np.float32), (T, 1, 1))
    wrist[:, :3, 3] = rng.normal(size=(T, 3))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))
    np.savez(folder / "steps.npz", ee_pos=rng.normal(size=(T, 3)), ee_quat=quat, joint_pos=rng.normal(size=(T, 7)),
             gripper=np.full((T, 1), 0.04), action=rng.normal(size=(T, 7)) * 3, cam_to_base_wrist=wrist)  # fmt: skip
    depths = {}
    for cam in schema.CAMERAS:
        (folder / cam / "rgb").mkdir(parents=True)
        (folder / cam / "depth").mkdir(parents=True)
        for t in range(T):
            Image.fromarray(rng.integers(0, 256, (H, W, 3), dtype=np.uint8)).save(folder / cam / "rgb" / f"{t:06d}.png")
            raw = rng.integers(300, 5000, (H, W), dtype=np.uint16)
            raw[0, 0] = raw[2, 3] = 0  # RealSense holes
            Image.fromarray(raw).save(folder / cam / "depth" / f"{t:06d}.png")
            depths[cam, t] = raw
    return depths


def test_import_keeps_depth_and_holes_exact(tmp_path):
    rng = np.random.default_rng(0)
    depths = _write_episode(tmp_path / "src" / "ep0", rng)
    import_folder(tmp_path / "src", tmp_path / "out")
    ds = DemoDataset(tmp_path / "out", horizon=2)
    assert len(ds) == T
    for t in range(T):
        rec = ds.record(t)
        for cam in schema.CAMERAS:
            np.testing.assert_array_equal(rec["observation"][cam]["depth"], depths[cam, t])
    sample = ds[1]
    c = sample["cameras"]["agentview_left"]
    assert c["depth"][0, 0] == 0 and c["depth"][2, 3] == 0
    _, valid = geo.pointmap(c["depth"], c["intrinsics"], c["cam_to_base"], frame="base")
    assert not bool(valid[0, 0]) and not bool(valid[2, 3]) and bool(valid[1, 1])
    assert sample["prompt"] == "put the cup in the sink" and ds.episodes[0]["scene"]["task"] == "real_pnp"
    assert np.abs(ds.index["action"]).max() > 1  # the robot's own action space is kept, not clipped


def test_depth_scale_converts_to_millimetres(tmp_path):
    rng = np.random.default_rng(1)
    depths = _write_episode(tmp_path / "src" / "ep0", rng)
    import_folder(tmp_path / "src", tmp_path / "out", depth_scale_m=0.0001)  # e.g. 0.1 mm units
    got = DemoDataset(tmp_path / "out", horizon=1).record(0)["observation"]["wrist"]["depth"]
    np.testing.assert_array_equal(got, np.round(depths["wrist", 0] / 10.0).astype(np.uint16))


def test_missing_pieces_are_named(tmp_path):
    rng = np.random.default_rng(2)
    _write_episode(tmp_path / "src" / "ep0", rng)
    (tmp_path / "src" / "ep0" / "wrist" / "depth" / "000002.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"wrist/depth/000002.png is missing"):
        import_folder(tmp_path / "src", tmp_path / "out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="No episode folders"):
        import_folder(tmp_path / "empty", tmp_path / "o2")
