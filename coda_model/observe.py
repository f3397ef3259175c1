"""Observation-side arrays shared by training data and inference: the resized image and point
map the encoders see, and the partial geometry seen in the depth map (for x_obs)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from coda_model.configs import CodaConfig
from coda_model.representation import fine_cell_centers, observed_occupancy, projective_tsdf
from real2sim.camera import invert_rigid


@dataclass
class ObservationArrays:
    """One observation prepared for the model.

    Attributes:
        rgb: (S, S, 3) uint8 resized image.
        points: (S, S, 3) float32 per-pixel world XYZ normalised to B (0 where invalid).
        valid: (S, S) bool valid depth (nearest-neighbour resize, no depth mixing).
        omega_obs: (R_c, R_c, R_c) bool coarse cells holding observed points (full resolution).
    """

    rgb: np.ndarray
    points: np.ndarray
    valid: np.ndarray
    omega_obs: np.ndarray


def prepare_observation(obs, cfg: CodaConfig) -> ObservationArrays:
    """``real2sim.observation.Observation`` -> :class:`ObservationArrays`."""
    s = cfg.condition.image_size
    ws = obs.workspace
    valid = obs.depth > 0
    pts = ws.normalize(obs.points_world().reshape(-1, 3)).reshape(obs.height, obs.width, 3)
    pts = np.where(valid[..., None], pts, 0.0).astype(np.float32)
    rgb = cv2.resize(np.ascontiguousarray(obs.rgb), (s, s), interpolation=cv2.INTER_AREA)
    pts_s = cv2.resize(pts, (s, s), interpolation=cv2.INTER_NEAREST)
    val_s = cv2.resize(valid.astype(np.uint8), (s, s), interpolation=cv2.INTER_NEAREST) > 0
    omega_obs = observed_occupancy(pts[valid], cfg.grid.coarse)
    return ObservationArrays(rgb=rgb, points=pts_s, valid=val_s, omega_obs=omega_obs)


def resize_labels(labels: np.ndarray, size: int) -> np.ndarray:
    """(H, W) int label image -> (size, size) by nearest neighbour."""
    return cv2.resize(labels.astype(np.int32), (size, size), interpolation=cv2.INTER_NEAREST)


def partial_geometry(
    obs, coords: np.ndarray, cfg: CodaConfig, omega_obs: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Partial fine geometry of the depth map at given coarse cells (stage-2 x_obs input).

    Args:
        obs: the Observation.
        coords: (N, 3) int coarse cell coordinates.
        omega_obs: the observation's observed coarse occupancy, if already computed.

    Returns:
        tsdf: (N, b, b, b) float32 projective TSDF of the observed depth (see
            :func:`~coda_model.representation.projective_tsdf`);
        observed: (N,) bool, the cell holds observed points (m_obs of stage 2).
    """
    g = cfg.grid
    arr_obs = (
        omega_obs
        if omega_obs is not None
        else observed_occupancy(
            obs.workspace.normalize(obs.points_world()[obs.depth > 0]), g.coarse
        )
    )
    coords = np.asarray(coords, np.int64).reshape(-1, 3)
    observed = arr_obs[coords[:, 0], coords[:, 1], coords[:, 2]]
    centres = obs.workspace.denormalize(fine_cell_centers(coords, g.block, g.fine).reshape(-1, 3))
    voxel = float(obs.workspace.size.max()) / g.fine
    tsdf = projective_tsdf(
        centres, obs.depth, obs.K, invert_rigid(obs.T_wc), voxel, g.truncation
    ).reshape(len(coords), g.block, g.block, g.block)
    return tsdf, observed
