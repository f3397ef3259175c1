"""Held-out figures a training run logs beside its losses: sampled, not teacher-forced losses.

A flow's velocity loss says little about what a sample scores once decoded. Every
``TrainConfig.sample_every`` steps the trainer samples the stage on a few held-out views with
the EMA weights, the earlier stages at ground truth (teacher-forced: the true Omega for stage 2,
the true Omega and shape for stage 3), decodes, and scores against the targets:

- ``shape``: surface F-score of the decoded field against the target field, at 1 and 2 fine
  voxels (the fixed set's F@5 mm is about 1 voxel of its 0.64 m workspace at 128^3);
- ``id``: share of near-surface fine cells whose decoded code is the true one.

Pure functions on numpy arrays in fine-voxel units; the sampler is the one the pipeline uses
(:class:`~coda_model.flows.solver.ODESolver` on the stage's :class:`FlowPath`).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes

from coda_model.decode import assemble_field
from coda_model.flows.path import grounded_init
from coda_model.flows.solver import ODESolver
from coda_model.representation import nearest_code


def surface_points(field: np.ndarray) -> np.ndarray:
    """(R, R, R) field (< 0 inside) -> (M, 3) float zero-level-set vertices [fine voxels]."""
    if not (field < 0).any() or (field < 0).all():
        return np.zeros((0, 3))
    verts, _, _, _ = marching_cubes(np.pad(field, 1, constant_values=1.0), level=0.0)
    return verts - 1


def points_fscore(pred: np.ndarray, true: np.ndarray, tau: float) -> float:
    """F-score of (M, 3) predicted vs (K, 3) true surface points at distance ``tau`` (their
    units): harmonic mean of the shares of each set within ``tau`` of the other."""
    if not len(pred) or not len(true):
        return 0.0
    p = float(np.mean(cKDTree(true).query(pred)[0] <= tau))
    r = float(np.mean(cKDTree(pred).query(true)[0] <= tau))
    return 0.0 if p + r == 0 else 2 * p * r / (p + r)


@torch.no_grad()
def sample_sparse(task, model, idx: list[int], device, steps: int = 16, seed: int = 0):
    """Stage 2 or 3 of ``task`` (a SparseFlowTask) sampled at the true sites of the examples
    ``idx``: (latents (B, N, C), padded sites dict). Shape starts from the observed-surface
    init, identity from noise, as the pipeline does."""
    mdl = model.module if hasattr(model, "module") else model
    gen = torch.Generator().manual_seed(seed)
    obs, s = task.batch(idx, gen)
    c = s["z"].shape[-1] if task.stage == "shape" else s["a"].shape[-1]
    eps = torch.randn((*s["mask"].shape, c), generator=gen)
    x0 = eps
    if task.stage == "shape" and task.cfg.shape_flow.observed_init:
        x0 = grounded_init(s["z_obs"], s["m_obs"], eps)
    mask = s["mask"].to(device)
    ctx = mdl.prepare(obs.to(device), s["coords"].to(device), mask)
    z = s["z"].to(device)

    def v(x, t):
        return model(x, t, ctx) if task.stage == "shape" else model(x, t, ctx, z)

    x = ODESolver(v, task.path).sample(x0.to(device) * mask[..., None], steps)
    return x.cpu(), s


@torch.no_grad()
def sampled_metrics(task, model, idx: list[int], device, steps: int = 16) -> dict[str, float]:
    """The held-out figures of the module docstring for a sparse flow stage's task (empty for
    the autoencoders and stage 1)."""
    stage = getattr(task, "stage", None)
    if stage not in ("shape", "id"):
        return {}
    cfg = task.cfg
    x, _ = sample_sparse(task, model, idx, device, steps)
    out: dict[str, list[float]] = {}
    for k, i in enumerate(idx):
        e = task.examples[i]
        n = len(e.coords)
        coords = e.coords.astype(np.int64)
        if stage == "shape":
            vae = task.vaes["vae-shape"]
            blocks = vae.decode(x[k, :n].to(next(vae.parameters()).device))[:, 0].cpu().numpy()
            pred = surface_points(assemble_field(coords, blocks, cfg.grid.coarse))
            true = surface_points(
                assemble_field(coords, e.tsdf.astype(np.float32), cfg.grid.coarse)
            )
            for tau in (1, 2):
                out.setdefault(f"f{tau}vox", []).append(points_fscore(pred, true, tau))
        else:
            vae = task.vaes["vae-id"]
            codes = vae.decode(x[k, :n].to(next(vae.parameters()).device)).cpu().numpy()
            c = codes.shape[1]
            got = nearest_code(codes.transpose(0, 2, 3, 4, 1).reshape(-1, c), task.codebook.numpy())
            near = (np.abs(e.tsdf.astype(np.float32)) * cfg.grid.truncation < 1.5).ravel()
            ok = got.reshape(-1) == e.labels.astype(np.int64).ravel()
            out.setdefault("code_accuracy", []).append(float(ok[near].mean()) if near.any() else 0)
    return {k: float(np.mean(v)) for k, v in out.items()}
