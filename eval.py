"""Evaluate a policy in the batched MJX kitchens and print the paper-style success table.

    python eval.py <config> --checkpoint DIR [--tasks all|<category>|<names>] [--episodes 50]
        [--cameras fixed|randomized|randomized_high|randomized_extreme|unseen] [--execute-steps 25] [--seed S]
        [--ablate none|images] [--layouts fixed|seen|unseen] [--spawn-deviation ALONG_M TOWARDS_M] [--out DIR]
    python eval.py --policy expert|random|zero [--tasks ...]      (no checkpoint needed)

Writes `results.json` ({"episodes": [{task, seed, success, steps, camera_poses, ...}], "summary": {...}}) and
`results.md` to --out. All logic lives in `pointmap_jax.eval`.
"""

from pointmap_jax.eval.cli import main

if __name__ == "__main__":
    from pointmap_jax import runtime

    runtime.setup()
    main()
