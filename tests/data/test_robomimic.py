"""robomimic / RoboCasa HDF5: a file written here with h5py in robomimic's layout from one of our kitchens
(MuJoCo's OpenGL renderer for RGB, depth and segmentation; depth stored as robosuite stores it, normalised
z-buffer values, rows bottom-first) imports with metric depth and calibration that put the counter where the
model says it is, from the agent-view cameras and the moving wrist camera; malformed files are refused by name;
train.py trains on an import."""

import json
import pathlib

import h5py
import mujoco
import numpy as np
import pytest

from pointmap_jax.data import schema
from pointmap_jax.data.dataset import DemoDataset
from pointmap_jax.data.import_robomimic import HDF5FormatError, import_file
from pointmap_jax.geometry import pointmap
from pointmap_jax.sim.kitchen import build_kitchen
from pointmap_jax.sim.panda import HOME_QPOS
from tests.data.imported import train_two_steps

XDIST_GROUP = "data_import"  # with test_lerobot: the two train.py runs share one compiled training step
OURS = {"base_body": "panda_link0", "ee_site": "panda_ee", "image_convention": "opengl",
        "camera_map": {"agentview_left": "left", "agentview_right": "right", "wrist": "panda_wrist"}}  # fmt: skip
COUNTER = "counter_right"  # the counter slab beside the drawer, in front of the robot


def _look_at(eye, target) -> str:
    """MJCF xyaxes of a camera at `eye` looking at `target` (MuJoCo cameras look along -z, +y up)."""
    forward = np.subtract(target, eye) / np.linalg.norm(np.subtract(target, eye))
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return " ".join(f"{v:.6f}" for v in (*right, *up))


def _scene_xml() -> str:
    """Our kitchen's MJCF plus two world cameras (robosuite's agent views are MJCF cameras)."""
    xml = build_kitchen(None, objects=False).xml
    target = (0.3, -1.9, 0.92)
    cameras = "".join(
        f'<camera name="{name}" pos="{eye[0]} {eye[1]} {eye[2]}" xyaxes="{_look_at(eye, target)}" fovy="60"/>'
        for name, eye in (("left", (-0.6, -1.3, 1.6)), ("right", (-0.5, -2.4, 1.5)))
    )
    head, tail = xml.rsplit("</worldbody>", 1)
    return f"{head}{cameras}</worldbody>{tail}"


def _arm_poses(model: mujoco.MjModel, steps: int) -> np.ndarray:
    """qpos [steps, nq]: the home pose with the shoulder and elbow swept, so the wrist camera moves."""
    qpos = np.tile(model.qpos0, (steps, 1))
    for t in range(steps):
        for j, angle in enumerate(HOME_QPOS):
            qpos[t, model.jnt_qposadr[model.joint(f"panda_joint{j + 1}").id]] = angle
        qpos[t, model.jnt_qposadr[model.joint("panda_joint1").id]] += 0.25 * t
        qpos[t, model.jnt_qposadr[model.joint("panda_joint4").id]] += 0.2 * t
    return qpos


def write_robomimic(path: pathlib.Path, *, steps: int = 3, size: tuple[int, int] = (48, 64), demos: int = 1) -> dict:
    """Writes `path` in robomimic's layout; returns the ground truth (segmentation, counter top) for the test."""
    xml = _scene_xml()
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    h, w = size
    renderer = mujoco.Renderer(model, h, w)
    near, far = model.vis.map.znear * model.stat.extent, model.vis.map.zfar * model.stat.extent
    qpos = _arm_poses(model, steps)
    truth = {"seg": {}, "counter": model.geom(COUNTER).id}
    with h5py.File(path, "w") as f:
        f.create_group("data").attrs["env_args"] = json.dumps({"env_name": "KitchenFromHere", "type": 1})
        for d in range(demos):
            demo = f.create_group(f"data/demo_{d}")
            demo.attrs["model_file"] = xml
            demo.attrs["ep_meta"] = json.dumps({"lang": "close the drawer", "layout_id": 0, "style_id": 0})
            states = np.concatenate([np.zeros((steps, 1)), qpos, np.zeros((steps, model.nv))], axis=1)
            demo.create_dataset("states", data=states)
            demo.create_dataset("actions", data=np.random.default_rng(d).uniform(-1, 1, (steps, 12)))
            images = {cam: [] for cam in ("left", "right", "panda_wrist")}
            depths = {cam: [] for cam in images}
            for t in range(steps):
                data.qpos[:] = qpos[t]
                mujoco.mj_forward(model, data)
                for cam in images:
                    renderer.update_scene(data, cam)
                    images[cam].append(renderer.render()[::-1].copy())  # OpenGL rows: bottom first
                    renderer.enable_depth_rendering()
                    renderer.update_scene(data, cam)
                    metres = renderer.render().astype(np.float64)
                    renderer.disable_depth_rendering()
                    zbuffer = np.where(metres >= far * 0.999, 1.0, (1.0 - near / metres) / (1.0 - near / far))
                    depths[cam].append(zbuffer[::-1, :, None].astype(np.float32))
                    renderer.enable_segmentation_rendering()
                    renderer.update_scene(data, cam)
                    seg = renderer.render()
                    renderer.disable_segmentation_rendering()
                    geom = np.where(seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM, seg[..., 0], -1)
                    truth["seg"].setdefault(cam, []).append(geom)
            for cam in images:
                demo.create_dataset(f"obs/{cam}_image", data=np.stack(images[cam]))
                demo.create_dataset(f"obs/{cam}_depth", data=np.stack(depths[cam]))
            fingers = [model.jnt_qposadr[model.joint(n).id] for n in ("panda_finger_left", "panda_finger_right")]
            demo.create_dataset("obs/robot0_joint_pos", data=qpos[:, [model.jnt_qposadr[model.joint(
                f"panda_joint{j}").id] for j in range(1, 8)]])  # fmt: skip
            demo.create_dataset("obs/robot0_gripper_qpos", data=qpos[:, fingers])
    renderer.close()
    base = model.body("panda_link0").id
    mujoco.mj_forward(model, data)
    slab = model.geom(COUNTER).id
    base_rot = data.xmat[base].reshape(3, 3)
    truth["counter_top_base"] = base_rot.T @ (data.geom_xpos[slab] + [0, 0, model.geom_size[slab][2]] - data.xpos[base])
    truth["counter_half_size"] = model.geom_size[slab]
    world_from_base, world_from_slab = np.eye(4), np.eye(4)
    world_from_base[:3, :3], world_from_base[:3, 3] = base_rot, data.xpos[base]
    world_from_slab[:3, :3], world_from_slab[:3, 3] = data.geom_xmat[slab].reshape(3, 3), data.geom_xpos[slab]
    truth["slab_from_base"] = np.linalg.inv(world_from_slab) @ world_from_base
    return truth


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("robomimic") / "demo.hdf5"
    return path, write_robomimic(path)


def test_pointmaps_put_the_counter_where_the_model_says(recorded, tmp_path):
    path, truth = recorded
    dataset = DemoDataset(import_file(path, tmp_path / "out", **OURS), horizon=1)
    assert len(dataset) == 3 and dataset.episodes[0]["num_steps"] == 3
    wrist_poses = []
    for t in range(3):
        record = dataset.record(t)
        assert record["language_instruction"] == b"close the drawer"
        for cam, theirs in OURS["camera_map"].items():
            frame = record["observation"][cam]
            assert frame["rgb"].shape == (48, 64, 3)
            points, valid = pointmap(schema.depth_to_m(frame["depth"]), frame["intrinsics"], frame["cam_to_base"],
                                     frame="base")  # fmt: skip
            points, valid = np.asarray(points), np.asarray(valid)
            on_counter = (truth["seg"][theirs][t] == truth["counter"]) & valid
            assert on_counter.sum() >= 20, (cam, t, on_counter.sum())
            # every counter pixel lies on the slab (its top face or, at grazing views, its front edge) and most
            # on the top face: the box's pose is the model's
            slab = np.abs(points[on_counter] @ truth["slab_from_base"][:3, :3].T + truth["slab_from_base"][:3, 3])
            assert (slab <= truth["counter_half_size"] + 5e-3).all(axis=1).mean() >= 0.98, (cam, t)
            height_err = np.abs(points[on_counter][:, 2] - truth["counter_top_base"][2])
            assert np.median(height_err) < 2e-3, (cam, t)
        wrist_poses.append(record["observation"]["wrist"]["cam_to_base"])
    assert np.linalg.norm(wrist_poses[2][:3, 3] - wrist_poses[0][:3, 3]) > 0.05  # per-step wrist extrinsics
    written = np.random.default_rng(0).uniform(-1, 1, (3, 12))[:, :7]  # the arm + gripper part of 12-D actions
    np.testing.assert_allclose([dataset.record(t)["action"] for t in range(3)], written, rtol=1e-6)


def test_malformed_files_are_refused_by_name(recorded, tmp_path):
    path, _ = recorded
    out = iter(tmp_path / f"out{i}" for i in range(10))
    with pytest.raises(HDF5FormatError, match=r"'nowhere'.*--camera-map"):
        import_file(path, next(out), **{**OURS, "camera_map": {**OURS["camera_map"], "wrist": "nowhere"}})
    with pytest.raises(HDF5FormatError, match=r"site 'tcp'.*--ee-site"):
        import_file(path, next(out), **{**OURS, "ee_site": "tcp"})
    copy = tmp_path / "edited.hdf5"
    copy.write_bytes(path.read_bytes())
    with h5py.File(copy, "a") as f:
        del f["data/demo_0/obs/left_depth"]
        f["data/demo_0/obs/left_depth"] = np.full((3, 48, 64, 1), 1.7, np.float32)  # metres, not normalised
    with pytest.raises(HDF5FormatError, match=r"left.*not robosuite's normalised.*--depth metres"):
        import_file(copy, next(out), **OURS)
    with h5py.File(copy, "a") as f:
        del f["data/demo_0"].attrs["model_file"]
    with pytest.raises(HDF5FormatError, match="model_file"):
        import_file(copy, next(out), **OURS)
    with pytest.raises(HDF5FormatError, match="--action-slice 0:9 gives 9"):
        import_file(path, next(out), **{**OURS, "action_slice": (0, 9)})
    truncated = tmp_path / "truncated.hdf5"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(HDF5FormatError, match="truncated"):
        import_file(truncated, next(out), **OURS)


def test_train_py_trains_on_an_imported_file(tmp_path):
    write_robomimic(tmp_path / "demo.hdf5", steps=6, size=(64, 64), demos=2)
    imported = import_file(tmp_path / "demo.hdf5", tmp_path / "imported", **OURS).parents[1]
    train_two_steps(imported, tmp_path, "robomimic")
