"""The seen-surface pass (real2sim.observed) and the completion's fast Voronoi rule."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from real2sim.camera import intrinsics_matrix, look_at
from real2sim.errors import InputError
from real2sim.observed import (
    ObservedSurfaceConfig,
    denoised_depth,
    keep_observed_surface,
    snap_to_depth,
)
from real2sim.reconstruction import ReconstructedObject, Reconstruction

W, H = 160, 120
K = intrinsics_matrix(150.0, 150.0, 80.0, 60.0)


def _top_camera(height: float = 0.6) -> np.ndarray:
    """Camera straight above the origin, looking down (-z), world frame."""
    return look_at(np.array([0.0, 0.0, height]), np.zeros(3), up=np.array([0.0, 1.0, 0.0]))


def _plane_depth(T_wc: np.ndarray, z_top: float) -> np.ndarray:
    """(H, W) depth of a horizontal plane at height z_top seen by the top camera [m]."""
    return np.full((H, W), T_wc[2, 3] - z_top, np.float32)


def _blob_box(top: float) -> trimesh.Trimesh:
    """A 10 cm box whose top face sits at ``top`` [m], finely subdivided (many vertices)."""
    box = trimesh.creation.box(extents=(0.1, 0.1, top))
    box.apply_translation([0, 0, top / 2])
    v, f = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, 0.01)
    return trimesh.Trimesh(v, f)


def test_config_rejects_bad_values():
    with pytest.raises(InputError, match="tolerance"):
        ObservedSurfaceConfig(tolerance=0)
    with pytest.raises(InputError, match="median_px"):
        ObservedSurfaceConfig(median_px=7)
    with pytest.raises(InputError, match="erode_px"):
        ObservedSurfaceConfig(erode_px=-1)


def test_snap_moves_the_seen_top_onto_the_depth_and_keeps_the_rest():
    T = _top_camera()
    mesh = _blob_box(top=0.106)  # completion 6 mm above the measured top (0.100 m)
    depth = _plane_depth(T, 0.100)
    mask = np.ones((H, W), bool)
    out, n = snap_to_depth(mesh, depth, mask, K, T, tolerance=0.012)
    v0, v1 = np.asarray(mesh.vertices), np.asarray(out.vertices)
    top = np.isclose(v0[:, 2], 0.106)
    assert n == top.sum() > 50
    assert np.allclose(v1[top, 2], 0.100, atol=1e-6)
    # moved along camera rays: the image position of every vertex is unchanged
    cam = T[:3, 3]
    r0 = (v0[top] - cam) / np.linalg.norm(v0[top] - cam, axis=1, keepdims=True)
    r1 = (v1[top] - cam) / np.linalg.norm(v1[top] - cam, axis=1, keepdims=True)
    assert np.allclose(r0, r1, atol=1e-9)
    assert np.array_equal(v0[~top], v1[~top])  # sides and bottom: not seen, not moved
    assert out.is_watertight and out.volume > 0


def test_snap_leaves_hidden_geometry_and_other_pixels_alone():
    T = _top_camera()
    mesh = _blob_box(top=0.13)  # 3 cm above the depth: beyond the tolerance, not the seen surface
    depth = _plane_depth(T, 0.100)
    out, n = snap_to_depth(mesh, depth, np.ones((H, W), bool), K, T, tolerance=0.012)
    assert n == 0 and np.array_equal(out.vertices, mesh.vertices)
    mesh = _blob_box(top=0.106)
    out, n = snap_to_depth(mesh, depth, np.zeros((H, W), bool), K, T, tolerance=0.012)
    assert n == 0  # the object explains no pixel


def test_denoised_depth_removes_a_spike_and_keeps_holes():
    d = np.full((20, 20), 0.5, np.float32)
    d[10, 10] = 0.6
    d[3, 3] = 0
    out = denoised_depth(d, 5)
    assert out[10, 10] == pytest.approx(0.5)
    assert out[3, 3] == 0
    assert np.array_equal(denoised_depth(d, 0), d)


def test_keep_observed_surface_on_a_reconstruction():
    from types import SimpleNamespace

    T = _top_camera()
    depth = _plane_depth(T, 0.100)
    mask = np.zeros((H, W), bool)
    mask[30:90, 40:120] = True
    obs = SimpleNamespace(depth=depth, K=K, T_wc=T)  # what the pass reads of an Observation
    o = ReconstructedObject("object_00", _blob_box(0.106), pixel_mask=mask)
    bare = ReconstructedObject("object_01", _blob_box(0.106))  # no mask: kept as it is
    rec = Reconstruction([], [o, bare], "test", 0)
    (new,) = keep_observed_surface([rec], obs)
    assert new.info["observed_vertices"]["object_00"] > 0
    assert new.objects[1].mesh is bare.mesh
    assert rec.objects[0].mesh is o.mesh  # the input is not modified
    top = np.isclose(o.mesh.vertices[:, 2], 0.106)
    assert np.allclose(new.objects[0].mesh.vertices[top, 2], 0.100, atol=1e-6)
    (same,) = keep_observed_surface([rec], obs, ObservedSurfaceConfig(enabled=False))
    assert same is rec


def test_voronoi_rule_matches_brute_force():
    """The bracketed rule (4) decides exactly as comparing every distance."""
    from real2sim.backends.geometric.completion import _voronoi_losers, thin_points

    rng = np.random.default_rng(3)
    pts = [rng.uniform([0, 0, 0], [0.08, 0.1, 0.05], (400, 3))]
    pts.append(rng.uniform([0.06, 0, 0], [0.14, 0.1, 0.05], (300, 3)))
    pts.append(rng.uniform([0.0, 0.09, 0], [0.1, 0.16, 0.05], (200, 3)))
    trees = [cKDTree(p) for p in pts]
    origin, vox, gap = np.array([-0.01, -0.01, 0.0025]), 0.005, 0.006
    occ = rng.random((22, 24, 10)) < 0.7
    for i in range(3):
        got = _voronoi_losers(occ, origin, vox, pts[i], trees, i, gap)
        c = origin + vox * np.argwhere(occ)
        d_own = trees[i].query(c)[0]
        d_other = np.min([trees[j].query(c)[0] for j in range(3) if j != i], axis=0)
        want = np.zeros_like(occ)
        want[tuple(np.argwhere(occ)[d_own + gap > d_other].T)] = True
        assert np.array_equal(got, want)
        assert not (got & ~occ).any()
    thin = thin_points(pts[0], 0.01)
    assert len(thin) < len(pts[0])
    cell = np.floor((thin - pts[0].min(0)) / 0.01)
    assert len(np.unique(cell, axis=0)) == len(thin)  # one point per cell


def test_smoothing_the_displacements_removes_sensor_noise():
    T = _top_camera()
    rng = np.random.default_rng(0)
    depth = _plane_depth(T, 0.100) + rng.normal(0, 0.002, (H, W)).astype(np.float32)
    mesh = _blob_box(top=0.104)
    top = np.isclose(mesh.vertices[:, 2], 0.104)
    mask = np.ones((H, W), bool)
    raw, _ = snap_to_depth(mesh, depth, mask, K, T, 0.012, smooth=0)
    smooth, _ = snap_to_depth(mesh, depth, mask, K, T, 0.012, smooth=3)
    err_raw = np.abs(raw.vertices[top, 2] - 0.100)
    err_smooth = np.abs(smooth.vertices[top, 2] - 0.100)
    assert err_smooth.std() < 0.6 * err_raw.std()
    assert abs(np.median(smooth.vertices[top, 2]) - 0.100) < 5e-4  # no bias
