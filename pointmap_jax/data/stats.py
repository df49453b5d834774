"""Normalisation statistics of a training config's dataset, checked before training.

    python -m pointmap_jax.data.stats --config pi05_kitchen_pointmap [--out data/kitchen_h50/norm_stats.json]

Computes mean, std, q01 and q99 of the state and the actions over every step of the dataset (from its
low-dimensional index, no image decoding), writes them in openpi's `norm_stats.json` schema (by default
next to the dataset, where the configs look for them) and reports the known pitfalls: near-constant
dimensions, q01 ~ q99 (quantile normalisation divides by their gap) and heavy outliers (values far outside
[q01, q99], which quantile normalisation maps far outside [-1, 1]). Exits 1 when a problem is found and
`--strict` is given.
"""

import argparse
import pathlib
import sys

import numpy as np

from pointmap_jax.data import normalize as norm

OUTLIER_GAPS = 5.0  # a value this many (q99 - q01) gaps beyond [q01, q99] is a heavy outlier


def dataset_stats(state: np.ndarray, actions: np.ndarray) -> dict[str, norm.NormStats]:
    """Statistics of state [N, S] and actions [N, A] (per step)."""
    return {"state": norm.compute_stats(state), "actions": norm.compute_stats(actions)}


def check_outliers(values: np.ndarray, stats: norm.NormStats, key: str, *, gaps: float = OUTLIER_GAPS) -> list[str]:
    """One line per dimension with values more than `gaps` x (q99 - q01) outside [q01, q99]."""
    values = np.asarray(values, np.float64)
    gap = np.maximum(stats.q99 - stats.q01, 1e-6)
    beyond = np.maximum(stats.q01 - values, values - stats.q99) / gap
    problems = []
    for d in np.flatnonzero((beyond > gaps).any(axis=0)):
        count = int((beyond[:, d] > gaps).sum())
        problems.append(
            f"{key}[{d}]: {count} value(s) up to {beyond[:, d].max():.1f} x (q99 - q01) outside [q01, q99] "
            f"(max |x| {np.abs(values[:, d]).max():.3g}); check for glitches or unit errors in those steps"
        )
    return problems


def compute_for_config(config_name: str, out: str | None = None) -> tuple[pathlib.Path, list[str]]:
    """Writes the stats of `config_name`'s dataset; returns (path, problems)."""
    import configs
    from pointmap_jax.data.dataset import DemoDataset, dataset_dir

    config = configs.get_config(config_name)
    if config.data.kind != "rlds" or not config.data.path:
        raise ValueError(f"Config {config_name!r} does not read a dataset (data.kind={config.data.kind!r}).")
    dataset = DemoDataset(config.data.path, horizon=1)
    state, actions = dataset.index["state"], dataset.index["action"]
    stats = dataset_stats(state, actions)
    problems = norm.check_stats(stats)
    problems += check_outliers(state, stats["state"], "state") + check_outliers(actions, stats["actions"], "actions")
    path = pathlib.Path(out) if out else dataset_dir(config.data.path).parents[1] / "norm_stats.json"
    norm.save_norm_stats(stats, path)
    return path, problems


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", required=True, help="a training config name (python train.py --help lists them)")
    parser.add_argument("--out", help="norm_stats.json path (default: next to the dataset)")
    parser.add_argument("--strict", action="store_true", help="exit 1 when a problem is found")
    args = parser.parse_args(argv)
    path, problems = compute_for_config(args.config, args.out)
    print(f"wrote {path}")
    for p in problems:
        print(f"WARNING {p}")
    return 1 if problems and args.strict else 0


if __name__ == "__main__":
    sys.exit(main())
