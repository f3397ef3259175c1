"""A camera looking straight down at a small workspace: the fixture of the fine-grid prior tests
(tests/test_coda_support.py, tests/test_coda_solidity.py)."""

from types import SimpleNamespace

import numpy as np

from real2sim.camera import intrinsics_matrix
from real2sim.observation import Workspace


def down_camera(depth_m: float):
    """A camera 1 m above the centre of a 0.32 m workspace looking straight down, measuring
    ``depth_m`` [m] at every pixel of a 128 x 128 image (0: no valid depth)."""
    K = intrinsics_matrix(400.0, 400.0, 64.0, 64.0)
    T_wc = np.eye(4)
    T_wc[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T_wc[:3, 3] = [0.0, 0.0, 1.0]
    depth = np.full((128, 128), depth_m, np.float32)
    ws = Workspace(center=[0.0, 0.0, 0.0], size=[0.32, 0.32, 0.32])
    return SimpleNamespace(depth=depth, K=K, T_wc=T_wc, workspace=ws)
