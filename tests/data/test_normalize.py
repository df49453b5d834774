"""Normalisation stats: openpi's norm_stats.json schema, (un)normalisation, and the pitfall checker."""

import json

import numpy as np
import pytest

from pointmap_jax.data import normalize as norm


def test_stats_file_round_trip_in_openpi_schema(tmp_path):
    rng = np.random.default_rng(0)
    values = rng.normal(2.0, 3.0, (5000, 4))
    stats = {"state": norm.compute_stats(values), "actions": norm.compute_stats(values[:, :2])}
    path = norm.save_norm_stats(stats, tmp_path / "assets" / "norm_stats.json")
    raw = json.loads(path.read_text())
    assert set(raw) == {"norm_stats"} and set(raw["norm_stats"]["state"]) == {"mean", "std", "q01", "q99"}
    back = norm.load_norm_stats(path)
    np.testing.assert_allclose(back["state"].mean, values.mean(0), rtol=1e-6)
    np.testing.assert_allclose(back["state"].q99, np.quantile(values, 0.99, axis=0), rtol=1e-6)
    with pytest.raises(FileNotFoundError, match="norm_stats"):
        norm.load_norm_stats(tmp_path / "missing" / "norm_stats.json")


@pytest.mark.parametrize("quantile", [True, False])
def test_normalize_unnormalize_round_trip_and_openpi_formulas(quantile):
    rng = np.random.default_rng(1)
    x = rng.uniform(-3, 5, (100, 3)).astype(np.float32)
    stats = norm.compute_stats(x)
    y = norm.normalize(x, stats, quantile=quantile)
    if quantile:  # openpi: (x - q01) / (q99 - q01 + 1e-6) * 2 - 1
        np.testing.assert_allclose(y, (x - stats.q01) / (stats.q99 - stats.q01 + 1e-6) * 2 - 1, rtol=1e-6)
    else:  # openpi: (x - mean) / (std + 1e-6)
        np.testing.assert_allclose(y, (x - stats.mean) / (stats.std + 1e-6), rtol=1e-6)
    np.testing.assert_allclose(norm.unnormalize(y, stats, quantile=quantile), x, atol=1e-5)
    # extra (padded) dims pass through un-normalisation untouched in the quantile case
    padded = np.concatenate([y, np.full((100, 2), 0.25, np.float32)], axis=-1)
    out = norm.unnormalize(padded, stats, quantile=quantile)
    np.testing.assert_allclose(out[:, :3], x, atol=1e-5)


def test_checker_flags_constant_dimensions():
    values = np.stack([np.linspace(-1, 1, 100), np.full(100, 0.5)], axis=1)
    problems = norm.check_stats({"actions": norm.compute_stats(values)})
    assert any("actions[1]" in p and "near-constant" in p for p in problems)
    assert not any("actions[0]" in p for p in problems)
