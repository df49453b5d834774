"""Normalisation statistics in openpi's `norm_stats.json` schema, and the (un)normalise transforms.

File: {"norm_stats": {"state": {"mean": [...], "std": [...], "q01": [...], "q99": [...]}, "actions": {...}}}.
pi0.5 uses quantile normalisation ((x - q01) / (q99 - q01 + 1e-6) * 2 - 1), pi0 z-scores, as openpi does.
"""

import dataclasses
import json
import pathlib

import numpy as np


@dataclasses.dataclass(frozen=True)
class NormStats:
    mean: np.ndarray
    std: np.ndarray
    q01: np.ndarray | None = None
    q99: np.ndarray | None = None

    def to_json(self) -> dict:
        return {k: None if v is None else np.asarray(v).tolist() for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_json(cls, data: dict) -> "NormStats":
        return cls(
            **{
                k: None if data.get(k) is None else np.asarray(data[k], np.float32)
                for k in ("mean", "std", "q01", "q99")
            }
        )


def compute_stats(values: np.ndarray) -> NormStats:
    """Exact statistics of values [N, D] (mean, std, 1st / 99th percentile per dimension)."""
    values = np.asarray(values, np.float64)
    return NormStats(
        mean=values.mean(0).astype(np.float32),
        std=values.std(0).astype(np.float32),
        q01=np.quantile(values, 0.01, axis=0).astype(np.float32),
        q99=np.quantile(values, 0.99, axis=0).astype(np.float32),
    )


def save_norm_stats(stats: dict[str, NormStats], path: str | pathlib.Path) -> pathlib.Path:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"norm_stats": {k: v.to_json() for k, v in stats.items()}}, indent=2))
    return path


def load_norm_stats(path: str | pathlib.Path) -> dict[str, NormStats]:
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"Normalisation stats {path} not found. Compute them for the dataset first "
            "(mean/std/q01/q99 of state and actions, openpi's norm_stats.json schema)."
        )
    data = json.loads(path.read_text())
    if "norm_stats" not in data:
        raise ValueError(f"{path} is not a norm_stats.json file (missing top-level key 'norm_stats').")
    return {k: NormStats.from_json(v) for k, v in data["norm_stats"].items()}


def normalize(x: np.ndarray, stats: NormStats, *, quantile: bool) -> np.ndarray:
    d = x.shape[-1]
    if quantile:
        q01, q99 = stats.q01[..., :d], stats.q99[..., :d]
        return (x - q01) / (q99 - q01 + 1e-6) * 2.0 - 1.0
    return (x - stats.mean[..., :d]) / (stats.std[..., :d] + 1e-6)


def unnormalize(x: np.ndarray, stats: NormStats, *, quantile: bool) -> np.ndarray:
    d = x.shape[-1]
    if quantile:
        q01, q99 = stats.q01, stats.q99
        n = q01.shape[-1]
        head = (x[..., :n] + 1.0) / 2.0 * (q99 - q01 + 1e-6) + q01
        return np.concatenate([head, x[..., n:]], axis=-1) if d > n else head[..., :d]
    mean = np.pad(stats.mean, (0, max(0, d - stats.mean.shape[-1])))[:d]
    std = np.pad(stats.std, (0, max(0, d - stats.std.shape[-1])), constant_values=1.0)[:d]
    return x * (std + 1e-6) + mean


def check_stats(stats: dict[str, NormStats], *, min_range: float = 1e-3) -> list[str]:
    """Warnings for the known openpi pitfall: near-constant dimensions or q01 ~ q99 blow up normalised values."""
    problems = []
    for key, s in stats.items():
        for d in range(len(s.mean)):
            if s.mean[d] == 0 and s.std[d] == 0:
                continue  # an all-zero padding dimension normalises to a constant: harmless
            if s.std[d] < min_range:
                problems.append(f"{key}[{d}]: near-constant (std {s.std[d]:.2e})")
            if s.q01 is not None and s.q99[d] - s.q01[d] < min_range:
                problems.append(f"{key}[{d}]: q99 - q01 = {s.q99[d] - s.q01[d]:.2e} (quantile normalisation explodes)")
    return problems
