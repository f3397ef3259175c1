"""Evaluation harness: the paper's metrics and tables for every backend.

    reference             -> EvalView, ReferenceScene (the data types, shared by the readers)
    dataset / bop / specs -> EvalView (observation + reference scene)
    baselines             -> oracle, visible-only, object-first, coda-* (registered on import)
    harness               -> backend.reconstruct, timed; per-view JSON, resumable
    metrics               -> association (raster + Hungarian), F-scores, retention, diversity
    aggregate / tables    -> Table I and Table III rows, markdown
    captures / capture_eval -> captures without ground truth: the written scene vs its input
                             (scene-level input-view F, coverage, depth error, retention)

Entry point: ``real2sim eval`` (:mod:`real2sim.eval.cli`).
"""

from real2sim.eval.association import Match, hungarian_match, iou_matrix  # noqa: F401
from real2sim.eval.fscore import FScore, SamplingConfig, point_fscore, surface_fscore  # noqa: F401
from real2sim.eval.groups import occlusion_group  # noqa: F401
