"""World frame and workspace when the capture does not give them.

Rule (as the CODA paper): with no ``T_wc``, fit the dominant support plane robustly (RANSAC),
put +z along its normal facing the camera and the world origin at the observed point cloud's
centroid, projected onto that plane (so the support lies at z = 0). World +x is the camera's
viewing direction projected onto the plane, so the camera looks along +x and a robot standing
beside the camera faces +x.
"""

from __future__ import annotations

import numpy as np

from real2sim.errors import InputError
from real2sim.geometry.plane import fit_plane_ransac, orient_towards
from real2sim.observation import Workspace

MIN_SUPPORT_FRACTION = 0.08  # the support plane must explain at least this share of the points


def estimate_T_wc(
    points_cam: np.ndarray, seed: int = 0, source: str = "capture", threshold: float = 0.01
) -> np.ndarray:
    """Camera-to-world transform from the dominant plane of a camera-frame point cloud.

    Args:
        points_cam: (N, 3) float, metres, camera frame (valid points only).
        seed: RANSAC seed.
        source: name used in error messages.
        threshold: RANSAC inlier distance [m].

    Returns:
        (4, 4) float64 rigid camera-to-world transform.
    """
    pts = _subsample(points_cam, 30000, seed)
    # the camera looks at the clutter: fit the plane to the central part of the view, so a floor
    # or wall filling the image border does not win over the table the objects stand on
    central = central_view_mask(pts)
    plane = fit_plane_ransac(pts[central], threshold=threshold, iterations=400, seed=seed)
    if plane is None or plane.inliers.mean() < MIN_SUPPORT_FRACTION:
        frac = 0.0 if plane is None else plane.inliers.mean()
        raise InputError(
            f"{source}: no support plane found (best plane explains {frac:.0%} of "
            f"the points, need {MIN_SUPPORT_FRACTION:.0%}). Give T_wc in camera.json "
            "(4x4 camera-to-world, +z up), or capture more of the table/shelf surface."
        )
    plane = orient_towards(plane, np.zeros(3))  # normal faces the camera
    z = plane.normal
    fwd = np.array([0.0, 0.0, 1.0]) - z * z[2]  # camera optical axis projected onto the plane
    if np.linalg.norm(fwd) < 1e-6:  # looking straight down: use image "up" (-y) as forward
        fwd = np.array([0.0, -1.0, 0.0]) - z * (-z[1])
    x = fwd / np.linalg.norm(fwd)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=0)  # rows: world axes in camera coordinates
    centroid = pts.mean(axis=0)
    origin = centroid - (plane.signed_distance(centroid[None])[0]) * z  # on the plane
    # p_world = R (p_cam - origin)
    T_wc = np.eye(4)
    T_wc[:3, :3] = R
    T_wc[:3, 3] = -R @ origin
    return T_wc


def central_view_mask(points_cam: np.ndarray, keep: float = 0.7) -> np.ndarray:
    """(N,) bool: points whose viewing angles are within the central ``keep`` quantile."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ax = np.abs(points_cam[:, 0] / points_cam[:, 2])
        ay = np.abs(points_cam[:, 1] / points_cam[:, 2])
    m = (ax <= np.quantile(ax, keep)) & (ay <= np.quantile(ay, keep))
    return m if m.sum() >= 100 else np.ones(len(points_cam), bool)


def default_workspace(
    points_world: np.ndarray, size: float = 1.0, seed: int = 0, central: np.ndarray | None = None
) -> Workspace:
    """A ``size`` m cube placed over the observed scene.

    The dominant horizontal surface of the central view (the table top or bin floor; ``central``
    selects those points, default all) sits 0.1 m above the cube's bottom face; horizontally the cube is centred on the median of the points lying within
    0.6 m above that surface (the clutter), so far background does not drag it away.

    Args:
        points_world: (N, 3) float, metres, world frame (+z up), valid points.
    """
    if central is not None:
        points_world = points_world[central]
    pts = _subsample(points_world, 30000, seed)
    plane = fit_plane_ransac(
        pts, threshold=0.01, iterations=300, seed=seed, normal_filter=lambda n: n[2] > 0.95
    )
    if plane is not None and plane.inliers.mean() > 0.05:
        z0 = float(np.median(pts[plane.inliers, 2]))
    else:
        z0 = float(np.percentile(pts[:, 2], 2))
    near = pts[(pts[:, 2] > z0 - 0.05) & (pts[:, 2] < z0 + 0.6)]
    if len(near) < 10:
        near = pts
    cxy = np.median(near[:, :2], axis=0)
    center = np.array([cxy[0], cxy[1], z0 - 0.1 + size / 2])
    return Workspace(center, np.full(3, size))


def _subsample(points: np.ndarray, n: int, seed: int) -> np.ndarray:
    pts = np.asarray(points, np.float64)
    if len(pts) <= n:
        return pts
    # deterministic and independent of the caller's RNG state
    idx = np.random.default_rng(seed).choice(len(pts), n, replace=False)
    return pts[np.sort(idx)]
