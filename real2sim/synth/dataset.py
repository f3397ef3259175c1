"""Running the generator over many scenes: sharding, worker processes, resume.

Scene ``i`` of a run with seed ``S`` is fully determined by ``(S, i)`` and the config, so work
splits with no coordination: ``--shard a/b`` makes the indices ``i`` with ``i % b == a``. Each
scene is written to a temp sibling and renamed when complete; a scene folder that exists is
finished and skipped, so a stopped run resumes where it stopped. Leftover temp folders of the
shard are removed at start.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from real2sim.errors import InputError, OutputError
from real2sim.synth.config import SynthConfig
from real2sim.synth.mesh_library import MeshLibrary
from real2sim.synth.scene import SceneRejected, generate_scene
from real2sim.synth.views import render_views
from real2sim.synth.writer import write_scene

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SceneResult:
    """Outcome of one scene index.

    Attributes:
        index: scene index; status: "written" | "skipped" (already complete) | "rejected"
            (every attempt failed the physics checks) | "failed" (an unexpected error; the
            run goes on).
        views: views written; seconds: wall time; message: reason when rejected.
    """

    index: int
    status: str
    views: int = 0
    seconds: float = 0.0
    message: str = ""


def parse_shard(text: str | None) -> tuple[int, int]:
    """ "i/n" -> (i, n) with 0 <= i < n; None -> (0, 1)."""
    if text is None:
        return 0, 1
    try:
        a, b = (int(x) for x in str(text).split("/"))
    except ValueError:
        raise InputError(f"--shard {text!r}: expected i/n with integers, e.g. 0/4.") from None
    if b < 1 or not 0 <= a < b:
        raise InputError(f"--shard {text!r}: expected 0 <= i < n, e.g. 0/4 ... 3/4.")
    return a, b


def scene_dir(out: Path, index: int) -> Path:
    return Path(out) / f"scene_{index:06d}"


def shard_indices(n: int, shard: tuple[int, int]) -> list[int]:
    a, b = shard
    return list(range(a, n, b))


def make_scene(
    config: SynthConfig,
    index: int,
    seed: int,
    out: Path,
    library: MeshLibrary | None = None,
    flat: bool = False,
) -> SceneResult:
    """Generate, render and write scene ``index`` (skips it when already complete)."""
    final = scene_dir(out, index)
    if final.exists():
        return SceneResult(index, "skipped")
    t0 = time.perf_counter()
    try:
        scene = generate_scene(config, index, seed, library)
        rng = np.random.default_rng(np.random.SeedSequence([seed, index, scene.attempt, 7919]))
        views = render_views(scene, config, rng)
        write_scene(scene, views, final, config.occupancy_resolution, flat=flat)
    except SceneRejected as e:
        log.warning("%s", e)
        return SceneResult(index, "rejected", message=str(e))
    except OutputError:
        raise  # the output folder is unusable: stop the run
    except Exception as e:
        log.exception("scene %d (seed %d) failed; continuing", index, seed)
        return SceneResult(index, "failed", message=f"{type(e).__name__}: {e}")
    return SceneResult(index, "written", len(views), time.perf_counter() - t0)


_WORKER: dict = {}


def _init_worker(config, seed, out, library, flat):
    os.environ.setdefault("MUJOCO_GL", "egl")
    _WORKER.update(config=config, seed=seed, out=out, library=library, flat=flat)


def _work(index: int) -> SceneResult:
    w = _WORKER
    return make_scene(w["config"], index, w["seed"], w["out"], w["library"], w["flat"])


def clean_stale(out: Path, indices: list[int]) -> int:
    """Remove leftover temp folders of ``indices`` (from a killed run); returns how many."""
    wanted = {f"scene_{i:06d}" for i in indices}
    n = 0
    for p in Path(out).glob(".tmp_scene_*"):
        name = "_".join(p.name.split("_")[1:3])
        if name in wanted:
            shutil.rmtree(p, ignore_errors=True)
            n += 1
    return n


def run_synth(
    config: SynthConfig,
    out: str | Path,
    n: int,
    seed: int = 0,
    shard: tuple[int, int] = (0, 1),
    workers: int | None = None,
    library: MeshLibrary | None = None,
    flat: bool = False,
) -> Iterator[SceneResult]:
    """Generate scenes ``0 .. n-1`` of this shard into ``out``; yields one result per index.

    Args:
        workers: processes (default: all cores); 1 runs in this process.
        flat: single-view flat folders (requires ``config.views == 1``).
    """
    if n < 1:
        raise InputError(f"--n {n}: expected a positive number of scenes.")
    if flat and config.views != 1:
        raise InputError("--flat needs --views 1 (a flat folder holds one view).")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    indices = shard_indices(n, shard)
    clean_stale(out, indices)
    todo = []
    for i in indices:
        if scene_dir(out, i).exists():
            yield SceneResult(i, "skipped")
        else:
            todo.append(i)
    workers = max(1, min(workers or os.cpu_count() or 1, len(todo) or 1))
    if workers == 1:
        for i in todo:
            yield make_scene(config, i, seed, out, library, flat)
        return
    ctx = mp.get_context("spawn")
    with ctx.Pool(
        workers, initializer=_init_worker, initargs=(config, seed, out, library, flat)
    ) as pool:
        yield from pool.imap_unordered(_work, todo)
