"""The CODA pipeline: complete the scene once, decompose it afterwards.

``CodaPipeline.run(obs, samples, seed)`` reads like the paper: sample the coarse occupancy
(stage 1), the shape latent at its sites (stage 2), the identity latent conditioned on the shape
(stage 3), decode the shape to a mesh and split it by nearest identity code. K samples run as
one batch from seeds seed, seed + 1, ...; sample k depends only on its own seed.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import trimesh

from coda_model.checkpoint import read_meta
from coda_model.configs import STAGES, CodaConfig, config_from_dict
from coda_model.data import TruthGrids
from coda_model.decode import (
    assemble_field,
    extract_mesh,
    label_solids,
    split_by_identity,
    split_solids,
    vertex_codes,
)
from coda_model.encoders.condition import ObservationBatch
from coda_model.errors import CheckpointError
from coda_model.flows.feature_matching import without_feature_matching
from coda_model.flows.path import FlowPath, grounded_init, seeded_noise
from coda_model.flows.solver import ODESolver
from coda_model.fusion import fuse_observation, lifted_identity
from coda_model.models import load_model
from coda_model.observe import (
    ObservationArrays,
    partial_geometry,
    prepare_observation,
    resize_labels,
)
from coda_model.precision import resolve_precision
from coda_model.representation import blocks_of, coarse_any, make_codebook, observed_occupancy
from coda_model.solidity import fill_behind_surface
from coda_model.support import rest_on_support
from coda_model.tasks import pad_sites

STAGE_SEED = {"occ": 0, "shape": 1, "id": 2}


def stage_seed(seed: int, stage: str) -> int:
    """Seed of a stage's noise for one sample (independent streams per stage)."""
    return int(seed) * 3 + STAGE_SEED[stage]


@dataclass
class CodaSample:
    """One completed, decomposed scene.

    Attributes:
        seed: the sample's seed.
        omega: (R_c, R_c, R_c) bool coarse occupancy.
        coords: (N, 3) int64 active sites; z: (N, C_z) shape latent; a: (N, C_a) identity latent
            (normalised latent space).
        scene_field: (R_f, R_f, R_f) float32 decoded (and, with fusion, fused) field over B,
            < 0 inside; workspace: B.
        mesh: the scene mesh, metres, world frame: the zero level set of ``scene_field``,
            extracted when first read (the lifted identity meshes each solid itself and does
            not need it: 0.1-0.5 s a sample).
        face_codes: (F,) identity code per triangle (0 = environment).
        environment: environment meshes; objects: object meshes (world frame).
        environment_boxes: (M, 2, 3) boxes filling the environment solid (collision geometry),
            metres, world frame, or None.
        timings: seconds per step of this batch (shared by the samples of a batch).
    """

    seed: int
    omega: np.ndarray
    coords: np.ndarray
    z: np.ndarray
    a: np.ndarray
    scene_field: np.ndarray
    workspace: object
    face_codes: np.ndarray
    environment: list[trimesh.Trimesh]
    objects: list[trimesh.Trimesh]
    timings: dict = field(default_factory=dict)
    environment_boxes: np.ndarray | None = None

    @functools.cached_property
    def mesh(self) -> trimesh.Trimesh:
        """The scene mesh (metres, world frame), extracted from ``scene_field`` once."""
        return extract_mesh(self.scene_field, self.workspace)


class CodaPipeline:
    """Six frozen networks and the sampler.

    Args:
        cfg: the model config.
        models: {"vae-occ", "vae-shape", "vae-id", "occ", "shape", "id"} -> module (eval mode).
        steps: ODE steps per stage (default: each flow config's ``steps``).
        solver: "euler" or "heun" (default: each flow config's ``solver``).
        fuse: fuse the observed surface into every decoded sample before meshing and splitting
            (``coda_model/fusion.py``: the seen surface stays the measured one, the hidden part
            the sample's); False decodes the samples as the model gives them.
        observed_cells: every coarse cell holding observed points is kept in each sample's
            Omega (the camera saw surface there, so it is occupied whatever stage 1 decodes);
            False takes stage 1's Omega as decoded.
        rest: with a lifted identity, fill the hidden gap under every object down to what it
            rests on (``coda_model/support.py``: the gravity prior the geometric backend's
            completion has), so undersides do not rock in simulation; False keeps the solids
            as decomposed.
        solid: with a lifted identity, fill every object's hidden interior between its seen
            surface and its completed back (``coda_model/solidity.py``: a sampled Omega with
            a gap leaves objects hollow); False keeps the solids as decomposed.
        hidden_reach: with a lifted identity and ``owners``, how far [m] an object may reach
            into hidden space beyond its seen cells and the completions' cells
            (``fusion.lifted_identity``'s ``reach``); None: without bound.
        precision: the flows' number format when sampling, ``"fp32"``, ``"bf16"`` or
            ``"auto"`` (:mod:`coda_model.precision`); on CUDA the flows always run in bf16.
    """

    def __init__(
        self,
        cfg: CodaConfig,
        models: dict,
        device: str = "cpu",
        steps: int | None = None,
        solver: str | None = None,
        fuse: bool = True,
        observed_cells: bool = True,
        rest: bool = True,
        solid: bool = True,
        hidden_reach: float | None = 0.0,
        precision: str = "fp32",
    ):
        missing = [s for s in STAGES if s not in models]
        if missing:
            raise CheckpointError(f"CodaPipeline needs all six models; missing {missing}.")
        self.cfg, self.models, self.device = cfg, models, device
        self.steps, self.solver, self.fuse = steps, solver, fuse
        self.observed_cells = observed_cells
        self.rest, self.solid = rest, solid
        self.hidden_reach = hidden_reach
        self.precision = resolve_precision(precision, device)
        self.path = FlowPath()
        self.codebook = make_codebook(cfg.codebook.size, cfg.codebook.dim)

    @classmethod
    def from_run(
        cls,
        run_dir: Path,
        device: str = "cpu",
        weights: str = "ema",
        vae_dir: Path | None = None,
        **kw,
    ) -> CodaPipeline:
        """Load ``run_dir/<stage>/`` for all six stages (the layout ``train`` writes); the
        autoencoders from ``vae_dir`` if given (an ablation run sharing the full model's)."""
        cfg = config_from_dict(read_meta(Path(run_dir) / "occ", "occ")["config"])
        models = {
            s: load_model(
                Path(vae_dir if (vae_dir and s.startswith("vae")) else run_dir) / s,
                s,
                cfg,
                weights=weights,
                device=device,
            )
            for s in STAGES
        }
        return cls(cfg, models, device, **kw)

    def ablate(self, variant: str) -> CodaPipeline:
        """This pipeline with a Table II variant's grounding switched off at inference.

        Observed initialisation is a sampling choice (x_init from noise instead of the
        observation); feature matching is removed by dropping the flows' injectors. The weights
        stay those trained with grounding, so this measures how much the trained model relies
        on each grounding, not what a model trained without it would reach (for that, train
        ``--config cpu-<variant>``).
        """
        from coda_model.configs import with_ablation

        cfg = with_ablation(self.cfg, variant)
        models = dict(self.models)
        for stage in ("occ", "shape", "id"):
            if not cfg.flow(stage).feature_matching and getattr(models[stage], "injector", None):
                models[stage] = without_feature_matching(models[stage])
        return CodaPipeline(
            cfg,
            models,
            self.device,
            self.steps,
            self.solver,
            self.fuse,
            self.observed_cells,
            self.rest,
            self.solid,
            self.hidden_reach,
            self.precision,
        )

    # -- the method ---------------------------------------------------------------------------
    @torch.no_grad()
    def run(
        self,
        obs,
        samples: int = 1,
        seed: int = 0,
        instance_mask: np.ndarray | None = None,
        pixel_labels: np.ndarray | None = None,
        owners: np.ndarray | None = None,
        truth: TruthGrids | None = None,
        from_truth: tuple[str, ...] = (),
    ) -> list[CodaSample]:
        """Complete and decompose the scene of ``obs`` (a real2sim Observation).

        Args:
            samples: K completions, seeds seed .. seed + K - 1, sampled as one batch.
            instance_mask: optional (H, W) bool mask of one object (object-first variant).
            pixel_labels: optional (H, W) int instance labelling of the image (0 environment,
                k >= 1 instance k, -1 none): the identity comes from it, lifted into each
                sample's solid (``fusion.lifted_identity``), instead of stage 3, which is not
                sampled (the samples' identity latents are then empty).
            owners: optional (R_f, R_f, R_f) int, with ``pixel_labels``: instance k's hidden
                cells where k >= 1 (``fusion.owner_grid`` of per-instance completions); a
                hidden cell it leaves at 0 goes to the nearest seen instance. (K, R_f, R_f,
                R_f): one grid per sample (the completions of a posterior sample each).
            truth, from_truth: the oracle ladder (``real2sim.eval.baselines.coda_ladder``): the
                stages named in ``from_truth`` take the ground truth ``truth`` instead of being
                sampled. ``"occ"``: Omega = truth.omega. ``"shape"``: the field is the true
                TSDF at the sites, through the same assembly as a decoded one (stage 3, if
                sampled, is conditioned on its encoding). ``"id"``: every cell inside the
                sample's solid takes the true label of its nearest occupied cell (codes used as
                codes); ``"id-split"``: the true codes at the sites go through the split that
                stage 3's codes go through (:func:`~coda_model.decode.label_solids`).
        """
        unknown = set(from_truth) - {"occ", "shape", "id", "id-split"}
        if unknown or (from_truth and truth is None):
            raise ValueError(
                f"from_truth takes 'occ', 'shape', 'id', 'id-split' with truth given; got "
                f"{sorted(from_truth)} (truth {'given' if truth is not None else 'None'})."
            )
        id_truth = {"id", "id-split"} & set(from_truth)
        seeds = [seed + k for k in range(samples)]
        timings: dict[str, float] = {}
        clock = time.perf_counter()

        def tick(name):
            nonlocal clock
            now = time.perf_counter()
            timings[name] = now - clock
            clock = now

        arrays = prepare_observation(obs, self.cfg)
        if instance_mask is not None:  # object-first: ground stage 1 in the object's pixels only
            arrays = self.masked_arrays(arrays, instance_mask)
        batch = self.observation_batch(arrays, instance_mask).to(self.device)  # one copy
        tick("prepare")
        if "occ" in from_truth:
            omega = torch.from_numpy(truth.omega)[None].repeat(len(seeds), 1, 1, 1)
        else:
            omega = self.sample_occupancy(batch, arrays, seeds)  # stage 1: (K, R, R, R) bool
        tick("occupancy")
        sites = self.active_sites(omega)  # fixed coordinates of Z and A
        if "shape" in from_truth:
            z = self.truth_latents(sites, truth)
        else:
            z = self.sample_shape(batch, sites, obs, seeds, arrays)  # stage 2: (K, N, C_z)
        tick("shape")
        stage3 = pixel_labels is None and not id_truth
        if stage3:
            a = self.sample_identity(batch, sites, z, seeds)  # stage 3: (K, N, C_a)
        tick("identity")
        out = []
        for k, s in enumerate(seeds):
            n = int(sites["mask"][k].sum())
            coords = sites["coords"][k, :n].cpu().numpy()
            if "shape" in from_truth:
                blocks = blocks_of(truth.tsdf, coords, self.cfg.grid.block)
                field = assemble_field(coords, blocks.astype(np.float32), self.cfg.grid.coarse)
            else:
                field = self.decode_field(coords, z[k, :n])
            if self.fuse:  # the seen surface is the measured one, in every sample
                field = fuse_observation(field, coords, obs, self.cfg)
            scene_field = field
            a_k = a[k, :n].cpu().numpy() if stage3 else np.zeros((n, 0), np.float32)
            if pixel_labels is not None:  # identity lifted from the image's instance labels
                own = owners[k] if owners is not None and owners.ndim == 4 else owners
                lab = lifted_identity(field, obs, pixel_labels, owners=own, reach=self.hidden_reach)
                if self.solid:
                    field, lab, _ = fill_behind_surface(field, lab, obs, self.cfg.grid.truncation)
                if self.rest:
                    field, lab, _ = rest_on_support(field, lab, obs, self.cfg.grid.truncation)
                split = split_solids(field, lab, obs.workspace)
            elif stage3:
                mesh = extract_mesh(field, obs.workspace)
                split = self.decompose(mesh, coords, a[k, :n], obs.workspace, field)
            elif "id" in from_truth:  # true labels, codes used as codes
                lab = np.where(field < 0, truth.labels, -1).astype(np.int16)
                split = split_solids(field, lab, obs.workspace)
            else:  # true codes through stage 3's split
                codes = self.codebook[blocks_of(truth.labels, coords, self.cfg.grid.block)]
                lab = label_solids(field, coords, codes.transpose(0, 4, 1, 2, 3), self.codebook)
                split = split_solids(field, lab, obs.workspace)
            sample = CodaSample(
                s,
                omega[k].cpu().numpy(),
                coords,
                z[k, :n].cpu().numpy(),
                a_k,
                scene_field,
                obs.workspace,
                split.face_codes,
                split.environment,
                split.objects,
                timings,
                split.environment_boxes,
            )
            if stage3:
                vars(sample)["mesh"] = mesh  # extracted already: the cached property's value
            out.append(sample)
        tick("decode")
        return out

    # -- stages -------------------------------------------------------------------------------
    def truth_latents(self, sites, truth: TruthGrids) -> torch.Tensor:
        """(K, N, C_z) shape-VAE encoding of the true TSDF blocks at the sites (what stage 3
        is conditioned on when the ladder takes stage 2 from the truth)."""
        vae = self.models["vae-shape"]
        k, n = sites["mask"].shape
        z = torch.zeros(k, n, self.cfg.shape_vae.latent_channels, device=self.device)
        for i in range(k):
            m = int(sites["mask"][i].sum())
            if m:
                c = sites["coords"][i, :m].cpu().numpy()
                blocks = blocks_of(truth.tsdf, c, self.cfg.grid.block).astype(np.float32)
                z[i, :m] = vae.encode(torch.from_numpy(blocks).to(self.device))
        return z

    def observation_batch(self, arrays: ObservationArrays, instance_mask=None) -> ObservationBatch:
        rgb = torch.from_numpy(arrays.rgb).permute(2, 0, 1)[None].float() / 255
        pts = torch.from_numpy(arrays.points).permute(2, 0, 1)[None].float()
        val = torch.from_numpy(arrays.valid)[None, None].float()
        mask = None
        if instance_mask is not None:
            m = resize_labels(np.asarray(instance_mask, np.int32), self.cfg.condition.image_size)
            mask = torch.from_numpy(m > 0)[None, None].float()
        return ObservationBatch(rgb, pts, val, mask)

    def masked_arrays(self, arrays: ObservationArrays, instance_mask) -> ObservationArrays:
        """Observed occupancy restricted to the mask's pixels (as the object-first training)."""
        m = resize_labels(np.asarray(instance_mask, np.int32), self.cfg.condition.image_size) > 0
        occ = observed_occupancy(arrays.points[m & arrays.valid], self.cfg.grid.coarse)
        return dataclasses.replace(arrays, omega_obs=occ)

    def _integrate(self, velocity, x_init, stage: str) -> torch.Tensor:
        fc = self.cfg.flow(stage)
        kind = str(self.device).split(":")[0]
        bf16 = kind == "cuda" or self.precision == "bf16"

        def v(x, t):  # the network in bf16 (autocast) where asked; the ODE state stays float32
            return velocity(x, t).float()

        solver = ODESolver(v, self.path)
        # one autocast context over all steps: the weights are cast to bf16 once, not per step
        with torch.autocast(kind, dtype=torch.bfloat16, enabled=bf16):
            return solver.sample(
                x_init, self.steps or fc.steps, self.solver or fc.solver, fc.time_shift
            )

    def sample_occupancy(
        self, batch: ObservationBatch, arrays: ObservationArrays, seeds: list[int]
    ) -> torch.Tensor:
        """Stage 1: x_init from the observed coarse occupancy, integrate, decode to Omega.

        ``batch`` holds the observation once (shared by the samples) or once per seed."""
        flow, vae = self.models["occ"], self.models["vae-occ"]
        r, c = self.cfg.latent_resolution, self.cfg.occ_vae.latent_channels
        eps = seeded_noise((c, r, r, r), [stage_seed(s, "occ") for s in seeds], self.device)
        x0 = eps
        if self.cfg.occ_flow.observed_init:
            ob = torch.from_numpy(arrays.omega_obs)[None, None].float().to(self.device)
            x_obs = vae.encode(ob)  # (1, C, r, r, r)
            m = torch.from_numpy(coarse_any(arrays.omega_obs, self.cfg.grid.coarse // r))
            x0 = grounded_init(x_obs, m[None, None].to(self.device), eps)
        ctx = flow.prepare(None, cond=self._encode(flow, batch, len(seeds)))
        x1 = self._integrate(lambda x, t: flow(x, t, ctx), x0, "occ")
        omega = vae.decode(x1)  # (K, R, R, R) bool
        if self.observed_cells:  # seen surface is occupied, whatever was decoded
            omega = omega | torch.from_numpy(arrays.omega_obs).to(omega.device)[None]
        return omega

    def active_sites(self, omega: torch.Tensor) -> dict[str, torch.Tensor]:
        """Padded coords (K, N, 3) int64 and mask (K, N) of Omega's active cells."""
        items = [{"coords": torch.nonzero(o).long().cpu()} for o in omega]
        s = pad_sites(items)
        return {k: v.to(self.device) for k, v in s.items()}

    def sample_shape(
        self, batch, sites, obs, seeds, arrays: ObservationArrays | None = None
    ) -> torch.Tensor:
        """Stage 2: Z at the fixed sites, x_init from the depth map's partial TSDF."""
        flow, vae = self.models["shape"], self.models["vae-shape"]
        cz = self.cfg.shape_vae.latent_channels
        x0 = self._sparse_noise(sites, cz, seeds, "shape")
        if self.cfg.shape_flow.observed_init:
            x_obs = torch.zeros_like(x0)
            m_obs = torch.zeros(x0.shape[:2], dtype=torch.bool, device=self.device)
            for k in range(len(seeds)):
                n = int(sites["mask"][k].sum())
                if n == 0:
                    continue
                tsdf, observed = partial_geometry(
                    obs,
                    sites["coords"][k, :n].cpu().numpy(),
                    self.cfg,
                    None if arrays is None else arrays.omega_obs,
                )
                x_obs[k, :n] = vae.encode(torch.from_numpy(tsdf).to(self.device))
                m_obs[k, :n] = torch.from_numpy(observed).to(self.device)
            x0 = grounded_init(x_obs, m_obs, x0) * sites["mask"][..., None]
        ctx = flow.prepare(
            None, sites["coords"], sites["mask"], cond=self._encode(flow, batch, len(seeds))
        )
        return self._integrate(lambda x, t: flow(x, t, ctx), x0, "shape")

    def sample_identity(self, batch, sites, z, seeds) -> torch.Tensor:
        """Stage 3: A from pure noise, conditioned on Z (concatenated at every step)."""
        flow = self.models["id"]
        x0 = self._sparse_noise(sites, self.cfg.id_vae.latent_channels, seeds, "id")
        ctx = flow.prepare(
            None, sites["coords"], sites["mask"], cond=self._encode(flow, batch, len(seeds))
        )
        return self._integrate(lambda x, t: flow(x, t, ctx, z), x0, "id")

    @staticmethod
    def _encode(flow, batch: ObservationBatch, k: int):
        """The flow's encoding of the observation(s), each repeated for its k samples.

        ``batch`` holds one observation (the K samples share it) or already K copies."""
        cond = flow.cond(batch)
        return cond.repeat(k) if batch.rgb.shape[0] == 1 and k > 1 else cond

    def _sparse_noise(self, sites, channels, seeds, stage) -> torch.Tensor:
        """(K, N, C) noise; sample k's first n_k rows come from its own seed."""
        k, n = sites["mask"].shape
        out = torch.zeros(k, n, channels, device=self.device)
        for i, s in enumerate(seeds):
            nk = int(sites["mask"][i].sum())
            if nk:
                out[i, :nk] = seeded_noise((nk, channels), [stage_seed(s, stage)], self.device)[0]
        return out

    # -- decoding -----------------------------------------------------------------------------
    def decode_field(self, coords: np.ndarray, z: torch.Tensor) -> np.ndarray:
        """Shape latents -> TSDF blocks -> (R_f, R_f, R_f) fine field (< 0 inside)."""
        blocks = self.models["vae-shape"].decode(z)[:, 0].cpu().numpy()  # (N, b, b, b)
        return assemble_field(coords, blocks, self.cfg.grid.coarse)

    def decode_shape(self, coords: np.ndarray, z: torch.Tensor, workspace) -> trimesh.Trimesh:
        """Shape latents -> fine field -> marching cubes (world frame)."""
        return extract_mesh(self.decode_field(coords, z), workspace)

    def decompose(self, mesh, coords, a: torch.Tensor, workspace, field: np.ndarray | None = None):
        """Identity latents -> codes -> per-triangle codes of ``mesh`` and, given the fine
        ``field``, watertight environment and object solids (:func:`split_solids`); without
        it, the surface split (open pieces)."""
        codes = self.models["vae-id"].decode(a).cpu().numpy()  # (N, 6, b, b, b)
        vc = vertex_codes(
            workspace.normalize(mesh.vertices),
            coords,
            codes,
            self.cfg.grid.coarse,
            self.cfg.grid.fine,
            self.codebook[0],
        )
        surface = split_by_identity(mesh, vc, self.codebook)
        if field is None:
            return surface
        solids = split_solids(field, label_solids(field, coords, codes, self.codebook), workspace)
        solids.face_codes = surface.face_codes
        return solids
