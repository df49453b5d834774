"""Train a policy by named config: `python train.py <config> --exp-name NAME [--resume | --overwrite]`.

All logic lives in `pointmap_jax.training`; configs are listed in `configs/__init__.py`.
"""

from pointmap_jax.training.cli import main

if __name__ == "__main__":
    main()
