"""The grain loader on the committed kitchen demos: deterministic in (seed, step), resumable mid-run, each
process reads its own slice of the global batch, chunks carry the episode's future actions."""

import pathlib

import numpy as np
import pytest

from pointmap_jax.data import normalize as norm
from pointmap_jax.data.dataset import DemoDataset
from pointmap_jax.data.loader import Loader
from pointmap_jax.models.tokenizer import WordHashTokenizer
from pointmap_jax.training.config import KITCHEN_CAMERA_SLOTS

DEBUG_DATA = pathlib.Path(__file__).resolve().parents[2] / "data" / "kitchen_debug"


@pytest.fixture(scope="module")
def dataset():
    words = WordHashTokenizer(16)
    return DemoDataset(DEBUG_DATA, horizon=10, tokenize=lambda prompt, state: words.tokenize(prompt))


def _loader(dataset, **kw):
    stats = {
        "state": norm.compute_stats(dataset.index["state"]),
        "actions": norm.compute_stats(dataset.index["action"]),
    }
    return Loader(dataset, global_batch=4, seed=5, camera_slots=KITCHEN_CAMERA_SLOTS, stats=stats, quantile=True,
                  action_dim=8, **kw)  # fmt: skip


def _equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_iterated_batches_are_the_step_functions_and_resume(dataset):
    loader = _loader(dataset)
    run = list(loader.iterate(0, 5, num_threads=2))
    assert all(_equal(run[s], loader.batch(s)) for s in range(5))
    resumed = list(loader.iterate(3, 5, num_threads=2))
    assert _equal(resumed[0], run[3]) and _equal(resumed[1], run[4])
    assert not _equal(run[0], run[1])
    assert run[0]["image/base_0_rgb"].dtype == np.uint8 and run[0]["actions"].shape == (4, 10, 8)


def test_processes_split_the_global_batch(dataset):
    whole = _loader(dataset).batch(2)
    parts = [_loader(dataset, process_index=p, process_count=2).batch(2) for p in range(2)]
    for key, value in whole.items():
        np.testing.assert_array_equal(np.concatenate([p[key] for p in parts]), value)


def test_samples_chunk_their_own_episode(dataset):
    for meta in dataset.episodes:
        last = meta["first_record"] + meta["num_steps"] - 1
        sample = dataset[last]
        assert sample["episode_id"] == meta["episode_id"] and sample["step"] == meta["num_steps"] - 1
        np.testing.assert_array_equal(sample["actions"], np.repeat(dataset.index["action"][last][None], 10, 0))
        assert sample["action_is_pad"][1:].all() and not sample["action_is_pad"][0]
        assert sample["prompt"] == meta["language_instruction"]
