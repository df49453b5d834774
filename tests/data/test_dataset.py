"""The demonstration dataset: write -> read is bit-exact, action chunks stop at episode ends, bad steps are
refused naming the episode, step and field, staging survives an interruption, norm-stats checks."""

import json

import numpy as np
import pytest

from pointmap_jax import geometry as geo
from pointmap_jax.data import normalize as norm
from pointmap_jax.data import schema
from pointmap_jax.data.dataset import DatasetWriter, DemoDataset
from pointmap_jax.data.stats import check_outliers, dataset_stats
from pointmap_jax.paths import flatten

SIZE = (6, 8)


def _rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _episode(rng, steps: int, nq: int = 5) -> dict:
    """A valid episode in the record layout: random images, depth with holes (0), rigid calibration."""
    h, w = SIZE
    cams = {}
    for _ in schema.CAMERAS:
        pose = np.tile(np.eye(4, dtype=np.float32), (steps, 1, 1))
        pose[:, :3, :3] = np.stack([_rotation(rng) for _ in range(steps)])
        pose[:, :3, 3] = rng.normal(size=(steps, 3))
        depth = rng.integers(0, 65535, (steps, h, w), dtype=np.uint16)
        depth[:, 0, :3] = 0  # holes stay holes
        k = np.array([[50.0, 0, w / 2], [0, 52.0, h / 2], [0, 0, 1]], np.float32)
        cams[_] = {
            "rgb": rng.integers(0, 256, (steps, h, w, 3), dtype=np.uint8), "depth": depth,
            "intrinsics": np.broadcast_to(k, (steps, 3, 3)).copy(), "cam_to_base": pose,
        }  # fmt: skip
    quat = rng.normal(size=(steps, 4)).astype(np.float32)
    return {
        "observation": {
            **cams, "ee_pos": rng.normal(size=(steps, 3)).astype(np.float32),
            "ee_quat": quat / np.linalg.norm(quat, axis=-1, keepdims=True),
            "joint_pos": rng.normal(size=(steps, 7)).astype(np.float32),
            "gripper": rng.uniform(0, 0.08, (steps, 1)).astype(np.float32),
        },
        "action": rng.uniform(-1, 1, (steps, 7)).astype(np.float32),
        "language_instruction": "open the drawer",
        "sim": {"qpos": rng.normal(size=(steps, nq)).astype(np.float32),
                "qvel": rng.normal(size=(steps, nq - 1)).astype(np.float32)},
    }  # fmt: skip


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    rng = np.random.default_rng(0)
    episodes = [_episode(rng, 4), _episode(rng, 7)]
    root = tmp_path_factory.mktemp("demos")
    writer = DatasetWriter(root, image_size=SIZE)
    for i, ep in enumerate(episodes):
        writer.add_episode(ep, {"seed": [0, i], "success": True, "scene": {"task": "OpenDrawer"}})
    writer.finalize()
    return root, episodes


def test_write_read_round_trip_is_bit_exact(written):
    root, episodes = written
    ds = DemoDataset(root, horizon=3)
    assert len(ds) == 11 and [e["num_steps"] for e in ds.episodes] == [4, 7]
    assert ds.episodes[1]["seed"] == [0, 1] and ds.episodes[1]["first_record"] == 4
    i = 0
    for e, ep in enumerate(episodes):
        for t in range(len(ep["action"])):
            rec = ds.record(i)
            assert (rec["episode_id"], rec["step"], rec["is_first"], rec["is_last"]) == (
                e,
                t,
                t == 0,
                t == len(ep["action"]) - 1,
            )
            for cam in schema.CAMERAS:
                for field in ("rgb", "depth", "intrinsics", "cam_to_base"):
                    got, want = rec["observation"][cam][field], ep["observation"][cam][field][t]
                    assert got.dtype == want.dtype and np.array_equal(got, want), (e, t, cam, field)
            for key in ("ee_pos", "ee_quat", "joint_pos", "gripper"):
                assert np.array_equal(rec["observation"][key], ep["observation"][key][t])
            assert np.array_equal(rec["action"], ep["action"][t])
            assert np.array_equal(rec["sim"]["qpos"], ep["sim"]["qpos"][t])
            assert np.array_equal(rec["sim"]["qvel"], ep["sim"]["qvel"][t])
            i += 1
    sample = ds[5]  # episode 1, step 1
    want = (episodes[1]["observation"]["wrist"]["depth"][1] / 1000.0).astype(np.float32)
    np.testing.assert_array_equal(sample["cameras"]["wrist"]["depth"], want)
    assert sample["cameras"]["wrist"]["depth"][0, 0] == 0.0 and sample["prompt"] == "open the drawer"
    ep = episodes[1]["observation"]
    rot = np.asarray(geo.quat_to_mat(ep["ee_quat"][1]), np.float64)
    want = np.concatenate([ep["ee_pos"][1], _axis_angle_f64(rot), ep["gripper"][1], [0.0]])
    np.testing.assert_allclose(sample["state"], want, atol=1e-5)


def _axis_angle_f64(rot: np.ndarray) -> np.ndarray:
    angle = np.arccos(np.clip((np.trace(rot) - 1) / 2, -1, 1))
    axis = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]]) / (2 * np.sin(angle))
    return axis * angle


def test_action_chunks_stop_at_the_episode_end(written):
    root, episodes = written
    ds = DemoDataset(root, horizon=3)
    first = episodes[0]["action"]
    actions, pad = ds.chunk(1)  # episode 0, step 1: steps 1, 2, 3 all inside
    np.testing.assert_array_equal(actions, first[1:4])
    assert not pad.any()
    actions, pad = ds.chunk(3)  # episode 0's last step: its action, then itself repeated (never episode 1's)
    np.testing.assert_array_equal(actions, first[[3, 3, 3]])
    np.testing.assert_array_equal(pad, [False, True, True])
    actions, pad = ds.chunk(4)  # episode 1, step 0
    np.testing.assert_array_equal(actions, episodes[1]["action"][:3])
    assert ds[3]["action_is_pad"].tolist() == [False, True, True]


@pytest.mark.parametrize(
    ("field", "corrupt", "message"),
    [
        ("cam_to_base", lambda ep: ep["observation"]["agentview_right"]["cam_to_base"].__setitem__((2, 0, 0), np.nan),
         r"episode 1, step 2: field `observation/agentview_right/cam_to_base` contains 1 NaN"),
        ("rotation", lambda ep: ep["observation"]["wrist"]["cam_to_base"][2, :3, :3].__imul__(1.1),
         r"episode 1, step 2: camera wrist: `cam_to_base` rotation is not orthonormal"),
        ("quat", lambda ep: ep["observation"]["ee_quat"].__setitem__((2, 0), 3.0),
         r"episode 1, step 2: field `observation/ee_quat` has norm"),
        ("depth dtype", lambda ep: ep["observation"]["wrist"].__setitem__(
            "depth", ep["observation"]["wrist"]["depth"].astype(np.float32)),
         r"episode 1, step 0: field `observation/wrist/depth` has dtype float32, expected uint16"),
        ("action", lambda ep: ep["action"].__setitem__((2, 6), 4.0),
         r"episode 1, step 2: field `action` leaves \[-1, 1\]"),
        ("missing camera", lambda ep: ep["observation"].pop("agentview_left"),
         r"episode 1, step 0: field `observation/agentview_left` is missing"),
    ],
)  # fmt: skip
def test_a_bad_step_is_refused_naming_it(tmp_path, field, corrupt, message):
    rng = np.random.default_rng(1)
    writer = DatasetWriter(tmp_path, image_size=SIZE)
    writer.add_episode(_episode(rng, 3), {"seed": 0})
    bad = _episode(rng, 3)
    corrupt(bad)
    with pytest.raises(schema.StepError, match=message):
        writer.add_episode(bad, {"seed": 1})
    assert len(writer.staged()) == 1  # nothing of the bad episode was written
    assert sorted(p.name for p in writer.staging.glob("episode_*")) == [
        "episode_000000.array_record",
        "episode_000000.index.npz",
        "episode_000000.json",
    ]


def test_worker_processes_write_the_same_dataset(written, tmp_path):
    root, episodes = written
    writer = DatasetWriter(tmp_path, image_size=SIZE, workers=1)
    for i, ep in enumerate(episodes):
        assert writer.add_episode(ep, {"seed": [0, i], "success": True, "scene": {"task": "OpenDrawer"}}) == i
    writer.flush()
    assert [m["episode_id"] for m in writer.staged()] == [0, 1]
    version_dir = writer.finalize()
    assert [p.name for p in version_dir.glob("*.array_record-*")] == ["kitchen_demos-train.array_record-00000-of-00001"]
    got, want = DemoDataset(version_dir, horizon=2), DemoDataset(root, horizon=2)
    assert len(got) == len(want) == 11 and got.episodes == want.episodes
    for i in range(len(want)):  # (the bytes differ: a proto map's order follows each process's string hashing)
        flat_got, flat_want = flatten(got.record(i)), flatten(want.record(i))
        assert flat_got.keys() == flat_want.keys()
        for key, value in flat_want.items():
            assert np.array_equal(flat_got[key], value), (i, key)


def test_float_depth_checks_before_quantisation():
    with pytest.raises(schema.StepError, match="NaN/inf; mark holes with 0"):
        schema.check_depth_m(np.array([[1.0, np.nan]]), where="episode 3 camera wrist")
    with pytest.raises(schema.StepError, match=r"exceeds 65\.535 m"):
        schema.check_depth_m(np.array([[850.0]]), where="x")
    np.testing.assert_array_equal(schema.depth_to_mm(np.array([0.0, 0.0004, 0.0016, 1.2345])), [0, 0, 2, 1234])


def test_staged_episodes_survive_an_interruption(tmp_path):
    rng = np.random.default_rng(2)
    DatasetWriter(tmp_path, image_size=SIZE).add_episode(_episode(rng, 2), {"seed": 7})
    (tmp_path / "_staging" / "episode_000001.array_record.tmp").write_bytes(b"cut off mid-write")
    (tmp_path / "_staging" / "episode_000001.index.npz").write_bytes(b"no JSON: never committed")
    resumed = DatasetWriter(tmp_path, image_size=SIZE)  # a new process picking the collection up
    assert sorted(p.name for p in resumed.staging.glob("episode_000001*")) == []  # the uncommitted parts are gone
    assert [m["seed"] for m in resumed.staged()] == [7]
    assert resumed.add_episode(_episode(rng, 2), {"seed": 8}) == 1
    with pytest.raises(ValueError, match="was started with"):
        DatasetWriter(tmp_path, image_size=(4, 4))
    resumed.finalize()
    assert len(DemoDataset(tmp_path, horizon=2)) == 4
    with pytest.raises(FileExistsError, match="already holds a finished dataset"):
        DatasetWriter(tmp_path, image_size=SIZE)
    with pytest.raises(FileNotFoundError, match=r"pointmap_jax\.sim\.collect"):
        DemoDataset(tmp_path / "nowhere", horizon=2)


def test_norm_stats_flag_constant_dims_and_outliers(tmp_path):
    rng = np.random.default_rng(3)
    state = rng.normal(size=(1000, 3))
    state[:, 1] = 0.25  # near-constant, not padding
    state[:, 2] = 0.0  # padding: all zero, harmless
    actions = rng.uniform(-1, 1, (1000, 2))
    actions[17, 0] = 40.0  # a glitch
    stats = dataset_stats(state, actions)
    problems = norm.check_stats(stats) + check_outliers(actions, stats["actions"], "actions")
    assert any(p.startswith("state[1]: near-constant") for p in problems)
    assert not any(p.startswith("state[2]") for p in problems)
    assert any(p.startswith("actions[0]: 1 value(s)") for p in problems)
    assert not any(p.startswith("actions[1]") for p in problems)
    np.testing.assert_allclose(stats["state"].q99[0], np.quantile(state[:, 0], 0.99), rtol=1e-6)
    path = norm.save_norm_stats(stats, tmp_path / "norm_stats.json")
    assert set(json.loads(path.read_text())["norm_stats"]) == {"state", "actions"}
