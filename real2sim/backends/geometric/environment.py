"""Environment from planes: table tops, shelf boards, walls, bin floors and walls.

Dominant horizontal and vertical planes with a large connected extent become solid slabs of
plausible thickness behind the observed surface (away from the camera), clipped to the
workspace B. Pure functions on numpy arrays; meshes are trimesh boxes (watertight).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import trimesh
from scipy import ndimage

from real2sim.geometry.plane import Plane, fit_plane_ransac, orient_towards, plane_basis
from real2sim.observation import Workspace


@dataclass(frozen=True)
class EnvironmentConfig:
    """Plane detection and slab construction.

    Attributes:
        plane_threshold: RANSAC inlier distance [m].
        min_plane_fraction: a plane must explain this share of the points in B ...
        min_plane_points: ... and at least this many points at 640x480 (scaled by the image's
            pixel count: a 320x240 view sees a quarter of the points on the same board).
        min_extent: its patch must span this much along its short side [m] ...
        min_length: ... and this much along its long side (object faces are smaller; tables,
            boards and walls larger) ...
        min_length_wall: ... or this much for walls (walls are seen in bands between boards).
        min_fill: ... and cover at least this share of its bounding rectangle (a real surface is
            seen nearly everywhere around the clutter; object tops at a common height are not).
        min_fill_wall: the same for walls, which clutter in front of them hides far more.
        horizontal_cos: |n_z| above this counts as horizontal (the world frame is gravity-aligned).
        vertical_sin: |n_z| below this counts as vertical (walls).
        min_separation: a new plane parallel to an accepted one (within 10 degrees) must lie at
            least this far from it [m] (shelf boards and walls are farther apart; closer
            "planes" are the sensor-noise band of the first one plus object bases).
        max_seen_through: a slab rectangle may overlap observed free space by at most this share.
        max_planes: stop after this many planes.
        min_edge_points: points a height band needs to be tried as a board seen edge-on.
        support_thickness: slab thickness under horizontal surfaces [m].
        wall_thickness: slab thickness behind vertical surfaces [m].
        cell: raster cell for the connected-patch analysis [m].
        seed: RANSAC seed.
    """

    plane_threshold: float = 0.008
    min_plane_fraction: float = 0.015
    min_plane_points: int = 1500
    min_extent: float = 0.12
    min_length: float = 0.3
    min_length_wall: float = 0.4
    min_fill: float = 0.4
    min_fill_wall: float = 0.12
    horizontal_cos: float = 0.998
    min_separation: float = 0.1
    max_seen_through: float = 0.15
    vertical_sin: float = 0.1
    max_planes: int = 8
    min_edge_points: int = 300
    support_thickness: float = 0.04
    wall_thickness: float = 0.02
    cell: float = 0.02
    seed: int = 0


@dataclass(frozen=True)
class EnvPlane:
    """A detected environment surface.

    Attributes:
        plane: normal facing the camera, world frame.
        kind: "support" (horizontal, facing up), "ceiling" (horizontal, facing down) or "wall".
        corners: (4, 3) float64, rectangle of the patch on the plane [m], world frame.
        point_idx: (M,) int indices (into the points given to detect_planes) of the patch.
        edge_only: only the front edge was seen (a board inferred by :func:`_edge_board`).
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
    win = np.convolve(hist, np.ones(5, int), mode="same")  # counts within +-1 cm
    peaks = [i for i in range(len(win)) if win[i] >= min_count
             and win[i] == win[max(0, i - 3):i + 4].max()]
    peaks.sort(key=lambda i: -win[i])
    centres = (edges[:-1] + edges[1:]) / 2
    out: list[float] = []
    for i in peaks:
        if all(abs(centres[i] - h) > 0.02 for h in out):
            out.append(float(centres[i]))
    return out


def _surface_patch(p2: np.ndarray, cfg: EnvironmentConfig, seen_fraction, fill_needed: float,
                   min_length: float):
    """The environment surface among a plane's inlier points, or (None, None).

    Patches are found on an occupancy raster after a morphological opening that removes strips
    thinner than ~10 cm (edges of boards and panels, which are not surfaces to stand on). The
    patch must span ``min_extent`` x ``min_length`` and be free of observed free space; the pieces of the
    same surface seen between occluders (a tenth of its size or more) join it when the joined
    rectangle is free of observed free space too. The result must cover ``fill_needed`` of its
    rectangle.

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
        return m, cv2.minAreaRect(p2[m].astype(np.float32))

    main = int(cells.argmax())
    pieces = np.nonzero(cells >= max(0.1 * cells[main], 10))[0]
    choice = None
    for used in ([*pieces], [main]) if len(pieces) > 1 else ([main],):
        patch, rect = rect_of(used)
        if seen_fraction(rect) <= cfg.max_seen_through:
            choice = (patch, rect, used)
            break
    if choice is None:
        return None, None
    patch, rect, used = choice
    fill = cells[used].sum() * cfg.cell ** 2 / max(rect[1][0] * rect[1][1], 1e-9)
    if min(rect[1]) < cfg.min_extent or max(rect[1]) < min_length or fill < fill_needed:
        return None, None
    return patch, rect


def _edge_board(edge: np.ndarray, camera_pos: np.ndarray, points: np.ndarray,
                cfg: EnvironmentConfig, seen_fraction, seed: int = 0,
                line_tolerance: float = 0.01, max_gap: float = 0.1,
                min_coverage: float = 0.6) -> np.ndarray | None:
    """A support board inferred from its front edge alone, or None.

    A shelf board seen from (nearly) its own height shows only its front edge: a long, straight,
    horizontal line of points, while its top is hidden by the objects on it. The dominant 2-D
    line of the ``edge`` points (RANSAC, ``line_tolerance`` [m]) is taken; its longest run with
    gaps of at most ``max_gap`` [m] (objects standing in front of the edge) must be at least
    ``cfg.min_length`` long and ``min_coverage`` covered (a continuous edge, not the bases of a
    few objects at one height), and the line must not go on 3-8 cm above (a horizontal cut
    through a vertical panel). The board then extends from the line away from the camera to the
    far side of the observed points (the back wall), shortened until the camera did not see
    through it.

    Args:
        edge: (M, 3) points of one height band, world frame. points: (N, 3) all points in B.
        seen_fraction: rectangle corners (4, 3) -> share of it the camera saw past.

    Returns:
        ((4, 3) rectangle corners at the edge's top height, world frame; (M,) bool, the edge's
        points among ``edge``), or None.
    """
    if len(edge) < 20:
        return None
    xy = edge[:, :2]
    rng = np.random.default_rng(seed)
    pairs = rng.integers(0, len(xy), size=(200, 2))
    best, best_n = None, 0
    for i, j in pairs:
        d = xy[j] - xy[i]
        norm = np.linalg.norm(d)
        if norm < 0.05:
            continue
        along = d / norm
        normal = np.array([-along[1], along[0]])
        n_in = int((np.abs((xy - xy[i]) @ normal) < line_tolerance).sum())
        if n_in > best_n:
            best, best_n = (xy[i], along, normal), n_in
    if best is None:
        return None
    origin, along, normal = best
    on = np.abs((xy - origin) @ normal) < line_tolerance
    s = (xy[on] - origin) @ along
    cells = np.unique(np.floor(s / cfg.cell).astype(np.int64))
    # the longest run of occupied cells with gaps <= max_gap
    breaks = np.nonzero(np.diff(cells) * cfg.cell > max_gap)[0]
    starts, ends = np.r_[0, breaks + 1], np.r_[breaks, len(cells) - 1]
    k = int(np.argmax(cells[ends] - cells[starts]))
    c0, c1 = cells[starts[k]], cells[ends[k]]
    length = (c1 - c0 + 1) * cfg.cell
    if length < cfg.min_length or (ends[k] - starts[k] + 1) < min_coverage * (c1 - c0 + 1):
        return None
    run = on.copy()
    run[on] = (s >= c0 * cfg.cell) & (s < (c1 + 1) * cfg.cell)
    offset = float(np.median((xy[run] - origin) @ normal))
    z = float(np.percentile(edge[run, 2], 90))
    # a board's front face is a few cm tall; a line that goes on above it is a horizontal cut
    # through a vertical panel (a cabinet front, a box side), not an edge
    near_line = np.abs((points[:, :2] - origin) @ normal - offset) < line_tolerance
    above = near_line & (points[:, 2] > z + 0.03) & (points[:, 2] < z + 0.08)
    sa = (points[above, :2] - origin) @ along
    sa = sa[(sa >= c0 * cfg.cell) & (sa < (c1 + 1) * cfg.cell)]
    if len(np.unique(np.floor(sa / cfg.cell))) > 0.5 * (c1 - c0 + 1):
        return None
    mid = origin + normal * offset + along * (c0 + c1 + 1) * cfg.cell / 2
    away = normal if normal @ (mid - camera_pos[:2]) > 0 else -normal
    depth = float(np.max((points[:, :2] - mid) @ away))
    half = along * length / 2
    for d in (depth, 0.75 * depth, 0.5 * depth, 0.3 * depth):
        if d < cfg.min_extent:
            break
        c2 = np.array([mid - half, mid + half, mid + half + away * d, mid - half + away * d])
        corners = np.column_stack([c2, np.full(4, z)])
        # test the part behind the edge (the edge itself is seen, not seen through)
        inner = corners.copy()
        inner[[0, 1], :2] += away * min(0.03, d / 4)
        if seen_fraction(inner) <= cfg.max_seen_through:
            return corners, run
    return None


def _seen_through_fraction(corners: np.ndarray, seen_through, n: int = 24) -> float:
    """Share of a rectangle (grid of n x n samples) that the camera saw past (free space)."""
    if seen_through is None:
        return 0.0
    s, t = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n)
    a, b = corners[1] - corners[0], corners[3] - corners[0]
    pts = corners[0] + s.reshape(-1, 1) * a + t.reshape(-1, 1) * b
    st = seen_through(pts)
    return float(st.mean())


def detect_planes(points: np.ndarray, camera_pos: np.ndarray,
                  cfg: EnvironmentConfig = EnvironmentConfig(),
                  seen_through=None, image_pixels: int | None = None) -> list[EnvPlane]:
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
    filters = [("h", lambda n: abs(n[2]) > cfg.horizontal_cos),
               ("v", lambda n: abs(n[2]) < cfg.vertical_sin)]

    def _try_edge(idx) -> bool:
        """A board seen edge-on (camera near its height, top hidden by its clutter): only its
        front edge is observed; infer the board behind it (appends it; True if found)."""
        nonlocal remaining
        if len(out) >= cfg.max_planes:
            return False
        found = _edge_board(points[idx], camera_pos, points, cfg,
                            lambda c: _seen_through_fraction(c, seen_through), cfg.seed)
        if found is None:
            return False
        rect_w, run = found
        idx = idx[run]
        z = float(rect_w[0, 2])
        if any(q.kind in ("support", "ceiling") and abs(abs(q.plane.offset) - z) < cfg.min_separation
               for q in out):
            return False
        out.append(EnvPlane(Plane(np.array([0.0, 0.0, 1.0]), z, None), "support", rect_w, idx,
                            edge_only=True))
        remaining = np.setdiff1d(remaining, idx, assume_unique=True)
        return True

    for tag, filt in filters:
        failures = 0
        fill_needed = cfg.min_fill if tag == "h" else cfg.min_fill_wall
        # weaker peaks than min_pts are kept for boards seen edge-on (see _edge_board)
        heights = list(_height_peaks(points[remaining], min(min_pts, cfg.min_edge_points))) \
            if tag == "h" else []
        # horizontal hypotheses are the finite list of height peaks, so every peak is tried (a
        # board's peak may come after several failed ones: object tops, floor noise); random
        # wall hypotheses stop after 4 failures
        while len(out) < cfg.max_planes and len(remaining) >= min_pts and \
                (tag == "h" or failures < 4):
            if tag == "h":
                # horizontal surfaces in a gravity-aligned frame: one hypothesis per peak of the
                # height histogram (a random triple rarely lands on a small shelf board)
                if not heights:
                    break
                z0 = heights.pop(0)
                band = remaining[np.abs(points[remaining, 2] - z0) < 0.015]
                pl = fit_plane_ransac(points[band], cfg.plane_threshold, 100,
                                      seed=cfg.seed + len(out), normal_filter=filt)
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
                pl = fit_plane_ransac(points[remaining], cfg.plane_threshold, 250,
                                      seed=cfg.seed + len(out) + 17 * failures, normal_filter=filt)
                if pl is None or pl.inliers.sum() < min_pts:
                    break
            pl = orient_towards(pl, camera_pos)
            idx = remaining[pl.inliers]
            R = plane_basis(pl.normal)
            p2 = points[idx] @ R[:, :2]
            def to_world(r):
                return cv2.boxPoints(r).astype(np.float64) @ R[:, :2].T + pl.normal * pl.offset

            patch, rect = _surface_patch(p2, cfg, lambda r: _seen_through_fraction(
                to_world(r), seen_through), fill_needed,
                cfg.min_length if tag == "h" else cfg.min_length_wall)
            parallel_near = any(
                abs(q.plane.normal @ pl.normal) > 0.985
                and abs(q.plane.offset - pl.offset * (q.plane.normal @ pl.normal)) < cfg.min_separation
                for q in out)
            if patch is None and tag == "h" and _try_edge(idx):
                continue
            if patch is None or patch.sum() < min_pts or parallel_near:
                failures += 1
                # exclude these points from further hypotheses of this orientation
                remaining = np.setdiff1d(remaining, idx, assume_unique=True)
                continue
            corners = to_world(rect)
            if tag == "h":
                kind = "support" if pl.normal[2] > 0 else "ceiling"
            else:
                kind = "wall"
            out.append(EnvPlane(pl, kind, corners, idx[patch]))
            remaining = np.setdiff1d(remaining, idx[patch], assume_unique=True)
    return out


def surface_residual(env: EnvPlane, inlier_points: np.ndarray, points: np.ndarray,
                     band: float = 0.03, iterations: int = 3) -> np.ndarray:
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


def grow_under(env: EnvPlane, points: np.ndarray) -> EnvPlane:
    """The patch extended to also cover the xy footprint of (N, 3) points resting on it.

    A table top continues under the objects standing on it even where they hide it.
    """
    if len(points) == 0:
        return env
    R = plane_basis(env.plane.normal)
    c2 = env.corners @ R[:, :2]
    p2 = np.concatenate([c2, points @ R[:, :2]]).astype(np.float32)
    corners2 = cv2.boxPoints(cv2.minAreaRect(p2)).astype(np.float64)
    corners = corners2 @ R[:, :2].T + env.plane.normal * env.plane.offset
    return EnvPlane(env.plane, env.kind, corners, env.point_idx)


def slab_mesh(env: EnvPlane, workspace: Workspace | None, cfg: EnvironmentConfig,
              margin: float = 0.01, keep: list[np.ndarray] | None = None) -> trimesh.Trimesh | None:
    """Solid box behind an environment patch (away from the camera), clipped to B.

    Args:
        workspace: B; None leaves the box unclipped.
        keep: (M, 3) float64 point sets (metres, world frame) of objects resting on the patch:
            the slab under each one's xy bounding box (plus ``margin``) is kept where it lies
            outside B, so an object standing at B's edge is not left hanging over a cut.

    Returns None if nothing of it lies inside B.
    """
    thick = cfg.wall_thickness if env.kind == "wall" else cfg.support_thickness
    c = env.corners
    a, b = c[1] - c[0], c[3] - c[0]
    la, lb = np.linalg.norm(a), np.linalg.norm(b)
    n = env.plane.normal
    T = np.eye(4)
    T[:3, 0] = a / la                       # in-plane, along the first rectangle side
    T[:3, 2] = n                            # plane normal (towards the camera)
    T[:3, 1] = np.cross(n, T[:3, 0])        # in-plane, along the second side
    T[:3, 3] = c[0] + a / 2 + b / 2 - n * thick / 2
    box = trimesh.creation.box(extents=[la + 2 * margin, lb + 2 * margin, thick], transform=T)
    if workspace is None:
        return box
    clipped = clip_to_workspace(box, workspace)
    b_lo = workspace.center[:2] - workspace.size[:2] / 2
    b_hi = workspace.center[:2] + workspace.size[:2] / 2
    feet = [(pts[:, :2].min(axis=0) - margin, pts[:, :2].max(axis=0) + margin) for pts in keep or ()]
    feet = [(lo, hi) for lo, hi in feet if (lo < b_lo).any() or (hi > b_hi).any()]  # across B's edge
    if clipped is None or not feet:
        return clipped
    from real2sim.geometry.manifold import from_manifold, to_manifold

    slab, out = to_manifold(box), to_manifold(clipped)
    zlo, zhi = box.bounds[:, 2]
    for lo, hi in feet:
        under = trimesh.creation.box(bounds=[[lo[0], lo[1], zlo - margin], [hi[0], hi[1], zhi + margin]])
        out = out + (slab ^ to_manifold(under))
    return from_manifold(out)


def clip_to_workspace(mesh: trimesh.Trimesh, workspace: Workspace) -> trimesh.Trimesh | None:
    """Intersection of a watertight mesh with the box B (manifold3d); None if empty."""
    from real2sim.geometry.manifold import from_manifold, to_manifold

    bbox = trimesh.creation.box(extents=workspace.size,
                                transform=trimesh.transformations.translation_matrix(workspace.center))
    res = to_manifold(mesh) ^ to_manifold(bbox)
    return None if res.is_empty() else from_manifold(res)
