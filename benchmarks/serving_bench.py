"""End-to-end policy latency over the websocket protocol vs the model's own inference latency.

    python -m benchmarks.serving_bench [--geometry pointmap] [--requests 20] [--tiny]

A full-size pi0.5 (+ EE pointmap tower) with random bf16 weights behind `PolicyServer` on loopback; the real
`openpi-client` sends 3 cameras (224 x 224 RGB + uint16 depth + calibration) per request. Reports the median
client round trip, the median model time inside the policy (`policy_timing.model_ms`), and the overhead.
"""

import argparse
import asyncio
import dataclasses
import statistics
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

import configs
from benchmarks.record import write_record
from pointmap_jax.data.normalize import NormStats
from pointmap_jax.models import policies
from pointmap_jax.models.attention import ATTENTION
from pointmap_jax.models.geometry_encoders import GeometryConfig
from pointmap_jax.serving.policy import Policy
from pointmap_jax.serving.serve import PolicyServer
from pointmap_jax.training.checkpoints import build_assets
from pointmap_jax.training.config import DataConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--geometry", default="pointmap")
    parser.add_argument("--requests", type=int, default=20)
    parser.add_argument("--attention", default="einsum", choices=ATTENTION, help="attention kernel (Pi0Config)")
    parser.add_argument("--tiny", action="store_true", help="the debug model: a CPU smoke run of this script")
    args = parser.parse_args()
    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    base = configs.get_config("debug_pointmap" if args.tiny else "pi05_kitchen_pointmap")
    config = dataclasses.replace(
        base,
        model=dataclasses.replace(base.model, geometry=GeometryConfig(args.geometry), attention=args.attention),
        data=DataConfig(kind="synthetic", image_size=224),
    )
    model = policies.make_model(config.model, rngs=nnx.Rngs(0))
    if not args.tiny:  # inference weights in bf16, as openpi's policy loader restores them
        graphdef, params = nnx.split(model, nnx.Param)
        model = nnx.merge(graphdef, jax.tree.map(lambda x: x.astype(jnp.bfloat16), params))
    identity = NormStats(
        np.zeros(7, np.float32), np.ones(7, np.float32), -np.ones(7, np.float32), np.ones(7, np.float32)
    )
    state_stats = NormStats(*(np.resize(x, 8) for x in (identity.mean, identity.std, identity.q01, identity.q99)))
    policy = Policy(model, build_assets(config, {"state": state_stats, "actions": identity}))

    server = PolicyServer(policy, host="127.0.0.1", port=0)
    ready, loop, stop = threading.Event(), asyncio.new_event_loop(), asyncio.Event()
    threading.Thread(target=lambda: loop.run_until_complete(server.serve_async(ready, stop)), daemon=True).start()
    ready.wait(120)
    client = WebsocketClientPolicy(host="127.0.0.1", port=server.port)
    obs = policy.example_observation()
    rng = np.random.default_rng(0)
    for cam in obs["cameras"].values():
        cam["rgb"] = rng.integers(0, 255, cam["rgb"].shape, dtype=np.uint8)
        cam["depth"] = rng.integers(300, 2500, cam["depth"].shape).astype(np.uint16)
    for _ in range(3):
        client.infer(obs)
    e2e, model_ms, in_process = [], [], []
    for _ in range(args.requests):
        start = time.perf_counter()
        reply = client.infer(obs)
        e2e.append(1e3 * (time.perf_counter() - start))
        model_ms.append(reply["policy_timing"]["model_ms"])
    for _ in range(args.requests):
        start = time.perf_counter()
        policy.infer(obs)
        in_process.append(1e3 * (time.perf_counter() - start))
    loop.call_soon_threadsafe(stop.set)
    result = {
        "model": "debug_pointmap" if args.tiny else "pi05_kitchen_pointmap (full size, bf16 weights)",
        "geometry": args.geometry,
        "attention": args.attention,
        "requests": args.requests,
        "cameras": 3,
        "image_size": 224,
        "e2e_median_ms": statistics.median(e2e),
        "policy_infer_median_ms": statistics.median(in_process),
        "model_median_ms": statistics.median(model_ms),
        "overhead_vs_model_ms": statistics.median(e2e) - statistics.median(model_ms),
    }
    print(result)
    print(f"wrote {write_record('serving_bench', result)}")


if __name__ == "__main__":
    main()
