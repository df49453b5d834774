"""Initial weights for a run: random, an openpi checkpoint, a big_vision PaliGemma npz or (SmolVLA) a LeRobot
checkpoint, with new geometry subtrees filled as configured (copied from the RGB tower or left at random init)."""

import logging

from pointmap_jax.models import openpi_io, policies
from pointmap_jax.training.config import WeightsConfig

log = logging.getLogger(__name__)


def load_initial_weights(model: policies.Model, cfg: WeightsConfig) -> dict[str, list[str]]:
    """Loads `cfg` into `model` in place; returns {"loaded": [...], "initialised": [...]} top-level subtrees."""
    all_paths = list(openpi_io.model_params(model))
    if cfg.kind == "none":
        initialised = all_paths
    else:
        if cfg.path is None:
            raise ValueError(f"weights.kind={cfg.kind!r} needs weights.path.")
        family = policies.family(model.config)
        if cfg.kind not in family.weights_kinds:
            raise ValueError(f"weights.kind={cfg.kind!r} cannot initialise a {family.name} model; it loads "
                             f"{list(family.weights_kinds)} checkpoints.")  # fmt: skip
        if cfg.kind == "openpi":
            params = openpi_io.load_openpi_params(cfg.path)
            allow = model.config.geometry.new_params_regex()
        elif cfg.kind == "lerobot":
            from pointmap_jax.models.lerobot_io import load_lerobot_smolvla

            source, _ = load_lerobot_smolvla(cfg.path)
            params = openpi_io.model_params(source)
            allow = model.config.geometry.new_params_regex()
        else:
            params = openpi_io.load_paligemma_npz(cfg.path)
            allow = ".*"  # the npz has only SigLIP and the PaliGemma LLM expert
        initialised = openpi_io.load_into_model(model, params, allow_missing=allow)
    copied = []
    if model.config.geometry.enabled and model.config.geometry.init == "rgb":
        tower = model.config.geometry.tower_name
        copied = [f"{tower}/{p}" for p in model.init_geometry_from_rgb()]
    init_only = [p for p in initialised if p not in set(copied)]

    def roots(paths):
        return sorted({"/".join(p.split("/")[:2]) if p.startswith("PaliGemma/") else p.split("/")[0] for p in paths})

    loaded = [p for p in all_paths if p not in set(initialised)]
    summary = {"loaded": roots(loaded), "copied_from_rgb": roots(copied), "initialised": roots(init_only)}
    log.info("weights (%s): loaded %s; copied from RGB tower %s; random init %s", cfg.kind, summary["loaded"],
             summary["copied_from_rgb"], summary["initialised"])  # fmt: skip
    return summary
