"""Analytic tests of the evaluation metrics: F-score, association, raster, groups, diversity."""

import numpy as np
import pytest
import trimesh

from real2sim.camera import intrinsics_matrix, look_at
from real2sim.errors import InputError
from real2sim.eval.association import hungarian_match, iou_matrix, iou_matrix_from_labels
from real2sim.eval.diversity import (
    grid_for_meshes,
    observed_region,
    occupancy,
    pairwise_disagreement,
    sample_diversity,
)
from real2sim.eval.fscore import (
    SamplingConfig,
    point_fscore,
    sample_surface,
    surface_fscore,
    surface_fscores,
)
from real2sim.eval.groups import occlusion_group
from real2sim.eval.raster import rasterize


def _plate(size=0.2, z=0.0, subdiv=0):
    m = trimesh.Trimesh(
        [
            [-size / 2, -size / 2, z],
            [size / 2, -size / 2, z],
            [size / 2, size / 2, z],
            [-size / 2, size / 2, z],
        ],
        [[0, 1, 2], [0, 2, 3]],
        process=False,
    )
    for _ in range(subdiv):
        m = m.subdivide()
    return m


# ---------------------------------------------------------------- F-score
def test_identical_meshes_give_f_one():
    box = trimesh.creation.box((0.08, 0.05, 0.12))
    for tau in (0.005, 0.01):
        s = surface_fscore(box, box.copy(), tau)
        assert s.f == pytest.approx(1.0, abs=1e-3)
        assert s.precision > 0.999 and s.recall > 0.999


def test_normal_shift_6mm_f5_zero_f10_one():
    """A surface offset by 6 mm along its normal: every point is 6 mm off."""
    a = _plate(0.3)
    b = _plate(0.3, z=0.006)
    f5, f10 = surface_fscores(b, a, (0.005, 0.01))
    assert f5.f < 0.01
    assert f10.f > 0.98
    s = trimesh.creation.icosphere(4, radius=0.05)
    s6 = trimesh.creation.icosphere(4, radius=0.056)
    f5, f10 = surface_fscores(s6, s, (0.005, 0.01))
    assert f5.f < 0.05  # facet chords put a few points < 5 mm apart
    assert f10.f > 0.98


def test_rigid_translation_6mm_of_box():
    """A box translated by 6 mm along x: only the two x faces move off their reference; the
    faces parallel to x slide within themselves. So F@5 is the area fraction of the rest."""
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    moved = box.copy().apply_translation([0.006, 0, 0])
    f5, f10 = surface_fscores(moved, box, (0.005, 0.01))
    assert f10.f > 0.98
    assert 0.55 < f5.f < 0.75  # ~4/6 of the area stays within 5 mm


def test_density_independent_of_tessellation_and_density():
    coarse = trimesh.creation.box((0.1, 0.06, 0.04))
    fine = coarse.subdivide().subdivide().subdivide()
    ref = trimesh.creation.icosphere(3, radius=0.04)
    a = surface_fscore(coarse, ref, 0.01).f
    b = surface_fscore(fine, ref, 0.01).f
    assert abs(a - b) < 0.01
    lo = surface_fscore(fine, ref, 0.01, SamplingConfig(density=5e5)).f
    hi = surface_fscore(fine, ref, 0.01, SamplingConfig(density=2e6)).f
    assert abs(lo - hi) < 0.01


def test_sampling_is_area_weighted_and_seeded():
    m = _plate(0.2)
    cfg = SamplingConfig(density=1e5, min_points=10)
    p = sample_surface(m, cfg, seed=3)
    assert len(p) == 4000
    np.testing.assert_array_equal(p, sample_surface(m, cfg, seed=3))
    assert not np.array_equal(p, sample_surface(m, cfg, seed=4))
    # two unequal triangles of a split plate get points in proportion to area
    tri = trimesh.Trimesh(
        [[0, 0, 0], [0.3, 0, 0], [0, 0.1, 0], [0.3, 0.1, 0]], [[0, 1, 2], [1, 3, 2]], process=False
    )
    q = sample_surface(tri, SamplingConfig(density=1e6), seed=0)
    assert abs(np.mean(q[:, 0] < 0.15) - 0.5) < 0.01
    assert np.all(np.abs(q[:, 2]) < 1e-12)


def test_empty_prediction_scores_zero_and_bad_inputs_raise():
    ref = np.random.default_rng(0).random((100, 3))
    assert point_fscore(np.zeros((0, 3)), ref, 0.005).f == 0.0
    with pytest.raises(InputError):
        point_fscore(ref, ref, 0.0)
    with pytest.raises(InputError):
        SamplingConfig(density=-1)


# ---------------------------------------------------------------- raster + association
K = intrinsics_matrix(300.0, 300.0, 80.0, 60.0)
W, H = 160, 120


def test_raster_depth_and_occlusion():
    near = trimesh.creation.box((0.1, 0.1, 0.1)).apply_translation([0, 0, 0.6])
    far = trimesh.creation.box((0.4, 0.4, 0.1)).apply_translation([0, 0, 1.0])
    r = rasterize([far, near], [1, 0], K, np.eye(4), W, H)
    assert r.label[60, 80] == 0
    assert r.depth[60, 80] == pytest.approx(0.55)
    assert r.label[60, 20] == 1 and r.depth[60, 20] == pytest.approx(0.95)
    # the near box's front face spans 0.1 m at 0.55 m: 54.5 px -> 55 x 55 pixel centres
    assert abs(int(r.mask(0).sum()) - 55 * 55) <= 2 * 55


def test_raster_clips_geometry_behind_camera():
    T = look_at([0, 0, 0.5], [0, 0.5, 0.0])
    floor = _plate(6.0)
    r = rasterize([floor], [0], K, T, W, H)
    assert (r.label == 0).sum() > 0.5 * W * H  # lower part of the image sees the floor


def test_swapped_pair_is_matched_back():
    a = np.zeros((H, W), bool)
    a[10:50, 10:50] = True
    b = np.zeros((H, W), bool)
    b[60:110, 90:150] = True
    label = np.full((H, W), -1)
    label[b] = 0  # prediction 0 covers target 1
    label[a] = 1  # prediction 1 covers target 0
    iou = iou_matrix_from_labels(label, 2, [a, b])
    np.testing.assert_allclose(iou, [[0, 1], [1, 0]])
    m = hungarian_match(iou)
    assert [(x.pred, x.target) for x in m] == [(1, 0), (0, 1)]
    np.testing.assert_allclose(iou, iou_matrix([label == 0, label == 1], [a, b]))


def test_zero_overlap_pairs_rejected():
    iou = np.array([[0.5, 0.0], [0.0, 0.0], [0.0, 0.0]])
    m = hungarian_match(iou)
    assert [(x.pred, x.target) for x in m] == [(0, 0)]  # target 1 stays unmatched
    assert hungarian_match(np.zeros((0, 3))) == []


def test_hungarian_prefers_global_optimum():
    iou = np.array([[0.6, 0.5], [0.55, 0.0]])  # greedy would take (0,0) and leave 1 unmatched
    m = hungarian_match(iou)
    assert {(x.pred, x.target) for x in m} == {(0, 1), (1, 0)}


# ---------------------------------------------------------------- groups
@pytest.mark.parametrize(
    "v,g",
    [
        (1.0, "easy"),
        (0.75, "easy"),
        (0.7499, "mid"),
        (0.40, "mid"),
        (0.3999, "hard"),
        (0.10, "hard"),
        (0.0999, None),
        (1.02, "easy"),
    ],
)
def test_occlusion_groups(v, g):
    assert occlusion_group(v) == g


# ---------------------------------------------------------------- diversity
def _front_depth(meshes, T_wc):
    return rasterize(meshes, list(range(len(meshes))), K, T_wc, W, H).depth


def test_identical_samples_have_zero_disagreement():
    T = look_at([0, -0.6, 0.4], [0, 0, 0.05])
    box = trimesh.creation.box((0.1, 0.1, 0.1)).apply_translation([0, 0, 0.05])
    depth = _front_depth([box], T)
    d = sample_diversity([box, box.copy(), box.copy()], depth, K, T, voxel_size=0.01)
    assert d.d_vis == pytest.approx(0.0)
    assert d.d_hid == pytest.approx(0.0)


def test_hidden_variation_shows_in_d_hid_not_d_vis():
    """Two completions share the observed front but differ behind it."""
    T = look_at([0, -0.8, 0.0001], [0, 0, 0])  # looking along +y
    short = trimesh.creation.box((0.1, 0.06, 0.1)).apply_translation([0, -0.02, 0])
    long = trimesh.creation.box((0.1, 0.16, 0.1)).apply_translation([0, 0.03, 0])
    depth = _front_depth([short], T)
    d = sample_diversity([short, long], depth, K, T, voxel_size=0.01)
    assert d.d_vis < 0.1
    assert d.d_hid > 0.5
    # a sample that is missing entirely disagrees completely where the other one is
    d2 = sample_diversity([short, None], depth, K, T, voxel_size=0.01)
    assert d2.d_vis == pytest.approx(1.0) and d2.d_hid == pytest.approx(1.0)


def test_pairwise_disagreement_values_and_regions():
    a = np.array([1, 1, 0, 0], bool)
    b = np.array([1, 0, 1, 0], bool)
    reg = np.ones(4, bool)
    assert pairwise_disagreement([a, b], reg) == pytest.approx(1 - 1 / 3)
    assert np.isnan(pairwise_disagreement([a, b], np.zeros(4, bool)))
    grid = grid_for_meshes([trimesh.creation.box((0.05, 0.05, 0.05))], 0.01)
    occ = occupancy(trimesh.creation.box((0.05, 0.05, 0.05)), grid)
    assert 4**3 <= occ.sum() <= 7**3
    vis = observed_region(grid, np.zeros((H, W)), K, look_at([0, -1, 0.0001], [0, 0, 0]))
    assert not vis.any()  # invalid depth everywhere: nothing is observed


def test_sampling_counts_follow_density_with_clamps():
    cfg = SamplingConfig()
    assert cfg.count(0.01) == 10_000  # 1e6 points / m^2
    assert cfg.count(1e-6) == cfg.min_points
    assert cfg.count(5.0) == cfg.max_points  # only environment-sized surfaces hit the cap


def test_point_fscore_matches_brute_force():
    rng = np.random.default_rng(1)
    a = rng.random((300, 3)) * 0.1
    b = a[:200] + rng.normal(0, 0.004, (200, 3))
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    for tau in (0.005, 0.01):
        p = np.mean(d.min(1) <= tau)
        r = np.mean(d.min(0) <= tau)
        s = point_fscore(a, b, tau)
        assert s.precision == pytest.approx(p) and s.recall == pytest.approx(r)
        assert s.f == pytest.approx(2 * p * r / (p + r))
