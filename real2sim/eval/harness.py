"""Run backends over a dataset: resumable per-view results, steady-state timing, aggregates.

Layout of ``out/`` (one folder per backend; ``--samples K`` is part of the folder name when
K > 1 so stochastic and single-sample runs never mix)::

    out/<backend>[_kK]/views/<view_id>.json   per view: fingerprint + ViewResult (per target)
    out/<backend>[_kK]/objects.json           every object-view target, flattened
    out/<backend>[_kK]/aggregate.json         the Aggregate (table row, groups, runtime)
    out/table.md, out/summary.json            all backends of the call

Every file is written atomically (temporary file in the same folder, then ``os.replace``), so a
stopped run never leaves a half-written JSON; a restarted run skips views whose JSON exists with
the same fingerprint (backend, samples, seed, protocol, and a hash of the backend's and the
conversion's source) and recomputes the others.

Timing: the backend's ``reconstruct`` call is timed per view (all K samples in one call);
the first call of each backend in a process is the warm-up (imports, caches, JIT) and is flagged
``warmup`` and left out of the runtime means. Backends may add their own stage timings in
``Reconstruction.info["timings"]`` (stage -> seconds); they are reported as ``backend.<stage>``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import real2sim.eval.baselines  # noqa: F401  (registers the evaluation-only baselines)
from real2sim.backends.registry import get_backend
from real2sim.errors import OutputError, ReconstructionError
from real2sim.eval.aggregate import Aggregate, aggregate
from real2sim.eval.metrics import EvalConfig, ViewResult, evaluate_view
from real2sim.observed import ObservedSurfaceConfig, keep_observed_surface
from real2sim.reconstruction import Reconstruction

log = logging.getLogger(__name__)

FORMAT_VERSION = 1


@dataclass(frozen=True)
class HarnessConfig:
    """How backends are run.

    Attributes:
        samples: K reconstructions per view (stochastic backends; Table III needs K >= 2).
        seed: base seed passed to ``reconstruct``.
        resume: reuse per-view results with a matching fingerprint.
        eval: the metric protocol.
        backend_kwargs: backend name -> constructor keyword arguments.
        observed: the seen-surface pass every backend's output goes through
            (``real2sim.observed``, as in ``real2sim scene``).
    """

    samples: int = 1
    seed: int = 0
    resume: bool = True
    eval: EvalConfig = field(default_factory=EvalConfig)
    backend_kwargs: dict = field(default_factory=dict)
    observed: ObservedSurfaceConfig = field(default_factory=ObservedSurfaceConfig)


def _clean(x):
    """JSON-safe copy: NaN/inf -> None, tuples -> lists, numpy scalars -> Python."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        try:
            x = x.item()
        except (ValueError, AttributeError):
            pass
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_json_atomic(path: Path, data) -> None:
    """Write ``data`` as JSON to ``path`` atomically (temp file + rename in the same folder)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w") as f:
            json.dump(_clean(data), f, indent=1, allow_nan=False)
        os.replace(tmp, path)
    except OSError as e:
        raise OutputError(f"Cannot write {path}: {e}. Choose a writable --out folder.") from e


def write_text_atomic(path: Path, text: str) -> None:
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError as e:
        raise OutputError(f"Cannot write {path}: {e}. Choose a writable --out folder.") from e


def _nan(x):
    return float("nan") if x is None else x


def view_result_from_json(d: dict) -> ViewResult:
    """Inverse of the per-view JSON (None back to NaN where a float is expected)."""
    r = dict(d)
    for k in ("retention_matched", "retention_all"):
        r[k] = _nan(r.get(k))
    tg = []
    for t in r["targets"]:
        t = dict(t)
        for k in ("d_vis", "d_hid"):
            t[k] = _nan(t.get(k))
        tg.append(t)
    r["targets"] = tg
    return ViewResult.from_dict(r)


def code_hash(obj) -> str:
    """Hash of the source that produces a backend's results: ``obj``'s module file (its package
    folder for an ``__init__``), every module under ``real2sim/backends`` (the baselines share
    the geometric rule), the baselines and the reference they read (``real2sim/eval/baselines``,
    ``real2sim/eval/reference.py``), the seen-surface pass ``real2sim/observed.py`` and the
    conversion package ``real2sim/sim``. Editing any of
    them invalidates stored per-view results instead of silently mixing code versions. A coda
    backend (a class built on ``real2sim.backends.coda``) adds the model package ``coda_model``
    and the ``config.json`` of every stage of its checkpoint (they hold the weights' sha256),
    so results of other weights are not reused either."""
    import sys

    pkg = Path(__file__).resolve().parent.parent
    files = sorted((pkg / "backends").rglob("*.py")) + sorted((pkg / "sim").glob("*.py"))
    files += sorted((pkg / "eval" / "baselines").glob("*.py")) + [pkg / "eval" / "reference.py"]
    files += [pkg / "observed.py"]
    if any(c.__module__ == "real2sim.backends.coda" for c in type(obj).__mro__):
        files += sorted((pkg.parent / "coda_model").rglob("*.py"))
        run = getattr(obj, "run_dir", None)
        if run is not None:
            files += sorted(Path(run).glob("*/config.json"))
    mod = sys.modules.get(getattr(obj, "__module__", "") or type(obj).__module__)
    f = getattr(mod, "__file__", None)
    if f:
        f = Path(f).resolve()
        own = sorted(f.parent.glob("*.py")) if f.name == "__init__.py" else [f]
        files += [q for q in own if q not in files]
    h = hashlib.sha1()
    for q in files:
        try:
            h.update(q.read_bytes())
        except OSError:
            pass
    return h.hexdigest()[:12]


def fingerprint(backend: str, config: HarnessConfig, code: str = "") -> str:
    """Hash of everything that changes a per-view result (protocol, run settings, code)."""
    key = json.dumps(
        _clean(
            {
                "v": FORMAT_VERSION,
                "backend": backend,
                "samples": config.samples,
                "seed": config.seed,
                "eval": config.eval.to_dict(),
                "kw": config.backend_kwargs.get(backend, {}),
                "observed": asdict(config.observed),
                "code": code,
            }
        ),
        sort_keys=True,
    )
    return hashlib.sha1(key.encode()).hexdigest()[:16]


def run_dir(out: Path, backend: str, samples: int) -> Path:
    return Path(out) / (backend if samples == 1 else f"{backend}_k{samples}")


def _reconstruct(backend, view, config: HarnessConfig):
    obs = (
        view.observation_with_ground_truth()
        if getattr(backend, "needs_ground_truth", False)
        else view.observation
    )
    recons = backend.reconstruct(obs, seed=config.seed, samples=config.samples)
    if getattr(backend, "keeps_observed_surface", True):  # as real2sim scene does
        recons = keep_observed_surface(recons, obs, config.observed)
    return recons


def evaluate_backend(
    name: str,
    views: list,
    out: Path,
    config: HarnessConfig = HarnessConfig(),
    progress: Callable[[str, str], None] | None = None,
) -> list[ViewResult]:
    """Run backend ``name`` on every view (resuming) and write its per-view JSON.

    Args:
        name: registered backend name.
        views: :class:`~real2sim.eval.dataset.ViewRef` items (``view_id`` and ``load()``).
        out: results folder.
        config: harness settings.
        progress: called as ``progress(backend, view_id)`` after each view.

    Returns:
        The per-view results in ``views`` order.
    """
    backend = get_backend(name, **config.backend_kwargs.get(name, {}))
    rdir = run_dir(out, name, config.samples)
    fp = fingerprint(name, config, code_hash(backend))
    results, warm = [], False
    for ref in views:
        path = rdir / "views" / f"{ref.view_id}.json"
        if config.resume and path.is_file():
            try:
                stored = json.loads(path.read_text())
                if stored.get("fingerprint") == fp:
                    results.append(view_result_from_json(stored["result"]))
                    if progress:
                        progress(name, ref.view_id)
                    continue
            except (json.JSONDecodeError, KeyError, TypeError) as e:
                log.warning("Ignoring unreadable %s (%s); recomputing it.", path, e)
        view = ref.load()
        t0 = time.perf_counter()
        error = None
        try:
            recons = _reconstruct(backend, view, config)
        except ReconstructionError as e:
            error = f"ReconstructionError: {e}"
            log.warning("%s on %s: %s (scored as an empty reconstruction)", name, ref.view_id, e)
            recons = [Reconstruction([], [], name, config.seed + k) for k in range(config.samples)]
        t_rec = time.perf_counter() - t0
        timings = {"reconstruct": t_rec}
        bt = recons[0].info.get("timings") if recons and isinstance(recons[0].info, dict) else None
        if isinstance(bt, dict):
            timings.update({f"backend.{k}": float(v) for k, v in bt.items()})
        res = evaluate_view(
            view, recons, config.eval, backend=name, timings=timings, warmup=not warm
        )
        warm = True
        if error and not res.error:
            res.error = error
        write_json_atomic(
            path, {"format_version": FORMAT_VERSION, "fingerprint": fp, "result": res.to_dict()}
        )
        results.append(res)
        if progress:
            progress(name, ref.view_id)
    return results


def write_backend_summary(
    name: str, results: list[ViewResult], out: Path, config: HarnessConfig
) -> Aggregate:
    """Write ``objects.json`` and ``aggregate.json`` for one backend; return the Aggregate."""
    rdir = run_dir(out, name, config.samples)
    agg = aggregate(results, name)
    write_json_atomic(
        rdir / "objects.json",
        [dict(t.__dict__, layout=v.layout) for v in results for t in v.targets],
    )
    write_json_atomic(
        rdir / "aggregate.json",
        {
            "format_version": FORMAT_VERSION,
            "protocol": config.eval.to_dict(),
            "aggregate": agg.to_dict(),
        },
    )
    return agg
