"""Closed-loop evaluation wall time of a full-size pi0.5 + EE pointmap policy (random bf16 weights: the time,
not the success, is measured) through `eval.py`'s batched path: every chunk one `Policy.infer_batch` call
for the whole batch of environments, action chunk 50, 25 executed.

    python -m benchmarks.eval_model_bench [--tasks all] [--episodes 50] [--max-steps N] [--tiny]

Random weights rarely succeed, so every episode runs to its horizon: the worst case of a real evaluation.
With --max-steps the horizons are capped and the record says so (extrapolate per chunk from `chunk_s`).
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

import configs
from benchmarks.record import write_record
from pointmap_jax.data.normalize import NormStats
from pointmap_jax.eval import rollout, tables
from pointmap_jax.models import policies
from pointmap_jax.models.tokenizer import WordHashTokenizer
from pointmap_jax.serving.policy import Policy
from pointmap_jax.training.checkpoints import build_assets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="all")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--max-steps", type=int, default=None)
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--tiny", action="store_true", help="the debug model: a CPU smoke run of this script")
    args = parser.parse_args()
    config = configs.get_config("debug_pointmap" if args.tiny else "pi05_kitchen_pointmap")
    model = policies.make_model(config.model, rngs=nnx.Rngs(0))
    if not args.tiny:
        graphdef, params = nnx.split(model, nnx.Param)
        model = nnx.merge(graphdef, jax.tree.map(lambda x: x.astype(jnp.bfloat16), params))
    identity = NormStats(
        np.zeros(8, np.float32), np.ones(8, np.float32), -np.ones(8, np.float32), np.ones(8, np.float32)
    )
    policy = Policy(model, build_assets(config, {"state": identity, "actions": identity}), warmup=False)  # as eval.py
    words = WordHashTokenizer(config.model.max_token_len)

    def prompt_fn(text):
        ids, mask = words.tokenize(text)
        return {"tokenized_prompt": ids, "tokenized_prompt_mask": mask}

    eval_config = rollout.EvalConfig(tasks=tables.resolve_tasks(args.tasks), episodes=args.episodes,
                                     image_size=args.image_size, max_steps=args.max_steps)  # fmt: skip
    start = time.perf_counter()
    episodes = rollout.evaluate(eval_config, policy, prompt_fn=prompt_fn, progress=False)
    wall = time.perf_counter() - start
    steps = max(e["steps"] for e in episodes)
    record = {
        "model": "debug_pointmap (tiny)" if args.tiny else "pi05 + pointmap (ee), bf16, random weights",
        "tasks": len(eval_config.tasks),
        "episodes_per_task": args.episodes, "max_steps": args.max_steps, "image_size": args.image_size,
        "wall_s": wall, "compile_included": True, "max_episode_steps": steps,
        "chunks": -(-steps // eval_config.execute_steps), "env_steps": sum(e["steps"] for e in episodes),
        "success_rate": tables.summarize(episodes)["average"],
    }  # fmt: skip
    record["chunk_s"] = wall / record["chunks"]
    path = write_record("eval_model_bench", record)
    print({k: v for k, v in record.items()}, f"\nwrote {path}")


if __name__ == "__main__":
    main()
