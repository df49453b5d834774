"""`python eval.py`: argument parsing, the policy (a checkpoint or a builtin), the run, the results."""

import argparse
import json
import pathlib
import time

from pointmap_jax.eval import rollout, tables
from pointmap_jax.sim.env import RENDERERS
from pointmap_jax.training import tracking


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="eval.py", description=(__doc__ or "").splitlines()[0])
    parser.add_argument("config", nargs="?", help="the training config name of --checkpoint (for the record)")
    parser.add_argument("--checkpoint", help="a checkpoint step directory written by train.py")
    parser.add_argument("--policy", choices=rollout.BUILTIN_POLICIES, help="a builtin policy instead of a checkpoint")
    parser.add_argument("--tasks", default="all", help="'all', a category (e.g. Doors) or comma-separated tasks")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--cameras", default="fixed", choices=sorted(rollout.CAMERA_PROTOCOLS))
    parser.add_argument("--execute-steps", type=int, default=25, help="actions executed per predicted chunk")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--max-steps", type=int, default=None, help="cap every task's horizon (smoke runs)")
    parser.add_argument("--style", default="unseen", choices=("seen", "unseen"), help="kitchen palettes")
    parser.add_argument("--instances", default="B", choices=("A", "B"), help="object instance split")
    parser.add_argument("--videos", type=int, default=0, help="episodes per task written to OUT/videos as mp4")
    parser.add_argument("--ablate", default="none", choices=rollout.ABLATIONS,
                        help="'images': the blind control, constant zero RGB and depth to the policy")  # fmt: skip
    parser.add_argument("--layouts", default="fixed", choices=("fixed", "seen", "unseen"),
                        help="kitchen layouts (sim.layouts): the default, or varied training / held-out")  # fmt: skip
    parser.add_argument("--spawn-deviation", type=float, nargs=2, default=(0.0, 0.0), metavar=("ALONG_M", "TOWARDS_M"),
                        help="robot placement deviation half-ranges; RoboCasa365's: 0.15 0.05")  # fmt: skip
    parser.add_argument("--renderer", default="jax", choices=RENDERERS,
                        help="what draws the policy's frames: the JAX ray caster or MuJoCo Warp")  # fmt: skip
    parser.add_argument("--tokenizer", help="PaliGemma SentencePiece model, for checkpoints that take text prompts")
    parser.add_argument("--out", default="eval_out")
    parser.add_argument("--wandb", action="store_true", help="also log the table and videos to Weights & Biases")
    parser.add_argument("--wandb-project", default="pointmap_jax")
    parser.add_argument("--wandb-mode", choices=("online", "offline"), help="default: WANDB_MODE's (online)")
    args = parser.parse_args(argv)
    if (args.checkpoint is None) == (args.policy is None):
        parser.error("give exactly one of --checkpoint DIR or --policy {expert,random,zero}")
    return args


def load_policy(checkpoint: str, tokenizer: str | None = None):
    """A checkpoint step directory -> (serving.Policy, prompt_fn or None for `rollout.evaluate`)."""
    from pointmap_jax.serving.policy import Policy

    policy = Policy.from_checkpoint(checkpoint, tokenizer=tokenizer, warmup=False)  # evaluate calls infer_batch only
    prompt_fn = None
    if policy.tokenizer is None:  # checkpoints from before tokenizer assets, trained without PaliGemma's: word ids
        from pointmap_jax.models.tokenizer import WordHashTokenizer

        words = WordHashTokenizer(policy.config.max_token_len)

        def prompt_fn(text: str) -> dict:
            ids, mask = words.tokenize(text)
            return {"tokenized_prompt": ids, "tokenized_prompt_mask": mask}

    return policy, prompt_fn


def _track(args, run: dict, summary: dict, episodes: list[dict], out: pathlib.Path) -> None:
    """With --wandb: one wandb `eval` run (in OUT) with the success table, the average and the videos."""
    name = f"eval {args.config or args.policy or ''} {args.cameras}".strip()
    tracker = tracking.start(out, enabled=args.wandb, name=name, config=run, project=args.wandb_project,
                             mode=args.wandb_mode, job_type="eval")  # fmt: skip
    if not tracker.enabled:
        return
    rows = [
        [task, tables.TASK_CATEGORY[task], t["episodes"], t["success_rate"]] for task, t in summary["tasks"].items()
    ]
    tracker.table("success", ["task", "category", "episodes", "success_rate"], rows)
    for ep in episodes:
        if "video" in ep:
            tracker.video(f"videos/{ep['task']}", ep["video"])
    tracker.summary({"average_success": summary["average"], **{f"success/{c}": r for c, r in
                                                                summary["categories"].items()}})  # fmt: skip
    tracker.finish()


def main(argv=None) -> dict:
    args = parse_args(argv)
    config = rollout.EvalConfig(
        tasks=tables.resolve_tasks(args.tasks), episodes=args.episodes, cameras=args.cameras,
        execute_steps=args.execute_steps, seed=args.seed, image_size=args.image_size, max_steps=args.max_steps,
        style=args.style, instances=args.instances, videos=args.videos, ablate=args.ablate, layouts=args.layouts,
        spawn_deviation_m=tuple(args.spawn_deviation), renderer=args.renderer,
    )  # fmt: skip
    policy, prompt_fn = (args.policy, None) if args.policy else load_policy(args.checkpoint, args.tokenizer)
    start = time.perf_counter()
    out = pathlib.Path(args.out)
    episodes = rollout.evaluate(config, policy, prompt_fn=prompt_fn, video_dir=str(out / "videos"))
    wall = time.perf_counter() - start
    summary = tables.write_results(episodes, out)
    run = {"config": args.config, "checkpoint": args.checkpoint, "policy": args.policy or "checkpoint",
           "eval": {k: v for k, v in vars(config).items()}, "wall_s": wall}  # fmt: skip
    (out / "run.json").write_text(json.dumps(run, indent=2, default=list))
    _track(args, run, summary, episodes, out)
    print(tables.markdown_table(summary))
    print(f"{len(episodes)} episodes in {wall:.1f} s; results in {out}/")
    return summary
