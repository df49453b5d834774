"""Export a training checkpoint step as an openpi-style checkpoint directory.

    python -m pointmap_jax.tools.export --checkpoint RUN_DIR/STEP --out OUT_DIR [--asset-id kitchen]

Writes OUT_DIR/params (orbax, openpi's released layout: readable by openpi's `restore_params` and by
`pointmap_jax.models.openpi_io.load_openpi_params`) and OUT_DIR/assets/<asset-id>/norm_stats.json (openpi's
schema), plus OUT_DIR/assets/<asset-id>/pointmap_jax.json with the geometry conventions and the config.
"""

import argparse
import json
import pathlib

from pointmap_jax.models import openpi_io
from pointmap_jax.training.checkpoints import read_assets


def export(checkpoint: str | pathlib.Path, out: str | pathlib.Path, asset_id: str = "kitchen") -> pathlib.Path:
    checkpoint, out = pathlib.Path(checkpoint), pathlib.Path(out)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"{out} exists and is not empty; choose a new --out directory.")
    assets = read_assets(checkpoint)
    params = openpi_io.load_openpi_params(checkpoint)
    openpi_io.export_openpi_params(params, out / "params")
    asset_dir = out / "assets" / asset_id
    asset_dir.mkdir(parents=True, exist_ok=True)
    (asset_dir / "norm_stats.json").write_text(json.dumps({"norm_stats": assets["norm_stats"]}, indent=2))
    extra = {k: assets[k] for k in ("geometry", "camera_slots", "norm_stats_quantile", "config") if k in assets}
    (asset_dir / "pointmap_jax.json").write_text(json.dumps(extra, indent=2))
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, help="a checkpoint step directory (holds params/, assets/)")
    parser.add_argument("--out", required=True)
    parser.add_argument("--asset-id", default="kitchen")
    args = parser.parse_args(argv)
    print(f"exported to {export(args.checkpoint, args.out, args.asset_id)}")


if __name__ == "__main__":
    main()
