"""The input of every backend: one RGB-D view with calibration and a workspace.

``Observation`` is what the loaders in ``real2sim.io`` return and what every backend consumes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from real2sim.camera import backproject_depth, transform_points


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned reconstruction region B in the world frame.

    Attributes:
        center: (3,) float64, metres, world frame.
        size: (3,) float64, metres (edge lengths along x, y, z).
    """

    center: np.ndarray
    size: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "center", np.asarray(self.center, np.float64).reshape(3))
        object.__setattr__(self, "size", np.asarray(self.size, np.float64).reshape(3))

    @property
    def lower(self) -> np.ndarray:
        return self.center - self.size / 2

    @property
    def upper(self) -> np.ndarray:
        return self.center + self.size / 2

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N,) bool, inside B (closed box)."""
        p = np.asarray(points)
        return np.all((p >= self.lower) & (p <= self.upper), axis=-1)

    def normalize(self, points: np.ndarray) -> np.ndarray:
        """World points [m] -> coordinates normalised to [-0.5, 0.5]^3 (divided by the max edge)."""
        return (np.asarray(points, np.float64) - self.center) / float(self.size.max())

    def denormalize(self, points: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`normalize`."""
        return np.asarray(points, np.float64) * float(self.size.max()) + self.center

    def to_dict(self) -> dict:
        return {"center": self.center.tolist(), "size": self.size.tolist()}


@dataclass(frozen=True)
class Observation:
    """One RGB-D view, calibrated, in the world frame.

    Attributes:
        rgb: (H, W, 3) uint8 colour image.
        depth: (H, W) float32, metres along the optical axis, 0 = invalid.
        K: (3, 3) float64 intrinsics [px].
        T_wc: (4, 4) float64 camera-to-world rigid transform (world +z up, metres).
        T_wc_source: "given" (from the capture) or "estimated" (support-plane fit).
        workspace: the region B to reconstruct.
        source: human-readable description of where it was loaded from.
        depth_scale: metres per depth-file unit, where the depth came from an integer image.
    """

    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    T_wc: np.ndarray
    T_wc_source: str
    workspace: Workspace
    source: str = ""
    depth_scale: float | None = None
    extras: dict = field(default_factory=dict)

    @property
    def height(self) -> int:
        return int(self.depth.shape[0])

    @property
    def width(self) -> int:
        return int(self.depth.shape[1])

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool, pixels with a valid depth."""
        return self.depth > 0

    def points_camera(self) -> np.ndarray:
        """(H, W, 3) float64 point map, metres, camera frame (invalid pixels = 0)."""
        return backproject_depth(self.depth, self.K)

    def points_world(self) -> np.ndarray:
        """(H, W, 3) float64 point map, metres, world frame (invalid pixels hold garbage: mask
        with :attr:`valid`)."""
        pc = self.points_camera().reshape(-1, 3)
        return transform_points(self.T_wc, pc).reshape(self.height, self.width, 3)
