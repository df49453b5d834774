"""The LeRobot side of tests/data/test_lerobot_reader.py, run by a Python that has `lerobot` (and no JAX):

    python lerobot_side.py read ROOT OUT.npz     LeRobot's own reader -> every frame's features as arrays
    python lerobot_side.py write ROOT IN.npz     LeRobot's own writer (its default depth encoding) <- arrays

Arrays: per camera `rgb_<cam>` uint8 [N, H, W, 3], `depth_<cam>` float32 metres [N, H, W], `intrinsics_<cam>`
[N, 4], `cam_to_base_<cam>` [N, 16]; `ee_pos` [N, 3], `ee_quat` [N, 4], `joint_pos` [N, 7], `gripper` [N, 1],
`state` [N, 8], `action` [N, 7], `episode_index` [N]; `task` (write only).
"""

import sys

import numpy as np

CAMERAS = ("agentview_left", "agentview_right", "wrist")
LOW_DIM = {"ee_pos": 3, "ee_quat": 4, "joint_pos": 7, "gripper": 1}


def read(root: str, out: str) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/pointmap_jax_export", root=root, depth_output_unit="m")
    columns: dict[str, list] = {}
    for i in range(len(ds)):
        item = ds[i]
        row = {"state": item["observation.state"], "action": item["action"], "episode_index": item["episode_index"]}
        row.update({name: item[f"observation.{name}"] for name in LOW_DIM})
        for cam in CAMERAS:
            rgb = item[f"observation.images.{cam}"]  # float [3, H, W] in [0, 1]
            row[f"rgb_{cam}"] = np.rint(rgb.permute(1, 2, 0).numpy() * 255).astype(np.uint8)
            row[f"depth_{cam}"] = item[f"observation.depth.{cam}"].numpy().reshape(rgb.shape[1:])
            row[f"intrinsics_{cam}"] = item[f"observation.intrinsics.{cam}"]
            row[f"cam_to_base_{cam}"] = item[f"observation.cam_to_base.{cam}"]
        for key, value in row.items():
            columns.setdefault(key, []).append(np.asarray(value))
    np.savez(out, **{k: np.stack(v) for k, v in columns.items()})


def write(root: str, source: str) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    arrays = dict(np.load(source))
    n, h, w = arrays["depth_wrist"].shape
    vector = lambda d: {"dtype": "float32", "shape": (d,), "names": None}
    features = {"observation.state": vector(8), "action": vector(7),
                **{f"observation.{name}": vector(d) for name, d in LOW_DIM.items()}}  # fmt: skip
    for cam in CAMERAS:
        features[f"observation.images.{cam}"] = {"dtype": "video", "shape": (h, w, 3),
                                                 "names": ["height", "width", "channels"]}  # fmt: skip
        features[f"observation.depth.{cam}"] = {"dtype": "video", "shape": (h, w, 1),
                                                "names": ["height", "width", "channels"],
                                                "info": {"is_depth_map": True}}  # fmt: skip
        features[f"observation.intrinsics.{cam}"] = vector(4)
        features[f"observation.cam_to_base.{cam}"] = vector(16)
    ds = LeRobotDataset.create("local/written_by_lerobot", fps=20, features=features, root=root, robot_type="panda")
    task = str(arrays["task"])
    episodes = arrays["episode_index"]
    for i in range(n):
        frame = {"task": task, "observation.state": arrays["state"][i], "action": arrays["action"][i]}
        frame.update({f"observation.{name}": arrays[name][i] for name in LOW_DIM})
        for cam in CAMERAS:
            frame[f"observation.images.{cam}"] = arrays[f"rgb_{cam}"][i]
            frame[f"observation.depth.{cam}"] = arrays[f"depth_{cam}"][i][..., None]  # float metres
            frame[f"observation.intrinsics.{cam}"] = arrays[f"intrinsics_{cam}"][i]
            frame[f"observation.cam_to_base.{cam}"] = arrays[f"cam_to_base_{cam}"][i]
        ds.add_frame(frame)
        if i == n - 1 or episodes[i + 1] != episodes[i]:
            ds.save_episode()
    ds.finalize()


if __name__ == "__main__":
    command, root, path = sys.argv[1:]
    {"read": read, "write": write}[command](root, path)
