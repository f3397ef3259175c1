"""Training data: scene examples built from ground truth, cached once per dataset.

A dataset directory holds view directories (anything below it with a ``camera.json``, the layout
``real2sim synth`` writes); each is read with ``real2sim.synth.ground_truth.load_ground_truth``
and turned into a :class:`SceneExample` by :func:`build_example`, saved as
``DIR/.coda_cache/<key>/<view>.npz``, where ``key`` hashes the representation settings (grids,
codebook, image size), so changing a flow's size never rebuilds the cache.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from coda_model.configs import CodaConfig
from coda_model.errors import DataError
from coda_model.observe import partial_geometry, prepare_observation, resize_labels
from coda_model.representation import (
    blocks_of,
    coarse_any,
    label_grid,
    nearest_labels,
    object_order,
    signed_distance,
)

log = logging.getLogger(__name__)
CACHE_VERSION = 1


@dataclass
class SceneExample:
    """One view with its targets (numpy; coarse coords sorted lexicographically).

    Attributes:
        rgb: (S, S, 3) uint8. points: (S, S, 3) float32 normalised. valid: (S, S) bool.
        instance: (S, S) int16 identity code index per pixel (0 environment / background).
        omega: (R_c, R_c, R_c) bool target coarse occupancy.
        omega_obs: (R_c, R_c, R_c) bool cells with observed points.
        coords: (N, 3) int16 active cells of omega.
        tsdf: (N, b, b, b) float16 target TSDF blocks in [-1, 1].
        labels: (N, b, b, b) int16 identity code index of every fine cell (nearest occupied).
        label_bits: (N,) int64 bitmask of code indices whose surface touches the cell.
        obs_tsdf: (N, b, b, b) float16 projective TSDF of the depth map at coords.
        obs_mask: (N,) bool cells of coords that hold observed points.
        n_objects: number of objects (codes 1..n_objects).
    """

    rgb: np.ndarray
    points: np.ndarray
    valid: np.ndarray
    instance: np.ndarray
    omega: np.ndarray
    omega_obs: np.ndarray
    coords: np.ndarray
    tsdf: np.ndarray
    labels: np.ndarray
    label_bits: np.ndarray
    obs_tsdf: np.ndarray
    obs_mask: np.ndarray
    n_objects: int

    def save(self, path: Path) -> None:
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, version=CACHE_VERSION, **asdict(self))
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path) -> SceneExample:
        try:
            with np.load(path) as z:
                if int(z["version"]) != CACHE_VERSION:
                    raise DataError(
                        f"Cache {path} has version {int(z['version'])}, expected "
                        f"{CACHE_VERSION}; delete it to rebuild."
                    )
                kw = {f.name: z[f.name] for f in fields(cls)}
        except (OSError, KeyError, ValueError) as e:
            raise DataError(f"Cache file {path} is unreadable ({e}); delete it to rebuild.") from e
        kw["n_objects"] = int(kw["n_objects"])
        return cls(**kw)


@dataclass
class TruthGrids:
    """A scene's ground truth on the model's grids (the targets, before blocking them).

    Attributes:
        sdf: (R_f, R_f, R_f) float signed distance [fine voxels], > 0 outside every solid.
        omega: (R_c, R_c, R_c) bool coarse cells whose block holds surface (|sdf| < 1 voxel).
        labels: (R_f, R_f, R_f) int identity code of every fine cell, that of its nearest
            occupied cell (0 environment, j >= 1 the j-th object of the given order).
        truncation: TSDF truncation [fine voxels].
    """

    sdf: np.ndarray
    omega: np.ndarray
    labels: np.ndarray
    truncation: float

    @property
    def tsdf(self) -> np.ndarray:
        """(R_f, R_f, R_f) float TSDF in [-1, 1], positive outside (the shape target)."""
        return np.clip(self.sdf / self.truncation, -1, 1)


def truth_grids(environment, objects, workspace, cfg: CodaConfig) -> TruthGrids:
    """Watertight environment and object meshes (metres, world frame; objects in code order
    1, 2, ...) -> :class:`TruthGrids` over the workspace B."""
    g = cfg.grid
    labels_f = label_grid(list(environment), list(objects), workspace.normalize, g.fine)
    sdf = signed_distance(labels_f >= 0)
    omega = coarse_any(np.abs(sdf) < 1.0, g.block)
    return TruthGrids(sdf, omega, nearest_labels(labels_f), g.truncation)


def build_example(gt, cfg: CodaConfig) -> SceneExample:
    """Ground truth (``real2sim.synth.ground_truth.GroundTruth`` or the same fields) -> targets.

    Objects get identity codes 1..M in :func:`~coda_model.representation.object_order` (nearest
    to the camera first); the environment gets code 0.
    """
    obs = gt.observation
    g, q = cfg.grid, cfg.codebook.size
    n = len(gt.objects)
    if n > q - 1:
        raise DataError(
            f"Scene {obs.source!r} has {n} objects but codebook.size={q} holds "
            f"{q - 1}; use a config with a larger codebook."
        )
    order = (
        object_order(
            np.array([o.mesh.centroid for o in gt.objects]).reshape(-1, 3), obs.T_wc[:3, 3]
        )
        if n
        else np.zeros(0, np.int64)
    )
    objs = [gt.objects[i] for i in order]
    truth = truth_grids(list(gt.environment), [o.mesh for o in objs], obs.workspace, cfg)
    sdf, omega, lab = truth.sdf, truth.omega, truth.labels
    tsdf = truth.tsdf
    near = np.abs(sdf) < 1.0
    coords = np.argwhere(omega)
    if len(coords) == 0:
        raise DataError(f"Scene {obs.source!r} has no surface inside the workspace.")
    bits = np.zeros(len(coords), np.int64)
    near_lab = np.where(near, lab, -1)
    for j in range(n + 1):
        hit = coarse_any(near_lab == j, g.block)[coords[:, 0], coords[:, 1], coords[:, 2]]
        bits |= hit.astype(np.int64) << j
    arrays = prepare_observation(obs, cfg)
    inst_full = np.zeros(obs.depth.shape, np.int32)
    for code, o in enumerate(objs, start=1):
        inst_full[np.asarray(gt.instance_mask) == o.instance_id] = code
    obs_tsdf, obs_mask = partial_geometry(obs, coords, cfg)
    return SceneExample(
        rgb=arrays.rgb,
        points=arrays.points,
        valid=arrays.valid,
        instance=resize_labels(inst_full, cfg.condition.image_size).astype(np.int16),
        omega=omega,
        omega_obs=arrays.omega_obs,
        coords=coords.astype(np.int16),
        tsdf=blocks_of(tsdf, coords, g.block).astype(np.float16),
        labels=blocks_of(lab, coords, g.block).astype(np.int16),
        label_bits=bits,
        obs_tsdf=obs_tsdf.astype(np.float16),
        obs_mask=obs_mask,
        n_objects=n,
    )


def cache_key(cfg: CodaConfig) -> str:
    """Hash of the settings the cached examples depend on."""
    d = {
        "grid": asdict(cfg.grid),
        "codebook": cfg.codebook.size,
        "image_size": cfg.condition.image_size,
        "v": CACHE_VERSION,
    }
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]


def find_views(data_dir: Path) -> list[Path]:
    """View directories below data_dir (those holding a camera.json), sorted."""
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise DataError(
            f"Dataset directory {data_dir} does not exist; generate one with "
            f"`real2sim synth --out {data_dir}`."
        )
    views = sorted(p.parent for p in data_dir.rglob("camera.json") if ".coda_cache" not in p.parts)
    if not views:
        raise DataError(
            f"No view directories (with camera.json) below {data_dir}; generate "
            f"scenes with `real2sim synth --out {data_dir}`."
        )
    return views


def _load_gt(view: Path):
    try:
        from real2sim.synth.ground_truth import load_ground_truth
    except ImportError as e:
        raise DataError(
            "real2sim.synth.ground_truth is not available in this installation; "
            "training data needs the scene generator's ground truth."
        ) from e
    return load_ground_truth(view)


def _build_one(view: Path, cfg: CodaConfig, path: Path) -> Path:
    build_example(_load_gt(view), cfg).save(path)
    return path


class SceneCache:
    """All examples of a dataset directory, built on first use and cached on disk."""

    def __init__(self, data_dir: Path, cfg: CodaConfig, progress=None):
        self.data_dir = Path(data_dir)
        self.cfg = cfg
        self.dir = self.data_dir / ".coda_cache" / cache_key(cfg)
        self.views = find_views(self.data_dir)
        self.progress = progress  # optional callable wrapping an iterable (tqdm)

    def path_of(self, view: Path) -> Path:
        rel = view.relative_to(self.data_dir).as_posix().replace("/", "__") or "root"
        return self.dir / f"{rel}.npz"

    def build(self, workers: int = 1) -> None:
        """Build every missing cache file (once per dataset), in ``workers`` processes.

        If building fails, cache folders this call created and left empty are removed again,
        so a failed run leaves the dataset folder as it was."""
        created = [d for d in (self.dir.parent, self.dir) if not d.exists()]
        self.dir.mkdir(parents=True, exist_ok=True)
        try:
            self._build(workers)
        except BaseException:
            for d in reversed(created):
                try:
                    d.rmdir()  # only if still empty
                except OSError:
                    pass
            raise

    def _build(self, workers: int) -> None:
        todo = [v for v in self.views if not self.path_of(v).exists()]
        wrap = (
            (lambda it: self.progress(it, total=len(todo), desc="caching targets"))
            if (self.progress and todo)
            else (lambda it: it)
        )
        if workers > 1 and len(todo) > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            # spawn, not fork: forking a process that already runs torch/OpenMP threads can
            # deadlock the children
            with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
                futures = [pool.submit(_build_one, v, self.cfg, self.path_of(v)) for v in todo]
                for f in wrap(futures):
                    f.result()
        else:
            for view in wrap(todo):
                _build_one(view, self.cfg, self.path_of(view))
        if todo:
            log.info("cached %d views in %s", len(todo), self.dir)

    def load_all(self) -> list[SceneExample]:
        self.build()
        return [SceneExample.load(self.path_of(v)) for v in self.views]
