"""Evaluation and demo collection draw their scenes from disjoint key streams, for every seed and task."""

import itertools

import jax
import numpy as np
import pytest

from pointmap_jax.sim import seeds


def _key_set(stream: str, seed: int, task: str, n: int) -> set[tuple[int, ...]]:
    data = np.asarray(jax.random.key_data(seeds.episode_keys(stream, seed, task, range(n))))
    return {tuple(row) for row in data.reshape(n, -1)}


@pytest.mark.parametrize("task", ["CloseDrawer", "OpenSingleDoor", "PnPCounterToCabinet"])
def test_no_evaluation_key_is_a_demo_key(task):
    """Any collection seed against any evaluation seed (0-3), 200 episodes / attempts each: no reset key is shared,
    so no evaluation episode starts from a demo's scene (the arm noise, fixture state, placement and cameras are
    all drawn from this key)."""
    collect = {s: _key_set("collect", s, task, 200) for s in range(4)}
    evaluate = {s: _key_set("eval", s, task, 200) for s in range(4)}
    for a, b in itertools.product(range(4), repeat=2):
        assert not collect[a] & evaluate[b], (a, b)
    assert len(set().union(*evaluate.values())) == 800  # episodes of one evaluation are distinct too


def test_episode_seed_names_its_stream_and_rejects_unknown_streams():
    assert seeds.episode_seed("eval", 3, "CloseDrawer", 7) == ["eval", 3, seeds.TASK_ORDER.index("CloseDrawer"), 7]
    single = np.asarray(jax.random.key_data(seeds.episode_key("eval", 3, "CloseDrawer", 7)))
    batched = np.asarray(jax.random.key_data(seeds.episode_keys("eval", 3, "CloseDrawer", [7])))[0]
    np.testing.assert_array_equal(single, batched)
    with pytest.raises(ValueError, match="stream must be one of"):
        seeds.episode_key("train", 0, "CloseDrawer", 0)
