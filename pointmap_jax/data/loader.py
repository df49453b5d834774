"""Deterministic batching: the batch of step s is a pure function of (seed, s), so a resumed run sees
exactly the batches an uninterrupted run would; each process materialises only its share of the global
batch (multi-host). Samples become the model's flat batch dict (image slots, raw calibration, normalised and
padded state/actions); images stay uint8 until the jitted step."""

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from pointmap_jax.data import normalize as norm
from pointmap_jax.data.transforms import actions_to_camera_frame


class DeterministicSampler:
    """Epoch-wise permutations of range(num_examples); global_batch indices per step."""

    def __init__(self, num_examples: int, global_batch: int, seed: int) -> None:
        if num_examples <= 0:
            raise ValueError("the dataset is empty")
        self.num_examples, self.global_batch, self.seed = num_examples, global_batch, seed

    def indices(self, step: int) -> np.ndarray:
        start = step * self.global_batch
        positions = np.arange(start, start + self.global_batch)
        epochs = positions // self.num_examples
        out = np.empty(self.global_batch, np.int64)
        for epoch in np.unique(epochs):
            perm = np.random.default_rng([self.seed, int(epoch)]).permutation(self.num_examples)
            sel = epochs == epoch
            out[sel] = perm[positions[sel] % self.num_examples]
        return out


def to_model_batch(
    samples: Sequence[Mapping],
    *,
    camera_slots: Sequence[tuple[str, str | None]],
    stats: Mapping[str, norm.NormStats] | None,
    quantile: bool,
    action_dim: int,
    action_frame_camera: str | None = None,
    cameras_off: bool = False,
) -> dict[str, np.ndarray]:
    """Stacks samples into the flat batch dict the train step consumes.

    Keys: image/<slot> uint8 [B, H, W, 3], image_mask/<slot>, depth/<slot> [B, H, W] metres,
    intrinsics/<slot> [B, 3, 3], cam_to_base/<slot> [B, 4, 4], ee_pos [B, 3], state [B, action_dim],
    tokenized_prompt(_mask) [B, L], and (when the samples have them) actions [B, H, action_dim]. A slot whose
    camera is absent gets zeros and mask False. With action_frame_camera, actions are rotated into that camera's
    frame (OC-VLA) first. With cameras_off (the state-only baseline) every slot is absent.
    """
    first = samples[0]["cameras"]
    batch: dict[str, np.ndarray] = {}
    known = {name for _, name in camera_slots if name is not None}
    for sample in samples:
        unknown = sorted(set(sample["cameras"]) - known)
        if unknown:
            raise ValueError(f"Sample cameras {unknown} are not mapped to an image slot ({dict(camera_slots)}).")
    for slot, name in camera_slots:
        present = not cameras_off and name is not None and all(name in s["cameras"] for s in samples)
        ref = first[name] if present else next(iter(first.values()))
        for field in ("rgb", "depth", "intrinsics", "cam_to_base"):
            key = "image" if field == "rgb" else field
            if present:
                batch[f"{key}/{slot}"] = np.stack([s["cameras"][name][field] for s in samples])
            else:
                shape, dtype = (len(samples), *ref[field].shape), ref[field].dtype
                if field in ("intrinsics", "cam_to_base"):
                    batch[f"{key}/{slot}"] = np.broadcast_to(np.eye(shape[-1], dtype=dtype), shape).copy()
                else:
                    batch[f"{key}/{slot}"] = np.zeros(shape, dtype)
        batch[f"image_mask/{slot}"] = np.full(len(samples), present)
    state = np.stack([s["state"] for s in samples]).astype(np.float32)
    if stats is not None:
        state = norm.normalize(state, stats["state"], quantile=quantile)
    if state.shape[-1] > action_dim:
        raise ValueError(f"state dim {state.shape[-1]} exceeds the model's action_dim {action_dim}.")
    batch["state"] = np.pad(state, ((0, 0), (0, action_dim - state.shape[-1]))).astype(np.float32)
    if "actions" in samples[0]:  # training; inference samples carry no actions
        actions = np.stack([s["actions"] for s in samples]).astype(np.float32)
        if action_frame_camera is not None:
            cams = np.stack([s["cameras"][action_frame_camera]["cam_to_base"] for s in samples])
            actions = np.asarray(actions_to_camera_frame(actions, cams))
        if stats is not None:
            actions = norm.normalize(actions, stats["actions"], quantile=quantile)
        if actions.shape[-1] > action_dim:
            raise ValueError(f"action dim {actions.shape[-1]} exceeds the model's action_dim {action_dim}.")
        batch["actions"] = np.pad(actions, ((0, 0), (0, 0), (0, action_dim - actions.shape[-1]))).astype(np.float32)
    batch["ee_pos"] = np.stack([s["ee_pos"] for s in samples]).astype(np.float32)
    batch["tokenized_prompt"] = np.stack([s["tokenized_prompt"] for s in samples]).astype(np.int32)
    batch["tokenized_prompt_mask"] = np.stack([s["tokenized_prompt_mask"] for s in samples]).astype(bool)
    return batch


class Loader:
    """`batch(step)` -> this process's share of global batch `step` (flat batch dict).

    `augment_samples`: applied to a batch's samples before they are stacked, e.g. `sim.rerender.OnlineRerender`;
    each sample then carries `batch_step` and `batch_slot` (its position in the global batch) so that the
    augmentation can be a pure function of (seed, step) as the batch is."""

    def __init__(
        self, dataset, *, global_batch: int, seed: int, process_index: int = 0, process_count: int = 1,
        augment_samples: Callable[[list[dict]], list[dict]] | None = None, **transform,
    ) -> None:  # fmt: skip
        if global_batch % process_count:
            raise ValueError(f"global batch {global_batch} is not divisible by the process count {process_count}.")
        self.dataset, self.transform, self.augment_samples = dataset, transform, augment_samples
        self.sampler = DeterministicSampler(len(dataset), global_batch, seed)
        local = global_batch // process_count
        self.local_slice = slice(process_index * local, (process_index + 1) * local)

    def _sample(self, step: int, j: int) -> dict:
        """Sample j of this process's share of batch `step`."""
        sample = self.dataset[int(self.sampler.indices(step)[self.local_slice][j])]
        return {**sample, "batch_step": step, "batch_slot": self.local_slice.start + j}

    def _stack(self, samples: list[dict]) -> dict[str, np.ndarray]:
        if self.augment_samples is not None:
            samples = self.augment_samples(samples)
        return to_model_batch(samples, **self.transform)

    def batch(self, step: int) -> dict[str, np.ndarray]:
        return self._stack([self._sample(step, j) for j in range(self.local_slice.stop - self.local_slice.start)])

    def iterate(self, start_step: int, end_step: int, *, num_threads: int = 8, prefetch: int = 2):
        """Batches start_step .. end_step - 1 in order, read by grain with `num_threads` threads and `prefetch`
        batches ahead. Step s's batch is exactly `batch(s)` (a pure function of (seed, s)), so a resumed run
        that starts here sees what an uninterrupted one saw."""
        import grain

        local = self.local_slice.stop - self.local_slice.start
        offset = start_step * local

        samples = grain.MapDataset.range((end_step - start_step) * local).map(
            lambda position: self._sample(*divmod(offset + position, local))
        )
        batches = samples.batch(local, batch_fn=self._stack)
        options = grain.ReadOptions(num_threads=num_threads, prefetch_buffer_size=prefetch * local)
        return iter(batches.to_iter_dataset(options))
