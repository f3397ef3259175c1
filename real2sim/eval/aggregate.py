"""Aggregate per-view results into the paper's table rows.

Table I (paper): complete F@5 weighted by target visible-pixel count and input-view F@5 weighted
by valid observed-point count, pooled over every object-view target of the dataset; pose
retention the fraction of evaluated (matched) objects retained, pooled over all views.
Table III: per occlusion group, best F@10, visible F@10, D_vis, D_hid averaged equally over the
targets of the group (NaN D values, i.e. K = 1 or empty regions, are left out of the mean).
Runtime: mean seconds per view of each stage over the non-warm-up views.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from real2sim.eval.groups import GROUPS
from real2sim.eval.metrics import ViewResult


@dataclass
class GroupRow:
    """Table III row for one occlusion group (NaN where no target)."""

    group: str
    n: int
    best_f10: float
    visible_f10: float
    d_vis: float
    d_hid: float


@dataclass
class Aggregate:
    """One backend's aggregate over a dataset.

    Attributes:
        backend, samples: the run. n_views, n_targets, n_matched: counts.
        complete_f5, complete_f10: visible-pixel-weighted complete-surface F.
        input_f5, input_f10: observed-point-weighted input-view F.
        retention: matched objects retained / matched objects. retention_all: over all
            predicted objects. n_evaluated: matched objects that were simulated.
        runtime: stage -> mean seconds per view (warm-up excluded); "reconstruct" is the
            backend call (all K samples).
        groups: Table III rows. n_errors: views whose conversion/settling failed.
    """

    backend: str
    samples: int
    n_views: int
    n_targets: int
    n_matched: int
    complete_f5: float
    complete_f10: float
    input_f5: float
    input_f10: float
    retention: float
    retention_all: float
    n_evaluated: int
    runtime: dict = field(default_factory=dict)
    groups: list[GroupRow] = field(default_factory=list)
    n_errors: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


def _wmean(values, weights) -> float:
    v = np.asarray(values, np.float64)
    w = np.asarray(weights, np.float64)
    return float((v * w).sum() / w.sum()) if w.sum() > 0 else float("nan")


def _nanmean(values) -> float:
    v = np.asarray([x for x in values if x is not None], np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else float("nan")


def aggregate(views: list[ViewResult], backend: str = "") -> Aggregate:
    """Pool per-view results (one backend) into an :class:`Aggregate`."""
    tg = [t for v in views for t in v.targets]
    wv = [t.visible_pixels for t in tg]
    wo = [t.observed_points for t in tg]
    ret = [t.retained for t in tg if t.retained is not None]
    all_settled = [s["retained"] for v in views for s in v.settled]
    all_pred = sum(v.n_pred for v in views)
    # all predicted objects: those that failed to convert count as not retained
    ret_all = (sum(bool(x) for x in all_settled) / all_pred) if all_pred else float("nan")
    steady = [v for v in views if not v.warmup] or views
    stages = sorted({k for v in steady for k in v.timings})
    runtime = {k: float(np.mean([v.timings.get(k, 0.0) for v in steady])) for k in stages}
    groups = []
    for name, _, _ in GROUPS:
        g = [t for t in tg if t.group == name]
        groups.append(
            GroupRow(
                group=name,
                n=len(g),
                best_f10=_nanmean([t.best_f10 for t in g]),
                visible_f10=_nanmean([t.visible_f10 for t in g]),
                d_vis=_nanmean([t.d_vis for t in g]),
                d_hid=_nanmean([t.d_hid for t in g]),
            )
        )
    return Aggregate(
        backend=backend or (views[0].backend if views else ""),
        samples=views[0].samples if views else 0,
        n_views=len(views),
        n_targets=len(tg),
        n_matched=sum(t.matched is not None for t in tg),
        complete_f5=_wmean([t.complete.get("f5", 0.0) for t in tg], wv),
        complete_f10=_wmean([t.complete.get("f10", 0.0) for t in tg], wv),
        input_f5=_wmean([t.input_view.get("f5", 0.0) for t in tg], wo),
        input_f10=_wmean([t.input_view.get("f10", 0.0) for t in tg], wo),
        retention=float(np.mean(ret)) if ret else float("nan"),
        retention_all=ret_all,
        n_evaluated=len(ret),
        runtime=runtime,
        groups=groups,
        n_errors=sum(v.error is not None for v in views),
    )
