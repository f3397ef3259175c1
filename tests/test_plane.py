import numpy as np

from real2sim.geometry.plane import fit_plane_ransac, orient_towards


def _noisy_plane(n=3000, noise=0.003, seed=0):
    rng = np.random.default_rng(seed)
    normal = np.array([0.2, -0.1, 1.0])
    normal /= np.linalg.norm(normal)
    a = np.cross(normal, [1, 0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    st = rng.uniform(-0.5, 0.5, (n, 2))
    pts = st[:, :1] * a + st[:, 1:] * b + 0.3 * normal + rng.normal(0, noise, (n, 1)) * normal
    outliers = rng.uniform(-0.5, 0.5, (n // 4, 3))
    return np.concatenate([pts, outliers]), normal, 0.3


def test_plane_fit_recovers_noisy_plane_with_outliers():
    pts, normal, d = _noisy_plane()
    pl = orient_towards(fit_plane_ransac(pts, threshold=0.01, seed=1), normal * 10)
    assert np.degrees(np.arccos(np.clip(pl.normal @ normal, -1, 1))) < 1.0
    assert abs(pl.offset - d) < 0.003
    assert pl.inliers[:3000].mean() > 0.95


def test_plane_fit_order_invariant_and_rigid_equivariant():
    pts, _, _ = _noisy_plane(seed=3)
    a = fit_plane_ransac(pts, 0.01, seed=5)
    perm = np.random.default_rng(9).permutation(len(pts))
    b = fit_plane_ransac(pts[perm], 0.01, seed=5)
    np.testing.assert_allclose(abs(a.normal @ b.normal), 1.0, atol=1e-9)
    np.testing.assert_array_equal(a.inliers[perm], b.inliers)
    # rigid motion: the fitted plane moves with the points
    th = 0.7
    R = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1.0]])
    t = np.array([0.3, -1.0, 2.0])
    c = fit_plane_ransac(pts @ R.T + t, 0.01, seed=5)
    assert abs(abs(c.normal @ (R @ a.normal)) - 1) < 1e-4
    assert c.inliers.sum() == a.inliers.sum()


def test_plane_fit_none_for_too_few_points():
    assert fit_plane_ransac(np.zeros((2, 3))) is None


def _grid(a, b, step=0.004):
    return np.arange(a, b, step)


def _edge_scene(panel_top: float):
    """A floor board at z = 0, a back wall at x = 0.3 and a front panel x = 0 from z = panel_top
    - 0.027 (a board's front face) or from 0 (a cabinet front) up to panel_top, camera at -x."""
    y = _grid(-0.3, 0.3)
    floor = np.array([[x, v, 0.0] for x in _grid(0.0, 0.3, 0.01) for v in y])
    wall = np.array([[0.3, v, z] for v in y[::2] for z in _grid(0.0, 0.6, 0.008)])
    lo = panel_top - 0.027 if panel_top < 0.5 else 0.0
    front = np.array([[0.0, v, z] for v in y for z in _grid(lo, panel_top, 0.004)])
    return np.concatenate([floor, wall, front]), np.array([-1.0, 0.0, panel_top + 0.01])


def test_board_seen_edge_on_is_inferred_from_its_front_edge():
    from real2sim.backends.geometric.config import EnvironmentConfig
    from real2sim.backends.geometric.planes import detect_planes

    pts, cam = _edge_scene(0.33)
    planes = detect_planes(pts, cam, EnvironmentConfig(min_plane_points=300))
    edge = [p for p in planes if p.edge_only]
    assert len(edge) == 1 and edge[0].kind == "support"
    assert abs(edge[0].height - 0.33) < 0.01
    c = edge[0].corners
    assert c[:, 0].min() > -0.02 and c[:, 0].max() > 0.25  # from the edge back to the wall
    assert np.ptp(c[:, 1]) > 0.55


def test_horizontal_cut_through_a_vertical_panel_is_no_board():
    from real2sim.backends.geometric.config import EnvironmentConfig
    from real2sim.backends.geometric.planes import detect_planes

    pts, cam = _edge_scene(0.6)  # a 0.6 m tall front panel: every height band is a line
    planes = detect_planes(pts, cam, EnvironmentConfig(min_plane_points=300))
    assert not [p for p in planes if p.edge_only and 0.05 < p.height < 0.55]
