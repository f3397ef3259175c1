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


def test_a_small_band_of_a_back_wall_joins_its_patch():
    """A back panel seen as a large band (0.6 x 0.5 m) and, above a board, a small piece between
    the objects (0.2 x 0.12 m, 8 % of the band's raster cells): the piece is the same wall, and
    the patch the environment explains reaches up to it (a piece left out became, with the side
    panel it touches, one free body in the shipped shelf example)."""
    from real2sim.backends.geometric.config import EnvironmentConfig
    from real2sim.backends.geometric.planes import detect_planes

    band = [[0.3, v, z] for v in _grid(-0.3, 0.3) for z in _grid(0.0, 0.5)]
    piece = [[0.3, v, z] for v in _grid(-0.3, -0.1) for z in _grid(0.56, 0.68)]
    pts, cam = np.array(band + piece), np.array([-1.0, 0.0, 0.3])

    def wall_top(share):
        cfg = EnvironmentConfig(min_plane_points=300, piece_share_wall=share)
        (wall,) = [p for p in detect_planes(pts, cam, cfg) if p.kind == "wall"]
        return wall.corners[:, 2].max()

    assert wall_top(EnvironmentConfig().piece_share_wall) > 0.66
    assert wall_top(0.1) < 0.51  # the tenth that surfaces keep leaves it out


def test_a_wall_rectangle_stands_upright():
    """A long, low band of points on a wall, 3 cm tall and sloping 2.4 cm over its 0.4 m (a
    cabinet's front seen with the foot of a side panel, sensor noise) gets a rectangle with
    level top and bottom sides, its bounds along the vertical and the horizontal; the
    smallest-area rectangle of the same points tilts with the slope (its slab's top rose
    centimetres above the board in front of it at one end)."""
    import cv2

    from real2sim.backends.geometric.planes import upright_rect

    rng = np.random.default_rng(0)
    u = rng.uniform(0.0, 0.4, 4000)  # horizontal, in-plane
    v = rng.uniform(0.0, 0.03, 4000) + 0.06 * u  # vertical
    up = np.array([np.cos(0.3), np.sin(0.3)])  # the plane's coordinates are rotated by 0.3 rad
    side = np.array([-up[1], up[0]])
    p2 = v[:, None] * up + u[:, None] * side
    corners = cv2.boxPoints(upright_rect(p2, up)).astype(np.float64)
    np.testing.assert_allclose(sorted(corners @ up), [v.min()] * 2 + [v.max()] * 2, atol=1e-5)
    np.testing.assert_allclose(sorted(corners @ side), [u.min()] * 2 + [u.max()] * 2, atol=1e-5)
    tilted = cv2.boxPoints(cv2.minAreaRect(p2.astype(np.float32))) @ up
    assert np.ptp(np.sort(tilted)[:2]) > 0.01  # its bottom side is not level


def _bin_scene(floor_z: float, walls: bool = True):
    """A table at z = 0 (1.0 x 0.8 m), on it a bin's floor at ``floor_z`` (0.30 x 0.40 m) seen
    only between six 8 cm objects standing on it, and three of the bin's walls, 15 cm tall
    (the near one is not seen from the camera, above and in front)."""
    s = 0.005
    table = np.array(
        [
            [x, y, 0.0]
            for x in _grid(-0.5, 0.5, s)
            for y in _grid(-0.4, 0.4, s)
            if not (abs(x) < 0.16 and abs(y) < 0.21)
        ]
    )

    def covered(x, y):  # under one of the objects
        return any(
            abs(x - cx) < 0.04 and abs(y - cy) < 0.04
            for cx in (-0.08, 0.08)
            for cy in (-0.12, 0.0, 0.12)
        )

    floor = np.array(
        [
            [x, y, floor_z]
            for x in _grid(-0.15, 0.15, s)
            for y in _grid(-0.2, 0.2, s)
            if not covered(x, y)
        ]
    )
    parts = [table, floor]
    if walls:
        z = _grid(floor_z + 0.03, 0.15, s)  # their feet hidden by the objects
        parts += [
            np.array([[x, y, h] for y in _grid(-0.2, 0.2, s) for h in z]) for x in (-0.155, 0.155)
        ]
        parts += [np.array([[x, y, h] for x in _grid(-0.15, 0.15, s) for h in z]) for y in (0.205,)]
    return np.concatenate(parts), np.array([-0.6, 0.0, 0.7])


def test_a_bin_floor_raised_above_the_table_is_a_support_of_its_own():
    """A floor 1.6 cm above the table (a bin's, seen between the objects on it) is no peak of
    the height histogram beside the table and lies within the planes' minimum separation;
    found once the walls are, it is a support at its own height, over the bin."""
    from real2sim.backends.geometric.config import EnvironmentConfig
    from real2sim.backends.geometric.planes import detect_planes

    cfg = EnvironmentConfig(min_plane_points=300)
    pts, cam = _bin_scene(0.016)
    low = lambda planes: sorted(p.height for p in planes if p.kind == "support" and p.height < 0.05)
    sup = low(detect_planes(pts, cam, cfg))
    assert len(sup) == 2 and abs(sup[0]) < 0.003 and abs(sup[1] - 0.016) < 0.003
    floor = next(p for p in detect_planes(pts, cam, cfg) if abs(p.height - 0.016) < 0.003)
    assert np.ptp(floor.corners[:, 0]) > 0.25 and np.ptp(floor.corners[:, 1]) > 0.35
    # without the rule (or without walls: no bin) the floor stays part of the table's band
    off = EnvironmentConfig(min_plane_points=300, raised_floor_max=0.0)
    assert low(detect_planes(pts, cam, off)) == sup[:1]
    pts, cam = _bin_scene(0.016, walls=False)
    assert len(low(detect_planes(pts, cam, cfg))) == 1
    # points spread over the band, as the bottom centimetre of objects' walls is, are no floor
    pts, cam = _bin_scene(0.016)
    at = np.abs(pts[:, 2] - 0.016) < 1e-9
    pts[at, 2] = np.random.default_rng(0).uniform(0.006, 0.026, at.sum())
    assert len(low(detect_planes(pts, cam, cfg))) == 1


def test_a_bin_floor_over_a_table_seen_only_by_its_front_edge():
    """A bin hides the table but for its front face, so the table is a support inferred from
    its edge (``edge_only``: vertical points, no surface to fit a height field to); the bin's
    floor above it is still a support of its own, at its height above the table's."""
    from real2sim.backends.geometric.config import EnvironmentConfig
    from real2sim.backends.geometric.planes import EnvPlane, Plane, _raised_floors

    pts, _ = _bin_scene(0.016)
    pts = pts[np.abs(pts[:, 2]) > 1e-9]  # the table's top is hidden
    face = np.array(
        [[-0.5, y, z] for y in _grid(-0.4, 0.4, 0.005) for z in _grid(-0.027, 0, 0.004)]
    )
    face[:, 0] += np.random.default_rng(1).normal(0, 0.002, len(face))  # sensor noise
    pts = np.concatenate([face, pts])
    corners = np.array([[-0.5, -0.4, 0], [0.5, -0.4, 0], [0.5, 0.4, 0], [-0.5, 0.4, 0.0]])
    table = EnvPlane(
        Plane(np.array([0, 0, 1.0]), 0.0, None),
        "support",
        corners,
        np.arange(len(face)),
        edge_only=True,
    )
    out = [table]
    _raised_floors(pts, np.arange(len(face), len(pts)), out, EnvironmentConfig(), 300, None)
    assert len(out) == 2 and out[1].kind == "support" and abs(out[1].height - 0.016) < 0.003
