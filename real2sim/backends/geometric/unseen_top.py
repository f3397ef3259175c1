"""Structure above the image: walls the image's top border cuts go on above what was seen.

A shelf seen from in front by a camera that does not see its top has side walls (and a back
panel) whose seen patches end at the image's top rows: the camera saw them cut by the border,
not ending. Above lies the rest of the shelf, its top board among it, where the reconstruction
would otherwise put free space: a planner sending the arm over the seen top of the walls
drove it through the true top board (on the hidden-family planning benchmark 3 of the 26
ground-truth collisions, hidden_013, hidden_016, hidden_023, were the hand in the shelf's top
board, 4-7 cm above the walls' seen tops, and 2 more the arm in a side wall's unseen upper
part).

The rule: when the camera is upright (its image's up direction within ``UnseenTopConfig.min_up``
of world up, so the top border looks up, not away) and walls' seen pixels reach the image's top
``border`` share of rows, one box continues them upward by ``height``: over the footprint of
those walls' slabs (their union's bounding rectangle in xy: the shelf's top between its side
walls), from the highest of their seen tops, or above every object standing in that footprint
if one reaches higher, clipped to B. A box, not a board: how far the unseen part goes and where
the top board is, nothing in the view says; the box keeps the planner out of the space the
camera could not see, and its bottom is where the seen walls end, so it touches nothing seen.
"""

from __future__ import annotations

import cv2
import numpy as np
import trimesh

from real2sim.backends.geometric.config import GeometricConfig
from real2sim.backends.geometric.environment import EnvironmentModel
from real2sim.backends.geometric.slabs import clip_to_workspace, slab_mesh
from real2sim.observation import Observation
from real2sim.reconstruction import EnvironmentPart, ReconstructedObject

__all__ = ["cut_walls", "unseen_top"]


def cut_walls(obs: Observation, env: EnvironmentModel, border: float) -> list[int]:
    """Indices into ``env.planes`` of the walls whose seen pixels reach the image's top
    ``border`` share of rows (at least one row)."""
    rows = max(1, round(border * obs.depth.shape[0]))
    ys, _ = np.nonzero(env.usable)
    return [
        i
        for i, p in enumerate(env.planes)
        if p.kind == "wall" and len(p.point_idx) and int(ys[p.point_idx].min()) < rows
    ]


def unseen_top(
    obs: Observation,
    env: EnvironmentModel,
    objects: list[ReconstructedObject],
    cfg: GeometricConfig,
    name: str,
) -> EnvironmentPart | None:
    """The box above the walls the image's top border cuts (module docstring), named
    ``name``, or None (the camera not upright, no wall cut, or nothing of it inside B).

    Args:
        objects: the scene's objects (world frame meshes): the box starts above every one
            standing in its footprint.
    """
    uc = cfg.unseen_top
    if uc.height <= 0:
        return None
    up = obs.T_wc[:3, :3] @ np.array([0.0, -1.0, 0.0])  # the image's up, world frame
    if up[2] < uc.min_up:
        return None
    idx = cut_walls(obs, env, uc.border)
    if not idx:
        return None
    # unclipped (workspace None), slab_mesh always gives the wall's box
    verts = np.vstack([slab_mesh(env.planes[i], None, cfg.environment).vertices for i in idx])
    rect = cv2.minAreaRect(verts[:, :2].astype(np.float32))
    corners = cv2.boxPoints(rect).astype(np.float64)  # (4, 2) the footprint, world xy
    bottom = max(float(env.planes[i].corners[:, 2].max()) for i in idx)
    for o in objects:
        v = np.asarray(o.mesh.vertices)
        if len(v) and _inside(v[:, :2].mean(axis=0), corners):
            bottom = max(bottom, float(v[:, 2].max()) + uc.clearance)
    top = bottom + uc.height
    prism = np.vstack([np.c_[corners, np.full(4, bottom)], np.c_[corners, np.full(4, top)]])
    box = trimesh.convex.convex_hull(prism)
    box = clip_to_workspace(box, obs.workspace)
    if box is None or not len(box.faces):
        return None
    rgba = np.array([0.6, 0.6, 0.6, 0.35])  # drawn see-through: inferred, not seen
    return EnvironmentPart(name=name, mesh=box, kind="wall", rgba=rgba)


def _inside(p: np.ndarray, corners: np.ndarray) -> bool:
    """(2,) point inside the (4, 2) rectangle ``corners`` (cv2.boxPoints order)."""
    return cv2.pointPolygonTest(corners.astype(np.float32), (float(p[0]), float(p[1])), False) >= 0
