"""The merge and environment rules of the mask-free segmentation on tiny analytic point maps: a
smooth convex seam rejoins one object's pieces, a concave valley or a flat face keeps two apart."""

from dataclasses import replace

import numpy as np

from real2sim.backends.geometric.config import SegmentationConfig
from real2sim.backends.geometric.seg_cues import fold_measure, surface_normals
from real2sim.backends.geometric.seg_seams import hull_depth, merge_smooth_seams, seam_folds

PIXEL = 0.001  # [m] per pixel of the orthographic point maps below
H, W = 60, 80
CAMERA = np.array([0.0, 0.0, 0.0])  # looking along +z; depth = z


def _grid():
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    return (u - (W - 1) / 2) * PIXEL, (v - (H - 1) / 2) * PIXEL


def _front_map(z):
    """(H, W, 3) points and (H, W) float32 depth of a surface z(x, y) [m] seen from CAMERA."""
    x, y = _grid()
    return np.stack([x, y, z], -1), z.astype(np.float32)


def _seam_merge(points, depth, labels, cfg=None):
    cfg = cfg or SegmentationConfig()
    fold = fold_measure(points, surface_normals(points, depth > 0, CAMERA, cfg.seam_step), 5)
    return merge_smooth_seams(labels, depth, points, fold, cfg)


def _cylinder(x, cx, r=0.045):
    """Front surface of a vertical cylinder of radius r [m] centred at x = cx, z = 0.5."""
    return 0.5 - np.sqrt(np.clip(r**2 - (x - cx) ** 2, 0, None))


def test_hull_depth_tells_one_convex_surface_from_two_side_by_side():
    x, y = _grid()
    one = _front_map(0.5 - np.sqrt(np.clip(0.1**2 - x**2 - y**2, 0, None)))[0].reshape(-1, 3)
    two = _front_map(np.minimum(_cylinder(x, -0.02, 0.02), _cylinder(x, 0.02, 0.02)))[0]
    assert hull_depth(one) < 5e-4
    assert hull_depth(two[:, 1:-1].reshape(-1, 3)) > 3e-3  # the valley: 2 cm radii


def test_seam_folds_medians_skip_undefined_pixels():
    fold = np.zeros((4, 4, 2))
    fold[0, :, 0] = 0.4  # bends away along y on the first row
    fold[1, :, 1] = -0.6  # folds towards the camera along x on the second
    i, j = np.arange(0, 4), np.arange(4, 8)  # rows 0 and 1
    convex, concave = seam_folds(fold, i, j)
    assert convex == 0.2 and concave == 0.3  # medians of (0.4, 0.4, .., 0, 0, ..)
    assert seam_folds(fold, np.arange(8, 12), np.arange(12, 16)) == (0.0, 0.0)


def test_a_cylinder_cut_across_by_a_colour_edge_merges():
    x, _ = _grid()
    points, depth = _front_map(_cylinder(x, 0.0))
    labels = np.where(np.arange(H)[:, None] < 25, 1, 2) * np.ones((1, W), int)  # a label band
    out = _seam_merge(points, depth, labels)
    assert out.max() == 1
    # without the rule, or demanding more curvature than a 4.5 cm cylinder has, it stays apart
    assert _seam_merge(points, depth, labels, SegmentationConfig(seam_share=1.0)).max() == 2
    assert _seam_merge(points, depth, labels, SegmentationConfig(seam_convex=2.0)).max() == 2


def test_two_cylinders_side_by_side_stay_apart():
    x, _ = _grid()
    points, depth = _front_map(np.minimum(_cylinder(x, -0.02, 0.02), _cylinder(x, 0.02, 0.02)))
    labels = np.where(x < 0, 1, 2)
    out = _seam_merge(points, depth, labels)
    assert out.max() == 2
    # the valley keeps them apart even where the seam's folds are not asked about
    loose = SegmentationConfig(seam_convex=0.0, seam_concave=10.0)
    assert _seam_merge(points, depth, labels, loose).max() == 2
    assert _seam_merge(points, depth, labels, replace(loose, seam_hull_depth=1.0)).max() == 1


def test_a_flat_face_cut_by_colour_stays_apart():
    x, _ = _grid()
    points, depth = _front_map(np.full_like(x, 0.5))  # two boxes flush, front to front
    labels = np.where(x < 0, 1, 2)
    assert _seam_merge(points, depth, labels).max() == 2
    assert _seam_merge(points, depth, labels, SegmentationConfig(seam_convex=0.0)).max() == 1
