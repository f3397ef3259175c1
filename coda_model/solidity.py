"""Objects are solid behind what the camera saw: the hidden-interior prior on a decomposed sample.

Omega (stage 1) marks the coarse cells that hold the surface, and the fine field takes one sign
per connected region of the cells between them (``decode.assemble_field``). A sampled Omega
that leaves one coarse cell open in an object's hidden back lets the object's interior region
run into the free space outside, and the whole interior takes the sign of free space; coarse
cells that stage 1 activates inside an object decode as outside too (the shape flow was only
trained on surface cells). Measured on a fixed-set table view (scene 0, view 0), 30 % of a
seen cylinder's interior cells were outside for the first reason and 23 % for the second: the
object came out a shell with the volume of half the true solid and 1.4 times its surface, and
the inner walls are surface the ground truth does not have (complete precision).

This prior fills what lies between an object's seen surface and its own completed back:

    Along the camera ray of every valid pixel, from the measured depth on, the ray's object j
    is the first object label within ``lead`` behind the surface. Every empty cell of the ray
    between there and the last cell of j before the ray meets anything else (another object,
    the environment) or leaves ``reach`` becomes j's, unless the camera saw it empty. Then
    every cavity enclosed by j's cells is filled.

A gap the camera saw into (a cup's inside, the space under a handle) stays open, and a hidden
gap between two objects stays open because it lies between cells of different labels. What a
concave hidden side hides (the far side of a ring, seen across its hole) is filled: the camera
cannot tell it from a solid, and the shape flow's back surface is kept.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from coda_model.support import FILL_VALUE, seen_empty
from real2sim.camera import backproject_pixels, invert_rigid, transform_points


def _ray_cells(obs, v: np.ndarray, u: np.ndarray, r: int, step: float, n_steps: int):
    """Fine-cell indices along the camera rays of pixels (v, u) (P,), from the measured depth on.

    Returns ``(ijk, ok)``: (P, S, 3) int64 cell indices (clipped to the grid) and (P, S) bool
    (inside the grid), S = ``n_steps``, ``step`` [m] apart in depth along the ray.
    """
    z0 = obs.depth[v, u].astype(np.float64)
    rays = backproject_pixels(u, v, np.ones_like(z0), obs.K)  # (P, 3) camera frame, z = 1
    # grid coordinates are affine in the depth t along the ray: g(t) = g0 + t * dg
    scale = r / float(obs.workspace.size.max())
    dg = (rays @ obs.T_wc[:3, :3].T) * scale
    g0 = (obs.T_wc[:3, 3] - obs.workspace.center) * scale + r / 2
    start = (g0 + z0[:, None] * dg).astype(np.float32)
    t = (step * np.arange(n_steps)).astype(np.float32)
    g = start[:, None, :] + t[None, :, None] * dg.astype(np.float32)[:, None, :]
    ijk = np.floor(g).astype(np.int64)
    ok = ((ijk >= 0) & (ijk < r)).all(axis=-1)
    return np.clip(ijk, 0, r - 1), ok


def fill_behind_surface(
    field: np.ndarray,
    labels: np.ndarray,
    obs,
    truncation: float,
    reach: float = 0.3,
    lead: float = 0.01,
    seen_free: float = 0.0,
    chunk: int = 4000,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Fill every object's hidden interior between its seen surface and its back (module
    docstring).

    Args:
        field: (R, R, R) float32 fused TSDF (< 0 inside), truncation units.
        labels: (R, R, R) int16 identity of ``field``'s cells, -1 outside, 0 environment,
            j >= 1 object j (:func:`coda_model.fusion.lifted_identity`).
        obs: the real2sim Observation (depth [m], K, T_wc, workspace: the grid spans
            ``workspace.size.max()`` on every axis).
        truncation: the grid's TSDF truncation [fine voxels].
        reach: farthest depth behind the measured surface that is filled [m].
        lead: how far behind the surface the ray's object must start [m].
        seen_free: a cell whose projective TSDF exceeds this [truncation units] was seen empty
            and is never filled (0: its centre lies in front of the surface its pixel measured).
        chunk: rays marched at once (memory: about 100 bytes per ray and step).

    Returns:
        ``(field, labels, n_filled)``: new arrays (the inputs are unchanged) and the number of
        cells filled.
    """
    r = labels.shape[0]
    voxel = float(obs.workspace.size.max()) / r
    field, labels = field.copy(), labels.copy()
    empty = labels == -1
    if not (labels > 0).any():
        return field, labels, 0
    step = voxel / 2
    n_steps = int(np.ceil(reach / step)) + 1
    n_lead = max(1, int(np.ceil(lead / step)))
    # rays at most 0.7 voxels apart at the far end of the grid
    half = float(obs.workspace.size.max()) / 2
    corners = obs.workspace.center + half * np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T
    far = float((transform_points(invert_rigid(obs.T_wc), corners)[:, 2]).max())
    stride = max(1, int(0.7 * voxel * float(obs.K[0, 0]) / far))
    pv, pu = np.nonzero(obs.depth[::stride, ::stride] > 0)
    pv, pu = pv * stride, pu * stride
    # only the rays that start in an object are marched the whole way
    ijk, ok = _ray_cells(obs, pv, pu, r, step, n_lead)
    starts = (np.where(ok, labels[ijk[..., 0], ijk[..., 1], ijk[..., 2]], -2) > 0).any(axis=1)
    pv, pu = pv[starts], pu[starts]
    cells, owner = [], []
    idx = np.arange(n_steps)[None]
    for a in range(0, len(pv), chunk):
        ijk, ok = _ray_cells(obs, pv[a : a + chunk], pu[a : a + chunk], r, step, n_steps)
        lab = np.where(ok, labels[ijk[..., 0], ijk[..., 1], ijk[..., 2]], -2)
        head = np.where(lab[:, :n_lead] > 0, lab[:, :n_lead], 0)
        has = (head > 0).any(axis=1)
        j = head[np.arange(len(head)), np.argmax(head > 0, axis=1)]
        j = np.where(has, j, -3)[:, None]
        blocked = ((lab >= 0) & (lab != j)) | (lab == -2)
        stop = np.where(blocked.any(axis=1), np.argmax(blocked, axis=1), n_steps)[:, None]
        own = (lab == j) & (idx < stop)
        last = np.where(own.any(axis=1), n_steps - 1 - np.argmax(own[:, ::-1], axis=1), -1)
        first = np.argmax(own, axis=1)
        fill = (lab == -1) & (idx > first[:, None]) & (idx < last[:, None])
        p, s = np.nonzero(fill)
        cells.append(ijk[p, s])
        owner.append(np.broadcast_to(j, lab.shape)[p, s])
    cells = np.concatenate(cells) if cells else np.zeros((0, 3), np.int64)
    owner = np.concatenate(owner) if owner else np.zeros(0, np.int64)
    if len(cells):
        flat = (cells[:, 0] * r + cells[:, 1]) * r + cells[:, 2]
        _, once = np.unique(flat, return_index=True)
        cells, owner = cells[once], owner[once]
        keep = ~seen_empty(cells, obs, r, truncation, seen_free)
        cells, owner = cells[keep], owner[keep]
        labels[cells[:, 0], cells[:, 1], cells[:, 2]] = owner.astype(labels.dtype)
    filled = len(cells)
    # cavities enclosed by one object's cells
    for j, sl in enumerate(ndimage.find_objects(np.maximum(labels, 0)), start=1):
        if sl is None:
            continue
        sub = labels[sl]
        solid = ndimage.binary_fill_holes(sub == j)
        new = solid & (sub == -1)
        sub[new] = j
        filled += int(new.sum())
    newly = (labels > 0) & empty
    field[newly] = np.minimum(field[newly], FILL_VALUE)
    return field, labels, filled
