"""Numerical parity with openpi's own JAX code, on every shared fixture set (float32 and bfloat16 compute)."""

import functools
import subprocess
import sys

import numpy as np
import pytest

from pointmap_jax.tools import openpi_parity

SETS = ["tiny_pi0_seed0", "tiny_pi05_seed0", "tiny_pi0_mixed_seed0", "tiny_pi05_mixed_seed0"]
PREFIX_SIDE = ("prefix_tokens", "kv_cache_k", "kv_cache_v")
SUFFIX_SIDE = ("suffix_tokens", "v_t", "loss", "sample_actions", "sample_actions_1step")


@functools.cache
def _run(fixture_dir: str, dtype: str) -> tuple[dict, dict, dict]:
    with np.load(f"{fixture_dir}/inputs.npz") as f:
        inputs = dict(f)
    with np.load(f"{fixture_dir}/outputs_{dtype}.npz") as f:
        expected = dict(f)
    # the fixtures' own loss noise and time, as a user's inputs file would carry them
    inputs_with_noise = {**inputs, "loss_noise": expected["loss_noise"], "loss_time": expected["loss_time"]}
    model = openpi_parity.load_model(f"{fixture_dir}/checkpoint", inputs, dtype)
    return inputs, expected, openpi_parity.run_parity(model, inputs_with_noise)


def _diff(name: str, got: np.ndarray, want: np.ndarray, prefix_mask: np.ndarray) -> np.ndarray:
    diff = np.abs(got.astype(np.float64) - want.astype(np.float64))
    if name.startswith("kv_cache"):  # rows of masked queries are meaningless (fixture README)
        diff = np.where(prefix_mask[None, :, :, None, None], diff, 0.0)
    return diff


@pytest.mark.parametrize("fixture_set", SETS)
def test_float32_matches_openpi(openpi_fixtures, fixture_set):
    _, expected, got = _run(str(openpi_fixtures / fixture_set), "float32")
    np.testing.assert_array_equal(got["prefix_mask"], expected["prefix_mask"])
    for name in PREFIX_SIDE + SUFFIX_SIDE:
        assert got[name].shape == expected[name].shape, name
        err = _diff(name, got[name], expected[name], expected["prefix_mask"]).max()
        assert err < 1e-5, f"{fixture_set}/{name}: max |diff| {err:.3g}"


@pytest.mark.parametrize("fixture_set", SETS)
def test_bfloat16_within_bf16_tolerance(openpi_fixtures, fixture_set):
    _, expected, got = _run(str(openpi_fixtures / fixture_set), "bfloat16")
    np.testing.assert_array_equal(got["prefix_mask"], expected["prefix_mask"])
    for name in PREFIX_SIDE + SUFFIX_SIDE:
        scale = np.abs(expected[name]).max()
        err = _diff(name, got[name], expected[name], expected["prefix_mask"]).max() / scale
        # bf16 has 8 mantissa bits (rel. eps 3.9e-3); hidden states accumulate a few roundings
        limit = 3e-2 if name.startswith("kv_cache") else 1e-2
        assert err < limit, f"{fixture_set}/{name}: max |diff| / max |ref| = {err:.3g}"


def test_loss_rng_reproduces_openpi_noise_and_time(openpi_fixtures):
    import jax.numpy as jnp

    d = openpi_fixtures / "tiny_pi05_seed0"
    inputs, expected, _ = _run(str(d), "float32")
    noise, time = openpi_parity.loss_noise_and_time(inputs, jnp.asarray(inputs["actions"]))
    # Same recipe, same threefry bits; jax 0.12's normal sampler can differ from openpi's jax 0.5.3 by 1 ulp.
    np.testing.assert_allclose(np.asarray(noise), expected["loss_noise"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(time), expected["loss_time"], rtol=0, atol=1e-6)


def test_cli_writes_the_fixture_schema(openpi_fixtures, tmp_path):
    d = openpi_fixtures / "tiny_pi05_mixed_seed0"
    out = tmp_path / "out.npz"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pointmap_jax.tools.openpi_parity",
            "--checkpoint",
            str(d / "train_checkpoint" / "0"),
            "--inputs",
            str(d / "inputs.npz"),
            "--out",
            str(out),
            "--num-steps",
            "10",
        ],
        check=True,
        capture_output=True,
    )
    with np.load(out) as f:
        written = dict(f)
    assert set(written) == set(openpi_parity.OUTPUT_KEYS)
    with np.load(d / "outputs_float32.npz") as f:
        expected = dict(f)
    for name in SUFFIX_SIDE:
        assert np.abs(written[name] - expected[name]).max() < 1e-5, name
