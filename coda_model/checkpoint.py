"""Checkpoints: a folder per model with ``config.json`` (format version, model kind, the full
CodaConfig, sha256 of the weights) and ``model.safetensors``; trainers add ``ema.safetensors``,
``optimizer.pt`` and ``state.json`` (step) for resuming."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from coda_model.configs import CodaConfig, config_from_dict, config_to_dict
from coda_model.errors import CheckpointError

FORMAT_VERSION = 1


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _rebuild_hint(kind: str, cfg_name: str = "NAME") -> str:
    return (
        f"rebuild it with `real2sim train --stage {kind} --config {cfg_name} --data DIR --out RUN`"
    )


def save_checkpoint(
    folder: Path,
    kind: str,
    cfg: CodaConfig,
    state: dict[str, torch.Tensor],
    ema_state: dict[str, torch.Tensor] | None = None,
    extra: dict | None = None,
) -> Path:
    """Write config.json + model.safetensors (+ ema.safetensors) atomically into ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    hashes = {}
    for fname, sd in (("model.safetensors", state), ("ema.safetensors", ema_state)):
        if sd is None:
            continue
        tmp = folder / (fname + ".tmp")
        save_file({k: v.detach().contiguous().cpu() for k, v in sd.items()}, str(tmp))
        tmp.replace(folder / fname)
        hashes[fname] = sha256_of(folder / fname)
    meta = {
        "format_version": FORMAT_VERSION,
        "kind": kind,
        "config": config_to_dict(cfg),
        "sha256": hashes,
        **(extra or {}),
    }
    tmp = folder / "config.json.tmp"
    tmp.write_text(json.dumps(meta, indent=1))
    tmp.replace(folder / "config.json")
    return folder


def read_meta(folder: Path, kind: str | None = None) -> dict:
    folder = Path(folder)
    path = folder / "config.json"
    if not path.exists():
        raise CheckpointError(f"Checkpoint {path} is missing; " + _rebuild_hint(kind or "STAGE"))
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(
            f"Checkpoint {path} is corrupt ({e}); " + _rebuild_hint(kind or "STAGE")
        ) from e
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"Checkpoint {path} has format_version "
            f"{meta.get('format_version')}, expected {FORMAT_VERSION}."
        )
    if kind is not None and meta.get("kind") != kind:
        raise CheckpointError(
            f"Checkpoint {folder} holds a {meta.get('kind')!r} model, expected {kind!r}."
        )
    return meta


def load_checkpoint(
    folder: Path, kind: str | None = None, weights: str = "ema", verify: bool = True
) -> tuple[CodaConfig, dict[str, torch.Tensor], dict]:
    """Read a checkpoint folder.

    Args:
        weights: "ema" (falls back to "model" when absent) or "model".
        verify: check the sha256 recorded in config.json.

    Returns:
        (config, state dict, meta).
    """
    folder = Path(folder)
    meta = read_meta(folder, kind)
    cfg = config_from_dict(meta["config"])
    fname = (
        "ema.safetensors"
        if weights == "ema" and "ema.safetensors" in meta["sha256"]
        else "model.safetensors"
    )
    path = folder / fname
    hint = _rebuild_hint(meta.get("kind", kind or "STAGE"), cfg.name)
    if not path.exists():
        raise CheckpointError(f"Checkpoint weights {path} are missing; {hint}")
    if verify and sha256_of(path) != meta["sha256"].get(fname):
        raise CheckpointError(
            f"Checkpoint weights {path} do not match the sha256 in "
            f"{folder / 'config.json'} (corrupt or replaced); {hint}"
        )
    try:
        state = load_file(str(path))
    except Exception as e:  # safetensors raises several exception types for bad files
        raise CheckpointError(f"Checkpoint weights {path} are unreadable ({e}); {hint}") from e
    return cfg, state, meta
