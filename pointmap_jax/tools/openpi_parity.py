"""Run this project's pi0 / pi0.5 on openpi-format inputs and write openpi-comparable outputs.

    python -m pointmap_jax.tools.openpi_parity --checkpoint DIR --inputs IN.npz --out OUT.npz \
        [--dtype float32|bfloat16] [--num-steps 10]

The config is inferred from the checkpoint's shapes (and action_horizon / max_token_len from the inputs).
IN.npz uses the schema of the shared openpi fixtures' `inputs.npz`: `image/<slot>`, `image_mask/<slot>`,
`state`, `tokenized_prompt`, `tokenized_prompt_mask`, `actions`, `sample_noise`, and either `loss_noise` +
`loss_time` (used as given) or `loss_rng_key_data` (threefry key data; noise and time drawn as openpi draws
them). OUT.npz holds `prefix_tokens`, `prefix_mask`, `kv_cache_k`, `kv_cache_v`, `suffix_tokens`, `v_t`,
`loss`, `sample_actions`, `sample_actions_1step`, widened to float32.
"""

import argparse
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from pointmap_jax.models import openpi_io
from pointmap_jax.models.observation import Observation
from pointmap_jax.models.pi0 import Pi0

OUTPUT_KEYS = (
    "prefix_tokens",
    "prefix_mask",
    "kv_cache_k",
    "kv_cache_v",
    "suffix_tokens",
    "v_t",
    "loss",
    "sample_actions",
    "sample_actions_1step",
)


def load_model(checkpoint: str | pathlib.Path, inputs: dict, dtype: str) -> Pi0:
    params = openpi_io.load_openpi_params(checkpoint)
    config = openpi_io.infer_config(
        params,
        action_horizon=inputs["actions"].shape[1],
        max_token_len=inputs["tokenized_prompt"].shape[1],
        dtype=dtype,
        remat_policy=None,
    )
    model = nnx.eval_shape(lambda: Pi0(config, rngs=nnx.Rngs(0)))
    openpi_io.load_into_model(model, params)
    return model


def loss_noise_and_time(inputs: dict, actions: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The flow-matching noise [B, H, D] and time [B]: from the file, or drawn from its rng key as openpi does."""
    if "loss_noise" in inputs and "loss_time" in inputs:
        return jnp.asarray(inputs["loss_noise"]), jnp.asarray(inputs["loss_time"])
    if "loss_rng_key_data" not in inputs:
        raise ValueError("inputs need `loss_noise` + `loss_time`, or `loss_rng_key_data`.")
    rng = jax.random.wrap_key_data(jnp.asarray(inputs["loss_rng_key_data"], jnp.uint32))
    _, noise_rng, time_rng = jax.random.split(rng, 3)
    noise = jax.random.normal(noise_rng, actions.shape)
    time = jax.random.beta(time_rng, 1.5, 1, actions.shape[:-2]) * 0.999 + 0.001
    return noise, time


def run_parity(model: Pi0, inputs: dict, num_steps: int = 10) -> dict[str, np.ndarray]:
    """All OUTPUT_KEYS for `inputs` (a dict of numpy arrays in the fixtures' schema)."""
    obs = Observation.from_dict(
        {k: v for k, v in inputs.items() if k.startswith(("image/", "image_mask/", "state", "tokenized_prompt"))}
    )
    actions = jnp.asarray(inputs["actions"])
    noise, time = loss_noise_and_time(inputs, actions)
    sample_noise = jnp.asarray(inputs["sample_noise"])

    @jax.jit
    def forward(obs, actions, noise, time, sample_noise):
        prefix_tokens, prefix_mask, _ = model.embed_prefix(obs)
        kv_cache, _ = model.prefill(obs)
        x_t = time[:, None, None] * noise + (1 - time[:, None, None]) * actions
        suffix_tokens, _, _, _ = model.embed_suffix(obs, x_t, time)
        return {
            "prefix_tokens": prefix_tokens,
            "prefix_mask": prefix_mask,
            "kv_cache_k": kv_cache[0],
            "kv_cache_v": kv_cache[1],
            "suffix_tokens": suffix_tokens,
            "v_t": model.velocity(obs, x_t, time),
            "loss": model.compute_loss(jax.random.key(0), obs, actions, noise=noise, time=time),
            "sample_actions": model.sample_actions(None, obs, num_steps=num_steps, noise=sample_noise),
            "sample_actions_1step": model.sample_actions(None, obs, num_steps=1, noise=sample_noise),
        }

    out = forward(obs, actions, noise, time, sample_noise)
    return {k: np.asarray(v if v.dtype == jnp.bool_ else v.astype(jnp.float32)) for k, v in out.items()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, help="openpi params checkpoint (or the dir holding params/)")
    parser.add_argument("--inputs", required=True, help="inputs .npz in the openpi fixtures' schema")
    parser.add_argument("--out", required=True, help="output .npz")
    parser.add_argument("--dtype", default="float32", choices=("float32", "bfloat16"))
    parser.add_argument("--num-steps", type=int, default=10)
    args = parser.parse_args(argv)

    with np.load(args.inputs) as f:
        inputs = dict(f)
    model = load_model(args.checkpoint, inputs, args.dtype)
    outputs = run_parity(model, inputs, args.num_steps)
    np.savez(args.out, **outputs)
    print(f"wrote {args.out}: " + ", ".join(f"{k} {v.shape}" for k, v in outputs.items()))


if __name__ == "__main__":
    main()
