"""Build the network of a stage and load one from a checkpoint folder."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from coda_model.autoencoders import IdentityVAE, OccupancyVAE, ShapeVAE
from coda_model.checkpoint import load_checkpoint
from coda_model.configs import STAGES, CodaConfig
from coda_model.errors import CheckpointError, ConfigError
from coda_model.flows import IdentityFlow, OccupancyFlow, ShapeFlow
from coda_model.lora import apply_lora


def build_model(stage: str, cfg: CodaConfig) -> nn.Module:
    """A freshly initialised network of ``stage`` (one of STAGES)."""
    builders = {
        "vae-occ": lambda: OccupancyVAE(cfg.occ_vae),
        "vae-shape": lambda: ShapeVAE(cfg.shape_vae, cfg.grid.block),
        "vae-id": lambda: IdentityVAE(cfg.id_vae, cfg.grid.block, cfg.codebook.dim),
        "occ": lambda: OccupancyFlow(cfg),
        "shape": lambda: ShapeFlow(cfg),
        "id": lambda: IdentityFlow(cfg),
    }
    if stage not in builders:
        raise ConfigError(f"Stage {stage!r} does not exist. Available stages: {list(STAGES)}")
    return builders[stage]()


def load_model(
    folder: Path, stage: str, cfg: CodaConfig | None = None, weights: str = "ema", device="cpu"
) -> nn.Module:
    """Network of ``stage`` with the weights of checkpoint ``folder`` (eval mode, no grads).

    If ``cfg`` is given, the checkpoint must have been trained with the same representation
    (config name, or the same grids and codebook for an ablation of it).
    """
    ck_cfg, state, meta = load_checkpoint(folder, stage, weights)
    same = (
        cfg is None
        or ck_cfg.name == cfg.name
        or (
            ck_cfg.grid == cfg.grid
            and ck_cfg.codebook == cfg.codebook
            and ck_cfg.condition.image_size == cfg.condition.image_size
        )
    )
    if not same:
        raise CheckpointError(
            f"Checkpoint {folder} was trained with config {ck_cfg.name!r}, expected {cfg.name!r}."
        )
    model = build_model(stage, ck_cfg)
    lora = meta.get("lora")
    if lora:
        apply_lora(model, lora["rank"], lora["alpha"])
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise CheckpointError(
            f"Checkpoint {folder} does not fit the {stage!r} model of config "
            f"{ck_cfg.name!r}: missing {missing[:5]}, unexpected "
            f"{unexpected[:5]}."
        )
    model.requires_grad_(False)
    return model.eval().to(device)


VAES_OF_STAGE = {"occ": ("vae-occ",), "shape": ("vae-shape",), "id": ("vae-shape", "vae-id")}


def load_frozen_vaes(
    run_dir: Path, cfg: CodaConfig, stage: str, device="cpu"
) -> dict[str, nn.Module]:
    """The autoencoders a flow stage needs, from a run folder (``RUN/vae-occ`` ...), frozen."""
    return {s: load_model(Path(run_dir) / s, s, cfg, device=device) for s in VAES_OF_STAGE[stage]}


@torch.no_grad()
def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
