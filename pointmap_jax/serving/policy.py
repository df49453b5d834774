"""A trained checkpoint as a policy: raw robot observation in, un-normalised action chunk out.

The observation is a dict (what a robot client sends):

    {"cameras": {name: {"rgb": uint8 [H, W, 3],
                        "depth": uint16 [H, W] millimetres (0 = invalid) or float32 [H, W] metres,
                        "intrinsics": float [3, 3], "cam_to_base": float [4, 4]}, ...},
     "state": float [S], "ee_pos": float [3] (base frame; needed by EE-frame geometry),
     "prompt": str (with a tokenizer) or "tokenized_prompt": int [L] (+ "tokenized_prompt_mask": bool [L]),
     "noise": optional float [H, action_dim] (flow-matching start, for reproducible calls)}

It goes through exactly the training transforms (`data.loader.to_model_batch`: camera -> slot mapping,
normalisation with the checkpoint's stats, padding), then the jitted `sample_actions`, which computes the
geometry on device. Actions are un-normalised, cut to the dataset's action dims and, for OC-VLA checkpoints,
rotated back to the base frame.
"""

import dataclasses
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from pointmap_jax.data import normalize as norm
from pointmap_jax.data.loader import to_model_batch
from pointmap_jax.data.transforms import actions_from_camera_frame
from pointmap_jax.geometry import validate_calibration
from pointmap_jax.models import openpi_io, policies
from pointmap_jax.models.geometry_encoders import GeometryConfig
from pointmap_jax.models.observation import Observation
from pointmap_jax.models.tokenizer import PaligemmaTokenizer, WordHashTokenizer
from pointmap_jax.training.checkpoints import read_assets

_OBSERVATION_KEYS = {"cameras", "state", "ee_pos", "prompt", "tokenized_prompt", "tokenized_prompt_mask", "noise"}


class ObservationError(ValueError):
    """A malformed observation; the message names the offending key."""


def _geometry_from_assets(geometry: dict) -> GeometryConfig:
    fields = {f.name for f in dataclasses.fields(GeometryConfig)}
    return GeometryConfig(**{k: v for k, v in geometry.items() if k in fields})


class Policy:
    def __init__(
        self,
        model: policies.Model,
        assets: dict,
        *,
        num_steps: int = 10,
        seed: int = 0,
        tokenizer: str | pathlib.Path | None = None,
        warmup: bool = True,
    ) -> None:
        """model: a Pi0 or SmolVLA with loaded weights; assets: the checkpoint's assets
        (`training.checkpoints.build_assets`). warmup: compile the one-observation program (`infer`) now, so that
        a server's first request does not wait for it; a batched evaluation, which only calls `infer_batch`,
        passes False (it would compile a whole sampler at batch 1 that it never runs)."""
        self.assets = assets
        config = model.config
        self.config = config
        self.stats = {k: norm.NormStats.from_json(v) for k, v in self.assets["norm_stats"].items()}
        self.quantile = bool(self.assets["norm_stats_quantile"])
        self.camera_slots = [tuple(x) for x in self.assets["camera_slots"]]
        self.cameras = [name for _, name in self.camera_slots if name is not None]
        self.state_dim = len(self.stats["state"].mean)
        self.action_dim = len(self.stats["actions"].mean)
        trained_with = self.assets.get("tokenizer", {})
        if tokenizer is not None:
            self.tokenizer = PaligemmaTokenizer(tokenizer, config.max_token_len)
        elif trained_with.get("kind") == "word_hash":  # a checkpoint trained without PaliGemma's tokenizer
            self.tokenizer = WordHashTokenizer(config.max_token_len, vocab_size=trained_with["vocab_size"])
        else:
            self.tokenizer = None
        data = self.assets.get("data", {})
        self.image_size = int(data.get("image_size", 224))
        self.action_frame_camera = data.get("action_frame_camera") if data.get("action_frame") == "camera" else None
        self.cameras_off = bool(data.get("cameras_off", False))  # a state-only checkpoint
        graphdef, state = nnx.split(model, nnx.Param)
        self._params = state
        self._key = jax.random.key(seed)
        self._calls = 0

        @jax.jit
        def sample(params, batch, rng, noise):
            obs = Observation.from_dict(batch)
            return nnx.merge(graphdef, params).sample_actions(rng, obs, num_steps=num_steps, noise=noise)

        self._sample = sample
        if warmup:
            self.infer(self.example_observation(), _warmup=True)  # compile before the first request

    def reseed(self, seed: int) -> None:
        """Restarts the flow-matching noise stream at `seed`: the calls that follow draw what a fresh Policy
        with this seed would (an evaluation that resumes in a new process then repeats its results)."""
        self._key = jax.random.key(seed)
        self._calls = 0

    @classmethod
    def from_checkpoint(
        cls, checkpoint: str | pathlib.Path, *, dtype: str | None = None, attention: str | None = None, **kwargs
    ) -> "Policy":
        """A checkpoint step directory holding `params/` and `assets/` (written by train.py). dtype / attention
        override the compute dtype and (pi0 / pi0.5) the attention kernel (`models.attention.ATTENTION`): the
        weights are the same whichever kernel runs them."""
        checkpoint = pathlib.Path(checkpoint)
        assets = read_assets(checkpoint)
        params = openpi_io.load_openpi_params(checkpoint)
        model_assets = assets["model"]
        family = policies.assets_family(model_assets)
        overrides = {"dtype": dtype, "attention": attention}
        unsupported = [k for k, v in overrides.items() if v and k not in family.overrides]
        if unsupported:
            raise ValueError(f"{unsupported} cannot be overridden for {checkpoint}: a {family.name} checkpoint "
                             f"takes {list(family.overrides)}.")  # fmt: skip
        config = family.config_from_assets(params, model_assets, _geometry_from_assets(assets["geometry"]),
                                           {k: v for k, v in overrides.items() if v})  # fmt: skip
        model = nnx.eval_shape(lambda: family.model_type(config, rngs=nnx.Rngs(0)))
        openpi_io.load_into_model(model, params)
        return cls(model, assets, **kwargs)

    # -- schema --------------------------------------------------------------------------------------------
    def example_observation(self) -> dict:
        """A valid observation dict (a client can copy its keys, shapes and dtypes)."""
        size = self.image_size
        f = size / 2.0 / np.tan(np.deg2rad(30.0))
        k = np.array([[f, 0, (size - 1) / 2], [0, f, (size - 1) / 2], [0, 0, 1]], np.float32)
        cameras = {
            name: {
                "rgb": np.zeros((size, size, 3), np.uint8),
                "depth": np.full((size, size), 1000, np.uint16),
                "intrinsics": k,
                "cam_to_base": np.eye(4, dtype=np.float32),
            }
            for name in self.cameras
        }
        obs = {"cameras": cameras, "state": np.zeros(self.state_dim, np.float32), "ee_pos": np.zeros(3, np.float32)}
        if self.tokenizer is not None:
            obs["prompt"] = "pick up the object"
        else:
            obs["tokenized_prompt"] = np.zeros(self.config.max_token_len, np.int32)
            obs["tokenized_prompt_mask"] = np.arange(self.config.max_token_len) < 4
        return obs

    @property
    def metadata(self) -> dict:
        return {
            "cameras": self.cameras,
            "camera_slots": dict(self.camera_slots),
            "image": "uint8 [H, W, 3] RGB (any size; resized with padding to {} x {} inside the model)".format(
                *self.config.image_resolution
            ),
            "training_image_size": self.image_size,
            "depth_encoding": "uint16 [H, W] millimetres (0 = invalid) or float32 [H, W] metres",
            "intrinsics": "float [3, 3] pinhole K for the sent image size; pixel (row i, col j) is (u, v) = (j, i)",
            "cam_to_base": "float [4, 4] OpenCV camera (+x right, +y down, +z forward) -> robot base frame",
            "state_dim": self.state_dim,
            "ee_pos": "float [3] end-effector position in the base frame (metres)",
            "prompt": "str"
            if self.tokenizer is not None
            else "tokenized_prompt int32 [L] + tokenized_prompt_mask bool [L]",
            "action_dim": self.action_dim,
            "action_horizon": self.config.action_horizon,
            "actions": "float32 [action_horizon, action_dim], un-normalised, base frame",
            "geometry": self.assets["geometry"],
            "example_observation": self.example_observation(),
        }

    # -- inference -----------------------------------------------------------------------------------------
    def _validate(self, obs) -> dict:
        if not isinstance(obs, dict):
            raise ObservationError(f"observation must be a dict, got {type(obs).__name__}")
        unknown = sorted(set(obs) - _OBSERVATION_KEYS)
        if unknown:
            raise ObservationError(f"unexpected observation keys {unknown}; allowed: {sorted(_OBSERVATION_KEYS)}")
        cams = obs.get("cameras")
        if not isinstance(cams, dict):
            raise ObservationError(
                "observation['cameras'] must be a dict {camera name: {rgb, depth, intrinsics, cam_to_base}}"
            )
        missing, extra = sorted(set(self.cameras) - set(cams)), sorted(set(cams) - set(self.cameras))
        if missing or extra:
            raise ObservationError(
                f"observation['cameras']: missing {missing}, unexpected {extra}; expected {self.cameras}"
            )
        out = {}
        for name, cam in cams.items():
            where = f"observation['cameras'][{name!r}]"
            if not isinstance(cam, dict) or set(cam) != {"rgb", "depth", "intrinsics", "cam_to_base"}:
                got = sorted(cam) if isinstance(cam, dict) else type(cam).__name__
                raise ObservationError(
                    f"{where} must have exactly keys ['cam_to_base', 'depth', 'intrinsics', 'rgb'], got {got}"
                )
            rgb, depth = np.asarray(cam["rgb"]), np.asarray(cam["depth"])
            if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[-1] != 3:
                raise ObservationError(f"{where}['rgb'] must be uint8 [H, W, 3], got {rgb.dtype} {rgb.shape}")
            if depth.shape != rgb.shape[:2]:
                raise ObservationError(f"{where}['depth'] must be [H, W] = {rgb.shape[:2]}, got {depth.shape}")
            if depth.dtype == np.uint16:
                depth = depth.astype(np.float32) / 1000.0  # millimetres, 0 stays 0 (invalid)
            elif depth.dtype == np.float32:
                depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
            else:
                raise ObservationError(
                    f"{where}['depth'] must be uint16 millimetres or float32 metres, got {depth.dtype}"
                )
            k, t = np.asarray(cam["intrinsics"], np.float32), np.asarray(cam["cam_to_base"], np.float32)
            try:
                validate_calibration(k, t)
            except ValueError as err:
                raise ObservationError(f"{where}: {err}") from None
            out[name] = {"rgb": rgb, "depth": depth, "intrinsics": k, "cam_to_base": t}
        sample = {"cameras": out}
        state = np.asarray(obs.get("state", np.zeros(0)), np.float32)
        if state.shape != (self.state_dim,) or not np.isfinite(state).all():
            raise ObservationError(
                f"observation['state'] must be finite float [{self.state_dim}], got shape {state.shape}"
            )
        sample["state"] = state
        ee = np.asarray(obs.get("ee_pos", np.zeros(3)), np.float32)
        if self.config.geometry.uses_ee and "ee_pos" not in obs:
            raise ObservationError("observation['ee_pos'] [3] (base frame) is required by this EE-frame geometry model")
        if ee.shape != (3,) or not np.isfinite(ee).all():
            raise ObservationError(f"observation['ee_pos'] must be finite float [3], got {ee.shape}")
        sample["ee_pos"] = ee
        if self.tokenizer is not None and "tokenized_prompt" not in obs:
            if not isinstance(obs.get("prompt"), str):
                raise ObservationError("observation['prompt'] (str) or 'tokenized_prompt' is required")
            disc = self.config.discrete_state_input
            normed = norm.normalize(state, self.stats["state"], quantile=self.quantile) if disc else None
            sample["tokenized_prompt"], sample["tokenized_prompt_mask"] = self.tokenizer.tokenize(obs["prompt"], normed)
        else:
            ids = np.asarray(obs.get("tokenized_prompt", np.zeros(0)))
            if ids.shape != (self.config.max_token_len,) or not np.issubdtype(ids.dtype, np.integer):
                raise ObservationError(
                    f"observation['tokenized_prompt'] must be int [{self.config.max_token_len}] "
                    "(this server has no tokenizer; start it with --tokenizer to send 'prompt')"
                )
            sample["tokenized_prompt"] = ids.astype(np.int32)
            sample["tokenized_prompt_mask"] = np.asarray(obs.get("tokenized_prompt_mask", ids != 0), bool)
        return sample

    def infer_batch(self, observations: list[dict], noise: np.ndarray | None = None) -> np.ndarray:
        """Actions [N, action_horizon, action_dim] for N observations in one model call (batched closed-loop
        evaluation); each observation is validated as in `infer`. noise: optional [N, horizon, model action dim]."""
        samples = [self._validate(obs) for obs in observations]
        batch = to_model_batch(
            samples, camera_slots=self.camera_slots, stats=self.stats, quantile=self.quantile,
            action_dim=self.config.action_dim, cameras_off=self.cameras_off,
        )  # fmt: skip
        shape = (len(samples), self.config.action_horizon, self.config.action_dim)
        if noise is None:
            noise = jax.random.normal(jax.random.fold_in(self._key, self._calls), shape)
        self._calls += 1
        actions = np.asarray(
            self._sample(self._params, batch, self._key, jnp.asarray(noise, jnp.float32).reshape(shape))
        )
        actions = norm.unnormalize(actions[..., : self.action_dim], self.stats["actions"], quantile=self.quantile)
        if self.action_frame_camera is not None:
            cams = np.stack([s["cameras"][self.action_frame_camera]["cam_to_base"] for s in samples])
            actions = np.asarray(actions_from_camera_frame(actions, cams))
        return actions.astype(np.float32)

    def infer(self, obs: dict, *, _warmup: bool = False) -> dict:
        t0 = time.perf_counter()
        sample = self._validate(obs)
        batch = to_model_batch(
            [sample], camera_slots=self.camera_slots, stats=self.stats, quantile=self.quantile,
            action_dim=self.config.action_dim, cameras_off=self.cameras_off,
        )  # fmt: skip
        noise = obs.get("noise")
        shape = (1, self.config.action_horizon, self.config.action_dim)
        if noise is not None:
            noise = np.asarray(noise, np.float32).reshape(shape)
        else:
            noise = np.asarray(jax.random.normal(jax.random.fold_in(self._key, self._calls), shape))
        t1 = time.perf_counter()
        actions = np.asarray(self._sample(self._params, batch, self._key, jnp.asarray(noise)))[0]
        t2 = time.perf_counter()
        actions = norm.unnormalize(actions[:, : self.action_dim], self.stats["actions"], quantile=self.quantile)
        if self.action_frame_camera is not None:
            cam = sample["cameras"][self.action_frame_camera]["cam_to_base"]
            actions = np.asarray(actions_from_camera_frame(actions[None], cam[None]))[0]
        if not _warmup:
            self._calls += 1
        t3 = time.perf_counter()
        return {
            "actions": actions.astype(np.float32),
            "policy_timing": {"transforms_ms": 1e3 * (t1 - t0 + t3 - t2), "model_ms": 1e3 * (t2 - t1)},
        }
