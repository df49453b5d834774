"""Writing and reading demonstration datasets: TFDS in `array_record` format (no TensorFlow needed), one
record per step in the layout of `schema.py`.

Writing goes through a staging area so that an interrupted collection loses nothing: `DatasetWriter.add_episode`
validates every step and stores the episode as `_staging/episode_XXXXXX.npz` + `.json` (the JSON is written
last, so a half-written episode is never seen); `finalize()` builds the TFDS dataset from the staged episodes
in episode-id order and removes the staging area. Layout of a finished dataset:

    ROOT/kitchen_demos/1.0.0/{dataset_info.json, features.json, metadata.json, *.array_record-*, steps_index.npz}

`metadata.json` holds `{"episodes": [{episode_id, seed, num_steps, first_record, language_instruction,
camera: {...}, scene: {task, ...}, ...}], "image_size": [H, W]}`; `steps_index.npz` holds the low-dimensional columns
(`episode_id`, `step`, `action`, `state`) of every record in record order, so action chunks and
normalisation statistics need no image decoding. Records keep generation order (shuffling is disabled), and
the reader checks each record's (episode_id, step) against the index.
"""

import json
import os
import pathlib
import shutil
from collections.abc import Iterator, Mapping

import numpy as np

from pointmap_jax.data import schema
from pointmap_jax.paths import flatten, unflatten

DATASET_NAME = "kitchen_demos"
VERSION = "1.0.0"


def _png(rgb: np.ndarray) -> bytes:
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def features(image_size: tuple[int, int]):
    """The TFDS FeaturesDict of one step record (schema.py)."""
    import tensorflow_datasets as tfds

    h, w = image_size
    tensor = tfds.features.Tensor
    camera = lambda: tfds.features.FeaturesDict({  # noqa: E731
        "rgb": tfds.features.Image(shape=(h, w, 3), encoding_format="png"),
        "depth": tensor(shape=(h, w), dtype=np.uint16, encoding=tfds.features.Encoding.ZLIB),
        "intrinsics": tensor(shape=(3, 3), dtype=np.float32),
        "cam_to_base": tensor(shape=(4, 4), dtype=np.float32),
    })  # fmt: skip
    return tfds.features.FeaturesDict({
        "episode_id": np.int32, "step": np.int32, "is_first": np.bool_, "is_last": np.bool_, "is_terminal": np.bool_,
        "observation": tfds.features.FeaturesDict({
            **{cam: camera() for cam in schema.CAMERAS},
            "ee_pos": tensor(shape=(3,), dtype=np.float32), "ee_quat": tensor(shape=(4,), dtype=np.float32),
            "joint_pos": tensor(shape=(7,), dtype=np.float32), "gripper": tensor(shape=(1,), dtype=np.float32),
        }),
        "action": tensor(shape=(schema.ACTION_DIM,), dtype=np.float32),
        "language_instruction": tfds.features.Text(),
        "sim": tfds.features.FeaturesDict({
            "qpos": tensor(shape=(None,), dtype=np.float32), "qvel": tensor(shape=(None,), dtype=np.float32),
        }),
    })  # fmt: skip


class DatasetWriter:
    """Validates and stages episodes under `root`, then writes the TFDS dataset (`finalize`).

    An episode is a nested dict in the record layout with a leading time axis T on every array (depth uint16
    millimetres [T, H, W]), `language_instruction` one string, plus `metadata` (JSON-serialisable: task,
    seed, camera configuration, scene parameters, ...). `action_bound`: the |action| limit the writer enforces
    (1.0 for the kitchen's normalised delta actions; None for real-robot action spaces).
    """

    def __init__(
        self, root: str | os.PathLike, *, image_size: tuple[int, int], action_bound: float | None = 1.0
    ) -> None:
        self.root = pathlib.Path(root)
        self.staging = self.root / "_staging"
        self.image_size, self.action_bound = tuple(image_size), action_bound
        if (self.root / DATASET_NAME).exists():
            raise FileExistsError(f"{self.root} already holds a finished dataset; choose another --out or delete it.")
        self.staging.mkdir(parents=True, exist_ok=True)
        config = {"image_size": list(self.image_size)}
        config_path = self.staging / "config.json"
        if config_path.exists():
            previous = json.loads(config_path.read_text())
            if previous != config:
                raise ValueError(f"{self.staging} was started with {previous}, not {config}; use another --out.")
        else:
            config_path.write_text(json.dumps(config))

    def staged(self) -> list[dict]:
        """Metadata of the complete episodes staged so far (sorted by episode id)."""
        return [json.loads(p.read_text()) for p in sorted(self.staging.glob("episode_*.json"))]

    def add_episode(self, episode: Mapping, metadata: Mapping) -> int:
        """Validates every step (raising schema.StepError naming the episode, step and field) and stages the
        episode; returns its id. Nothing is written for an episode with a bad step."""
        episode_id = len(self.staged())
        steps = np.asarray(episode["action"]).shape[0]
        if steps < 1:
            raise schema.StepError(f"episode {episode_id}: has no steps")
        flat = flatten({k: v for k, v in episode.items() if k != "language_instruction"})
        for key, value in flat.items():
            if np.shape(value)[:1] != (steps,):
                raise schema.StepError(f"episode {episode_id}: field `{key}` has {np.shape(value)[:1]} steps, not {steps}")
        for t in range(steps):
            step = unflatten({k: v[t] for k, v in flat.items()})
            step["language_instruction"] = episode["language_instruction"]
            schema.validate_step(
                step, episode=episode_id, t=t, image_size=self.image_size, action_bound=self.action_bound
            )
        name = self.staging / f"episode_{episode_id:06d}"
        np.savez_compressed(f"{name}.npz", **{k: np.asarray(v) for k, v in flat.items()})
        record = {**metadata, "episode_id": episode_id, "num_steps": steps,
                  "language_instruction": episode["language_instruction"]}  # fmt: skip
        tmp = name.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(record))
        tmp.rename(name.with_suffix(".json"))
        return episode_id

    def _records(self, episodes: list[dict]) -> Iterator[tuple[int, dict]]:
        key = 0
        for meta in episodes:
            with np.load(self.staging / f"episode_{meta['episode_id']:06d}.npz") as z:
                arrays = {k: z[k] for k in z.files}
            n = meta["num_steps"]
            for t in range(n):
                step = unflatten({k: v[t] for k, v in arrays.items()})
                for cam in schema.CAMERAS:
                    step["observation"][cam]["rgb"] = _png(step["observation"][cam]["rgb"])
                step.update(
                    episode_id=meta["episode_id"], step=t, is_first=t == 0, is_last=t == n - 1,
                    is_terminal=bool(t == n - 1 and meta.get("success", False)),
                    language_instruction=meta["language_instruction"],
                )  # fmt: skip
                yield key, step
                key += 1

    def finalize(self, *, description: str = "") -> pathlib.Path:
        """Writes the TFDS dataset from every staged episode; returns its version directory."""
        import tensorflow_datasets as tfds

        episodes = self.staged()
        if not episodes:
            raise ValueError(f"No staged episodes in {self.staging}; nothing to write.")
        first = np.cumsum([0] + [e["num_steps"] for e in episodes[:-1]])
        for e, f in zip(episodes, first, strict=True):
            e["first_record"] = int(f)
        writer = self
        feats = features(self.image_size)

        class KitchenDemos(tfds.core.GeneratorBasedBuilder, skip_registration=True):
            VERSION = tfds.core.Version(VERSION)

            def _info(self):
                return tfds.core.DatasetInfo(
                    builder=self, description=description or "Calibrated RGB-D robot demonstrations (pointmap_jax).",
                    features=feats, disable_shuffling=True,
                    metadata=tfds.core.MetadataDict(
                        episodes=episodes, image_size=list(writer.image_size),
                    ),
                )  # fmt: skip

            def _split_generators(self, dl_manager):
                return {"train": self._generate_examples()}

            def _generate_examples(self):
                return writer._records(episodes)

        builder = KitchenDemos(data_dir=str(self.root), file_format="array_record")
        builder.download_and_prepare()
        version_dir = pathlib.Path(builder.data_dir)
        index = {"episode_id": [], "step": [], "action": [], "state": []}
        for meta in episodes:
            with np.load(self.staging / f"episode_{meta['episode_id']:06d}.npz") as z:
                index["action"].append(z["action"])
                index["state"].append(
                    schema.kitchen_state(z["observation/ee_pos"], z["observation/ee_quat"], z["observation/gripper"])
                )
            index["episode_id"].append(np.full(meta["num_steps"], meta["episode_id"], np.int32))
            index["step"].append(np.arange(meta["num_steps"], dtype=np.int32))
        np.savez(version_dir / "steps_index.npz", **{k: np.concatenate(v) for k, v in index.items()})
        shutil.rmtree(self.staging)
        return version_dir


def dataset_dir(root: str | os.PathLike) -> pathlib.Path:
    """The version directory of the dataset under `root` (root itself may be the version directory)."""
    root = pathlib.Path(root)
    if (root / "dataset_info.json").is_file():
        return root
    found = sorted(root.glob(f"{DATASET_NAME}/*/dataset_info.json"))
    if not found:
        staged = " (it has a `_staging` area: finish the collection, or run it again to resume)" if (
            root / "_staging").exists() else ""  # fmt: skip
        raise FileNotFoundError(
            f"No dataset at {root}{staged}. Produce one with `python -m pointmap_jax.sim.collect --out {root}` "
            "or `python -m pointmap_jax.data.import_rgbd`."
        )
    return found[-1].parent


class DemoDataset:
    """Random access to the training samples of a dataset: `ds[i]` is record i (a step) with its action chunk.

    A sample: `cameras` {name: {rgb uint8 [H, W, 3], depth float32 [H, W] m (0 = invalid), intrinsics [3, 3],
    cam_to_base [4, 4]}}, `state` [8], `ee_pos` [3], `actions` [horizon, 7] (steps t..t+horizon-1 of the
    episode, padded with its last action), `action_is_pad` [horizon] bool, `prompt` str, `episode_id`, `step`;
    with `tokenize(prompt, state) -> (ids [L], mask [L])` (e.g. a tokenizer with pi0.5's discretised state), also
    `tokenized_prompt` / `tokenized_prompt_mask`.
    """

    def __init__(self, root: str | os.PathLike, *, horizon: int, tokenize=None) -> None:
        import tensorflow_datasets as tfds

        self.path = dataset_dir(root)
        self.builder = tfds.builder_from_directory(str(self.path))
        self.source = self.builder.as_data_source(split="train")
        meta = self.builder.info.metadata
        self.episodes = list(meta["episodes"])
        self.image_size = tuple(meta["image_size"])
        with np.load(self.path / "steps_index.npz") as z:
            self.index = {k: z[k] for k in z.files}
        if len(self.source) != len(self.index["step"]):
            raise ValueError(
                f"{self.path}: {len(self.source)} records but steps_index.npz lists {len(self.index['step'])}; "
                "the dataset is incomplete or was modified."
            )
        self.first = np.asarray([e["first_record"] for e in self.episodes])
        self.lengths = np.asarray([e["num_steps"] for e in self.episodes])
        self.horizon, self.tokenize = horizon, tokenize

    def __len__(self) -> int:
        return len(self.source)

    def record(self, i: int) -> dict:
        """The decoded record i (nested dict, depth uint16 mm) exactly as written."""
        rec = self.source[int(i)]
        if (int(rec["episode_id"]), int(rec["step"])) != (int(self.index["episode_id"][i]), int(self.index["step"][i])):
            raise ValueError(f"{self.path}: record {i} is out of order relative to steps_index.npz.")
        return rec

    def chunk(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(actions [horizon, 7], is_pad [horizon]) for record i: the episode's next actions, last one repeated."""
        e, t = int(self.index["episode_id"][i]), int(self.index["step"][i])
        steps = t + np.arange(self.horizon)
        is_pad = steps >= self.lengths[e]
        rows = self.first[e] + np.minimum(steps, self.lengths[e] - 1)
        return self.index["action"][rows], is_pad

    def __getitem__(self, i: int) -> dict:
        if not 0 <= i < len(self):
            raise IndexError(i)
        rec = self.record(i)
        obs = rec["observation"]
        cameras = {
            cam: {
                "rgb": obs[cam]["rgb"],
                "depth": schema.depth_to_m(obs[cam]["depth"]),
                "intrinsics": obs[cam]["intrinsics"],
                "cam_to_base": obs[cam]["cam_to_base"],
            }
            for cam in schema.CAMERAS
        }
        actions, is_pad = self.chunk(i)
        prompt = rec["language_instruction"]
        prompt = prompt.decode() if isinstance(prompt, bytes) else str(prompt)
        sample = {
            "cameras": cameras, "state": self.index["state"][i], "ee_pos": obs["ee_pos"], "actions": actions,
            "action_is_pad": is_pad, "prompt": prompt, "episode_id": int(rec["episode_id"]), "step": int(rec["step"]),
        }  # fmt: skip
        if self.tokenize is not None:
            sample["tokenized_prompt"], sample["tokenized_prompt_mask"] = self.tokenize(prompt, sample["state"])
        return sample
