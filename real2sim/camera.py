"""Pinhole camera math. Pure functions on numpy arrays.

Conventions: the camera frame is OpenCV's (x right, y down, z forward), metres. ``T_wc`` is the
(4, 4) camera-to-world rigid transform; the world frame is gravity-aligned with +z up.
Pixel (u, v) has its centre at integer coordinates (u = column, v = row).
"""

from __future__ import annotations

import numpy as np


def intrinsics_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Return K: (3, 3) float64 from focal lengths and principal point [px]."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)


def pixel_grid(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Return (u, v): two (H, W) float64 arrays of pixel column and row coordinates."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    return u, v


def backproject_depth(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Point map of a depth image in the camera frame.

    Args:
        depth: (H, W) float, metres along the optical axis (z), 0 = invalid.
        K: (3, 3) intrinsics.

    Returns:
        (H, W, 3) float64, metres, camera frame. Invalid pixels give (0, 0, 0).
    """
    h, w = depth.shape
    u, v = pixel_grid(h, w)
    z = depth.astype(np.float64)
    x = (u - K[0, 2]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    return np.stack([x, y, z], axis=-1)


def backproject_pixels(u: np.ndarray, v: np.ndarray, z: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N,) pixel coordinates and depths [m] -> (N, 3) float64 points, camera frame."""
    x = (np.asarray(u, np.float64) - K[0, 2]) / K[0, 0] * z
    y = (np.asarray(v, np.float64) - K[1, 2]) / K[1, 1] * z
    return np.stack([x, y, np.asarray(z, np.float64)], axis=-1)


def project_points(points_cam: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project camera-frame points to pixels.

    Args:
        points_cam: (N, 3) float, metres, camera frame.
        K: (3, 3) intrinsics.

    Returns:
        uv: (N, 2) float64 pixel coordinates (column, row); z: (N,) float64 depth [m].
        Points with z <= 0 get uv = nan.
    """
    p = np.asarray(points_cam, dtype=np.float64)
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * p[:, 0] / z + K[0, 2]
        v = K[1, 1] * p[:, 1] / z + K[1, 2]
    uv = np.stack([u, v], axis=-1)
    uv[z <= 0] = np.nan
    return uv, z


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) rigid transform to (N, 3) points; returns (N, 3) float64."""
    p = np.asarray(points, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def invert_rigid(T: np.ndarray) -> np.ndarray:
    """Inverse of a (4, 4) rigid transform, using R^T (exact for rigid T)."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def rigidity_error(T: np.ndarray) -> float:
    """How far a (4, 4) matrix is from a proper rigid transform (0 = exactly rigid).

    Max of |R^T R - I|, |det R - 1| and |last row - (0, 0, 0, 1)|.
    """
    T = np.asarray(T, dtype=np.float64)
    R = T[:3, :3]
    e1 = np.abs(R.T @ R - np.eye(3)).max()
    e2 = abs(np.linalg.det(R) - 1.0)
    e3 = np.abs(T[3] - np.array([0, 0, 0, 1.0])).max()
    return float(max(e1, e2, e3))


def look_at(
    eye: np.ndarray,
    target: np.ndarray,
    up: np.ndarray | tuple = (0.0, 0.0, 1.0),
    roll: float = 0.0,
) -> np.ndarray:
    """Camera-to-world (4, 4) for an OpenCV camera at ``eye`` [m] looking at ``target`` [m].

    ``roll`` [rad] rotates the camera about its optical axis.
    """
    eye = np.asarray(eye, np.float64)
    z = np.asarray(target, np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight along up
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1)
    c, s = np.cos(roll), np.sin(roll)
    R = R @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = eye
    return T
