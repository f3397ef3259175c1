"""Mask-free instance segmentation of the non-environment points (step 2).

Pixels are nodes of the image grid; neighbours are joined when their 3D points are close
(depth-discontinuity cue) and, where depth changes at all, when their colours agree (colour
cue); concave creases and colour edges cut the graph (``seg_cues.py``). Connected components
(``seg_graph.py``) are the instances, after the merge rules: fragments that touch in 3D and
share colour (``seg_fragments.py``), segments another one encloses or whose cavity it is
(``seg_enclosed.py``), segments that continue one smooth convex surface (``seg_seams.py``),
the sheets of a bin (``seg_containers.py``). No 2D masks, no known
object count.

``segment_instances`` runs these steps; the cue and rule functions are re-exported here for
the code that imported them from this module.
"""

from __future__ import annotations

import cv2
import numpy as np

from real2sim.backends.geometric.config import ContainerConfig, SegmentationConfig
from real2sim.backends.geometric.seg_containers import keep_containers_whole
from real2sim.backends.geometric.seg_cues import (
    color_edge_pixels,
    crease_pixels,
    fold_measure,
    surface_normals,
)
from real2sim.backends.geometric.seg_enclosed import merge_enclosed
from real2sim.backends.geometric.seg_fragments import merge_fragments
from real2sim.backends.geometric.seg_graph import pixel_components, reattach
from real2sim.backends.geometric.seg_seams import merge_smooth_seams

__all__ = [
    "SegmentationConfig",
    "color_edge_pixels",
    "crease_pixels",
    "fold_measure",
    "keep_containers_whole",
    "merge_enclosed",
    "segment_instances",
    "surface_normals",
]

_DEFAULT = SegmentationConfig()
_CONTAINER = ContainerConfig()


def segment_instances(
    candidate: np.ndarray,
    depth: np.ndarray,
    rgb: np.ndarray,
    points_world: np.ndarray,
    cfg: SegmentationConfig = _DEFAULT,
    camera: np.ndarray | None = None,
    container: ContainerConfig | None = _CONTAINER,
) -> np.ndarray:
    """Label object pixels.

    Args:
        candidate: (H, W) bool, pixels that are neither environment nor invalid.
        depth: (H, W) float32 metres.
        rgb: (H, W, 3) uint8.
        points_world: (H, W, 3) float64, metres, world frame.
        camera: (3,) camera centre, world frame; enables the crease cue.
        container: the bin test under which a bin cut apart by the colour cue is joined again
            (``keep_containers_whole``); None: not.

    Returns:
        (H, W) int32 labels: 0 = none, 1..M instances ordered by decreasing pixel count.
    """
    h, w = depth.shape
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    all_candidate = candidate
    crease = np.zeros((h, w), bool)
    convex = fold = None
    if camera is not None and (cfg.crease > 0 or cfg.convex_fold > 0):  # cues
        normals = surface_normals(points_world, depth > 0, camera, cfg.crease_step)
        fold = fold_measure(points_world, normals, cfg.crease_step)
        valid = depth > 0
        if cfg.crease > 0:
            crease = valid & (fold.min(axis=-1) < -cfg.crease)
            candidate = candidate & ~crease
        if cfg.convex_fold > 0:
            convex = valid[..., None] & (fold > cfg.convex_fold)
    if cfg.color_edge > 0:
        candidate = candidate & ~color_edge_pixels(lab, cfg, convex)
    ys, xs, comp = pixel_components(candidate, depth, lab, cfg, cfg.diagonal)  # graph
    if len(ys) == 0:
        return np.zeros((h, w), np.int32)
    comp = merge_fragments(comp, points_world[ys, xs], lab[ys, xs], cfg, rgb[ys, xs])
    labels = _size_filtered(comp, ys, xs, points_world[ys, xs], (h, w), cfg)
    labels = reattach(labels, all_candidate, points_world, cfg.reattach_distance)
    if cfg.enclosed < 1 or cfg.cavity < 1:  # merge rules on the label image
        labels = merge_enclosed(labels, depth, crease, cfg, points_world)
    if camera is not None and cfg.seam_share < 1:
        normals = surface_normals(points_world, depth > 0, camera, cfg.seam_step)
        coarse_fold = fold_measure(points_world, normals, cfg.seam_step)
        defined = np.linalg.norm(normals, axis=-1) > 0
        labels = merge_smooth_seams(labels, depth, points_world, coarse_fold, cfg, defined, fold)
    if container is not None and cfg.color_edge > 0:
        coarse = all_candidate & ~crease
        labels = keep_containers_whole(
            labels, pixel_components(coarse, depth, lab, cfg, True), points_world, container
        )
    return labels


def _size_filtered(
    comp: np.ndarray,
    ys: np.ndarray,
    xs: np.ndarray,
    pts: np.ndarray,
    shape: tuple[int, int],
    cfg: SegmentationConfig,
) -> np.ndarray:
    """(H, W) int32 label image of the components of at least ``cfg.min_pixels`` pixels whose
    3D extent (5th to 95th percentile of their (N, 3) ``pts`` [m], any axis) reaches
    ``cfg.min_size``, numbered 1.. by decreasing pixel count."""
    labels = np.zeros(shape, np.int32)
    counts = np.bincount(comp)
    order = np.argsort(-counts, kind="stable")
    next_id = 1
    for k in order:
        if counts[k] < cfg.min_pixels:
            break
        m = comp == k
        ext = np.percentile(pts[m], 95, axis=0) - np.percentile(pts[m], 5, axis=0)
        if ext.max() < cfg.min_size:
            continue
        labels[ys[m], xs[m]] = next_id
        next_id += 1
    return labels
