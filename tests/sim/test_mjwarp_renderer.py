"""MuJoCo Warp behind the kitchen's cameras (`make_env(..., renderer="mjwarp")`, `sim.mjwarp_renderer`): its depth
and geom ids against MuJoCo's own OpenGL renderer, its batched form against one world at a time, and one
evaluation and one collection drawn with it (their physics unchanged; the stored frames re-render exactly with the
renderer their scene records)."""

import jax
import numpy as np
import pytest

from pointmap_jax.data.dataset import DemoDataset
from pointmap_jax.eval import rollout
from pointmap_jax.sim import cameras as rig
from pointmap_jax.sim import collect as collect_mod
from pointmap_jax.sim.rerender import rerender_episode
from tests.eval.test_blind import CONFIG, Spy
from tests.sim.mujoco_reference import world_camera_view

pytest.importorskip("warp", reason="renderer='mjwarp' needs warp-lang (the mjwarp extra; requirements.lock has it)")

# The kitchens, resets and rollout programs of the evaluation and collection tests (tests/eval, test_collect.py):
# compiled once in one worker; only the frames differ.
XDIST_GROUP = "kitchen_small"
SIZE = CONFIG["image_size"]


@pytest.fixture(scope="module")
def env():
    return rollout._env(CONFIG["tasks"], SIZE, "unseen", "B")


@pytest.fixture(scope="module")
def states(env):
    """Two kitchens of different tasks and palettes, cameras at `low` jitter draws."""
    keys = jax.random.split(jax.random.key(11), 2)
    jitter = np.asarray(rig.JITTER["low"], np.float32)
    return rollout.batched_reset(env)(keys, np.arange(2, dtype=np.int32), jitter)


def _views(view, states):
    """jit(vmap): per state, every camera's (rgb, depth, geom id) from MuJoCo Warp, and the camera poses."""

    def one(state):
        state = view.pose_from_qpos(state)
        pos, rot, _ = view.camera_world_poses(state)
        d = state.data
        return view.warp.render(d.geom_xpos, d.geom_xmat, pos, rot, view.episode_rgba(state),
                                view.model(state).geom_size), (pos, rot)  # fmt: skip

    return jax.jit(jax.vmap(one))(states)


def test_depth_and_geom_ids_match_mujoco_and_the_batch_renders_each_world(env, states):
    view = env.with_renderer("mjwarp")
    (rgb, depth, ids), (pos, rot) = (jax.tree.map(np.asarray, x) for x in _views(view, states))
    assert rgb.dtype == np.uint8 and rgb.shape == (2, len(env.cameras), SIZE, SIZE, 3)
    for i in range(2):
        state = jax.tree.map(lambda x, i=i: x[i], states)
        for c, cam in enumerate(env.cameras):
            ref_depth, ref_ids = world_camera_view(env, state, pos[i, c], rot[i, c], rig.FOVY_DEG[cam], SIZE)
            assert (ids[i, c] == ref_ids).mean() >= 0.97 and len(np.unique(ids[i, c][ids[i, c] >= 0])) >= 3, cam
            both = (ids[i, c] >= 0) & (ids[i, c] == ref_ids)
            err = np.abs(depth[i, c] - ref_depth)[both]
            assert np.median(err) < 1e-3 and (err < 0.01).mean() >= 0.98, cam
            assert (depth[i, c][ids[i, c] < 0] == 0).all()  # no hit: invalid depth
        # one world alone (a context of one world) draws what the batch drew for it, up to the float rounding of
        # the poses, computed in another program
        alone_rgb, alone_depth, alone_ids = (
            np.asarray(x)[0] for x in _views(view, jax.tree.map(lambda x: x[None], state))[0]
        )
        assert (alone_ids == ids[i]).mean() >= 0.999 and (alone_rgb == rgb[i]).all(-1).mean() >= 0.999
        np.testing.assert_allclose(alone_depth, depth[i], atol=1e-4)
    assert not np.array_equal(rgb[0], rgb[1])  # per-world palettes and poses


def _requests(renderer: str):
    spy = Spy(reads_images=False)
    episodes = rollout.evaluate(rollout.EvalConfig(**CONFIG, renderer=renderer), spy, progress=False)
    return episodes, spy.requests


def test_an_evaluation_runs_the_same_physics_and_sees_the_same_depth():
    jax_episodes, jax_requests = _requests("jax")
    warp_episodes, warp_requests = _requests("mjwarp")
    outcomes = lambda eps: [(e["task"], e["seed"], e["success"], e["steps"]) for e in eps]
    assert outcomes(jax_episodes) == outcomes(warp_episodes)
    assert all(e["renderer"] == "mjwarp" for e in warp_episodes)
    assert len(warp_requests) == len(jax_requests) > len(jax_episodes)  # a second chunk too
    for a, b in zip(jax_requests, warp_requests, strict=True):
        np.testing.assert_array_equal(a["state"], b["state"])
        for cam, view in b["cameras"].items():
            ref = a["cameras"][cam]
            np.testing.assert_array_equal(ref["cam_to_base"], view["cam_to_base"])
            np.testing.assert_array_equal(ref["intrinsics"], view["intrinsics"])
            assert view["rgb"].dtype == np.uint8 and view["rgb"].any(), cam
            # the project's ray caster matches MuJoCo on these primitive scenes: so must MuJoCo Warp's depth, but at
            # edge pixels (a ray that grazes a geom's silhouette)
            both = (ref["depth"] > 0) & (view["depth"] > 0)
            err = np.abs(ref["depth"] - view["depth"])[both]
            assert both.mean() >= 0.95 and np.median(err) < 1e-3 and (err < 0.01).mean() >= 0.97, cam


def test_a_collection_records_its_renderer_and_re_renders_exactly(tmp_path):
    out = tmp_path / "demos"
    collect_mod.collect(list(CONFIG["tasks"]), 1, "low", out, image_size=SIZE, batch=2, progress=False,
                        renderer="mjwarp")  # fmt: skip
    ds = DemoDataset(out, horizon=4)
    assert [e["scene"]["renderer"] for e in ds.episodes] == ["mjwarp"] * len(CONFIG["tasks"])
    for meta in ds.episodes:
        records = [ds.record(i) for i in range(meta["first_record"], meta["first_record"] + meta["num_steps"])]
        again = rerender_episode(ds, meta["episode_id"])  # through the renderer the scene names
        for cam in rig.CAMERAS:
            np.testing.assert_array_equal(np.stack([r["observation"][cam]["rgb"] for r in records]), again[cam]["rgb"])
            np.testing.assert_array_equal(
                np.stack([r["observation"][cam]["depth"] for r in records]), again[cam]["depth"]
            )
