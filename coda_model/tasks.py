"""What one training step of each stage computes: batches from cached examples and the loss.

The flow stages use the frozen autoencoders to turn cached targets into latents once (at task
construction), and :class:`~coda_model.flows.path.FlowPath` for the path (the same object the
sampler uses). Loss of the flows: mean squared error between predicted and target velocity
along the path from x_init = m_obs * x_obs + (1 - m_obs) * eps to the target latent.
"""

from __future__ import annotations

import numpy as np
import torch

from coda_model.configs import CodaConfig
from coda_model.data import SceneExample
from coda_model.encoders.condition import ObservationBatch
from coda_model.flows.path import FlowPath, grounded_init
from coda_model.representation import coarse_any, make_codebook, observed_occupancy


def observation_batch(
    examples: list[SceneExample], masks: list[np.ndarray | None] | None = None
) -> ObservationBatch:
    rgb = torch.from_numpy(np.stack([e.rgb for e in examples])).permute(0, 3, 1, 2).float() / 255
    pts = torch.from_numpy(np.stack([e.points for e in examples])).permute(0, 3, 1, 2).float()
    val = torch.from_numpy(np.stack([e.valid for e in examples]))[:, None].float()
    mask = None
    if masks is not None and any(m is not None for m in masks):
        mask = torch.from_numpy(
            np.stack(
                [
                    np.zeros(e.valid.shape, np.float32) if m is None else m.astype(np.float32)
                    for e, m in zip(examples, masks)
                ]
            )
        )[:, None]
    return ObservationBatch(rgb, pts, val, mask)


def pad_sites(items: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Pad per-scene site tensors (N_i, ...) to (B, N_max, ...) and add mask (B, N_max)."""
    n = max(1, max(len(it["coords"]) for it in items))
    out = {}
    for key in items[0]:
        t0 = items[0][key]
        buf = torch.zeros((len(items), n, *t0.shape[1:]), dtype=t0.dtype)
        for i, it in enumerate(items):
            buf[i, : len(it[key])] = it[key]
        out[key] = buf
    mask = torch.zeros(len(items), n, dtype=torch.bool)
    for i, it in enumerate(items):
        mask[i, : len(it["coords"])] = True
    out["mask"] = mask
    return out


class Task:
    """Base: holds the examples, draws batches, computes the loss of ``model``."""

    def __init__(self, cfg: CodaConfig, examples: list[SceneExample], vaes: dict | None = None):
        self.cfg = cfg
        self.examples = examples
        self.vaes = vaes or {}
        self.path = FlowPath()
        self.codebook = torch.from_numpy(make_codebook(cfg.codebook.size, cfg.codebook.dim))

    def loss(self, model, idx: list[int], gen: torch.Generator, device) -> dict:
        raise NotImplementedError

    def _flow_loss(self, v: torch.Tensor, dx: torch.Tensor, mask=None) -> torch.Tensor:
        err = (v - dx.to(v.dtype)).pow(2)
        if mask is None:
            return err.mean()
        m = mask[..., None].to(err.dtype)
        return (err * m).sum() / (m.sum() * err.shape[-1]).clamp(min=1)


class VAEOccTask(Task):
    def loss(self, model, idx, gen, device):
        omega = torch.from_numpy(np.stack([self.examples[i].omega for i in idx]))[:, None]
        return model(omega.float().to(device), gen)


class VAEShapeTask(Task):
    max_cells = 8192

    def _cells(self, idx, gen):
        cells = torch.cat([torch.from_numpy(self.examples[i].tsdf.astype(np.float32)) for i in idx])
        if len(cells) > self.max_cells:
            cells = cells[torch.randperm(len(cells), generator=gen)[: self.max_cells]]
        return cells

    def loss(self, model, idx, gen, device):
        return model(self._cells(idx, gen).to(device), gen)


class VAEIdTask(Task):
    max_cells = 8192

    def loss(self, model, idx, gen, device):
        lab = torch.cat([torch.from_numpy(self.examples[i].labels.astype(np.int64)) for i in idx])
        tsdf = torch.cat([torch.from_numpy(self.examples[i].tsdf.astype(np.float32)) for i in idx])
        if len(lab) > self.max_cells:
            sel = torch.randperm(len(lab), generator=gen)[: self.max_cells]
            lab, tsdf = lab[sel], tsdf[sel]
        codes = self.codebook[lab].permute(0, 4, 1, 2, 3)  # (M, 6, b, b, b)
        weight = (tsdf.abs() * self.cfg.grid.truncation < 1.5).float()  # near-surface cells
        return model(codes.to(device), weight.to(device), gen)


class OccFlowTask(Task):
    """Stage 1. Latents: x1 = E(Omega), x_obs = E(Omega_obs), m_obs = latent cells whose
    coarse footprint holds observed points. Object-first mixing when the mask encoder is on."""

    def __init__(self, cfg, examples, vaes):
        super().__init__(cfg, examples, vaes)
        self.vae = vaes["vae-occ"]
        self.factor = cfg.grid.coarse // cfg.latent_resolution
        om = torch.from_numpy(np.stack([e.omega for e in examples]))[:, None]
        ob = torch.from_numpy(np.stack([e.omega_obs for e in examples]))[:, None]
        self.x1 = self._encode(om)
        self.x_obs = self._encode(ob)
        self.m_obs = torch.from_numpy(
            np.stack([coarse_any(e.omega_obs, self.factor) for e in examples])
        )[:, None]

    @torch.no_grad()
    def _encode(self, omega: torch.Tensor) -> torch.Tensor:
        dev = next(self.vae.parameters()).device
        return torch.cat(
            [
                self.vae.encode(omega[i : i + 16].float().to(dev)).cpu()
                for i in range(0, len(omega), 16)
            ]
        )

    def _masked(self, i: int, gen: torch.Generator):
        """A single-object variant of example i: (mask, x1, x_obs, m_obs) or None."""
        e = self.examples[i]
        codes = [j for j in range(1, e.n_objects + 1) if (e.instance == j).any()]
        if not codes:
            return None
        j = codes[int(torch.randint(len(codes), (1,), generator=gen))]
        mask = e.instance == j
        om = np.zeros_like(e.omega)
        c = e.coords[(e.label_bits >> j) & 1 == 1].astype(np.int64)
        om[c[:, 0], c[:, 1], c[:, 2]] = True
        ob = observed_occupancy(e.points[mask & e.valid], self.cfg.grid.coarse)
        x = self._encode(torch.from_numpy(np.stack([om, ob]))[:, None])
        return mask, x[0], x[1], torch.from_numpy(coarse_any(ob, self.factor))[None]

    def batch(self, idx, gen):
        x1, x_obs, m_obs = self.x1[idx].clone(), self.x_obs[idx].clone(), self.m_obs[idx].clone()
        masks = [None] * len(idx)
        p = self.cfg.condition.mask_probability if self.cfg.condition.mask_encoder else 0.0
        for k, i in enumerate(idx):
            if p > 0 and float(torch.rand((), generator=gen)) < p:
                v = self._masked(i, gen)
                if v is not None:
                    masks[k], x1[k], x_obs[k], m_obs[k] = v
        return observation_batch([self.examples[i] for i in idx], masks), x1, x_obs, m_obs

    def loss(self, model, idx, gen, device):
        obs, x1, x_obs, m_obs = self.batch(idx, gen)
        eps = torch.randn(x1.shape, generator=gen)
        x0 = grounded_init(x_obs, m_obs, eps) if self.cfg.occ_flow.observed_init else eps
        t = self.path.sample_t(len(idx), gen)
        ps = self.path.sample(x0, x1, t)
        mdl = model.module if hasattr(model, "module") else model
        ctx = mdl.prepare(obs.to(device))
        v = model(ps.x_t.to(device), t.to(device), ctx)
        return {"loss": self._flow_loss(v, ps.dx_t.to(device))}


class SparseFlowTask(Task):
    """Stages 2 and 3 on ground-truth coordinates. Latents per scene: Z = E_shape(TSDF),
    Z_obs = E_shape(projective TSDF of the depth), A = E_id(codes)."""

    stage = "shape"

    def __init__(self, cfg, examples, vaes):
        super().__init__(cfg, examples, vaes)
        shape_vae, id_vae = vaes["vae-shape"], vaes.get("vae-id")
        dev = next(shape_vae.parameters()).device
        enc = lambda vae, x: vae.encode(x.to(dev)).cpu()
        self.sites = []
        with torch.no_grad():
            for e in examples:
                item = {
                    "coords": torch.from_numpy(e.coords.astype(np.int64)),
                    "z": enc(shape_vae, torch.from_numpy(e.tsdf.astype(np.float32))),
                    "z_obs": enc(shape_vae, torch.from_numpy(e.obs_tsdf.astype(np.float32))),
                    "m_obs": torch.from_numpy(e.obs_mask),
                }
                if self.stage == "id":
                    codes = self.codebook[torch.from_numpy(e.labels.astype(np.int64))]
                    item["a"] = enc(id_vae, codes.permute(0, 4, 1, 2, 3))
                self.sites.append(item)

    def batch(self, idx, gen):
        items, masks = [], []
        p = self.cfg.condition.mask_probability if self.cfg.condition.mask_encoder else 0.0
        for i in idx:
            item, mask = self.sites[i], None
            e = self.examples[i]
            if p > 0 and float(torch.rand((), generator=gen)) < p:
                codes = [j for j in range(1, e.n_objects + 1) if (e.instance == j).any()]
                if codes:
                    j = codes[int(torch.randint(len(codes), (1,), generator=gen))]
                    keep = torch.from_numpy((e.label_bits >> j) & 1 == 1)
                    item = {k: v[keep] for k, v in item.items()}
                    mask = e.instance == j
            items.append(item)
            masks.append(mask)
        return observation_batch([self.examples[i] for i in idx], masks), pad_sites(items)

    def loss(self, model, idx, gen, device):
        obs, s = self.batch(idx, gen)
        target = s["z"] if self.stage == "shape" else s["a"]
        eps = torch.randn(target.shape, generator=gen)
        flow_cfg = self.cfg.flow(self.stage)
        if self.stage == "shape" and flow_cfg.observed_init:
            x0 = grounded_init(s["z_obs"], s["m_obs"], eps)
        else:
            x0 = eps
        t = self.path.sample_t(len(idx), gen)
        ps = self.path.sample(x0, target, t)
        mdl = model.module if hasattr(model, "module") else model
        mask = s["mask"].to(device)
        ctx = mdl.prepare(obs.to(device), s["coords"].to(device), mask)
        if self.stage == "shape":
            v = model(ps.x_t.to(device), t.to(device), ctx)
        else:
            v = model(ps.x_t.to(device), t.to(device), ctx, s["z"].to(device))
        return {"loss": self._flow_loss(v, ps.dx_t.to(device), mask)}


class IdFlowTask(SparseFlowTask):
    stage = "id"


TASKS = {
    "vae-occ": VAEOccTask,
    "vae-shape": VAEShapeTask,
    "vae-id": VAEIdTask,
    "occ": OccFlowTask,
    "shape": SparseFlowTask,
    "id": IdFlowTask,
}


@torch.no_grad()
def fit_latent_stats(stage: str, vae, task: Task, max_cells: int = 65536) -> None:
    """Fit the per-channel latent normalisation of a VAE on the training examples."""
    dev = next(vae.parameters()).device
    ex = task.examples
    if stage == "vae-occ":
        om = torch.from_numpy(np.stack([e.omega for e in ex]))[:, None].float()
        mus = [vae.encode_raw(om[i : i + 16].to(dev))[0] for i in range(0, len(om), 16)]
        mu = torch.cat(mus).permute(0, 2, 3, 4, 1).reshape(-1, vae.cfg.latent_channels)
    elif stage == "vae-shape":
        cells = torch.cat([torch.from_numpy(e.tsdf.astype(np.float32)) for e in ex])[:max_cells]
        mu = vae.encode_raw(cells.to(dev))[0]
    else:
        lab = torch.cat([torch.from_numpy(e.labels.astype(np.int64)) for e in ex])[:max_cells]
        mu = vae.encode_raw(task.codebook[lab].permute(0, 4, 1, 2, 3).to(dev))[0]
    vae.stats.fit(mu.float())
