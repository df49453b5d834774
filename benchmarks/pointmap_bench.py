"""Pointmap construction throughput: batch x 3 cameras x 224 x 224, jitted, vs. device copy bandwidth.

    .venv/bin/python -m benchmarks.pointmap_bench [--batch 1 8 32] [--repeats 20]

Measures the model's preprocessing path for pointmaps (depth + K + cam_to_base + ee_pos ->
EE-frame pointmap -> normalised model input). Bytes counted are the minimum that must move:
depth read (4 B/px) + normalised pointmap written (12 B/px) + validity mask written (1 B/px).
"""

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.record import copy_bandwidth, time_fn, write_record
from pointmap_jax import geometry as geo

H = W = 224
CAMERAS = 3
BYTES_PER_PIXEL = 4 + 12 + 1


@jax.jit
def _pointmap_input(depth, intrinsics, cam_to_base, ee_pos):
    points, valid = geo.pointmap(depth, intrinsics, cam_to_base, ee_pos[:, None], frame="ee")
    return geo.normalize_pointmap(points, valid), valid


def _inputs(batch: int):
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 3.0, (batch, CAMERAS, H, W)).astype(np.float32)
    depth[:, :, ::17, ::13] = 0.0  # holes, as on a RealSense
    k = np.broadcast_to(geo.intrinsics_from_fovy(60.0, H, W), (batch, CAMERAS, 3, 3))
    cams = np.broadcast_to(np.eye(4, dtype=np.float32), (batch, CAMERAS, 4, 4)).copy()
    cams[..., :3, 3] = rng.normal(size=(batch, CAMERAS, 3))
    ee = rng.normal(size=(batch, 3)).astype(np.float32)
    return tuple(jnp.asarray(x) for x in (depth, k, cams, ee))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 8, 32])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()

    bandwidth = copy_bandwidth(repeats=args.repeats)
    rows = []
    for batch in args.batch:
        inputs = _inputs(batch)
        timing = time_fn(_pointmap_input, *inputs, repeats=args.repeats)
        pixels = batch * CAMERAS * H * W
        achieved = pixels * BYTES_PER_PIXEL / timing["median_s"]
        rows.append(
            {
                "batch": batch,
                "cameras": CAMERAS,
                "height": H,
                "width": W,
                **timing,
                "pixels_per_s": pixels / timing["median_s"],
                "bytes_per_s": achieved,
                "fraction_of_copy_bandwidth": achieved / bandwidth,
            }
        )
        print(
            f"batch {batch:4d} x {CAMERAS} cams: {timing['median_s'] * 1e3:8.3f} ms  "
            f"{achieved / 1e9:7.2f} GB/s  ({100 * achieved / bandwidth:5.1f}% of copy {bandwidth / 1e9:.1f} GB/s)"
        )
    path = write_record(
        "pointmap_bench",
        {"copy_bandwidth_bytes_per_s": bandwidth, "bytes_per_pixel": BYTES_PER_PIXEL, "rows": rows},
    )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
