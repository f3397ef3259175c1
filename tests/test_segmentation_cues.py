"""The cues of the mask-free segmentation on analytic captures: colour edges separate objects
touching at equal depth, an object's own shaded edges and printed patches do not split it, thin
objects lying flat are kept off the support's surface."""

from dataclasses import replace

import numpy as np
from synthetic_capture import render_boxes

from real2sim.backends.geometric.config import GeometricConfig, SegmentationConfig
from real2sim.backends.geometric.environment import thin_object_pixels
from real2sim.backends.geometric.segmentation import segment_instances
from real2sim.backends.geometric.structure import is_surface_remnant

# two 6 cm boxes side by side, touching along y, their fronts and tops flush: no depth step and
# no crease between them, only colour
SIDE_BY_SIDE = (((0.0, -0.03, 0.03), (0.06, 0.06, 0.06)), ((0.0, 0.03, 0.03), (0.06, 0.06, 0.06)))


def _points(depth, K, T_wc):
    """(H, W, 3) world points of a depth map [m]."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    pc = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    pc *= depth[..., None]
    return pc @ T_wc[:3, :3].T + T_wc[:3, 3]


def _segment(rgb, depth, K, T_wc, inst, cfg=None):
    cfg = replace(cfg or SegmentationConfig(), min_pixels=20)
    pw = _points(depth, K, T_wc)
    return segment_instances(inst > 0, depth, rgb, pw, cfg, camera=T_wc[:3, 3])


def _counts(labels, inst):
    """Segments holding at least a quarter of each GT object's pixels."""
    return [
        len(
            {
                s
                for s in np.unique(labels[inst == k])
                if s and (labels[inst == k] == s).mean() > 0.25
            }
        )
        for k in range(1, inst.max() + 1)
    ]


def _render(**kw):
    return render_boxes(width=240, height=180, boxes=SIDE_BY_SIDE, eye=(-0.35, 0.0, 0.3), **kw)


def test_objects_touching_at_equal_depth_are_told_apart_by_colour():
    rgb, depth, K, T_wc, inst = _render(target=(0.0, 0.0, 0.03))
    labels = _segment(rgb, depth, K, T_wc, inst)
    assert labels.max() == 2
    assert _counts(labels, inst) == [1, 1]
    # each segment is one box: the boxes' pixels do not share a label
    assert set(np.unique(labels[inst == 1])) & set(np.unique(labels[inst == 2])) <= {0}
    # without the colour cue nothing separates them
    off = _segment(rgb, depth, K, T_wc, inst, SegmentationConfig(color_edge=0))
    assert off.max() == 1


def test_shaded_faces_and_a_printed_patch_do_not_split_an_object():
    rgb, depth, K, T_wc, inst = _render(target=(0.0, 0.0, 0.03))
    rgb, inst = rgb.copy(), np.where(inst == 2, 0, inst)  # one box only
    pw = _points(depth, K, T_wc)
    box = inst == 1
    top = box & (pw[..., 2] > 0.059)
    rgb[top] = (240, 120, 120)  # its lit top: the same hue, much lighter
    front = box & ~top
    ys, xs = np.nonzero(front)
    patch = front & (np.abs(np.arange(rgb.shape[0])[:, None] - ys.mean()) < 6)
    patch &= np.abs(np.arange(rgb.shape[1])[None, :] - xs.mean()) < 8
    rgb[patch] = (250, 250, 250)  # a white label printed on its front
    labels = _segment(rgb, depth, K, T_wc, inst)
    assert _counts(labels, inst) == [1]
    assert len(np.unique(labels[box & (labels > 0)])) == 1 and (labels[box] > 0).mean() > 0.9
    # with neither the convex-fold exemption nor the enclosure merge the cues split it
    off = _segment(
        rgb, depth, K, T_wc, inst, SegmentationConfig(convex_fold=0, enclosed=1.0, cavity=1.0)
    )
    assert len(np.unique(off[box & (off > 0)])) > 1


def test_a_thin_object_lying_flat_is_kept_off_the_surface():
    rng = np.random.default_rng(0)
    h, w = 60, 80
    height = rng.normal(0, 0.0008, (h, w))  # the table's surface, 0.8 mm noise
    rgb = np.full((h, w, 3), (200, 170, 130), np.uint8)
    pen = (slice(20, 26), slice(10, 60))
    height[pen] += 0.007  # a pen 7 mm tall, dark blue
    rgb[pen] = (30, 30, 120)
    shadow = (slice(40, 46), slice(10, 60))
    rgb[shadow] = (110, 90, 70)  # a shadow: another colour, not raised
    bump = (slice(50, 56), slice(20, 40))
    height[bump] += 0.007  # a raised patch in the table's own colour (the fit is off there)
    out = thin_object_pixels(height, rgb, GeometricConfig().thin)
    assert out[pen].mean() > 0.9
    assert not out[shadow].any() and not out[bump].any()
    assert out.sum() < 1.2 * out[pen].size
    # the segment the pen gives survives the surface-remnant test; noise above the clearance
    # (no pixel of it within the clearance) is a remnant as before
    cfg = GeometricConfig()
    pen_pts = np.column_stack(
        [rng.uniform(0, 0.1, 200), rng.uniform(0, 0.01, 200), rng.uniform(0.002, 0.007, 200)]
    )
    assert not is_surface_remnant(pen_pts, 0.0, True, cfg)
    noise = pen_pts * [1, 1, 0.4] + [0, 0, 0.0085]  # 8.6-11.3 mm: above the clearance
    assert is_surface_remnant(noise, 0.0, True, cfg)
    assert is_surface_remnant(
        pen_pts, 0.0, True, replace(cfg, filters=replace(cfg.filters, thin_height=0))
    )
