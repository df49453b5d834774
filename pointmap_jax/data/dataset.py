"""Writing and reading demonstration datasets: TFDS in `array_record` format (no TensorFlow needed), one
record per step in the layout of `schema.py`.

Writing goes through a staging area so that an interrupted collection loses nothing: `DatasetWriter.add_episode`
validates every step and stages the episode's serialised records (encoded in worker processes if asked);
`finalize()` concatenates the staged records in episode-id order into the dataset's shards, writes its TFDS
metadata and removes the staging area. Layout of a finished dataset:

    ROOT/kitchen_demos/1.0.0/{dataset_info.json, features.json, metadata.json, *.array_record-*, steps_index.npz}

`metadata.json` holds `{"episodes": [{episode_id, seed, num_steps, first_record, language_instruction,
camera: {...}, scene: {task, ...}, ...}], "image_size": [H, W]}`; `steps_index.npz` holds the low-dimensional columns
(`episode_id`, `step`, `action`, `state`) of every record in record order, so action chunks and
normalisation statistics need no image decoding. Records keep generation order (shuffling is disabled), and
the reader checks each record's (episode_id, step) against the index.
"""

import collections
import concurrent.futures
import functools
import json
import logging
import multiprocessing
import os
import pathlib
import shutil
from collections.abc import Mapping

import numpy as np

from pointmap_jax.data import records, schema
from pointmap_jax.paths import flatten


class _DropOpenCVNotice:
    """TFDS decodes PNG frames with PIL when OpenCV is absent and says so at WARNING on the first frame: a
    notice, not a fault (OpenCV decodes a 128 px frame in ~0.16 ms against PIL's ~0.26 ms, measured, and is a
    170 MB install). Only that line is dropped; `pip install opencv-python-headless` makes TFDS use it."""

    def filter(self, record) -> bool:
        return not str(record.msg).startswith("OpenCV is not installed")


_OPENCV_NOTICE_FILTER = _DropOpenCVNotice()

DATASET_NAME = "kitchen_demos"
VERSION = "1.0.0"
SHARD_BYTES = 256 * 2**20  # target size of a finished dataset's array_record files


class DatasetWriter:
    """Validates and stages episodes under `root`, then writes the TFDS dataset (`finalize`).

    An episode is a nested dict in the record layout with a leading time axis T on every array (depth uint16
    millimetres [T, H, W]), `language_instruction` one string, plus `metadata` (JSON-serialisable: task,
    seed, camera configuration, scene parameters, ...). `action_bound`: the |action| limit the writer enforces
    (1.0 for the kitchen's normalised delta actions; None for real-robot action spaces). `workers`: processes
    that encode staged episodes (PNG, zlib, serialisation: most of the cost of writing) while the caller goes
    on; 0 encodes in the calling process.

    Staging: every episode becomes `_staging/episode_XXXXXX.array_record` (its serialised step records) +
    `.index.npz` (its actions and states) + `.json` (its metadata). The JSONs are written in episode-id order,
    each once its records are complete, so an interrupted collection keeps a contiguous prefix of complete
    episodes and a new writer on the same root resumes after it.
    """

    def __init__(
        self, root: str | os.PathLike, *, image_size: tuple[int, int], action_bound: float | None = 1.0,
        workers: int = 0,
    ) -> None:  # fmt: skip
        self.root = pathlib.Path(root)
        self.staging = self.root / "_staging"
        self.image_size, self.action_bound, self.workers = tuple(image_size), action_bound, workers
        if list(self.root.glob(f"{DATASET_NAME}/*/dataset_info.json")):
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
        committed = [m["episode_id"] for m in self.staged()]
        if committed != list(range(len(committed))):
            raise ValueError(f"{self.staging}: the staged episodes are not numbered 0..{len(committed) - 1}; "
                             "was a file deleted by hand? Restore it or start a new --out.")  # fmt: skip
        self._next_id = len(committed)
        for path in self.staging.glob("episode_*"):  # parts of episodes an interruption cut off before their JSON
            if int(path.name.split(".")[0].removeprefix("episode_")) >= self._next_id:
                path.unlink()
        self._pending: collections.deque = collections.deque()  # (episode id, future of its record file, metadata)
        self._pool: concurrent.futures.Executor | None = None

    def staged(self) -> list[dict]:
        """Metadata of the complete episodes staged so far (sorted by episode id)."""
        return [json.loads(p.read_text()) for p in sorted(self.staging.glob("episode_*.json"))]

    def add_episode(self, episode: Mapping, metadata: Mapping) -> int:
        """Validates every step (raising schema.StepError naming the episode, step and field) and stages the
        episode; returns its id. Nothing is written for an episode with a bad step. With workers, the episode
        is complete on disk once a later call, `flush()` or `finalize()` has committed it."""
        episode_id = self._next_id
        schema.validate_episode(
            episode, episode_id=episode_id, image_size=self.image_size, action_bound=self.action_bound
        )
        flat = {
            k: np.asarray(v)
            for k, v in flatten({k: v for k, v in episode.items() if k != "language_instruction"}).items()
        }
        name = self._name(episode_id)
        obs = episode["observation"]
        state = schema.kitchen_state(obs["ee_pos"], obs["ee_quat"], obs["gripper"])
        np.savez(f"{name}.index.npz", action=flat["action"], state=state)
        job = functools.partial(
            records.write_episode, f"{name}.array_record", flat, episode_id=episode_id,
            language_instruction=episode["language_instruction"], terminal=bool(metadata.get("success", False)),
            image_size=self.image_size, cameras=schema.CAMERAS, action_dim=schema.ACTION_DIM,
        )  # fmt: skip
        if self.workers:
            if self._pool is None:
                # spawn, not fork: forking a process that runs XLA's threads can deadlock; workers only encode
                context = multiprocessing.get_context("spawn")
                self._pool = concurrent.futures.ProcessPoolExecutor(self.workers, mp_context=context)
            future = self._pool.submit(job)
        else:
            future = concurrent.futures.Future()
            future.set_result(job())
        record = {**metadata, "episode_id": episode_id, "num_steps": len(flat["action"]),
                  "language_instruction": episode["language_instruction"]}  # fmt: skip
        self._pending.append((episode_id, future, record))
        self._next_id += 1
        self._commit(keep=2 * self.workers)  # bounded: each pending episode holds its arrays in memory
        return episode_id

    def _name(self, episode_id: int) -> pathlib.Path:
        return self.staging / f"episode_{episode_id:06d}"

    def _commit(self, keep: int) -> None:
        """Writes the JSON of every encoded episode, in id order, waiting while more than `keep` are pending."""
        while self._pending and (len(self._pending) > keep or self._pending[0][1].done()):
            episode_id, future, record = self._pending.popleft()
            record["num_bytes"] = future.result()  # re-raises an error of the worker
            tmp = self._name(episode_id).with_suffix(".json.tmp")
            tmp.write_text(json.dumps(record))
            tmp.rename(self._name(episode_id).with_suffix(".json"))

    def flush(self) -> None:
        """Waits until every added episode is staged."""
        self._commit(keep=0)

    def close(self) -> None:
        """Flushes and stops the worker processes."""
        try:
            self.flush()
        finally:
            if self._pool is not None:
                self._pool.shutdown()
                self._pool = None

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def finalize(self, *, description: str = "") -> pathlib.Path:
        """Writes the TFDS dataset from every staged episode (their records concatenated into shards of about
        SHARD_BYTES, in episode-id order); returns its version directory."""
        import tensorflow_datasets as tfds
        from array_record.python import array_record_module

        self.close()
        episodes = self.staged()
        if not episodes:
            raise ValueError(f"No staged episodes in {self.staging}; nothing to write.")
        first = np.cumsum([0] + [e["num_steps"] for e in episodes[:-1]])
        shards: list[list[dict]] = [[]]
        for e, f in zip(episodes, first, strict=True):
            e["first_record"] = int(f)
            if shards[-1] and sum(x["num_bytes"] for x in shards[-1]) + e["num_bytes"] > SHARD_BYTES:
                shards.append([])
            shards[-1].append(e)
        build = self.root / DATASET_NAME / f"incomplete.{VERSION}"  # renamed to VERSION once complete
        shutil.rmtree(build, ignore_errors=True)
        build.mkdir(parents=True)
        for i, shard in enumerate(shards):
            path = build / f"{DATASET_NAME}-train.array_record-{i:05d}-of-{len(shards):05d}"
            writer = array_record_module.ArrayRecordWriter(os.fspath(path), records.ARRAY_RECORD_OPTIONS)
            for e in shard:
                reader = array_record_module.ArrayRecordReader(os.fspath(self._name(e["episode_id"])) + ".array_record")
                if reader.num_records() != e["num_steps"]:
                    raise ValueError(f"{self.staging}: episode {e['episode_id']} has {reader.num_records()} records, "
                                     f"its metadata {e['num_steps']} steps; the staging area is damaged.")  # fmt: skip
                for serialized in reader.read_all():
                    writer.write(serialized)
                reader.close()
            writer.close()
        index = {"episode_id": [], "step": [], "action": [], "state": []}
        for e in episodes:
            with np.load(f"{self._name(e['episode_id'])}.index.npz") as z:
                index["action"].append(z["action"])
                index["state"].append(z["state"])
            index["episode_id"].append(np.full(e["num_steps"], e["episode_id"], np.int32))
            index["step"].append(np.arange(e["num_steps"], dtype=np.int32))
        np.savez(build / "steps_index.npz", **{k: np.concatenate(v) for k, v in index.items()})
        split = tfds.core.SplitInfo(
            name="train", shard_lengths=[sum(e["num_steps"] for e in shard) for shard in shards],
            num_bytes=sum(e["num_bytes"] for e in episodes),
        )  # fmt: skip
        tfds.folder_dataset.write_metadata(
            data_dir=build, features=records.features(self.image_size, schema.CAMERAS, schema.ACTION_DIM),
            split_infos=[split], version=VERSION, check_data=False,
            description=description or "Calibrated RGB-D robot demonstrations (pointmap_jax).",
            disable_shuffling=True,
            metadata=tfds.core.MetadataDict(episodes=episodes, image_size=list(self.image_size)),
        )  # fmt: skip
        version_dir = build.with_name(VERSION)
        build.rename(version_dir)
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
    episode, padded with its last action), `action_is_pad` [horizon] bool, `prompt` str, `episode_id`, `step`,
    `sim` {qpos [nq], qvel [nv]} (the simulator state that re-renders the step; empty for real-robot data);
    with `tokenize(prompt, state) -> (ids [L], mask [L])` (e.g. a tokenizer with pi0.5's discretised state), also
    `tokenized_prompt` / `tokenized_prompt_mask`.
    """

    def __init__(self, root: str | os.PathLike, *, horizon: int, tokenize=None) -> None:
        import tensorflow_datasets as tfds

        logging.getLogger("absl").addFilter(_OPENCV_NOTICE_FILTER)  # a no-op when already added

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
            "sim": rec["sim"],
        }  # fmt: skip
        if self.tokenize is not None:
            sample["tokenized_prompt"], sample["tokenized_prompt_mask"] = self.tokenize(prompt, sample["state"])
        return sample
