"""Sanity checks of a loaded capture. Each raises InputError naming the source and the fix."""

from __future__ import annotations

import numpy as np

from real2sim.camera import rigidity_error
from real2sim.errors import InputError

MIN_DEPTH_M = 0.05  # closer than any RGB-D camera measures
MAX_DEPTH_M = 20.0  # farther than any tabletop capture


def check_intrinsics(K: np.ndarray, width: int, height: int, source: str) -> None:
    """Reject non-positive or absurd intrinsics for a (width x height) image."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if not np.all(np.isfinite([fx, fy, cx, cy])):
        raise InputError(
            f"{source}: intrinsics contain NaN/inf (fx={fx}, fy={fy}, cx={cx}, cy={cy})."
        )
    if fx <= 0 or fy <= 0:
        raise InputError(f"{source}: focal lengths must be positive pixels, got fx={fx}, fy={fy}.")
    # field of view between ~0.5 and ~170 degrees horizontally
    if not (0.04 * width <= fx <= 100 * width and 0.04 * height <= fy <= 100 * height):
        raise InputError(
            f"{source}: focal lengths fx={fx}, fy={fy} are implausible for a "
            f"{width}x{height} image (expected roughly {0.4 * width:.0f}-{3 * width:.0f} px). "
            "Check that they are in pixels, not millimetres or normalised units."
        )
    if not (0 <= cx <= width and 0 <= cy <= height):
        raise InputError(
            f"{source}: principal point (cx={cx}, cy={cy}) lies outside the "
            f"{width}x{height} image. Check the intrinsics and the image size."
        )
    if abs(fx / fy - 1.0) > 0.5:
        raise InputError(
            f"{source}: fx={fx} and fy={fy} differ by more than 50%; pixels that "
            "non-square are implausible. Check the intrinsics."
        )


def check_sizes(rgb: np.ndarray, depth: np.ndarray, color_path, depth_path) -> None:
    if rgb.shape[:2] != depth.shape[:2]:
        raise InputError(
            f"Colour {color_path} is {rgb.shape[1]}x{rgb.shape[0]} but depth "
            f"{depth_path} is {depth.shape[1]}x{depth.shape[0]}. Register (align) "
            "depth to the colour camera so both have the same size."
        )


def check_depth_values(depth: np.ndarray, depth_path, scale: float | None) -> None:
    """Reject all-invalid depth and depth in the wrong unit."""
    valid = depth > 0
    if not valid.any():
        raise InputError(
            f"Depth {depth_path} has no valid pixel (all 0 or NaN). Check the "
            "capture or that depth was registered to colour."
        )
    med = float(np.median(depth[valid]))
    unit_hint = f"with depth_scale {scale} m per unit" if scale is not None else "read as metres"
    if med > MAX_DEPTH_M:
        fix = (
            "set depth_scale (metres per unit) correctly in camera.json or --depth-scale, "
            "e.g. 0.001 for millimetres"
            if scale is not None
            else "the values look like millimetres: divide by 1000 to store metres"
        )
        raise InputError(
            f"Depth {depth_path} {unit_hint} has median {med:.3g} m, implausible "
            f"for a tabletop capture (> {MAX_DEPTH_M} m): {fix}."
        )
    if med < MIN_DEPTH_M:
        fix = (
            "depth_scale is probably too small (e.g. 0.001 for millimetres, 0.0001 for 0.1 mm)"
            if scale is not None
            else "the values look like kilometres or were scaled twice"
        )
        raise InputError(
            f"Depth {depth_path} {unit_hint} has median {med:.3g} m, closer than any "
            f"depth camera measures (< {MIN_DEPTH_M} m): {fix}."
        )


def check_rigid(T: np.ndarray, source: str, tol: float = 1e-3) -> np.ndarray:
    """Return T as (4, 4) float64 if it is a rigid transform within ``tol``, else raise."""
    try:
        T = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{source}: T_wc must be a 4x4 array of numbers.") from None
    if T.shape != (4, 4):
        raise InputError(f"{source}: T_wc must be 4x4 (camera-to-world), got shape {T.shape}.")
    if not np.isfinite(T).all():
        raise InputError(f"{source}: T_wc contains NaN/inf.")
    err = rigidity_error(T)
    if err > tol:
        raise InputError(
            f"{source}: T_wc is not a rigid transform (orthonormality/determinant "
            f"error {err:.3g} > {tol}). Give a rotation with det +1 and translation "
            "in metres, last row (0, 0, 0, 1); or omit T_wc to estimate it."
        )
    return T
