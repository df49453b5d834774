"""Run this project's SmolVLA on LeRobot-format inputs and write LeRobot-comparable outputs.

    python -m pointmap_jax.tools.smolvla_parity --checkpoint DIR/pretrained_model --inputs DIR/inputs.npz \
        --out OUT.npz [--backbone DIR/backbone] [--dtype float32|bfloat16]

The config comes from the checkpoint (`lerobot_io.load_lerobot_smolvla`). IN.npz uses the schema of the shared
SmolVLA fixtures' `inputs.npz`: `observation.images.<camera>.float32` [B, 3, H, W] in [0, 1] (or the uint8
`observation.images.<camera>`), `observation.state`, `observation.language.tokens` / `.attention_mask`, `action`,
`action_is_pad`, `noise` [B, chunk, max_action_dim] and `time` [B]. OUT.npz holds the fixtures' key names
(`OUTPUT_KEYS`; images CHW, KV cache [L, B, K, P, D]), widened to float32.
"""

import argparse
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from pointmap_jax.models import params as P
from pointmap_jax.models.attention import make_attn_mask
from pointmap_jax.models.flow_matching import euler_times
from pointmap_jax.models.lerobot_io import IMAGE_PREFIX, load_lerobot_smolvla
from pointmap_jax.models.observation import Observation, preprocess_observation
from pointmap_jax.models.siglip import pixel_shuffle, siglip_embed, siglip_encode, siglip_head
from pointmap_jax.models.smolvla import SmolVLA, time_embedding

OUTPUT_KEYS = (  # per camera: also vision.embeddings / vision.last_hidden_state / connector.* / prefix.image_embs
    "prefix.embs", "prefix.lang_embs", "prefix.state_emb", "prefix.pad_masks", "prefix.att_masks",
    "prefix.att_2d_masks", "prefix.position_ids", "kv_cache.keys", "kv_cache.values", "prefix_pass.final_hidden",
    "prefix_pass.vlm_layer_inputs", "preprocess.state_padded", "preprocess.actions_padded", "train.x_t", "train.u_t",
    "train.time_emb", "train.action_emb", "train.suffix_embs", "train.att_2d_masks", "train.position_ids",
    "train.vlm_layer_inputs", "train.expert_layer_inputs", "train.suffix_out", "train.v_t", "train.losses",
    "train.policy_loss_mean", "train.policy_loss_mean_with_is_pad", "train.policy_loss_per_sample",
    "train.policy_loss_per_sample_with_is_pad", "sample.first_step.expert_layer_inputs",
    *(f"sample.steps{n}.{k}" for n in (1, 10)
      for k in ("actions", "actions_unpadded", "time_per_step", "x_t_per_step", "v_t_per_step")),
)  # fmt: skip


def observation(model: SmolVLA, inputs: dict) -> Observation:
    """The fixture schema's batch as an Observation (images HWC in [-1, 1], keyed by camera name)."""
    images = {}
    for key in model.config.image_keys:
        name = f"{IMAGE_PREFIX}{key}"
        if f"{name}.float32" in inputs:
            img = np.asarray(inputs[f"{name}.float32"], np.float32)
        elif name in inputs:
            img = np.asarray(inputs[name], np.float32) / 255.0
        else:
            raise ValueError(f"inputs have no image for camera {key!r} ({name}[.float32]).")
        images[key] = jnp.asarray(img.transpose(0, 2, 3, 1)) * 2.0 - 1.0
    return Observation(
        images=images, image_masks={}, state=jnp.asarray(inputs["observation.state"], jnp.float32),
        tokenized_prompt=jnp.asarray(inputs["observation.language.tokens"], jnp.int32),
        tokenized_prompt_mask=jnp.asarray(inputs["observation.language.attention_mask"], bool),
    )  # fmt: skip


def run_parity(model: SmolVLA, inputs: dict) -> dict[str, np.ndarray]:
    """Every array of the fixture schema this port computes, under the fixture's key names."""
    c = model.config
    obs = preprocess_observation(observation(model, inputs), c.image_keys, c.image_resolution, "top_left", False)
    actions, noise = jnp.asarray(inputs["action"]), jnp.asarray(inputs["noise"])
    time = jnp.asarray(inputs["time"], jnp.float32)
    is_pad = jnp.asarray(inputs.get("action_is_pad", np.zeros(actions.shape[:2], bool)))
    out: dict[str, jax.Array] = {}
    vision = P.module_arrays(model.vision)
    scale = float(np.sqrt(c.text.width))
    for key in c.image_keys:
        img = obs.images[key]
        out[f"preprocess.pixel_values.{key}"] = img.transpose(0, 3, 1, 2)
        out[f"preprocess.img_mask.{key}"] = obs.image_masks[key]
        embedded = siglip_embed(vision, img, c.vision)
        encoded = siglip_encode(vision, embedded, c.vision, model.dtype, None)
        out[f"vision.embeddings.{key}"] = embedded
        out[f"vision.last_hidden_state.{key}"] = encoded
        out[f"connector.pixel_shuffle.{key}"] = pixel_shuffle(encoded, c.vision.pixel_shuffle)
        out[f"connector.output.{key}"] = siglip_head(vision, encoded, c.vision, model.dtype)
        out[f"prefix.image_embs.{key}"] = out[f"connector.output.{key}"] * scale
    prefix, prefix_mask, prefix_ar = model.embed_prefix(obs)
    lang_len = obs.tokenized_prompt.shape[1]
    out.update({
        "prefix.embs": prefix, "prefix.lang_embs": prefix[:, -1 - lang_len : -1], "prefix.state_emb": prefix[:, -1:],
        "prefix.pad_masks": prefix_mask, "prefix.att_masks": jnp.broadcast_to(prefix_ar, prefix_mask.shape),
        "prefix.att_2d_masks": make_attn_mask(prefix_mask, prefix_ar),
        "prefix.position_ids": jnp.cumsum(prefix_mask, axis=1) - 1,
        "preprocess.state_padded": model._state(obs), "preprocess.actions_padded": model._actions(actions),
    })  # fmt: skip
    prefill = model.transformer(prefix, None, out["prefix.position_ids"], out["prefix.att_2d_masks"], layer_inputs=True)
    keys, values = prefill["kv_cache"]
    out.update({
        "kv_cache.keys": keys.transpose(0, 1, 3, 2, 4), "kv_cache.values": values.transpose(0, 1, 3, 2, 4),
        "prefix_pass.final_hidden": prefill["prefix"], "prefix_pass.vlm_layer_inputs": prefill["prefix_layer_inputs"],
    })  # fmt: skip
    padded = out["preprocess.actions_padded"]
    t = time[:, None, None]
    x_t = t * noise + (1 - t) * padded
    suffix, suffix_mask, suffix_ar = model.embed_suffix(x_t, time)
    pad = jnp.concatenate([prefix_mask, suffix_mask], axis=1)
    train = model.joint_forward(obs, x_t, time, layer_inputs=True)
    losses = jnp.square((noise - padded) - train["v_t"])
    real = losses[..., : c.loss_action_dim]
    keep = (~is_pad)[..., None].astype(real.dtype)
    valid_count = jnp.sum(keep, axis=(1, 2)) * real.shape[-1]
    out.update({
        "train.x_t": x_t, "train.u_t": noise - padded,
        "train.time_emb": time_embedding(time, c.expert.width, c.min_period, c.max_period),
        "train.action_emb": model.action_in_proj(x_t), "train.suffix_embs": suffix,
        "train.att_2d_masks": make_attn_mask(pad, jnp.concatenate([prefix_ar, suffix_ar])),
        "train.position_ids": jnp.cumsum(pad, axis=1) - 1,
        "train.vlm_layer_inputs": train["prefix_layer_inputs"],
        "train.expert_layer_inputs": train["suffix_layer_inputs"],
        "train.suffix_out": train["suffix"], "train.v_t": train["v_t"], "train.losses": losses,
        "train.policy_loss_mean": jnp.mean(real), "train.policy_loss_per_sample": jnp.mean(real, axis=(1, 2)),
        "train.policy_loss_mean_with_is_pad": jnp.sum(real * keep) / jnp.sum(valid_count),
        "train.policy_loss_per_sample_with_is_pad": jnp.sum(real * keep, axis=(1, 2)) / valid_count,
    })  # fmt: skip
    kv_cache = (keys, values)
    for n in (1, 10):
        dt = -1.0 / n
        x, xs, vs, ts = noise, [], [], []
        for k in range(n):
            step_time = jnp.broadcast_to(euler_times(n)[k], time.shape)
            v, layers = model.denoise_step(kv_cache, prefix_mask, x, step_time, layer_inputs=True)
            if n == 10 and k == 0:
                out["sample.first_step.expert_layer_inputs"] = layers
            xs.append(x), vs.append(v), ts.append(step_time)
            x = x + dt * v
        sampled = model.sample_actions(None, observation(model, inputs), num_steps=n, noise=noise)  # the API path
        out.update({
            f"sample.steps{n}.actions": sampled, f"sample.steps{n}.actions_unpadded": sampled[..., : c.loss_action_dim],
            f"sample.steps{n}.time_per_step": jnp.stack(ts), f"sample.steps{n}.x_t_per_step": jnp.stack(xs),
            f"sample.steps{n}.v_t_per_step": jnp.stack(vs),
        })  # fmt: skip
    return {k: np.asarray(v if v.dtype in (jnp.bool_, jnp.int32) else v.astype(jnp.float32)) for k, v in out.items()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, help="LeRobot pretrained_model/ folder")
    parser.add_argument("--inputs", required=True, help="inputs .npz in the SmolVLA fixtures' schema")
    parser.add_argument("--out", required=True, help="output .npz")
    parser.add_argument("--backbone", default=None, help="SmolVLM backbone folder (default: from config.json)")
    parser.add_argument("--dtype", default="float32", choices=("float32", "bfloat16"))
    args = parser.parse_args(argv)
    with np.load(args.inputs) as f:
        inputs = dict(f)
    model, _ = load_lerobot_smolvla(args.checkpoint, backbone=args.backbone, dtype=args.dtype)
    outputs = run_parity(model, inputs)
    pathlib.Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    np.savez(args.out, **outputs)
    print(f"wrote {args.out}: {len(outputs)} arrays")


if __name__ == "__main__":
    main()
