"""A small deterministic z-buffer rasteriser for evaluation (numpy, no OpenGL).

The harness renders predicted meshes into the input camera to get per-object projected masks
(for the Hungarian association) and depth (for input-view F-scores). It is written here, in
numpy, so that evaluation does not depend on a GL context and gives bit-identical results on
every machine.

Conventions: OpenCV pinhole camera (x right, y down, z forward), pixel (u, v) centres at integer
coordinates (u = column, v = row), ``T_wc`` the (4, 4) camera-to-world transform, metres.
A pixel is covered by a triangle when its centre lies inside the projected triangle (edges
inclusive); depth is interpolated perspective-correctly (1/z linear in screen space). Triangles
are clipped against the near plane ``z = near`` so large environment meshes that reach behind
the camera still occlude correctly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from real2sim.camera import invert_rigid, transform_points
from real2sim.errors import InputError

_CHUNK = 4_000_000  # candidate pixels per vectorised batch


@dataclass
class RasterResult:
    """Output of :func:`rasterize`.

    Attributes:
        depth: (H, W) float64, metres along the optical axis of the nearest surface, 0 = empty.
        label: (H, W) int32, the label of the mesh seen at each pixel, -1 = empty.
    """

    depth: np.ndarray
    label: np.ndarray

    def mask(self, label: int) -> np.ndarray:
        """(H, W) bool pixels where mesh ``label`` is the front-most surface."""
        return self.label == label


def _clip_near(tri: np.ndarray, near: float) -> np.ndarray:
    """Clip (F, 3, 3) camera-frame triangles against the plane z = near; returns (F', 3, 3)."""
    behind = tri[:, :, 2] < near
    nb = behind.sum(axis=1)
    keep = [tri[nb == 0]]

    def cut(a, b):  # point on segment a-b at z = near, a and b (N, 3)
        t = (near - a[:, 2]) / (b[:, 2] - a[:, 2])
        return a + t[:, None] * (b - a)

    # one vertex behind: the visible part is a quad -> two triangles
    one = tri[nb == 1]
    if len(one):
        k = np.argmax(one[:, :, 2] < near, axis=1)
        r = np.arange(len(one))
        p0 = one[r, k]
        p1 = one[r, (k + 1) % 3]
        p2 = one[r, (k + 2) % 3]
        a = cut(p0, p1)
        b = cut(p0, p2)
        keep.append(np.stack([a, p1, p2], axis=1))
        keep.append(np.stack([a, p2, b], axis=1))
    # two vertices behind: a smaller triangle
    two = tri[nb == 2]
    if len(two):
        k = np.argmax(two[:, :, 2] >= near, axis=1)
        r = np.arange(len(two))
        p0 = two[r, k]
        p1 = two[r, (k + 1) % 3]
        p2 = two[r, (k + 2) % 3]
        keep.append(np.stack([p0, cut(p1, p0), cut(p2, p0)], axis=1))
    return np.concatenate(keep, axis=0) if keep else np.zeros((0, 3, 3))


def rasterize(
    meshes: list[trimesh.Trimesh],
    labels: list[int],
    K: np.ndarray,
    T_wc: np.ndarray,
    width: int,
    height: int,
    near: float = 1e-3,
) -> RasterResult:
    """Render world-frame meshes into a pinhole camera with a z-buffer.

    Args:
        meshes: triangle meshes, metres, world frame.
        labels: one int label per mesh (>= 0), written to :attr:`RasterResult.label`.
        K: (3, 3) intrinsics [px]; T_wc: (4, 4) camera-to-world.
        width, height: image size [px].
        near: near clipping plane [m].

    Returns:
        :class:`RasterResult` with depth [m] and label per pixel.
    """
    if len(meshes) != len(labels):
        raise InputError(f"rasterize: {len(meshes)} meshes but {len(labels)} labels.")
    T_cw = invert_rigid(np.asarray(T_wc, np.float64))
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    depth = np.full(height * width, np.inf)
    label = np.full(height * width, -1, np.int32)

    tris, labs = [], []
    for mesh, lab in zip(meshes, labels):
        if mesh is None or len(mesh.faces) == 0:
            continue
        v = transform_points(T_cw, np.asarray(mesh.vertices, np.float64))
        t = _clip_near(v[np.asarray(mesh.faces)], near)
        tris.append(t)
        labs.append(np.full(len(t), int(lab), np.int32))
    if not tris:
        return RasterResult(np.zeros((height, width)), label.reshape(height, width))
    tri = np.concatenate(tris)
    lab = np.concatenate(labs)

    z = tri[:, :, 2]
    u = fx * tri[:, :, 0] / z + cx
    v = fy * tri[:, :, 1] / z + cy
    u0 = np.clip(np.ceil(u.min(1)), 0, width - 1).astype(np.int64)
    u1 = np.clip(np.floor(u.max(1)), 0, width - 1).astype(np.int64)
    v0 = np.clip(np.ceil(v.min(1)), 0, height - 1).astype(np.int64)
    v1 = np.clip(np.floor(v.max(1)), 0, height - 1).astype(np.int64)
    on = (u.max(1) >= 0) & (u.min(1) <= width - 1) & (v.max(1) >= 0) & (v.min(1) <= height - 1)
    area2 = (u[:, 1] - u[:, 0]) * (v[:, 2] - v[:, 0]) - (u[:, 2] - u[:, 0]) * (v[:, 1] - v[:, 0])
    bw = u1 - u0 + 1
    bh = v1 - v0 + 1
    ok = on & (bw > 0) & (bh > 0) & (np.abs(area2) > 1e-12)
    idx_all = np.nonzero(ok)[0]
    counts_all = (bw * bh)[idx_all]

    start = 0
    while start < len(idx_all):
        csum = np.cumsum(counts_all[start:])
        stop = start + max(1, int(np.searchsorted(csum, _CHUNK, side="right")))
        idx = idx_all[start:stop]
        cnt = counts_all[start:stop]
        start = stop
        t = np.repeat(idx, cnt)
        off = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        pu = u0[t] + off % bw[t]
        pv = v0[t] + off // bw[t]
        uu, vv, zz = u[t], v[t], z[t]
        inv_a = 1.0 / area2[t]
        w0 = ((uu[:, 1] - pu) * (vv[:, 2] - pv) - (uu[:, 2] - pu) * (vv[:, 1] - pv)) * inv_a
        w1 = ((uu[:, 2] - pu) * (vv[:, 0] - pv) - (uu[:, 0] - pu) * (vv[:, 2] - pv)) * inv_a
        w2 = 1.0 - w0 - w1
        eps = -1e-9
        inside = (w0 >= eps) & (w1 >= eps) & (w2 >= eps)
        if not inside.any():
            continue
        w0, w1, w2 = w0[inside], w1[inside], w2[inside]
        zz = zz[inside]
        pz = 1.0 / (w0 / zz[:, 0] + w1 / zz[:, 1] + w2 / zz[:, 2])
        pix = (pv[inside] * width + pu[inside]).astype(np.int64)
        pl = lab[t[inside]]
        np.minimum.at(depth, pix, pz)  # z-buffer
        win = pz <= depth[pix]  # the front-most candidate(s) of each pixel
        label[pix[win]] = pl[win]  # exact ties: the later mesh wins

    depth[~np.isfinite(depth)] = 0.0
    return RasterResult(depth.reshape(height, width), label.reshape(height, width))
