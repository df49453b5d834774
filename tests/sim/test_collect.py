"""Collected demonstrations: the collector end to end (with an interruption and resume), the physical sanity of
stored calibration (counter-top pixels land at the counter's height), and viewpoint re-rendering from the
stored simulator state, offline and in the training loader."""

import functools
import json
import pathlib

import jax
import numpy as np
import pytest

from pointmap_jax import geometry as geo
from pointmap_jax.data import normalize as norm
from pointmap_jax.data import schema
from pointmap_jax.data.dataset import DatasetWriter, DemoDataset
from pointmap_jax.data.loader import Loader
from pointmap_jax.models.tokenizer import WordHashTokenizer
from pointmap_jax.sim import cameras as rig
from pointmap_jax.sim import collect as collect_mod
from pointmap_jax.sim import fixtures as fx
from pointmap_jax.sim.renderer import render
from pointmap_jax.sim.rerender import OnlineRerender, family_env, jittered_poses, rerender_episode
from pointmap_jax.training.config import KITCHEN_CAMERA_SLOTS

DEBUG_DATA = pathlib.Path(__file__).resolve().parents[2] / "data" / "kitchen_debug"
COUNTER_GEOMS = ("counter_left", "counter_right", "counter_sink_front")


@pytest.fixture(scope="module")
def demos() -> DemoDataset:
    return DemoDataset(DEBUG_DATA, horizon=10)


# The tiny study (tests/tools/test_study.py) collects with the same tasks, size and batch: in one worker the
# collection programs compile once.
XDIST_GROUP = "kitchen_small"
TASKS = ["CloseDrawer", "TurnOnMicrowave"]


def test_collector_resumes_an_interrupted_collection(tmp_path, monkeypatch):
    out = tmp_path / "demos"

    def interrupted(self, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(DatasetWriter, "finalize", interrupted)
    with pytest.raises(KeyboardInterrupt):
        collect_mod.collect(TASKS, 1, "low", out, image_size=32, batch=2, progress=False)
    staged = DatasetWriter(out, image_size=(32, 32)).staged()
    assert [m["scene"]["task"] for m in staged] == TASKS
    assert all(m["seed"][0] == "collect" for m in staged)  # the collection key stream, never evaluation's
    monkeypatch.undo()
    summary = collect_mod.collect(TASKS, 1, "low", out, image_size=32, batch=2, progress=False)
    for task in TASKS:  # no re-run
        assert summary["tasks"][task] == {"attempts": 1, "successes": 1, "success_rate": 1.0}
    assert 0 < summary["resumed_wall_s"] <= summary["wall_s"]  # the first run's batch counts in the wall time
    assert json.loads((out / "collection.json").read_text())["short"] == {}
    ds = DemoDataset(out, horizon=4)
    assert [e["seed"] for e in ds.episodes] == [m["seed"] for m in staged]
    # The demos' states and actions stay those the collector recorded when the golden was written (the same
    # command with the IK's posture term, 03d8241; the same step counts as before the term, other joint paths).
    # Within 1e-4, not bit for bit: XLA compiles the CPU program for the host's vector units, and on an AVX2-only
    # host (no AVX-512) the same commit's qpos differ from the golden by up to 1.15e-5 after 23 steps (4 of 540
    # values over 1e-5); what the golden guards against, a changed expert, controller or reset, moves far more.
    golden = np.load(pathlib.Path(__file__).parent / "golden" / "collector_trajectories.npz")
    for e in ds.episodes:
        records = [ds.record(i) for i in range(e["first_record"], e["first_record"] + e["num_steps"])]
        task = e["scene"]["task"]
        np.testing.assert_allclose(np.stack([r["sim"]["qpos"] for r in records]), golden[f"{task}_qpos"], atol=1e-4)
        np.testing.assert_allclose(np.stack([r["action"] for r in records]), golden[f"{task}_action"], atol=1e-4)
    last = ds.record(len(ds) - 1)
    assert last["is_last"] and last["is_terminal"] and not ds.record(0)["is_terminal"]
    assert ds[0]["prompt"].startswith("close")


def _counter_mask(env, scene, record, camera_poses, cam: str) -> np.ndarray:
    """Pixels of `cam` that see a counter-top face, from a geom-id render of the stored state."""
    ids = _geom_ids(env, scene["image_size"])(
        rig.CAMERAS.index(cam), np.float32(rig.FOVY_DEG[cam]), env.tasks.index(scene["task"]), scene["variant"],
        np.asarray(scene["mount_pos"], np.float32), scene["palette"], camera_poses, record["sim"]["qpos"],
        record["sim"]["qvel"],
    )  # fmt: skip
    return np.isin(np.asarray(ids), [env.mj_model.geom(g).id for g in COUNTER_GEOMS])


@functools.lru_cache
def _geom_ids(env, size: int):
    """jit: the geom ids [size, size] camera `i` (traced, with its fovy: one program for every camera) sees."""

    def ids(i, fovy, task, variant, mount_pos, palette, camera_poses, qpos, qvel):
        state = env.pose_from_qpos(env.state_from_record(task, variant, mount_pos, palette, camera_poses, qpos, qvel))
        pos, rot, _ = env.camera_world_poses(state)
        return render(env.scene, state.data.geom_xpos, state.data.geom_xmat, pos[i], rot[i], fovy, size, size)[2]

    return jax.jit(ids)


def test_stored_calibration_puts_the_counter_top_at_its_height(demos):
    """Pointmaps recomputed from stored depth, intrinsics and cam_to_base only (no simulator), for the first and
    last step of every debug episode: counter-top pixels lie at the counter's height in the base frame."""
    top_in_base = fx.COUNTER_TOP_M - rig.MOUNT_HEIGHT_M
    for meta in demos.episodes:
        scene = meta["scene"]
        env = family_env(scene["family"], scene["image_size"])
        poses = np.stack([np.asarray(meta["camera"]["poses_mount_mujoco"][n], np.float32) for n in rig.THIRD_PERSON])
        for t in (0, meta["num_steps"] - 1):
            record = demos.record(meta["first_record"] + t)
            for cam in rig.THIRD_PERSON:
                c = record["observation"][cam]
                points, valid = geo.pointmap(schema.depth_to_m(c["depth"]), c["intrinsics"], c["cam_to_base"],
                                             frame="base")  # fmt: skip
                points = np.asarray(points)
                world = points + np.asarray(scene["mount_pos"])  # the base frame is the mount's, unrotated
                top = _counter_mask(env, scene, record, poses, cam) & np.asarray(valid)
                top &= world[..., 0] > 0.01  # the top face, not the slab's front face at world x = 0
                top &= np.abs(world[..., 1] - env.spec.layout.sink_y) > fx.SINK_HALF_Y + 0.025
                assert top.sum() > 10, (meta["episode_id"], t, cam)
                assert np.abs(points[top][:, 2] - top_in_base).max() < 5e-3, (meta["episode_id"], t, cam)


def test_rerendering_the_stored_state_reproduces_the_stored_frames(demos):
    meta = demos.episodes[-1]
    again = rerender_episode(demos, meta["episode_id"])
    for t in range(meta["num_steps"]):
        record = demos.record(meta["first_record"] + t)
        for cam in rig.CAMERAS:
            for field in ("depth", "rgb", "cam_to_base", "intrinsics"):
                assert np.array_equal(again[cam][field][t], record["observation"][cam][field]), (t, cam, field)
        assert np.array_equal(again["ee_pos"][t], record["observation"]["ee_pos"])


def test_rerendering_from_a_jittered_pose_shows_the_same_scene_differently(demos):
    meta = demos.episodes[0]
    stored = np.stack([np.asarray(meta["camera"]["poses_mount_mujoco"][n], np.float32) for n in rig.THIRD_PERSON])
    fresh = jittered_poses(jax.random.key(11), "high")
    assert np.abs(fresh[:, :3, 3] - stored[:, :3, 3]).max() > 0.02
    moved = rerender_episode(demos, meta["episode_id"], fresh)
    record = demos.record(meta["first_record"])
    for cam in rig.THIRD_PERSON:
        changed = moved[cam]["depth"][0] != record["observation"][cam]["depth"]
        assert changed.mean() > 0.2, cam
        c = {k: moved[cam][k][0] for k in ("depth", "intrinsics", "cam_to_base")}
        points, valid = geo.pointmap(schema.depth_to_m(c["depth"]), c["intrinsics"], c["cam_to_base"], frame="base")
        top = _counter_mask(family_env("kitchen", meta["scene"]["image_size"]), meta["scene"], record, fresh, cam)
        world = np.asarray(points) + np.asarray(meta["scene"]["mount_pos"])
        top &= np.asarray(valid) & (world[..., 0] > 0.01)
        top &= np.abs(world[..., 1] - family_env("kitchen", 64).spec.layout.sink_y) > fx.SINK_HALF_Y + 0.025
        assert np.abs(np.asarray(points)[top][:, 2] - (fx.COUNTER_TOP_M - rig.MOUNT_HEIGHT_M)).max() < 5e-3
    # the wrist camera rides on the hand: unchanged by moving the third-person cameras
    assert np.array_equal(moved["wrist"]["rgb"][0], record["observation"]["wrist"]["rgb"])


def test_online_rerendering_gives_the_sampled_steps_fresh_views(demos):
    """OnlineRerender against the whole-episode re-renderer (itself checked against the stored frames): each
    chosen sample shows its step from the poses drawn for its (step, slot); the wrist camera is kept."""
    meta = demos.episodes[0]
    t = meta["num_steps"] // 2
    sample = demos[meta["first_record"] + t]
    samples = [{**sample, "batch_step": 7, "batch_slot": j} for j in (0, 1)]  # the same step in two slots
    never = OnlineRerender(demos.episodes, probability=0.0, jitter="high", seed=3)
    assert all(a is b for a, b in zip(never(samples), samples, strict=True))
    always = OnlineRerender(demos.episodes, probability=1.0, jitter="high", seed=3, chunk=4)
    out = always(samples)
    chosen, poses = always.draw(7, np.asarray([0, 1]))
    assert chosen.all() and np.abs(poses[0, :, :3, 3] - poses[1, :, :3, 3]).max() > 0.01
    want = rerender_episode(demos, meta["episode_id"], poses[0])
    got = out[0]["cameras"]
    for cam in rig.THIRD_PERSON:
        depth_mm = schema.depth_to_mm(got[cam]["depth"])
        assert np.abs(depth_mm.astype(int) - want[cam]["depth"][t]).max() <= 1, cam
        assert np.abs(got[cam]["rgb"].astype(int) - want[cam]["rgb"][t]).max() <= 1, cam
        np.testing.assert_allclose(got[cam]["cam_to_base"], want[cam]["cam_to_base"][t], atol=1e-6)
        np.testing.assert_array_equal(got[cam]["intrinsics"], want[cam]["intrinsics"][t])
        for j in range(2):  # both slots differ from the stored view, and from each other
            assert (out[j]["cameras"][cam]["depth"] != sample["cameras"][cam]["depth"]).mean() > 0.2, (j, cam)
        assert (out[1]["cameras"][cam]["depth"] != got[cam]["depth"]).mean() > 0.1, cam
    assert all(o["cameras"]["wrist"] is sample["cameras"]["wrist"] for o in out)
    again = always(samples)  # a pure function of (seed, step, slot)
    assert all(np.array_equal(a["cameras"][c]["rgb"], b["cameras"][c]["rgb"]) for a, b in zip(again, out, strict=True)
               for c in rig.THIRD_PERSON)  # fmt: skip
    with pytest.raises(ValueError, match="no simulator scene"):
        OnlineRerender([{"episode_id": 0}], probability=0.5, jitter="low", seed=0)


def test_loader_rerenders_the_drawn_slots_of_each_batch():
    words = WordHashTokenizer(16)
    dataset = DemoDataset(DEBUG_DATA, horizon=10, tokenize=lambda prompt, state: words.tokenize(prompt))
    index = dataset.index
    stats = {"state": norm.compute_stats(index["state"]), "actions": norm.compute_stats(index["action"])}
    rerender = OnlineRerender(dataset.episodes, probability=0.5, jitter="low", seed=1, chunk=4)
    kw = dict(global_batch=4, seed=2, camera_slots=KITCHEN_CAMERA_SLOTS, stats=stats, quantile=True, action_dim=8)
    plain, augmented = Loader(dataset, **kw), Loader(dataset, augment_samples=rerender, **kw)
    iterated = list(augmented.iterate(0, 3, num_threads=2))
    seen = set()
    for step in range(3):
        batch, reference = augmented.batch(step), plain.batch(step)
        assert all(np.array_equal(batch[k], iterated[step][k]) for k in batch)  # grain's batches are the same
        chosen, _ = rerender.draw(step, np.arange(4))
        seen |= set(chosen.tolist())
        for slot in ("base_0_rgb", "right_wrist_0_rgb"):  # the third-person cameras
            differs = (batch[f"image/{slot}"] != reference[f"image/{slot}"]).any(axis=(1, 2, 3))
            np.testing.assert_array_equal(differs, chosen)
        np.testing.assert_array_equal(batch["image/left_wrist_0_rgb"], reference["image/left_wrist_0_rgb"])
        np.testing.assert_array_equal(batch["actions"], reference["actions"])
    assert seen == {False, True}
