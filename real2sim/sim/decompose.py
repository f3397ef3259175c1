"""Convex decomposition with CoACD, cached by mesh hash, in parallel across meshes.

The options are :class:`~real2sim.sim.config.CoacdConfig` (re-exported here).
"""

from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing as mp
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import QhullError

from real2sim.sim.config import CoacdConfig

log = logging.getLogger(__name__)


def mesh_hash(mesh: trimesh.Trimesh, cfg: CoacdConfig) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, np.float64).round(7).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, np.int64).tobytes())
    h.update(json.dumps(asdict(cfg), sort_keys=True).encode())
    return h.hexdigest()[:32]


def cache_dir() -> Path:
    return Path(os.environ.get("REAL2SIM_CACHE", Path.home() / ".cache" / "real2sim")) / "coacd"


def _decompose_one(args) -> list[tuple[np.ndarray, np.ndarray]]:
    verts, faces, cfg = args
    mesh = trimesh.Trimesh(verts, faces, process=False)
    hull = mesh.convex_hull
    if hull.volume > 0 and mesh.volume / hull.volume >= cfg.convex_ratio:
        return [(np.asarray(hull.vertices), np.asarray(hull.faces))]
    import coacd

    from real2sim.sim.repair import repair_mesh

    if len(faces) > cfg.input_faces:
        small = repair_mesh(mesh, cfg.input_faces)
        verts, faces = np.asarray(small.vertices), np.asarray(small.faces)
    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(verts, faces), **cfg.coacd_kwargs())
    out = []
    for v, f in parts:
        try:
            p = trimesh.Trimesh(np.asarray(v), np.asarray(f), process=True).convex_hull
        except QhullError:  # a flat or degenerate part (3 points after merging): no volume
            continue
        if p.volume > 1e-10:
            out.append((np.asarray(p.vertices), np.asarray(p.faces)))
    if not out:
        out = [(np.asarray(hull.vertices), np.asarray(hull.faces))]
    return out


def decompose_all(
    meshes: list[trimesh.Trimesh],
    cfg: CoacdConfig | None = None,
    workers: int | None = None,
    use_cache: bool = True,
) -> list[list[trimesh.Trimesh]]:
    """Convex parts of each (watertight) mesh, same frame as the input.

    Results are cached on disk under ``$REAL2SIM_CACHE/coacd`` (default ~/.cache/real2sim) by a
    hash of the mesh and the options; uncached meshes run in parallel processes.

    Returns:
        One list of convex trimesh parts per input mesh.
    """
    cfg = cfg or CoacdConfig()
    results: list = [None] * len(meshes)
    todo = []
    cdir = cache_dir()
    for i, m in enumerate(meshes):
        key = mesh_hash(m, cfg)
        f = cdir / f"{key}.npz"
        if use_cache and f.exists():
            try:
                z = np.load(f)
                n = int(z["n"])
                results[i] = [
                    trimesh.Trimesh(z[f"v{k}"], z[f"f{k}"], process=False) for k in range(n)
                ]
                continue
            except Exception:  # noqa: BLE001 - a corrupt cache entry is recomputed
                log.warning("ignoring unreadable cache entry %s", f)
        todo.append((i, key))
    if todo:
        args = [(np.asarray(meshes[i].vertices), np.asarray(meshes[i].faces), cfg) for i, _ in todo]
        workers = workers or min(len(todo), os.cpu_count() or 1)
        if workers > 1 and len(todo) > 1:
            # processes from a fork server: CoACD is not thread-safe (threads corrupted memory),
            # and forking a process that holds OpenMP/EGL threads (torch, the renderer) can
            # deadlock; the server preloads this module so each worker starts fast
            ctx = mp.get_context("forkserver")
            ctx.set_forkserver_preload([__name__])
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as ex:
                outs = list(ex.map(_decompose_one, args))
        else:
            outs = [_decompose_one(a) for a in args]
        for (i, key), parts in zip(todo, outs):
            results[i] = [trimesh.Trimesh(v, f, process=False) for v, f in parts]
            if use_cache:
                _write_cache(cdir / f"{key}.npz", parts)
    return results


def _write_cache(path: Path, parts) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {"n": np.array(len(parts))}
        for k, (v, f) in enumerate(parts):
            arrays[f"v{k}"], arrays[f"f{k}"] = v, f
        tmp = path.with_suffix(f".tmp{os.getpid()}.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    except OSError as e:  # a read-only cache only costs speed
        log.warning("cannot write CoACD cache %s: %s", path, e)
