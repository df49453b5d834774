"""Shared benchmark plumbing: timing with block_until_ready, device facts, JSON records."""

import datetime
import json
import os
import pathlib
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from importlib import metadata

import jax

# BENCH_RESULTS_DIR redirects the records (e.g. to a folder that a remote machine sends back as it writes).
RESULTS = pathlib.Path(os.environ.get("BENCH_RESULTS_DIR") or pathlib.Path(__file__).resolve().parent / "results")


def time_fn(fn: Callable, *args, warmup: int = 3, repeats: int = 20) -> dict:
    """Median / min / max wall seconds of fn(*args) after warm-up; every call is block_until_ready'd."""
    for _ in range(warmup):
        jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return {
        "median_s": statistics.median(times),
        "min_s": min(times),
        "max_s": max(times),
        "repeats": repeats,
    }


def copy_bandwidth(num_bytes: int = 1 << 28, repeats: int = 20) -> float:
    """Measured device copy bandwidth in bytes/s (bytes read + bytes written) of a large float32 array."""
    import jax.numpy as jnp

    x = jnp.ones((num_bytes // 4,), jnp.float32)
    copy = jax.jit(lambda a: a * 1.0000001)  # a real read + write pass XLA cannot elide
    t = time_fn(copy, x, repeats=repeats)["median_s"]
    return 2 * num_bytes / t


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def hardware() -> dict:
    dev = jax.devices()[0]
    return {
        "platform": dev.platform,
        "device_kind": dev.device_kind,
        "device_count": jax.device_count(),
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "processor": platform.processor() or platform.uname().processor,
    }


def versions() -> dict:
    names = ["jax", "jaxlib", "flax", "optax", "orbax-checkpoint", "numpy", "mujoco", "mujoco-mjx"]
    return {"python": platform.python_version(), **{n: _version(n) for n in names}}


def source_commit() -> str | None:
    """The repository's commit, with "+dirty" when tracked files differ from it. Without git (a copied tree, as on
    the GPU machine) it is `POINTMAP_COMMIT`, which the sender sets from its own clean checkout; else None."""
    root = pathlib.Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True)
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD"], cwd=root, capture_output=True)
    except OSError:
        head = None
    if head is None or head.returncode != 0:
        return os.environ.get("POINTMAP_COMMIT") or None
    return head.stdout.strip() + ("+dirty" if dirty.returncode else "")


def check_clean(commit: str | None) -> None:
    """A record names the code that produced it: refuse a dirty tree unless `POINTMAP_ALLOW_DIRTY=1` (then the
    record says `"dirty": true`, and its commit ends in "+dirty")."""
    if commit and commit.endswith("+dirty") and os.environ.get("POINTMAP_ALLOW_DIRTY") != "1":
        raise SystemExit(
            f"benchmark record refused: the tree has uncommitted changes ({commit}). Commit them, or set "
            "POINTMAP_ALLOW_DIRTY=1 to write a record marked dirty (for a trial, not for the README)."
        )


# The code a benchmark runs is the tree as it was when it started (each imports this module first): checked then,
# so that a run of many minutes is not spent on a record that would be refused, and recorded as such even if the
# tree changes while it runs.
COMMIT = source_commit()
check_clean(COMMIT)


def write_record(name: str, payload: dict, path: pathlib.Path | None = None) -> pathlib.Path:
    """Writes benchmarks/results/<name>_<device>_<utc>.json (or overwrites `path`) and returns its path."""
    commit = COMMIT
    RESULTS.mkdir(parents=True, exist_ok=True)
    hw = hardware()
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    kind = hw["device_kind"].replace(" ", "-").lower() if hw["platform"] != "cpu" else "cpu"
    path = path or RESULTS / f"{name}_{kind}_{stamp}.json"
    record = {
        "benchmark": name,
        "command": " ".join([pathlib.Path(sys.executable).name, *sys.argv]),
        "utc": stamp,
        "hardware": hw,
        "versions": versions(),
        "commit": commit,
        "dirty": bool(commit and commit.endswith("+dirty")),
        **payload,
    }
    path.write_text(json.dumps(record, indent=2) + "\n")
    return path
