"""Environment planes: table tops, shelf boards, walls, bin floors and walls (step 1).

Horizontal surfaces are hypotheses at the peaks of the height histogram, walls random RANSAC
hypotheses; a plane counts only if its patch is large, fills its rectangle and does not cover
space the camera saw through (``visibility.py``). A board seen edge-on is inferred from its
front edge (``edge_boards.py``), a bin's floor raised a little above the table from the height
left once the other planes are found (:func:`_raised_floors`). Pure functions on numpy arrays,
metres, world frame (+z up).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from real2sim.backends.geometric.config import EnvironmentConfig
from real2sim.backends.geometric.edge_boards import edge_board
from real2sim.backends.geometric.visibility import seen_through_fraction
from real2sim.geometry.plane import Plane, fit_plane_ransac, orient_towards, plane_basis

__all__ = ["EnvPlane", "detect_planes", "surface_residual"]

_DEFAULT = EnvironmentConfig()


@dataclass(frozen=True)
class EnvPlane:
    """A detected environment surface.

    Attributes:
        plane: normal facing the camera, world frame.
        kind: "support" (horizontal, facing up), "ceiling" (horizontal, facing down) or "wall".
        corners: (4, 3) float64, rectangle of the patch on the plane [m], world frame.
        point_idx: (M,) int indices (into the points given to detect_planes) of the patch.
        edge_only: only the front edge was seen (a board inferred by ``edge_boards.edge_board``).
    """

    plane: Plane
    kind: str
    corners: np.ndarray
    point_idx: np.ndarray
    edge_only: bool = False

    @property
    def height(self) -> float:
        """Mean z of the patch [m] (meaningful for horizontal planes)."""
        return float(self.corners[:, 2].mean())

    def contains_xy(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N, 2) world xy -> (N,) bool, inside the patch rectangle's xy footprint (+margin)."""
        c = self.corners[:, :2]
        o, a, b = c[0], c[1] - c[0], c[3] - c[0]
        la, lb = np.linalg.norm(a), np.linalg.norm(b)
        d = np.asarray(xy) - o
        s, t = d @ a / la, d @ b / lb
        return (s >= -margin) & (s <= la + margin) & (t >= -margin) & (t <= lb + margin)


def _height_peaks(points: np.ndarray, min_count: int, bin_size: float = 0.005) -> list[float]:
    """Heights [m] of the local maxima of the z histogram holding >= min_count points within
    +-1 cm, most populated first."""
    z = points[:, 2]
    if len(z) == 0:
        return []
    edges = np.arange(z.min() - bin_size, z.max() + 2 * bin_size, bin_size)
    hist, _ = np.histogram(z, edges)
    win = np.convolve(np.pad(hist, 2), np.ones(5, int), mode="valid")  # counts within +-1 cm
    peaks = [
        i
        for i in range(len(win))
        if win[i] >= min_count and win[i] == win[max(0, i - 3) : i + 4].max()
    ]
    peaks.sort(key=lambda i: -win[i])
    centres = (edges[:-1] + edges[1:]) / 2
    out: list[float] = []
    for i in peaks:
        if all(abs(centres[i] - h) > 0.02 for h in out):
            out.append(float(centres[i]))
    return out


def upright_rect(p2: np.ndarray, up: np.ndarray):
    """The smallest rectangle holding (N, 2) in-plane points [m] with one pair of sides along
    ``up`` ((2,): the world's +z projected into the plane's coordinates) and the other
    horizontal, as a cv2 rotated rectangle ((cx, cy), (w, h), angle [deg]; w along ``up``).

    A wall's patch: the world frame is gravity-aligned, so panels stand upright and their top
    and bottom edges are level (``cv2.minAreaRect`` tilts the rectangle of a long, low band
    of points by a few degrees: its slab then rose centimetres above the board in front of it
    at one end, a lip that is not there)."""
    e_up = np.asarray(up, np.float64) / max(float(np.linalg.norm(up)), 1e-12)
    e_side = np.array([-e_up[1], e_up[0]])
    s, t = p2 @ e_up, p2 @ e_side
    (s0, s1), (t0, t1) = (s.min(), s.max()), (t.min(), t.max())
    c = e_up * (s0 + s1) / 2 + e_side * (t0 + t1) / 2
    angle = float(np.degrees(np.arctan2(e_up[1], e_up[0])))
    return (float(c[0]), float(c[1])), (float(s1 - s0), float(t1 - t0)), angle


def _surface_patch(
    p2: np.ndarray,
    cfg: EnvironmentConfig,
    seen_fraction,
    fill_needed: float,
    min_length: float,
    piece_share: float,
    up: np.ndarray | None = None,
):
    """The environment surface among a plane's inlier points, or (None, None).

    Patches are found on an occupancy raster after a morphological opening that removes strips
    thinner than ~10 cm (edges of boards and panels, which are not surfaces to stand on). The
    patch must span ``min_extent`` x ``min_length`` and be free of observed free space; the
    pieces of the same surface seen between occluders (``piece_share`` of the largest piece's
    cells or more) join it when the joined rectangle is free of observed free space too. The
    result must cover ``fill_needed`` of its rectangle.

    Args:
        up: (2,) the world's +z in the in-plane coordinates (a wall's): the rectangle stands
            upright (``upright_rect``); None (a horizontal surface): ``cv2.minAreaRect``.

    Returns:
        (N,) bool points of the surface, and its cv2 rotated rectangle (in-plane coordinates).
    """
    lo = p2.min(axis=0)
    ij = np.floor((p2 - lo) / cfg.cell).astype(np.int64)
    shape = ij.max(axis=0) + 1
    occupied = np.zeros(shape, bool)
    occupied[ij[:, 0], ij[:, 1]] = True
    grid = ndimage.binary_closing(occupied, iterations=1) | occupied
    grid = ndimage.binary_opening(grid, iterations=2)
    lab, n = ndimage.label(grid, structure=np.ones((3, 3)))
    if n == 0:
        return None, None
    cells = np.bincount(lab[occupied & grid], minlength=n + 1)
    cells[0] = 0
    point_lab = lab[ij[:, 0], ij[:, 1]]

    def rect_of(labels):
        m = np.isin(point_lab, labels)
        if up is not None:
            return m, upright_rect(p2[m], up)
        return m, cv2.minAreaRect(p2[m].astype(np.float32))

    main = int(cells.argmax())
    pieces = np.nonzero(cells >= max(piece_share * cells[main], 10))[0]
    choice = None
    for used in ([*pieces], [main]) if len(pieces) > 1 else ([main],):
        patch, rect = rect_of(used)
        if seen_fraction(rect) <= cfg.max_seen_through:
            choice = (patch, rect, used)
            break
    if choice is None:
        return None, None
    patch, rect, used = choice
    fill = cells[used].sum() * cfg.cell**2 / max(rect[1][0] * rect[1][1], 1e-9)
    if min(rect[1]) < cfg.min_extent or max(rect[1]) < min_length or fill < fill_needed:
        return None, None
    return patch, rect


def _trim_seen_through(rect, seen_fraction, cfg: EnvironmentConfig):
    """A cv2 rotated rectangle (in-plane coordinates [m]) with each side moved in, ``cfg.cell``
    / 2 at a time, while more than ``cfg.trim_seen_through`` of its outermost strip is where the
    camera saw past the plane (``seen_fraction`` of a rectangle), down to ``cfg.min_extent``;
    a side that moved goes in by ``cfg.slab_margin`` more, so that the slab built on it
    (``slabs.slab_mesh``) ends where the free space begins."""
    (cx, cy), (w, h), angle = rect
    t = np.deg2rad(angle)
    axes = (np.array([np.cos(t), np.sin(t)]), np.array([-np.sin(t), np.cos(t)]))  # w, h sides
    centre, ext, strip = np.array([cx, cy], np.float64), np.array([w, h], np.float64), cfg.cell / 2
    for a in (0, 1):
        for sign in (1.0, -1.0):
            moved = False
            while ext[a] - strip >= cfg.min_extent:
                size = ext.copy()
                size[a] = strip
                c = centre + sign * axes[a] * (ext[a] - strip) / 2
                if seen_fraction((tuple(c), tuple(size), angle)) <= cfg.trim_seen_through:
                    break
                ext[a] -= strip
                centre -= sign * axes[a] * strip / 2
                moved = True
            if moved:
                cut = min(cfg.slab_margin, ext[a] - cfg.min_extent)
                ext[a] -= cut
                centre -= sign * axes[a] * cut / 2
    return (tuple(centre), tuple(ext), angle)


def detect_planes(
    points: np.ndarray,
    camera_pos: np.ndarray,
    cfg: EnvironmentConfig = _DEFAULT,
    seen_through=None,
    image_pixels: int | None = None,
) -> list[EnvPlane]:
    """Find environment planes in a world-frame point cloud.

    Args:
        points: (N, 3) float64, metres, world frame (+z up), the observed points inside B.
        camera_pos: (3,) camera centre, world frame.
        seen_through: optional ``(M, 3) world points -> (M,) bool``, True where the camera saw
            past the point (free space). A surface cannot be where the camera saw through, so
            patches are joined into one rectangle only if the camera did not see through it
            (the table behind clutter joins; the front edges of shelf boards do not).

        image_pixels: pixels of the view (H * W) the points come from; scales
            ``cfg.min_plane_points`` (given at 640x480). None: no scaling.

    Returns:
        Environment planes, horizontal ones first, each a large connected patch.
    """
    n_total = len(points)
    scale = 1.0 if image_pixels is None else image_pixels / (640 * 480)
    min_pts = max(int(cfg.min_plane_points * scale), int(cfg.min_plane_fraction * n_total))
    remaining = np.arange(n_total)
    out: list[EnvPlane] = []
    too_close: list[np.ndarray] = []  # horizontal hypotheses rejected as too near a plane
    filters = [
        ("h", lambda n: abs(n[2]) > cfg.horizontal_cos),
        ("v", lambda n: abs(n[2]) < cfg.vertical_sin),
    ]

    def _try_edge(idx) -> bool:
        """A board seen edge-on (camera near its height, top hidden by its clutter): only its
        front edge is observed; infer the board behind it (appends it; True if found)."""
        nonlocal remaining
        if len(out) >= cfg.max_planes:
            return False
        found = edge_board(
            points[idx],
            camera_pos,
            points,
            cfg,
            lambda c: seen_through_fraction(c, seen_through),
            cfg.seed,
        )
        if found is None:
            return False
        rect_w, run = found
        idx = idx[run]
        z = float(rect_w[0, 2])
        if any(
            q.kind in ("support", "ceiling") and abs(abs(q.plane.offset) - z) < cfg.min_separation
            for q in out
        ):
            return False
        out.append(
            EnvPlane(
                Plane(np.array([0.0, 0.0, 1.0]), z, None), "support", rect_w, idx, edge_only=True
            )
        )
        remaining = np.setdiff1d(remaining, idx, assume_unique=True)
        return True

    for tag, filt in filters:
        failures = 0
        fill_needed = cfg.min_fill if tag == "h" else cfg.min_fill_wall
        # weaker peaks than min_pts are kept for boards seen edge-on (see edge_boards.py)
        heights = (
            list(_height_peaks(points[remaining], min(min_pts, cfg.min_edge_points)))
            if tag == "h"
            else []
        )
        # horizontal hypotheses are the finite list of height peaks, so every peak is tried (a
        # board's peak may come after several failed ones: object tops, floor noise); random
        # wall hypotheses stop after 4 failures
        while (
            len(out) < cfg.max_planes
            and len(remaining) >= min_pts
            and (tag == "h" or failures < cfg.max_wall_failures)
        ):
            if tag == "h":
                # horizontal surfaces in a gravity-aligned frame: one hypothesis per peak of the
                # height histogram (a random triple rarely lands on a small shelf board)
                if not heights:
                    break
                z0 = heights.pop(0)
                band = remaining[np.abs(points[remaining, 2] - z0) < cfg.height_band]
                pl = fit_plane_ransac(
                    points[band],
                    cfg.plane_threshold,
                    100,
                    seed=cfg.seed + len(out),
                    normal_filter=filt,
                )
                if pl is None:
                    continue
                # the world frame is gravity-aligned, so supports are exactly horizontal: a fit
                # tilted by board edges or object bases would make objects slide off
                zb = points[band][pl.inliers, 2]
                sign = 1.0 if pl.normal[2] > 0 else -1.0
                pl = Plane(np.array([0.0, 0.0, sign]), sign * float(np.median(zb)), pl.inliers)
                # re-evaluate its inliers on all remaining points
                inl = np.abs(points[remaining] @ pl.normal - pl.offset) < cfg.plane_threshold
                pl = Plane(pl.normal, pl.offset, inl)
                if inl.sum() < min_pts:  # too sparse for a surface; maybe a board's edge
                    _try_edge(remaining[inl])
                    continue
            else:
                pl = fit_plane_ransac(
                    points[remaining],
                    cfg.plane_threshold,
                    250,
                    seed=cfg.seed + len(out) + 17 * failures,
                    normal_filter=filt,
                )
                if pl is None or pl.inliers.sum() < min_pts:
                    break
            pl = orient_towards(pl, camera_pos)
            idx = remaining[pl.inliers]
            R = plane_basis(pl.normal)
            p2 = points[idx] @ R[:, :2]

            def to_world(r, R=R, pl=pl):
                return cv2.boxPoints(r).astype(np.float64) @ R[:, :2].T + pl.normal * pl.offset

            patch, rect = _surface_patch(
                p2,
                cfg,
                lambda r: seen_through_fraction(to_world(r), seen_through),
                fill_needed,
                cfg.min_length if tag == "h" else cfg.min_length_wall,
                cfg.piece_share if tag == "h" else cfg.piece_share_wall,
                None if tag == "h" else R[2, :2],
            )
            parallel_near = any(
                abs(q.plane.normal @ pl.normal) > cfg.parallel_cos
                and abs(q.plane.offset - pl.offset * (q.plane.normal @ pl.normal))
                < cfg.min_separation
                for q in out
            )
            if patch is None and tag == "h" and _try_edge(idx):
                continue
            if patch is None or patch.sum() < min_pts or parallel_near:
                if tag == "h" and parallel_near:  # maybe a floor raised above a support
                    too_close.append(idx)
                failures += 1
                # exclude these points from further hypotheses of this orientation
                remaining = np.setdiff1d(remaining, idx, assume_unique=True)
                continue
            if tag == "v":
                rect = _trim_seen_through(
                    rect, lambda r: seen_through_fraction(to_world(r), seen_through), cfg
                )
            corners = to_world(rect)
            if tag == "h":
                kind = "support" if pl.normal[2] > 0 else "ceiling"
            else:
                kind = "wall"
            out.append(EnvPlane(pl, kind, corners, idx[patch]))
            remaining = np.setdiff1d(remaining, idx[patch], assume_unique=True)
    free = np.union1d(remaining, np.concatenate(too_close)) if too_close else remaining
    _raised_floors(points, free, out, cfg, min_pts, seen_through)
    return out


def _raised_floors(
    points, free: np.ndarray, out, cfg: EnvironmentConfig, min_pts: int, seen_through
) -> None:
    """Append the floors raised a little above an accepted support: a bin's or tray's floor
    standing on a table (in place).

    The height histogram's peaks are found once, over all points, and a floor 1-3 cm above a
    table is rarely a peak beside it (the table's points outnumber it); where it is, a plane
    within ``cfg.min_separation`` of an accepted one is rejected (that band is sensor noise and
    object bases). Its pieces, seen between the objects standing on it, then became free
    bodies, and the objects on it were completed down to the table through it. So, once the
    other planes are found, for each support: the strongest height peak of the points
    ``free`` (those no plane explains, with the horizontal hypotheses rejected as too near an
    accepted plane), ``cfg.raised_floor_min`` to ``cfg.raised_floor_max`` [m] above it, is a
    floor when it lies that high above the support's fitted surface too
    (:func:`surface_residual`: not the far part of a bent table), ``cfg.floor_flat_share`` of
    its points lie within ``cfg.floor_flat_band`` of its height (a surface: the bottom
    centimetre of the objects standing on a table, a band of their walls, spreads over the
    whole band; measured 0.48-0.55 on real captures against 0.85-0.99 on bin floors), its
    largest cluster (:func:`_largest_cluster`) spans ``cfg.min_extent`` both ways, fills
    ``cfg.min_fill_wall`` of its rectangle in ``cfg.cell`` cells (the clutter on a floor hides
    more of it than of a table: a support's fill and its opening of thin strips do not apply),
    is centred over the support's patch (within ``cfg.lowest_margin``; the bin hides the table
    under it), the camera did not see through its rectangle, and walls rise along at least two
    of the rectangle's sides (:func:`_rim_sides`: a bin's; a book or a board lying on the table
    has none). Its height is the mode of its points' z (:func:`_mode`)."""
    lo, hi = cfg.raised_floor_min, cfg.raised_floor_max
    if hi <= 0:
        return
    for base in [q for q in out if q.kind == "support"]:
        if len(out) >= cfg.max_planes:
            break
        z = points[free, 2]
        near = free[
            (z > base.height + 0.5 * cfg.plane_threshold) & (z < base.height + hi + cfg.height_band)
        ]
        for z0 in _height_peaks(points[near], min_pts):
            # the peak is a window's centre (5 mm bins, +-1 cm): re-centre on the mode near it
            wide = near[np.abs(points[near, 2] - z0) < cfg.height_band]
            if len(wide) < min_pts:
                continue
            zm = _mode(points[wide, 2])
            band = near[np.abs(points[near, 2] - zm) < cfg.plane_threshold]
            if len(band) < min_pts:
                continue
            band = _largest_cluster(points[band, :2], cfg.cell, band)
            zb = _mode(points[band, 2])
            xy = points[band, :2]
            rect = cv2.minAreaRect(xy.astype(np.float32))
            cells = np.unique(np.floor(xy / cfg.cell).astype(np.int64), axis=0)
            fill = len(cells) * cfg.cell**2 / max(rect[1][0] * rect[1][1], 1e-9)
            corners = np.c_[cv2.boxPoints(rect).astype(np.float64), np.full(4, zb)]
            # its height above the support's own fitted surface (a real table bends by a
            # centimetre: its far part is no floor); a support inferred from its front edge (a
            # table the bin hides but for a strip) has a strip of points, no surface to fit
            rise = (
                zb - base.height
                if base.edge_only
                else _mode(surface_residual(base, points[base.point_idx], points[band]))
            )
            if (
                len(band) < min_pts
                or not (lo <= zb - base.height <= hi)
                or not (lo <= rise <= hi)
                or (np.abs(points[band, 2] - zb) < cfg.floor_flat_band).mean()
                < cfg.floor_flat_share
                or min(rect[1]) < cfg.min_extent
                or fill < cfg.min_fill_wall
                or not base.contains_xy(np.array([rect[0]]), margin=cfg.lowest_margin)[0]
                or seen_through_fraction(corners, seen_through) > cfg.max_seen_through
                or _rim_sides(points, rect, zb, cfg) < 2
            ):
                continue
            out.append(
                EnvPlane(Plane(np.array([0.0, 0.0, 1.0]), zb, None), "support", corners, band)
            )
            free = np.setdiff1d(free, band, assume_unique=True)
            break


def _mode(z: np.ndarray) -> float:
    """The most populated height of (N,) ``z`` [m]: the median of the points in the densest
    5 mm window (1 mm bins). A median leans up where a support's inlier band cuts off the
    noise below a floor 1 cm above it; the mode does not."""
    hist, edges = np.histogram(z, np.arange(z.min(), z.max() + 0.002, 0.001))
    k = int(np.convolve(np.pad(hist, 2), np.ones(5), mode="valid").argmax())
    c = edges[k] + 0.0005
    near = z[np.abs(z - c) <= 0.0025]
    return float(np.median(near)) if len(near) else float(c)


def _largest_cluster(xy: np.ndarray, cell: float, idx: np.ndarray, gap: int = 3) -> np.ndarray:
    """The entries of ``idx`` whose (N, 2) points ``xy`` [m] form the largest cluster on a
    ``cell`` raster, cells up to ``gap`` cells apart joined (a floor seen in pieces between
    the objects standing on it is one cluster; stray points at its height elsewhere are not)."""
    ij = np.floor((xy - xy.min(axis=0)) / cell).astype(np.int64)
    grid = np.zeros(ij.max(axis=0) + 1 + 2 * gap, bool)
    grid[ij[:, 0] + gap, ij[:, 1] + gap] = True
    joined = ndimage.binary_closing(grid, iterations=gap)
    lab, n = ndimage.label(joined | grid, structure=np.ones((3, 3)))
    point_lab = lab[ij[:, 0] + gap, ij[:, 1] + gap]
    if n <= 1:
        return idx
    return idx[point_lab == np.bincount(point_lab, minlength=n + 1)[1:].argmax() + 1]


def _rim_sides(points: np.ndarray, rect, zb: float, cfg: EnvironmentConfig) -> int:
    """How many sides of a floor's rectangle (a cv2 rotated rectangle in world xy, the floor at
    height ``zb`` [m]) have a rim: at least ``cfg.rim_points`` points within ``cfg.rim_band``
    [m] of the side, along it, and ``cfg.rim_height`` [m] or more above the floor (a bin's
    wall; a book or a board lying on the table has none)."""
    (cx, cy), (w, h), angle = rect
    a = np.deg2rad(angle)
    d = points[:, :2] - [cx, cy]
    u = d @ [np.cos(a), np.sin(a)]
    v = d @ [-np.sin(a), np.cos(a)]
    high = points[:, 2] > zb + cfg.rim_height
    b = cfg.rim_band
    sides = 0
    for along, across, half, length in ((u, v, w / 2, h / 2), (v, u, h / 2, w / 2)):
        for sgn in (-1.0, 1.0):
            rim = high & (np.abs(along - sgn * half) < b) & (np.abs(across) < length)
            sides += int(rim.sum() >= cfg.rim_points)
    return sides


def surface_residual(
    env: EnvPlane,
    inlier_points: np.ndarray,
    points: np.ndarray,
    band: float = 0.03,
    iterations: int = 3,
) -> np.ndarray:
    """Signed distance of ``points`` to a quadratic surface fitted near the plane.

    Real depth sensors bend large planes by a centimetre or more at 1-2 m (lens and baseline
    calibration); a quadratic height field over the plane absorbs that, so the whole table is
    recognised as table, not only the part near where the plane fits best.

    Args:
        inlier_points: (M, 3) the plane's patch points [m], world frame.
        points: (N, 3) points to evaluate [m], world frame.
        band: initial inlier band around the plane [m].

    Returns:
        (N,) float64, metres, positive on the camera side.
    """
    R = plane_basis(env.plane.normal)

    def local(p):
        q = p @ R
        return q[:, 0], q[:, 1], q[:, 2] - env.plane.offset

    def design(u, v):
        return np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=1)

    if len(inlier_points) > 20000:  # the fit needs no more; evenly spaced, deterministic
        inlier_points = inlier_points[:: len(inlier_points) // 20000 + 1]
    u, v, w = local(inlier_points)
    keep = np.abs(w) < band
    coef = np.zeros(6)
    for _ in range(iterations):
        if keep.sum() < 50:
            break
        coef, *_ = np.linalg.lstsq(design(u[keep], v[keep]), w[keep], rcond=None)
        r = w - design(u, v) @ coef
        sigma = 1.4826 * np.median(np.abs(r[keep])) + 1e-4
        keep = np.abs(r) < max(3 * sigma, 0.004)
    pu, pv, pw = local(points)
    return pw - design(pu, pv) @ coef
