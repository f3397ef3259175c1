"""Camera sampling: realistic intrinsics and viewpoints looking into the workspace.

Intrinsics: a RealSense-D435-like colour camera (fx ~ 615 px at 640x480, 69 deg horizontal
field of view) with the focal length drawn from [500, 640] px at 640 px width (covers D435,
D415-like and Kinect-like lenses), scaled to the image width; fy = fx within 0.3 %; principal
point within 1 % of the image centre.

Viewpoint: the camera looks at the environment's ``view_target`` (jittered by a few cm) from
distance, elevation and azimuth drawn from the layout's ranges, with a roll about the optical
axis (std 6 deg, clipped to 15 deg). Cameras inside an environment box are redrawn.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from real2sim.camera import intrinsics_matrix, look_at
from real2sim.synth.layouts import Environment


@dataclass(frozen=True)
class ViewSpec:
    """One sampled view.

    Attributes:
        K: (3, 3) intrinsics [px]; T_wc: (4, 4) camera-to-world (OpenCV axes).
        width, height: [px]; distance [m], elevation [rad], azimuth [rad], roll [rad].
    """

    K: np.ndarray
    T_wc: np.ndarray
    width: int
    height: int
    distance: float
    elevation: float
    azimuth: float
    roll: float


def sample_intrinsics(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """(3, 3) K for a ``width`` x ``height`` image (D435-like, randomised)."""
    s = width / 640.0
    fx = rng.uniform(500.0, 640.0) * s
    fy = fx * (1 + rng.normal(0, 0.003))
    cx = width / 2 - 0.5 + rng.normal(0, 0.01 * width)
    cy = height / 2 - 0.5 + rng.normal(0, 0.01 * height)
    return intrinsics_matrix(fx, fy, cx, cy)


def _inside_env(env: Environment, p: np.ndarray, margin: float = 0.03) -> bool:
    for part in env.parts:
        c, h = np.asarray(part.center), np.asarray(part.half) + margin
        if (np.abs(p - c) <= h).all():
            return True
    return False


def sample_view(
    env: Environment,
    rng: np.random.Generator,
    width: int,
    height: int,
    tries: int = 50,
    target: np.ndarray | None = None,
) -> ViewSpec:
    """Draw one camera looking into ``env`` (at ``target`` [m] if given, else its view target)."""
    K = sample_intrinsics(rng, width, height)
    base = np.asarray(env.view_target if target is None else target, np.float64)
    for _ in range(tries):
        target = base + rng.normal(0, [0.04, 0.06, 0.02])
        d = rng.uniform(*env.view_distance)
        el = rng.uniform(*env.view_elevation)
        az = rng.uniform(*env.view_azimuth)
        roll = float(np.clip(rng.normal(0, np.deg2rad(6)), -np.deg2rad(15), np.deg2rad(15)))
        eye = target + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        if not _inside_env(env, eye):
            break
    T = look_at(eye, target, roll=roll)
    return ViewSpec(K, T, width, height, float(d), float(el), float(az), roll)
