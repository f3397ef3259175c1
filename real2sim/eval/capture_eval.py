"""Evaluation of captures without ground truth: how well the written scene explains its input.

For each capture (:mod:`.captures`) the scene is built as ``real2sim scene`` builds it
(:func:`real2sim.scene.build_scene` with the same :class:`~real2sim.scene.SceneConfig` defaults,
anchors included, then :func:`~real2sim.scene.write_bundle`); the written MJCF is loaded back
and its visual meshes, at their poses in the initial state, are rasterised into the input
camera with the capture's exact intrinsics (:func:`real2sim.eval.raster.rasterize`). Measured:

- input-view F@5 / F@10 (scene level): reference = the observed depth's scored pixels
  back-projected (:func:`scored_mask`: valid depth and, by default, the point inside the
  workspace B the scene is asked to reconstruct); prediction = the rendered depth at those
  pixels where the scene has a surface, back-projected the same way. Both sets are
  pixel-sampled, precision / recall / F as in :mod:`.fscore` (the harness's input-view F of
  one object, here over the whole scene);
- coverage: the share of scored pixels whose rendered depth lies within ``coverage_tol``
  (10 mm) of the observed depth;
- median absolute depth error [mm] over the scored pixels the scene renders;
- free bodies (objects), fixed environment parts, anchored objects;
- pose retention of the written scene after ``retention_duration`` s of gravity
  (:mod:`.retention` thresholds, 10 mm / 10 degrees): the share of free bodies retained; a body
  held by its anchor weld (``real2sim.sim.anchor``) is not retained, as ``real2sim settle``
  reports it;
- seconds of reconstruction (``backend.reconstruct``) and of the whole build (reconstruction,
  conversion and writing: what ``real2sim scene`` spends).

Layout of ``out/`` (``<run>`` = ``<backend>`` or ``<backend>_kK``, as in the harness)::

    out/<run>/captures/<capture_id>.json   per capture: fingerprint + CaptureResult
    out/<run>/scenes/<capture_id>/          the scene as written (scene.xml, scene.json, assets/)
    out/<run>/captures_aggregate.json       means over the captures
    out/table.md, out/summary.json          every backend of the call

A stopped run resumes: a capture whose JSON has the same fingerprint (backend, settings, code,
input files' sizes and times) is not rebuilt.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from real2sim.camera import backproject_pixels
from real2sim.errors import ConversionError, InputError, ReconstructionError
from real2sim.eval.fscore import FScore, point_fscores

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
COVERAGE_TOL = 0.010
"""Default coverage threshold: rendered depth within this of the observed [m]."""


@dataclass(frozen=True)
class CaptureEvalConfig:
    """How captures are scored.

    Attributes:
        taus: F-score thresholds [m] (F@5 and F@10).
        coverage_tol: a scored pixel is explained when |rendered - observed depth| <= this [m].
        workspace_only: score only observed points inside the workspace B (the region the scene
            reconstructs; the background beyond it is never modelled). False: every valid pixel.
        retention: settle the written scene and measure pose retention.
        retention_duration: simulated time [s].
    """

    taus: tuple[float, ...] = (0.005, 0.01)
    coverage_tol: float = COVERAGE_TOL
    workspace_only: bool = True
    retention: bool = True
    retention_duration: float = 2.0

    def __post_init__(self):
        if not self.taus or not all(t > 0 for t in self.taus):
            raise InputError(f"CaptureEvalConfig.taus must be positive metres, got {self.taus}.")
        if not self.coverage_tol > 0:
            raise InputError(f"coverage_tol must be > 0 m, got {self.coverage_tol}.")
        if not self.retention_duration > 0:
            raise InputError(f"retention_duration must be > 0 s, got {self.retention_duration}.")

    def to_dict(self) -> dict:
        return asdict(self)


# ---------------------------------------------------------------------------- pure scores


def depth_points(depth: np.ndarray, mask: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Back-project the pixels of ``mask`` with depth > 0.

    Args:
        depth: (H, W) float, metres along the optical axis, 0 = none.
        mask: (H, W) bool, pixels to use.
        K: (3, 3) intrinsics [px].

    Returns:
        (N, 3) float64 points [m], camera frame (OpenCV), in row-major pixel order.
    """
    v, u = np.nonzero(np.asarray(mask, bool) & (depth > 0))
    return backproject_pixels(u, v, depth[v, u].astype(np.float64), K)


def depth_fscores(
    rendered: np.ndarray,
    observed: np.ndarray,
    K: np.ndarray,
    mask: np.ndarray | None = None,
    taus: tuple[float, ...] = (0.005, 0.01),
) -> list[FScore]:
    """Input-view F-scores of a rendered depth against an observed one.

    Reference: the observed depth's valid pixels in ``mask``; prediction: the rendered depth's
    pixels (> 0) among the same; both back-projected with ``K`` (camera frame: distances do
    not depend on the frame) and compared by :func:`real2sim.eval.fscore.point_fscores`.

    Args:
        rendered, observed: (H, W) float depth [m], 0 = none.
        K: (3, 3) intrinsics [px].
        mask: (H, W) bool pixels to score (default: every pixel).
        taus: thresholds [m].

    Returns:
        One :class:`~real2sim.eval.fscore.FScore` per tau (all 0 when either set is empty).
    """
    m = np.ones(observed.shape, bool) if mask is None else np.asarray(mask, bool)
    m = m & (observed > 0)
    return point_fscores(depth_points(rendered, m, K), depth_points(observed, m, K), taus)


def depth_coverage(
    rendered: np.ndarray,
    observed: np.ndarray,
    tol: float = COVERAGE_TOL,
    mask: np.ndarray | None = None,
) -> float:
    """Share of the observed valid pixels (in ``mask``) that the rendered depth explains:
    rendered > 0 and |rendered - observed| <= ``tol`` [m].

    Args:
        rendered, observed: (H, W) float depth [m], 0 = none.
        mask: (H, W) bool pixels to score (default: every pixel).

    Returns:
        A fraction in [0, 1]; NaN when no pixel is scored.
    """
    m = (observed > 0) if mask is None else (np.asarray(mask, bool) & (observed > 0))
    n = int(m.sum())
    if n == 0:
        return float("nan")
    ok = m & (rendered > 0) & (np.abs(rendered.astype(np.float64) - observed) <= tol)
    return float(ok.sum()) / n


def median_depth_error(
    rendered: np.ndarray, observed: np.ndarray, mask: np.ndarray | None = None
) -> float:
    """Median of |rendered - observed| depth [m] over the pixels valid in both (and ``mask``).

    Args:
        rendered, observed: (H, W) float depth [m], 0 = none.

    Returns:
        Metres along the optical axis; NaN when no pixel is valid in both.
    """
    m = (rendered > 0) & (observed > 0)
    if mask is not None:
        m &= np.asarray(mask, bool)
    if not m.any():
        return float("nan")
    return float(np.median(np.abs(rendered[m].astype(np.float64) - observed[m])))


def scored_mask(obs, workspace_only: bool = True) -> np.ndarray:
    """(H, W) bool: the observation's valid pixels, and with ``workspace_only`` only those whose
    back-projected point lies inside its workspace B (world frame)."""
    valid = obs.valid
    if not workspace_only:
        return valid
    inside = obs.workspace.contains(obs.points_world())
    return valid & inside


# ---------------------------------------------------------------------------- the scene


@dataclass(frozen=True)
class SceneMesh:
    """One visual mesh of a compiled scene, world frame at the initial state.

    Attributes:
        body: body name. free: the body has a free joint (an object) or is fixed (environment).
        mesh: ``trimesh.Trimesh`` [m], world frame.
    """

    body: str
    free: bool
    mesh: object


def scene_meshes(model) -> list[SceneMesh]:
    """The visual meshes (geom group 2, ``real2sim.sim.mjcf``; every mesh geom if none) of a
    compiled ``mujoco.MjModel`` at ``qpos0``, transformed to the world frame."""
    import mujoco
    import trimesh

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    free = _free_bodies(model)
    meshes = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
    visual = [g for g in meshes if model.geom_group[g] == 2] or meshes
    out = []
    for g in visual:
        mid = int(model.geom_dataid[g])
        va, vn = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        fa, fn = model.mesh_faceadr[mid], model.mesh_facenum[mid]
        v = np.asarray(model.mesh_vert[va : va + vn], np.float64)
        R = data.geom_xmat[g].reshape(3, 3)
        vw = v @ R.T + data.geom_xpos[g]
        body = int(model.geom_bodyid[g])
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) or f"body_{body}"
        mesh = trimesh.Trimesh(vw, np.asarray(model.mesh_face[fa : fa + fn]), process=False)
        out.append(SceneMesh(name, body in free, mesh))
    return out


def _free_bodies(model) -> set[int]:
    """Ids of the bodies of a compiled model that have a free joint."""
    import mujoco

    free = mujoco.mjtJoint.mjJNT_FREE
    return {int(model.jnt_bodyid[j]) for j in range(model.njnt) if model.jnt_type[j] == free}


def body_counts(model) -> tuple[int, int]:
    """(free bodies, fixed bodies with geometry) of a compiled model (the world excluded)."""
    free = _free_bodies(model)
    with_geom = {int(b) for b in model.geom_bodyid if int(b) != 0}
    return len(free), len(with_geom - free)


def render_scene_depth(model, K: np.ndarray, T_wc: np.ndarray, width: int, height: int):
    """Rasterise a compiled scene's visual meshes into a pinhole camera.

    Args:
        model: ``mujoco.MjModel``. K: (3, 3) [px]. T_wc: (4, 4) camera-to-world (OpenCV camera,
            world +z up). width, height: image size [px].

    Returns:
        (depth (H, W) float64 [m] along the optical axis, 0 = no surface; label (H, W) int32:
        1 = a free body, 0 = the environment, -1 = nothing).
    """
    from real2sim.eval.raster import rasterize

    ms = scene_meshes(model)
    r = rasterize([m.mesh for m in ms], [int(m.free) for m in ms], K, T_wc, width, height)
    return r.depth, r.label


# ---------------------------------------------------------------------------- one capture


@dataclass
class CaptureResult:
    """Everything measured on one capture for one backend.

    Attributes:
        capture_id, source, backend, samples: identify the run (sample 0 is scored).
        T_wc_source: "given" or "estimated" (support-plane fit).
        width, height: image size [px]. valid_pixels: observed valid depth.
        scored_pixels: of those, the ones scored (inside B with ``workspace_only``).
        rendered_pixels: scored pixels where the scene has a surface.
        f5, f10: scene-level input-view F@5 / F@10. fscores: {"p5", "r5", "p10", "r10", ...}.
        coverage: share of scored pixels within ``coverage_tol`` [m] (recorded).
        depth_error_mm: median |rendered - observed| [mm] on pixels valid in both.
        n_free, n_fixed: free bodies and fixed environment parts of the written scene.
        fixed_kinds: {kind: count} of the fixed parts (scene.json: "support", "wall", "mesh").
        free_share: share of the scored pixels where a free body is the front-most surface
            (objects the backend left in a fixed "mesh" part explain depth but are not free:
            the depth figures do not see that, this share and ``fixed_kinds`` do).
        n_anchored: free bodies held by an anchor weld.
        retention: share of free bodies retained after settling (NaN: none, or not run).
        settled: per free body {"name", "translation" [m], "rotation" [rad], "retained"}.
        timings: seconds: "reconstruct", "build" (reconstruct + convert + write), the
            conversion's stages, "render", "score", "settle".
        scene: the written MJCF, relative to the run folder.
        warmup: first build of the backend in this process (left out of the runtime means).
        error: why the scene could not be built, if it could not (then it scores as empty).
    """

    capture_id: str
    source: str
    backend: str
    samples: int
    T_wc_source: str
    width: int
    height: int
    valid_pixels: int
    scored_pixels: int
    rendered_pixels: int = 0
    f5: float = 0.0
    f10: float = 0.0
    fscores: dict = field(default_factory=dict)
    coverage: float = 0.0
    coverage_tol: float = COVERAGE_TOL
    depth_error_mm: float = float("nan")
    n_free: int = 0
    n_fixed: int = 0
    n_anchored: int = 0
    fixed_kinds: dict = field(default_factory=dict)
    free_share: float = 0.0
    retention: float = float("nan")
    settled: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    scene: str | None = None
    warmup: bool = False
    error: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> CaptureResult:
        d = dict(d)
        for k in ("depth_error_mm", "retention", "coverage", "f5", "f10"):
            if d.get(k) is None:
                d[k] = float("nan")
        return CaptureResult(**d)


def _fs_keys(scores: list[FScore]) -> dict:
    out = {}
    for s in scores:
        k = f"{round(s.tau * 1000):g}"
        out.update({f"f{k}": s.f, f"p{k}": s.precision, f"r{k}": s.recall})
    return out


def score_depth(rendered: np.ndarray, obs, mask: np.ndarray, cfg: CaptureEvalConfig) -> dict:
    """The depth figures of :class:`CaptureResult` for a rendered depth (H, W) [m]."""
    fs = _fs_keys(depth_fscores(rendered, obs.depth, obs.K, mask, cfg.taus))
    return {
        "rendered_pixels": int(np.count_nonzero(mask & (rendered > 0))),
        "f5": fs.get("f5", float("nan")),
        "f10": fs.get("f10", float("nan")),
        "fscores": fs,
        "coverage": depth_coverage(rendered, obs.depth, cfg.coverage_tol, mask),
        "coverage_tol": cfg.coverage_tol,
        "depth_error_mm": 1000.0 * median_depth_error(rendered, obs.depth, mask),
    }


def settle_scene(model, anchored: set[str], duration: float) -> list:
    """Settle a compiled scene (:func:`real2sim.eval.retention.settle_compiled`); bodies in
    ``anchored`` (held by their weld) are marked not retained. Returns ObjectSettle items."""
    from real2sim.eval.retention import settle_compiled

    return [
        replace(o, retained=bool(o.retained and o.name not in anchored))
        for o in settle_compiled(model, duration)
    ]


def evaluate_capture(
    obs,
    scene_config,
    out_xml: Path,
    cfg: CaptureEvalConfig = CaptureEvalConfig(),
    backend=None,
    capture_id: str = "",
) -> CaptureResult:
    """Build, write and score the scene of one capture.

    Args:
        obs: the capture (:class:`~real2sim.observation.Observation`).
        scene_config: :class:`~real2sim.scene.SceneConfig` (what ``real2sim scene`` gets).
        out_xml: where the scene is written (a ``real2sim scene --out`` path).
        backend: a backend instance to reuse across captures (default: ``scene_config.backend``
            from the registry).

    Returns:
        The :class:`CaptureResult`; a scene that cannot be built (ReconstructionError,
        ConversionError) is recorded in ``error`` and scored as an empty scene.
    """
    import mujoco

    from real2sim.eval.retention import retention_fraction
    from real2sim.scene import build_scene, write_bundle

    mask = scored_mask(obs, cfg.workspace_only)
    res = CaptureResult(
        capture_id=capture_id,
        source=obs.source,
        backend=getattr(backend, "name", None) or scene_config.backend,
        samples=scene_config.samples,
        T_wc_source=obs.T_wc_source,
        width=obs.width,
        height=obs.height,
        valid_pixels=int(np.count_nonzero(obs.valid)),
        scored_pixels=int(np.count_nonzero(mask)),
    )
    t0 = time.perf_counter()
    try:
        with build_scene(obs, scene_config, backend) as bundle:
            written = write_bundle(bundle, out_xml)
    except (ReconstructionError, ConversionError) as e:
        res.error = f"{type(e).__name__}: {e}"
        log.warning("%s: %s (scored as an empty scene)", capture_id, res.error)
        res.timings["build"] = time.perf_counter() - t0
        for k, v in score_depth(np.zeros(obs.depth.shape), obs, mask, cfg).items():
            setattr(res, k, v)
        return res
    res.timings["build"] = time.perf_counter() - t0
    res.timings.update({k: float(v) for k, v in written.timings.items()})
    res.scene = Path(out_xml).as_posix()
    model = mujoco.MjModel.from_xml_path(str(out_xml))  # the scene as written
    t1 = time.perf_counter()
    rendered, label = render_scene_depth(model, obs.K, obs.T_wc, obs.width, obs.height)
    res.timings["render"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    for k, v in score_depth(rendered, obs, mask, cfg).items():
        setattr(res, k, v)
    res.timings["score"] = time.perf_counter() - t1
    res.free_share = float(np.count_nonzero(mask & (label == 1))) / max(res.scored_pixels, 1)
    res.n_free, res.n_fixed = body_counts(model)
    kinds = [e.get("kind", "?") for e in written.manifest.get("environment", [])]
    res.fixed_kinds = {k: kinds.count(k) for k in sorted(set(kinds))}
    anchored = {o["name"] for o in written.manifest.get("objects", []) if o.get("anchored")}
    res.n_anchored = len(anchored)
    if cfg.retention and res.n_free:
        t1 = time.perf_counter()
        settled = settle_scene(model, anchored, cfg.retention_duration)
        res.timings["settle"] = time.perf_counter() - t1
        res.retention = retention_fraction(settled)
        res.settled = [
            {
                "name": s.name,
                "translation": s.translation,
                "rotation": s.rotation,
                "retained": s.retained,
            }
            for s in settled
        ]
    return res


# ---------------------------------------------------------------------------- a run


@dataclass(frozen=True)
class CaptureRunConfig:
    """How a backend is run over captures.

    Attributes:
        scene: the :class:`~real2sim.scene.SceneConfig` (its ``backend`` is replaced by each
            backend's name).
        eval: the scoring protocol.
        resume: reuse per-capture results with a matching fingerprint.
    """

    scene: object
    eval: CaptureEvalConfig = field(default_factory=CaptureEvalConfig)
    resume: bool = True


def _files_key(files) -> list:
    out = []
    for f in files:
        try:
            st = Path(f).stat()
            out.append([str(f), st.st_size, st.st_mtime_ns])
        except OSError:
            out.append([str(f), None, None])
    return out


def capture_fingerprint(backend_name: str, code: str, run: CaptureRunConfig, files) -> str:
    """Hash of what changes a capture's result: backend, code, settings, input files."""
    from real2sim.eval.harness import _clean

    key = json.dumps(
        _clean(
            {
                "v": FORMAT_VERSION,
                "backend": backend_name,
                "code": code,
                "scene": asdict(run.scene),
                "eval": run.eval.to_dict(),
                "files": _files_key(files),
            }
        ),
        sort_keys=True,
        default=str,
    )
    return hashlib.sha1(key.encode()).hexdigest()[:16]


def _eval_code_hash(backend) -> str:
    """The harness's code hash of ``backend`` plus this module and the scoring modules."""
    from real2sim.eval.harness import code_hash

    here = Path(__file__).resolve().parent
    h = hashlib.sha1(code_hash(backend).encode())
    for n in ("capture_eval.py", "captures.py", "raster.py", "fscore.py", "retention.py"):
        try:
            h.update((here / n).read_bytes())
        except OSError:
            pass
    return h.hexdigest()[:12]


def run_folder(out: Path, backend: str, samples: int) -> Path:
    """``out/<backend>`` or ``out/<backend>_kK`` (the harness's naming)."""
    return Path(out) / (backend if samples == 1 else f"{backend}_k{samples}")


def capture_backend(name: str, run: CaptureRunConfig):
    """Instantiate backend ``name`` for captures (``run.scene.backend_options``).

    Raises:
        InputError: unknown name, or a backend that reads the ground truth (captures have none).
    """
    from real2sim.backends.registry import get_backend

    backend = get_backend(name, **dict(run.scene.backend_options))
    if getattr(backend, "needs_ground_truth", False):
        raise InputError(
            f"Backend {name} reads the ground truth, which captures do not have. Choose a "
            f"backend that works from the image alone (e.g. geometric)."
        )
    return backend


def evaluate_captures(
    name: str,
    captures: list,
    out: Path,
    run: CaptureRunConfig,
    progress: Callable[[str, str], None] | None = None,
    backend=None,
) -> list[CaptureResult]:
    """Run backend ``name`` on every capture (resuming) and write the per-capture JSON.

    Args:
        captures: :class:`~real2sim.eval.captures.CaptureRef` items.
        out: results folder. run: settings.
        progress: called as ``progress(backend, capture_id)`` after each capture.
        backend: the instance to use (default :func:`capture_backend`).

    Raises:
        InputError: the backend needs ground truth (captures have none); a capture is unusable.
    """
    from real2sim.eval.harness import write_json_atomic

    scfg = replace(run.scene, backend=name)
    backend = backend if backend is not None else capture_backend(name, run)
    rdir = run_folder(out, name, scfg.samples)
    code = _eval_code_hash(backend)
    results, warm = [], False
    for ref in captures:
        path = rdir / "captures" / f"{ref.capture_id}.json"
        fp = capture_fingerprint(name, code, replace(run, scene=scfg), ref.files)
        if run.resume and path.is_file():
            try:
                stored = json.loads(path.read_text())
                if stored.get("fingerprint") == fp:
                    results.append(CaptureResult.from_dict(stored["result"]))
                    if progress:
                        progress(name, ref.capture_id)
                    continue
            except (json.JSONDecodeError, KeyError, TypeError) as e:
                log.warning("Ignoring unreadable %s (%s); recomputing it.", path, e)
        obs = ref.load()
        xml = rdir / "scenes" / ref.capture_id / "scene.xml"
        res = evaluate_capture(obs, scfg, xml, run.eval, backend, ref.capture_id)
        if res.scene:
            res.scene = xml.relative_to(rdir).as_posix()
        res.warmup, warm = not warm, True
        write_json_atomic(
            path, {"format_version": FORMAT_VERSION, "fingerprint": fp, "result": res.to_dict()}
        )
        results.append(res)
        if progress:
            progress(name, ref.capture_id)
    return results


# ---------------------------------------------------------------------------- aggregate, tables


def _mean(xs) -> float:
    xs = [float(x) for x in xs if x is not None and math.isfinite(float(x))]
    return float(np.mean(xs)) if xs else float("nan")


def aggregate_captures(results: list[CaptureResult], backend: str) -> dict:
    """Means over the captures (equal weight each; NaN entries skipped): F@5, F@10, coverage,
    median depth error [mm]; pose retention pooled over every free body; body counts summed
    and averaged; timings averaged over the steady-state captures (warm-up left out when there
    are others)."""
    steady = [r for r in results if not r.warmup] or results
    bodies = [s for r in results for s in r.settled]
    stages = sorted({k for r in steady for k in r.timings})
    return {
        "backend": backend,
        "samples": results[0].samples if results else 1,
        "captures": len(results),
        "errors": sum(r.error is not None for r in results),
        "f5": _mean(r.f5 for r in results),
        "f10": _mean(r.f10 for r in results),
        "coverage": _mean(r.coverage for r in results),
        "coverage_tol": results[0].coverage_tol if results else COVERAGE_TOL,
        "depth_error_mm": _mean(r.depth_error_mm for r in results),
        "n_free": sum(r.n_free for r in results),
        "n_fixed": sum(r.n_fixed for r in results),
        "n_anchored": sum(r.n_anchored for r in results),
        "mean_free": _mean(r.n_free for r in results),
        "mean_fixed": _mean(r.n_fixed for r in results),
        "free_share": _mean(r.free_share for r in results),
        "retention": _mean([s["retained"] for s in bodies]) if bodies else float("nan"),
        "retained": sum(bool(s["retained"]) for s in bodies),
        "settled": len(bodies),
        "runtime": {k: _mean(r.timings.get(k) for r in steady) for k in stages},
    }


def write_capture_summary(
    name: str, results: list[CaptureResult], out: Path, samples: int, run: CaptureRunConfig
) -> dict:
    """Write ``captures_aggregate.json`` of one backend; return the aggregate."""
    from real2sim.eval.harness import write_json_atomic

    agg = aggregate_captures(results, name)
    write_json_atomic(
        run_folder(out, name, samples) / "captures_aggregate.json",
        {"format_version": FORMAT_VERSION, "protocol": run.eval.to_dict(), "aggregate": agg},
    )
    return agg


def _f(x, nd: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "--"
    return f"{x:.{nd}f}"


def _count(k: int, n: int) -> str:
    """`` (k/n)``, or nothing when n is 0."""
    return f" ({k}/{n})" if n else ""


def _fixed(kinds: dict, n: int) -> str:
    """``n`` fixed parts, with the count of "mesh" parts (objects left fixed) when there are."""
    m = kinds.get("mesh", 0)
    return f"{n} ({m} mesh)" if m else str(n)


def _label(backend: str, samples: int) -> str:
    return backend if samples <= 1 else f"{backend} (K={samples})"


_HEAD = (
    "| F@5 ↑ | F@10 ↑ | Coverage@{tol} ↑ | Depth err. [mm] ↓ | Free | Fixed | Free px | "
    "Pose ret. ↑ | Recon. s ↓ | Build s ↓ |"
)


def captures_table(results: list[CaptureResult], title: str = "") -> str:
    """One row per capture (one backend), plus the mean row."""
    tol = f"{1000 * (results[0].coverage_tol if results else COVERAGE_TOL):g}mm"
    lines = [f"**{title}**", ""] if title else []
    lines += ["| Capture " + _HEAD.format(tol=tol), "|---" * 11 + "|"]
    for r in results:
        note = " (failed)" if r.error else " (warm-up)" if r.warmup and len(results) > 1 else ""
        lines.append(
            f"| {r.capture_id}{note} | {_f(r.f5)} | {_f(r.f10)} | {_f(r.coverage)} | "
            f"{_f(r.depth_error_mm, 1)} | {r.n_free} | {_fixed(r.fixed_kinds, r.n_fixed)} | "
            f"{_f(r.free_share)} | {_f(r.retention)} | "
            f"{_f(r.timings.get('reconstruct'), 1)} | {_f(r.timings.get('build'), 1)} |"
        )
    a = aggregate_captures(results, "")
    lines.append(
        f"| **mean** | {_f(a['f5'])} | {_f(a['f10'])} | {_f(a['coverage'])} | "
        f"{_f(a['depth_error_mm'], 1)} | {_f(a['mean_free'], 1)} | {_f(a['mean_fixed'], 1)} | "
        f"{_f(a['free_share'])} | {_f(a['retention'])} | {_f(a['runtime'].get('reconstruct'), 1)} | "
        f"{_f(a['runtime'].get('build'), 1)} |"
    )
    return "\n".join(lines)


def backends_table(aggs: list[dict], title: str = "") -> str:
    """One row per backend: the means of :func:`aggregate_captures`."""
    tol = f"{1000 * (aggs[0]['coverage_tol'] if aggs else COVERAGE_TOL):g}mm"
    lines = [f"**{title}**", ""] if title else []
    lines += ["| Method " + _HEAD.format(tol=tol) + " Captures |", "|---" * 12 + "|"]
    for a in aggs:
        rt = a["runtime"]
        lines.append(
            f"| {_label(a['backend'], a['samples'])} | {_f(a['f5'])} | {_f(a['f10'])} | "
            f"{_f(a['coverage'])} | {_f(a['depth_error_mm'], 1)} | {a['n_free']} | "
            f"{a['n_fixed']} | {_f(a['free_share'])} | "
            f"{_f(a['retention'])}{_count(a['retained'], a['settled'])} | "
            f"{_f(rt.get('reconstruct'), 1)} | {_f(rt.get('build'), 1)} | {a['captures']}"
            + (f" ({a['errors']} failed)" if a["errors"] else "")
            + " |"
        )
    return "\n".join(lines)


def captures_report(
    per_backend: list[tuple[dict, list[CaptureResult]]], dataset: str, workspace_only: bool = True
) -> str:
    """All tables printed by ``real2sim eval`` on captures (markdown)."""
    aggs = [a for a, _ in per_backend]
    where = "inside the workspace B" if workspace_only else "(every valid pixel)"
    parts = [
        backends_table(aggs, f"Captures without ground truth — {dataset}"),
        "",
        (
            f"Scene-level input-view F@5/F@10 and coverage against the observed depth {where}; "
            "depth error = median |rendered - observed| on pixels valid in both; pose "
            "retention pooled over the free bodies (anchored = not retained); seconds per "
            "capture, warm-up excluded; Free/Fixed = bodies summed over the captures ('mesh': "
            "fixed parts of kind mesh, not a support, wall or container: objects may have been "
            "left fixed there); Free px = share of the scored pixels where a free body is in front."
        ),
    ]
    for a, res in per_backend:
        parts += ["", captures_table(res, _label(a["backend"], a["samples"]))]
    return "\n".join(parts) + "\n"
