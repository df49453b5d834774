"""The step records of a demonstration dataset: their TFDS feature spec, and the encoding of one validated
episode into its serialised step records (RGB as PNG, depth zlib-compressed) in an `array_record` file.

Encoding is the expensive part of writing a dataset (a few ms of CPU per 3-camera step at 128²), so it runs in
worker processes while the collector keeps the accelerator busy. This module therefore imports neither JAX nor
TensorFlow: a spawned worker loads numpy, PIL and tensorflow_datasets only and never touches the device.
"""

import functools
import io
import os
import pathlib

import numpy as np

from pointmap_jax.paths import unflatten

# one record per step, in the order of the episode; readable by array_record's reader and TFDS's data source
ARRAY_RECORD_OPTIONS = "group_size:1"


def features(image_size: tuple[int, int], cameras: tuple[str, ...], action_dim: int):
    """The TFDS FeaturesDict of one step record (the layout of `schema.py`)."""
    import tensorflow_datasets as tfds

    h, w = image_size
    tensor = tfds.features.Tensor
    camera = lambda: tfds.features.FeaturesDict({
        "rgb": tfds.features.Image(shape=(h, w, 3), encoding_format="png"),
        "depth": tensor(shape=(h, w), dtype=np.uint16, encoding=tfds.features.Encoding.ZLIB),
        "intrinsics": tensor(shape=(3, 3), dtype=np.float32),
        "cam_to_base": tensor(shape=(4, 4), dtype=np.float32),
    })  # fmt: skip
    return tfds.features.FeaturesDict({
        "episode_id": np.int32, "step": np.int32, "is_first": np.bool_, "is_last": np.bool_, "is_terminal": np.bool_,
        "observation": tfds.features.FeaturesDict({
            **{cam: camera() for cam in cameras},
            "ee_pos": tensor(shape=(3,), dtype=np.float32), "ee_quat": tensor(shape=(4,), dtype=np.float32),
            "joint_pos": tensor(shape=(7,), dtype=np.float32), "gripper": tensor(shape=(1,), dtype=np.float32),
        }),
        "action": tensor(shape=(action_dim,), dtype=np.float32),
        "language_instruction": tfds.features.Text(),
        "sim": tfds.features.FeaturesDict({
            "qpos": tensor(shape=(None,), dtype=np.float32), "qvel": tensor(shape=(None,), dtype=np.float32),
        }),
    })  # fmt: skip


_features = functools.lru_cache(maxsize=4)(features)


def png(rgb: np.ndarray) -> bytes:
    """uint8 [H, W, 3] -> PNG bytes (lossless; the fastest zlib level: images are written once, read often)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def write_episode(
    path: str | os.PathLike, arrays: dict[str, np.ndarray], *, episode_id: int, language_instruction: str,
    terminal: bool, image_size: tuple[int, int], cameras: tuple[str, ...], action_dim: int,
) -> int:  # fmt: skip
    """Serialises the steps of one episode into the array_record file `path`; returns the file's size in bytes.

    `arrays`: the episode's fields flattened to '/'-separated keys (`observation/wrist/rgb`, ...), each with a
    leading time axis T, already validated against the schema. The file is written under a temporary name
    and renamed when complete, so a file at `path` is never partial.
    """
    from array_record.python import array_record_module

    feats = _features(tuple(image_size), tuple(cameras), action_dim)
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    writer = array_record_module.ArrayRecordWriter(os.fspath(tmp), ARRAY_RECORD_OPTIONS)
    steps = len(arrays["action"])
    for t in range(steps):
        step = unflatten({key: value[t] for key, value in arrays.items()})
        for cam in cameras:
            step["observation"][cam]["rgb"] = png(step["observation"][cam]["rgb"])
        step.update(
            episode_id=episode_id, step=t, is_first=t == 0, is_last=t == steps - 1,
            is_terminal=bool(terminal and t == steps - 1), language_instruction=language_instruction,
        )  # fmt: skip
        writer.write(feats.serialize_example(step))
    writer.close()
    tmp.rename(path)
    return path.stat().st_size
