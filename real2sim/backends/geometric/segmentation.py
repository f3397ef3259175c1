"""Mask-free instance segmentation of the non-environment points.

Pixels are nodes of the image grid; neighbours are joined when their 3D points are close
(depth-discontinuity cue) and, where depth changes at all, when their colours agree (colour
cue). Connected components are the instances; fragments of one object split by an occluder are
merged back when they touch in 3D and share colour. No 2D masks, no known object count.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from real2sim.backends.geometric.config import ContainerConfig, SegmentationConfig

__all__ = ["SegmentationConfig", "crease_pixels", "segment_instances", "surface_normals"]

_DEFAULT = SegmentationConfig()
_CONTAINER = ContainerConfig()


def surface_normals(
    points: np.ndarray, valid: np.ndarray, camera: np.ndarray, step: int = 3
) -> np.ndarray:
    """Normals of a point map by central differences over ``step`` pixels.

    Args:
        points: (H, W, 3) float64 metres; valid: (H, W) bool; camera: (3,) camera centre, same
            frame. Returns (H, W, 3) unit normals facing the camera (0 where undefined).
    """
    p = points
    dx = np.zeros_like(p)
    dy = np.zeros_like(p)
    dx[:, step:-step] = p[:, 2 * step :] - p[:, : -2 * step]
    dy[step:-step] = p[2 * step :] - p[: -2 * step]
    n = np.cross(dx, dy)
    ok = np.zeros(valid.shape, bool)
    ok[step:-step, step:-step] = (
        valid[2 * step :, step:-step]
        & valid[: -2 * step, step:-step]
        & valid[step:-step, 2 * step :]
        & valid[step:-step, : -2 * step]
        & valid[step:-step, step:-step]
    )
    norm = np.linalg.norm(n, axis=-1)
    ok &= norm > 1e-12
    n[ok] /= norm[ok][:, None]
    n[~ok] = 0
    flip = np.einsum("hwc,hwc->hw", n, camera - p) < 0
    n[flip] *= -1
    return n


def fold_measure(points: np.ndarray, normals: np.ndarray, step: int) -> np.ndarray:
    """How the surface folds at each pixel along y and along x, over ``step`` pixels either
    side: ``(n_b - n_a) . d / |d|`` (dimensionless, sin-like), negative where it folds towards
    the camera's side (concave), positive where it bends away (convex).

    Args:
        points: (H, W, 3) float64 [m]; normals: (H, W, 3) unit, 0 where undefined.

    Returns:
        (H, W, 2) float64: the fold along y (axis 0) and along x (axis 1), 0 where undefined.
    """
    s = step
    out = np.zeros(points.shape[:2] + (2,))
    for axis in (0, 1):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        c = [slice(None), slice(None)]
        a[axis], b[axis], c[axis] = slice(2 * s, None), slice(None, -2 * s), slice(s, -s)
        dn = normals[tuple(a)] - normals[tuple(b)]
        dp = points[tuple(a)] - points[tuple(b)]
        length = np.linalg.norm(dp, axis=-1)
        ok = (np.linalg.norm(normals[tuple(a)], axis=-1) > 0) & (
            np.linalg.norm(normals[tuple(b)], axis=-1) > 0
        )
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.where(ok & (length > 0), np.einsum("hwc,hwc->hw", dn, dp) / length, 0.0)
        out[tuple(c) + (axis,)] = k
    return out


def crease_pixels(
    points: np.ndarray, normals: np.ndarray, valid: np.ndarray, cfg: SegmentationConfig
) -> np.ndarray:
    """(H, W) bool: pixels in a concave crease (see SegmentationConfig.crease)."""
    return valid & (fold_measure(points, normals, cfg.crease_step).min(axis=-1) < -cfg.crease)


def color_edge_pixels(
    lab: np.ndarray, cfg: SegmentationConfig, convex: np.ndarray | None = None
) -> np.ndarray:
    """(H, W) bool: pixels on a colour edge (see ``SegmentationConfig.color_edge``).

    The colour change of a pixel along x (along y) is the weighted Lab distance between the
    pixels ``color_step`` before and after it along x (y), after a Gaussian blur; a change along
    an axis on which the surface folds convexly there is an object's own shaded edge and does
    not count. Edge pixels are those whose larger change is above ``color_edge_low``, connected
    (8-neighbours) to one above ``color_edge`` (hysteresis, as in Canny: a boundary that fades
    along its length stays closed).

    Args:
        lab: (H, W, 3) float32 CIELAB image (OpenCV scale: L in [0, 255]).
        convex: (H, W, 2) bool, the surface folds convexly along y (0) and x (1), or None.
    """
    s = cfg.color_step
    w = np.array([cfg.color_lightness, 1.0, 1.0], np.float32)
    sm = (cv2.GaussianBlur(lab, (0, 0), cfg.color_blur) if cfg.color_blur > 0 else lab) * w
    gy = np.zeros(lab.shape[:2], np.float32)
    gx = np.zeros(lab.shape[:2], np.float32)
    gx[:, s:-s] = np.linalg.norm(sm[:, 2 * s :] - sm[:, : -2 * s], axis=-1)
    gy[s:-s] = np.linalg.norm(sm[2 * s :] - sm[: -2 * s], axis=-1)
    if convex is not None:
        gy[convex[..., 0]] = 0
        gx[convex[..., 1]] = 0
    g = np.maximum(gx, gy)
    weak = g > min(cfg.color_edge_low, cfg.color_edge)
    comp, n = ndimage.label(weak, structure=np.ones((3, 3), bool))
    if n == 0:
        return weak
    strong = np.zeros(n + 1, bool)
    strong[np.unique(comp[g > cfg.color_edge])] = True
    strong[0] = False
    return strong[comp]


def segment_instances(
    candidate: np.ndarray,
    depth: np.ndarray,
    rgb: np.ndarray,
    points_world: np.ndarray,
    cfg: SegmentationConfig = _DEFAULT,
    camera: np.ndarray | None = None,
    container: ContainerConfig | None = _CONTAINER,
) -> np.ndarray:
    """Label object pixels.

    Args:
        candidate: (H, W) bool, pixels that are neither environment nor invalid.
        depth: (H, W) float32 metres.
        rgb: (H, W, 3) uint8.
        points_world: (H, W, 3) float64, metres, world frame.
        camera: (3,) camera centre, world frame; enables the crease cue.
        container: the bin test under which a bin cut apart by the colour cue is joined again
            (``keep_containers_whole``); None: not.

    Returns:
        (H, W) int32 labels: 0 = none, 1..M instances ordered by decreasing pixel count.
    """
    h, w = depth.shape
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    all_candidate = candidate
    crease = np.zeros((h, w), bool)
    convex = None
    if camera is not None and (cfg.crease > 0 or cfg.convex_fold > 0):
        normals = surface_normals(points_world, depth > 0, camera, cfg.crease_step)
        fold = fold_measure(points_world, normals, cfg.crease_step)
        valid = depth > 0
        if cfg.crease > 0:
            crease = valid & (fold.min(axis=-1) < -cfg.crease)
            candidate = candidate & ~crease
        if cfg.convex_fold > 0:
            convex = valid[..., None] & (fold > cfg.convex_fold)
    if cfg.color_edge > 0:
        candidate = candidate & ~color_edge_pixels(lab, cfg, convex)
    ys, xs, comp = _components(candidate, depth, lab, cfg, cfg.diagonal)
    if len(ys) == 0:
        return np.zeros((h, w), np.int32)
    comp = _merge_fragments(comp, points_world[ys, xs], lab[ys, xs], cfg, rgb[ys, xs])
    # filter and order by size
    labels = np.zeros((h, w), np.int32)
    counts = np.bincount(comp)
    order = np.argsort(-counts, kind="stable")
    next_id = 1
    pts = points_world[ys, xs]
    for k in order:
        if counts[k] < cfg.min_pixels:
            break
        m = comp == k
        ext = np.percentile(pts[m], 95, axis=0) - np.percentile(pts[m], 5, axis=0)
        if ext.max() < cfg.min_size:
            continue
        labels[ys[m], xs[m]] = next_id
        next_id += 1
    labels = _reattach(labels, all_candidate, points_world, cfg.reattach_distance)
    if cfg.enclosed < 1 or cfg.cavity < 1:
        labels = merge_enclosed(labels, depth, crease, cfg, points_world)
    if container is not None and cfg.color_edge > 0:
        coarse = all_candidate & ~crease
        labels = keep_containers_whole(
            labels, _components(coarse, depth, lab, cfg, True), points_world, container
        )
    return labels


def _components(
    mask: np.ndarray, depth: np.ndarray, lab: np.ndarray, cfg: SegmentationConfig, diagonal: bool
):
    """Connected components of the pixel graph over ``mask``: neighbours (4-, or with
    ``diagonal`` 8-connected) joined where depth is continuous and, where depth changes at
    all, colour agrees (``color_split``). Returns (ys, xs, comp): the mask's pixels and each
    one's component id."""
    h, w = depth.shape
    idx = np.full((h, w), -1, np.int64)
    ys, xs = np.nonzero(mask)
    idx[ys, xs] = np.arange(len(ys))
    rows, cols = [], []
    steps = ((0, 1), (1, 0), (1, 1), (1, -1)) if diagonal else ((0, 1), (1, 0))
    for dy, dx in steps:
        y0, y1 = 0, h - dy
        x0, x1 = max(0, -dx), w - max(0, dx)
        a = idx[y0:y1, x0:x1]
        b = idx[y0 + dy : y1 + dy, x0 + dx : x1 + dx]
        both = (a >= 0) & (b >= 0)
        za = depth[y0:y1, x0:x1][both]
        zb = depth[y0 + dy : y1 + dy, x0 + dx : x1 + dx][both]
        jump = np.abs(za - zb)
        thr = cfg.depth_jump_abs + cfg.depth_jump_rel * np.minimum(za, zb)
        dcol = np.linalg.norm(
            lab[y0:y1, x0:x1][both] - lab[y0 + dy : y1 + dy, x0 + dx : x1 + dx][both], axis=-1
        )
        keep = (jump < thr) & ~((dcol > cfg.color_split) & (jump > thr / 3))
        rows.append(a[both][keep])
        cols.append(b[both][keep])
    r, c, n = np.concatenate(rows), np.concatenate(cols), len(ys)
    if n == 0:
        return ys, xs, np.zeros(0, np.int64)
    g = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(n, n))
    return ys, xs, connected_components(g, directed=False)[1]


def keep_containers_whole(
    labels: np.ndarray, coarse, points: np.ndarray, cfg: ContainerConfig
) -> np.ndarray:
    """Join again the pieces of a bin or tray that the colour cue cut apart.

    A bin's walls meet in concave corners, each lit differently, so colour edges and creases cut
    it into sheets; each sheet alone is neither a container nor (L-shaped, with its rim) a
    structure piece, and as free bodies they fall and throw the bin's contents about. Where a
    component of the coarse graph (depth continuity and creases only: the segmentation
    without the colour cue) is a container (``structure.container_shell``: the walls and the
    floor of a box), every segment lying on its shell (``cfg.fraction`` of its pixels) joins
    one segment; the objects inside it keep theirs.

    Args:
        labels: (H, W) int32 segments, 0 = none.
        coarse: (ys, xs, comp) of ``_components`` without the colour cue.
        points: (H, W, 3) float64 [m], world frame (+z up).

    Returns:
        (H, W) int32 labels 1..M ordered by decreasing pixel count.
    """
    from real2sim.backends.geometric.structure import container_shell

    ys, xs, comp = coarse
    if len(comp) == 0:
        return labels
    out = labels.copy()
    counts = np.bincount(comp)
    for k in np.nonzero(counts >= cfg.min_points)[0]:
        m = comp == k
        p = points[ys[m], xs[m]]
        shell = container_shell(p, float(np.percentile(p[:, 2], 1)), cfg)
        if shell is None:
            continue
        lab_k = labels[ys[m], xs[m]]
        on = np.bincount(lab_k, weights=shell, minlength=labels.max() + 1)
        tot = np.bincount(lab_k, minlength=labels.max() + 1)
        pieces = [j for j in np.nonzero(tot)[0] if j > 0 and on[j] >= cfg.fraction * tot[j]]
        if len(pieces) > 1:
            out[np.isin(out, pieces)] = pieces[0]
    ids, inv, cnt = np.unique(out, return_inverse=True, return_counts=True)
    order = np.argsort(-np.where(ids > 0, cnt, -1), kind="stable")
    new = np.zeros(len(ids), np.int32)
    new[order[ids[order] > 0]] = np.arange(1, (ids > 0).sum() + 1)
    return new[inv.reshape(out.shape)]


def _pixel_pairs(labels: np.ndarray, depth: np.ndarray, cfg: SegmentationConfig):
    """4-neighbour pixel pairs of a label image: (la, lb, continuous) arrays, one entry per pair
    whose first pixel is labelled and whose labels differ (lb may be 0); ``continuous`` where
    both depths are valid and within the depth-jump threshold."""
    out_a, out_b, out_c, out_i, out_j = [], [], [], [], []
    h, w = labels.shape
    flat = np.arange(h * w).reshape(h, w)
    for dy, dx in ((0, 1), (1, 0)):
        for a_sl, b_sl in (
            ((slice(0, h - dy), slice(0, w - dx)), (slice(dy, h), slice(dx, w))),
            ((slice(dy, h), slice(dx, w)), (slice(0, h - dy), slice(0, w - dx))),
        ):
            la, lb = labels[a_sl], labels[b_sl]
            m = (la > 0) & (la != lb)
            za, zb = depth[a_sl][m], depth[b_sl][m]
            thr = cfg.depth_jump_abs + cfg.depth_jump_rel * np.minimum(za, zb)
            out_a.append(la[m])
            out_b.append(lb[m])
            out_c.append((za > 0) & (zb > 0) & (np.abs(za - zb) < thr))
            out_i.append(flat[a_sl][m])
            out_j.append(flat[b_sl][m])
    return (
        np.concatenate(out_a),
        np.concatenate(out_b),
        np.concatenate(out_c),
        np.concatenate(out_i),
        np.concatenate(out_j),
    )


def _inside_cavity(a: np.ndarray, b: np.ndarray, share: float = 0.9) -> bool:
    """Whether (Na, 3) points ``a`` [m, world frame, +z up] lie below the rim of (Nb, 3) points
    ``b`` (their 95th-percentile height under b's 98th) and, for ``share`` of them, over b's
    footprint (the convex hull of b's xy): the inside of a bowl or a cup seen from above."""
    from scipy.spatial import Delaunay, QhullError

    if np.percentile(a[:, 2], 95) >= np.percentile(b[:, 2], 98):
        return False
    bxy = b[:: max(1, len(b) // 2000), :2]
    try:
        tri = Delaunay(bxy)
    except QhullError:
        return False
    axy = a[:: max(1, len(a) // 2000), :2]
    return bool((tri.find_simplex(axy) >= 0).mean() >= share)


def merge_enclosed(
    labels: np.ndarray,
    depth: np.ndarray,
    crease: np.ndarray,
    cfg: SegmentationConfig = _DEFAULT,
    points: np.ndarray | None = None,
) -> np.ndarray:
    """Merge each segment that another one encloses into it (a label, a logo, a shaded face
    split off by the colour cue; the inside of a bowl or a cup split off by its creases).

    A segment is enclosed by a neighbour when at least ``cfg.enclosed`` of its boundary (4-
    neighbour pixel pairs to other labels, to unlabelled pixels and across depth jumps) is a
    smooth, depth-continuous contact with that neighbour: neither pixel in a concave crease
    (an object standing in a bowl or on a box meets it in a crease). Two objects side by side
    each show the camera most of their outline against other things, so neither is enclosed.
    Smallest segments first, repeated until none is enclosed.

    The inside of an open container meets its rim in creases and across depth jumps: a segment
    whose boundary is at least ``cfg.cavity`` contact of any kind with one larger neighbour,
    lying below that neighbour's rim and over its footprint (``_inside_cavity``), is that
    neighbour's inside and merges too (an object standing in a bowl rises above its rim).

    Args:
        labels: (H, W) int32, 0 = none; depth: (H, W) float32 [m]; crease: (H, W) bool.
        points: (H, W, 3) float64 [m], world frame (+z up); enables the cavity rule.

    Returns:
        (H, W) int32 labels 1..M ordered by decreasing pixel count.
    """
    labels = labels.copy()
    cflat = crease.ravel()
    for _ in range(cfg.enclosed_rounds):
        la, lb, cont, i, j = _pixel_pairs(labels, depth, cfg)
        if len(la) == 0:
            break
        n = int(labels.max()) + 1
        boundary = np.bincount(la, minlength=n).astype(float)
        smooth = (lb > 0) & cont & ~cflat[i] & ~cflat[j]
        code = la[smooth].astype(np.int64) * n + lb[smooth]
        pairs, cnt = np.unique(code, return_counts=True)
        sizes = np.bincount(labels.ravel(), minlength=n)
        remap = np.arange(n)
        merged = False
        for k in np.argsort(cnt / boundary[pairs // n])[::-1]:
            a, b = int(pairs[k] // n), int(pairs[k] % n)
            if cnt[k] < cfg.enclosed * boundary[a] or sizes[a] > sizes[b]:
                continue
            if remap[a] != a or remap[b] != b:  # one merge per segment per round
                continue
            remap[a] = b
            merged = True
        if points is not None and cfg.cavity < 1:
            code = la[lb > 0].astype(np.int64) * n + lb[lb > 0]
            pairs, cnt = np.unique(code, return_counts=True)
            for k in np.argsort(cnt / boundary[pairs // n])[::-1]:
                a, b = int(pairs[k] // n), int(pairs[k] % n)
                if cnt[k] < cfg.cavity * boundary[a] or sizes[a] > sizes[b]:
                    continue
                if remap[a] != a or remap[b] != b or (remap == a).sum() > 1:
                    continue
                if _inside_cavity(points[labels == a], points[labels == b]):
                    remap[a] = b
                    merged = True
        if not merged:
            break
        labels = remap[labels]
    ids, inv, counts = np.unique(labels, return_inverse=True, return_counts=True)
    order = np.argsort(-np.where(ids > 0, counts, -1), kind="stable")
    new = np.zeros(len(ids), np.int32)
    new[order[ids[order] > 0]] = np.arange(1, (ids > 0).sum() + 1)
    return new[inv.reshape(labels.shape)]


def _reattach(
    labels: np.ndarray, candidate: np.ndarray, points: np.ndarray, max_dist: float
) -> np.ndarray:
    """Give unlabelled candidate pixels the label of the nearest labelled point within max_dist."""
    todo = candidate & (labels == 0)
    done = labels > 0
    if not todo.any() or not done.any():
        return labels
    tree = cKDTree(points[done])
    lab_done = labels[done]
    ty, tx = np.nonzero(todo)
    dist, nn = tree.query(points[ty, tx], k=1, distance_upper_bound=max_dist)
    ok = np.isfinite(dist)
    out = labels.copy()
    out[ty[ok], tx[ok]] = lab_done[nn[ok]]
    return out


def _same_surface_colour(ca, cb, ra, rb, cfg: SegmentationConfig) -> bool:
    """Whether two colour samples are one surface's: (3,) weighted Lab medians ``ca``, ``cb``
    within ``merge_color``, or (3,) mean RGB ``ra``, ``rb`` of one chromaticity (rgb / sum,
    within ``merge_chroma``) at intensities within a factor ``merge_shading`` (diffuse shading
    scales a colour's intensity, not its chromaticity; black and white differ by far more)."""
    if np.linalg.norm(ca - cb) <= cfg.merge_color:
        return True
    if cfg.merge_chroma <= 0:
        return False
    ia, ib = float(ra.sum()), float(rb.sum())
    if min(ia, ib) < 30 or max(ia, ib) > cfg.merge_shading * min(ia, ib):
        return False
    return float(np.linalg.norm(ra / ia - rb / ib)) <= cfg.merge_chroma


def _merge_fragments(
    comp: np.ndarray,
    pts: np.ndarray,
    lab: np.ndarray,
    cfg: SegmentationConfig,
    rgb: np.ndarray | None = None,
) -> np.ndarray:
    """Union components that touch in 3D (< merge_distance) where their colours agree
    (``_same_surface_colour``): the colours of the two components' points within
    ``merge_distance`` of each other (the colours on both sides of the contact, not the
    components' overall colours, which blur together in low-saturation real images).

    Args:
        comp: (N,) component id per point; pts: (N, 3) [m]; lab: (N, 3) float32 Lab;
        rgb: (N, 3) uint8 or None (no chromaticity test).
    """
    counts = np.bincount(comp)
    big = np.nonzero(counts >= max(10, cfg.min_pixels // 3))[0]
    if len(big) < 2:
        return comp
    w = np.array([cfg.merge_lightness, 1.0, 1.0])
    rgb = np.zeros_like(lab) if rgb is None else rgb.astype(np.float64)
    trees, colors, rgbs, boxes = {}, {}, {}, {}
    for k in big:
        m = comp == k
        p, c, q = pts[m], lab[m], rgb[m]
        if len(p) > 3000:
            step = len(p) // 3000 + 1
            p, c, q = p[::step], c[::step], q[::step]
        trees[k] = cKDTree(p)
        colors[k] = c * w
        rgbs[k] = q
        boxes[k] = (p.min(axis=0) - cfg.merge_distance, p.max(axis=0) + cfg.merge_distance)
    parent = {k: k for k in big}

    def find(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for i, a in enumerate(big):
        for b in big[i + 1 :]:
            if (boxes[a][0] > boxes[b][1]).any() or (boxes[b][0] > boxes[a][1]).any():
                continue
            near = trees[a].query_ball_tree(trees[b], cfg.merge_distance)
            ia = [j for j, lst in enumerate(near) if lst]
            if not ia:
                continue
            ib = np.unique(np.concatenate([near[j] for j in ia]).astype(np.int64))
            ca = np.median(colors[a][ia], axis=0)
            cb = np.median(colors[b][ib], axis=0)
            ra, rb = rgbs[a][ia].mean(axis=0), rgbs[b][ib].mean(axis=0)
            if _same_surface_colour(ca, cb, ra, rb, cfg):
                parent[find(b)] = find(a)
    remap = np.arange(len(counts))
    for k in big:
        remap[k] = find(k)
    return remap[comp]
