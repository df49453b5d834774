"""`python train.py <config> [--field=value ...] --exp-name NAME [--resume | --overwrite]`."""

import sys

import tyro

import configs
from pointmap_jax import runtime
from pointmap_jax.training.config import TrainConfig


def parse(argv: list[str]) -> TrainConfig:
    """Selects a named config by the first positional argument, then applies field overrides (tyro)."""
    if not argv or argv[0].startswith("-"):
        raise SystemExit(
            "usage: python train.py <config> [--field=value ...] --exp-name NAME [--resume | --overwrite]\n"
            f"configs: {', '.join(configs.names())}"
        )
    try:
        base = configs.get_config(argv[0])
    except ValueError as err:
        raise SystemExit(str(err)) from None
    # The model field is a union (Pi0Config | SmolVLAConfig): without AvoidSubcommands tyro would ask for a
    # subcommand naming the family; the named config has already chosen it, and its fields stay overridable.
    return tyro.cli(TrainConfig, default=base, args=argv[1:], description=configs.describe(argv[0]),
                    config=(tyro.conf.AvoidSubcommands,))  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    from pointmap_jax.training.train_loop import train

    runtime.setup()
    config = parse(sys.argv[1:] if argv is None else argv)
    train(config)
