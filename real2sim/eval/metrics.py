"""Per-view evaluation: association, complete / input-view F-scores, retention, diversity.

:func:`evaluate_view` scores the samples a backend returned for one :class:`EvalView` and returns
a :class:`ViewResult` with one :class:`TargetResult` per reference target. Aggregation over views
(weighted means, groups) lives in :mod:`real2sim.eval.aggregate`.

Protocol (paper, "Reconstruction Accuracy" and "Occlusion Accuracy"), with the choices this
harness makes where the paper is silent:
- Targets: the reference objects with at least ``min_visible_pixels`` visible pixels.
- Association per sample: predicted objects and environment are rasterised into the input camera
  (z-buffer); Hungarian matching on visible-mask IoU; zero-overlap pairs rejected
  (:mod:`.association`). An unmatched target scores F = 0 (complete and input view).
- Complete F@tau: the matched prediction's full surface vs the reference mesh, both sampled at a
  fixed density (:mod:`.fscore`).
- Input-view F@tau: reference = the observed depth points of the target (its visible mask and
  valid depth), back-projected to the world frame; prediction = the predicted surface as seen
  from the input camera: the rendered depth of the pixels where the matched prediction is
  front-most *and* the observation has valid depth (pixels with no measurement cannot be
  scored), back-projected the same way. Both are pixel-sampled, so their densities agree.
- Weights: complete F by the target's visible-pixel count, input-view F by its valid observed
  point count.
- Pose retention on sample 0 (:mod:`.retention`): among predictions matched to a target
  ("evaluated objects"); ``retention_all`` over every predicted object is reported too.
- K > 1 samples: Table I metrics use sample 0; best F@10 is the maximum complete F@10 over the
  samples, visible F@10 the mean input-view F@10 over the samples, D_vis / D_hid from the K
  matched meshes (:mod:`.diversity`).
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from real2sim.camera import backproject_pixels, transform_points
from real2sim.errors import Real2SimError
from real2sim.eval.association import hungarian_match, iou_matrix_from_labels
from real2sim.eval.diversity import sample_diversity
from real2sim.eval.fscore import SamplingConfig, point_fscores, surface_fscores
from real2sim.eval.groups import occlusion_group
from real2sim.eval.raster import rasterize

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation protocol parameters.

    Attributes:
        taus: F-score thresholds [m]; the first is the Table I threshold (F@5), 0.01 is F@10.
        sampling: surface sampling for complete F-scores.
        min_visible_pixels: reference objects with fewer visible pixels are not targets.
        retention: run the 2 s gravity simulation (needs real2sim.sim).
        retention_duration: simulated time [s].
        voxel_size: D_vis / D_hid voxel edge [m]; None = workspace max edge / 64.
        seed: sampling seed (same seed, same numbers).
    """

    taus: tuple[float, ...] = (0.005, 0.01)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    min_visible_pixels: int = 10
    retention: bool = True
    retention_duration: float = 2.0
    voxel_size: float | None = None
    seed: int = 0

    def __post_init__(self):
        if 0.005 not in self.taus or 0.01 not in self.taus:
            object.__setattr__(self, "taus", tuple(sorted(set(self.taus) | {0.005, 0.01})))

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class TargetResult:
    """Scores of one reference target in one view (F-scores in [0, 1]).

    Attributes:
        view_id, name, family: identify the target. visible_fraction, group: occlusion.
        visible_pixels: weight of complete F. observed_points: weight of input-view F.
        matched: name of the matched prediction in sample 0 (None = unmatched). iou: its IoU.
        complete: {"f5": F, "f10": F, "p5":..., "r5":...} vs the full reference mesh (sample 0).
        input_view: the same keys vs the observed points (sample 0).
        retained, translation [m], rotation [rad]: settling of the matched prediction (sample 0).
        best_f10, visible_f10, d_vis, d_hid: over the K samples (equal to sample 0 if K = 1;
            d_* NaN if K = 1).
    """

    view_id: str
    name: str
    family: str
    visible_fraction: float
    group: str | None
    visible_pixels: int
    observed_points: int
    matched: str | None = None
    iou: float = 0.0
    complete: dict = field(default_factory=dict)
    input_view: dict = field(default_factory=dict)
    retained: bool | None = None
    translation: float | None = None
    rotation: float | None = None
    best_f10: float = 0.0
    visible_f10: float = 0.0
    d_vis: float = float("nan")
    d_hid: float = float("nan")


@dataclass
class ViewResult:
    """Everything measured on one view for one backend.

    Attributes:
        view_id, layout, backend, samples: identify the run.
        n_pred: predicted objects in sample 0. targets: per-target scores.
        retention_matched: fraction of matched predictions retained (NaN if none matched).
        retention_all: fraction of all predicted objects retained.
        settled: per predicted object {"name", "translation", "rotation", "retained"}.
        timings: stage -> seconds (reconstruct, backend's own stages, convert+settle, metrics).
        warmup: this view's reconstruct call was the process's first (excluded from runtime).
        error: conversion/settling error text, if any.
    """

    view_id: str
    layout: str
    backend: str
    samples: int
    n_pred: int
    targets: list[TargetResult]
    retention_matched: float
    retention_all: float
    settled: list[dict] = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    warmup: bool = False
    error: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> ViewResult:
        d = dict(d)
        d["targets"] = [TargetResult(**t) for t in d["targets"]]
        return ViewResult(**d)


def _fs_dict(scores, taus) -> dict:
    out = {}
    for s in scores:
        k = f"{round(s.tau * 1000):g}"
        out[f"f{k}"] = s.f
        out[f"p{k}"] = s.precision
        out[f"r{k}"] = s.recall
    return out


def _zero_fs(taus) -> dict:
    out = {}
    for t in taus:
        k = f"{round(t * 1000):g}"
        out.update({f"f{k}": 0.0, f"p{k}": 0.0, f"r{k}": 0.0})
    return out


@dataclass
class _SampleScore:
    matches: dict  # target index -> (pred index, iou)
    complete: dict  # target index -> fs dict
    input_view: dict  # target index -> fs dict


def _world_points(
    depth: np.ndarray, mask: np.ndarray, K: np.ndarray, T_wc: np.ndarray
) -> np.ndarray:
    v, u = np.nonzero(mask)
    return transform_points(T_wc, backproject_pixels(u, v, depth[v, u].astype(np.float64), K))


def score_sample(view, recon, targets: list[int], config: EvalConfig) -> _SampleScore:
    """Associate one Reconstruction sample with the view's targets and compute its F-scores.

    Args:
        view: the :class:`~real2sim.eval.dataset.EvalView`.
        recon: one :class:`~real2sim.reconstruction.Reconstruction` (world frame).
        targets: indices into ``view.reference.objects`` that are targets.
    """
    obs = view.observation
    refs = view.reference.objects
    P = len(recon.objects)
    meshes = [o.mesh for o in recon.objects] + [e.mesh for e in recon.environment]
    labels = list(range(P)) + [P + j for j in range(len(recon.environment))]
    r = rasterize(meshes, labels, obs.K, obs.T_wc, obs.width, obs.height)
    iou = iou_matrix_from_labels(r.label, P, [refs[t].visible_mask for t in targets])
    matches = {targets[m.target]: (m.pred, m.iou) for m in hungarian_match(iou)}
    valid = obs.valid
    complete, inview = {}, {}
    for t in targets:
        ref = refs[t]
        if t not in matches:
            complete[t] = _zero_fs(config.taus)
            inview[t] = _zero_fs(config.taus)
            continue
        p = matches[t][0]
        complete[t] = _fs_dict(
            surface_fscores(
                recon.objects[p].mesh, ref.mesh, config.taus, config.sampling, config.seed
            ),
            config.taus,
        )
        ref_pts = _world_points(obs.depth, ref.visible_mask & valid, obs.K, obs.T_wc)
        pred_pts = _world_points(r.depth, (r.label == p) & valid, obs.K, obs.T_wc)
        inview[t] = _fs_dict(point_fscores(pred_pts, ref_pts, config.taus), config.taus)
    return _SampleScore(matches, complete, inview)


def evaluate_view(
    view,
    recons: list,
    config: EvalConfig = EvalConfig(),
    backend: str = "",
    timings: dict | None = None,
    warmup: bool = False,
) -> ViewResult:
    """Score a backend's samples for one view.

    Args:
        view: :class:`~real2sim.eval.dataset.EvalView`.
        recons: the K >= 1 :class:`~real2sim.reconstruction.Reconstruction` samples.
        config: protocol parameters.
        backend: name recorded in the result.
        timings: stage timings measured by the caller [s] (copied into the result).
        warmup: whether the caller's reconstruct call was a warm-up call.
    """
    t0 = time.perf_counter()
    obs = view.observation
    refs = view.reference.objects
    targets = [i for i, o in enumerate(refs) if o.visible_pixels >= config.min_visible_pixels]
    valid = obs.valid
    scores = [score_sample(view, rc, targets, config) for rc in recons]
    t_metrics = time.perf_counter() - t0
    s0 = scores[0]
    rec0 = recons[0]

    # ---- retention on sample 0
    timings = dict(timings or {})
    settled, error = [], None
    t1 = time.perf_counter()
    if config.retention and rec0.objects:
        from real2sim.eval.retention import settle_reconstruction

        try:
            settled = settle_reconstruction(rec0, config.retention_duration, timings=timings)
        except Real2SimError as e:
            error = f"{type(e).__name__}: {e}"
            log.warning(
                "view %s: conversion/settling failed (%s); its objects count as not retained.",
                view.view_id,
                error,
            )
    timings["convert_settle"] = time.perf_counter() - t1
    by_name = {s.name: s for s in settled}
    pred_names = [o.name for o in rec0.objects]

    # ---- diversity over samples
    t2 = time.perf_counter()
    vox = config.voxel_size or float(obs.workspace.size.max()) / 64.0
    results = []
    for t in targets:
        ref = refs[t]
        m = s0.matches.get(t)
        tr = TargetResult(
            view_id=view.view_id,
            name=ref.name,
            family=ref.family,
            visible_fraction=float(ref.visible_fraction),
            group=occlusion_group(ref.visible_fraction),
            visible_pixels=ref.visible_pixels,
            observed_points=int(np.count_nonzero(ref.visible_mask & valid)),
            matched=None if m is None else pred_names[m[0]],
            iou=0.0 if m is None else m[1],
            complete=s0.complete[t],
            input_view=s0.input_view[t],
        )
        if config.retention and m is not None:
            st = by_name.get(pred_names[m[0]])
            tr.retained = bool(st.retained) if st is not None else False
            if st is not None:
                tr.translation, tr.rotation = st.translation, st.rotation
        tr.best_f10 = float(max(s.complete[t]["f10"] for s in scores))
        tr.visible_f10 = float(np.mean([s.input_view[t]["f10"] for s in scores]))
        if len(recons) > 1:
            meshes = [
                rc.objects[s.matches[t][0]].mesh if t in s.matches else None
                for rc, s in zip(recons, scores)
            ]
            d = sample_diversity(meshes, obs.depth, obs.K, obs.T_wc, vox, config.seed)
            tr.d_vis, tr.d_hid = d.d_vis, d.d_hid
        results.append(tr)
    t_metrics += time.perf_counter() - t2
    timings["metrics"] = t_metrics

    matched_names = [pred_names[s0.matches[t][0]] for t in targets if t in s0.matches]
    if config.retention:
        ret_m = _fraction([by_name[n].retained if n in by_name else False for n in matched_names])
        ret_a = _fraction([by_name[n].retained if n in by_name else False for n in pred_names])
    else:
        ret_m = ret_a = float("nan")
    return ViewResult(
        view_id=view.view_id,
        layout=view.reference.layout,
        backend=backend,
        samples=len(recons),
        n_pred=len(rec0.objects),
        targets=results,
        retention_matched=ret_m,
        retention_all=ret_a,
        settled=[
            {
                "name": s.name,
                "translation": s.translation,
                "rotation": s.rotation,
                "retained": s.retained,
            }
            for s in settled
        ],
        timings=timings,
        warmup=warmup,
        error=error,
    )


def _fraction(flags: list[bool]) -> float:
    return float(np.mean(flags)) if flags else float("nan")
