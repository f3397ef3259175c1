"""Environments (table, shelf, open container) built from boxes, placed for a Franka Panda.

World frame: +z up, metres. The Panda base stands at ``PANDA_BASE_POSE``: world (-0.55, 0, 0),
facing +x (identity rotation), so the robot looks along +x into the layouts:

* table: the table top lies between z = 0.0 and 0.25 (relative to the base); objects are
  placed 0.25-0.75 m in front of the base, |y| <= 0.22 m.
* shelf: opens toward -x (toward the robot), front edge 0.38-0.45 m from the base, depth
  0.26-0.32 m, width 0.5-0.75 m, 1-3 boards (bottom board top at z 0.0-0.25, gaps 0.24-0.34 m;
  lower and tighter with three boards), side walls, back wall and a top; content 0.42-0.74 m
  in front of the base.
* container: an open bin (inner 0.26-0.38 x 0.3-0.45 m, walls 0.08-0.18 m) on a table,
  content 0.3-0.74 m in front of the base.

Every placement corner is within 0.9 m of the Panda shoulder (base + 0.333 m in z): the arm's
0.855 m reach plus part of the hand (tested in tests/test_synth_parts.py).

Every environment also has a floor (z = floor height) and the table legs, so renders look like a
room rather than floating furniture. The workspace ``B`` is an axis-aligned cube (1 m by
default) centred on the layout's content.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from real2sim.errors import InputError
from real2sim.reconstruction import env_name
from real2sim.synth.appearance import sample_texture

LAYOUTS = ("table", "shelf", "container")
PANDA_BASE_POSE = np.array(
    [[1.0, 0.0, 0.0, -0.55], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)
"""(4, 4) world pose of the Panda base (link0): at (-0.55, 0, 0), facing +x, z up."""


@dataclass(frozen=True)
class BoxPart:
    """One fixed environment box.

    Attributes:
        name: ``env_00``, ... in build order.
        kind: "support" (objects rest on it), "wall", "floor" or "leg".
        center: (3,) world centre [m]; half: (3,) half extents [m] (axis aligned).
        rgba: (4,) colour in [0, 1] (the mean colour when textured).
        texture: None or a texture tuple of :mod:`real2sim.synth.appearance`.
    """

    name: str
    kind: str
    center: tuple
    half: tuple
    rgba: tuple
    texture: tuple | None = None

    def mesh(self) -> trimesh.Trimesh:
        """Watertight world-frame box mesh."""
        m = trimesh.creation.box(extents=2 * np.asarray(self.half))
        m.apply_translation(self.center)
        return m


@dataclass(frozen=True)
class Region:
    """Where objects are placed: a horizontal rectangle on a support surface.

    Attributes:
        lo, hi: (2,) x-y corners [m], world frame.
        z: support surface height [m].
        max_height: free height above the surface [m] (inf for tables), objects must fit.
        keep_lo, keep_hi: (2,) where a settled object's centre may end up (None = the placement
            rectangle grown by 6 cm); outside it the object counts as ejected.
    """

    lo: tuple
    hi: tuple
    z: float
    max_height: float = float("inf")
    keep_lo: tuple | None = None
    keep_hi: tuple | None = None

    def keep_bounds(self, margin: float = 0.06) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) x-y rectangle where settled objects may rest [m]."""
        if self.keep_lo is not None:
            return np.asarray(self.keep_lo), np.asarray(self.keep_hi)
        return np.asarray(self.lo) - margin, np.asarray(self.hi) + margin

    @property
    def area(self) -> float:
        return float(np.prod(np.subtract(self.hi, self.lo)))


@dataclass(frozen=True)
class Environment:
    """A sampled layout.

    Attributes:
        layout: "table" | "shelf" | "container".
        parts: fixed boxes (the GT environment).
        regions: where objects go.
        workspace_center, workspace_size: (3,) the region B [m].
        view_target: (3,) a point cameras look at [m].
        view_azimuth: (lo, hi) camera azimuth range [rad] about +z (0 = camera at +x looking -x;
            pi = camera on the robot side looking +x).
        view_elevation: (lo, hi) [rad].
        view_distance: (lo, hi) [m] from the target.
    """

    layout: str
    parts: tuple
    regions: tuple
    workspace_center: tuple
    workspace_size: tuple
    view_target: tuple
    view_azimuth: tuple
    view_elevation: tuple
    view_distance: tuple
    info: dict = field(default_factory=dict)


def _colour(rng: np.random.Generator, lo: float = 0.25, hi: float = 0.85) -> tuple:
    base = rng.uniform(lo, hi)
    tint = rng.normal(0, 0.08, 3)
    return tuple(float(c) for c in np.clip(base + tint, 0.05, 1.0)) + (1.0,)


def _wood(rng):
    return tuple(
        float(c)
        for c in np.clip(
            np.array([0.55, 0.4, 0.25]) * rng.uniform(0.6, 1.5) + rng.normal(0, 0.04, 3), 0.05, 1
        )
    ) + (1.0,)


class _Builder:
    def __init__(self, rng):
        self.rng = rng
        self.parts: list[BoxPart] = []

    def box(self, kind, center, half, rgba, texture=None):
        self.parts.append(
            BoxPart(
                env_name(len(self.parts)),
                kind,
                tuple(float(c) for c in center),
                tuple(float(h) for h in half),
                tuple(rgba),
                texture,
            )
        )


def _texture(rng: np.random.Generator, rgba: tuple, kinds: tuple, prob: float):
    """A texture around ``rgba`` with probability ``prob``, else None (plain colour)."""
    return sample_texture(rng, rgba, kinds) if rng.random() < prob else None


def _table(
    b: _Builder, rng, top_z: float, cx: float, size_x: float, size_y: float, floor_z: float
) -> None:
    thick = rng.uniform(0.025, 0.05)
    col = _wood(rng) if rng.random() < 0.6 else _colour(rng)
    tex = _texture(rng, col, ("wood", "noise"), 0.75)
    b.box("support", (cx, 0.0, top_z - thick / 2), (size_x / 2, size_y / 2, thick / 2), col, tex)
    leg = rng.uniform(0.02, 0.04)
    leg_h = top_z - thick - floor_z
    for sx in (-1, 1):
        for sy in (-1, 1):
            b.box(
                "leg",
                (cx + sx * (size_x / 2 - leg), sy * (size_y / 2 - leg), floor_z + leg_h / 2),
                (leg, leg, leg_h / 2),
                col,
                tex,
            )


def _floor(b: _Builder, rng, floor_z: float) -> None:
    """Floor and the room's far wall (so distant pixels hit something, as in a real room)."""
    col = _colour(rng, 0.2, 0.6)
    b.box(
        "floor",
        (0.3, 0.0, floor_z - 0.02),
        (2.0, 2.0, 0.02),
        col,
        _texture(rng, col, ("checker", "noise", "wood"), 0.85),
    )
    wall_x = rng.uniform(1.2, 2.0)
    col = _colour(rng, 0.45, 0.9)
    b.box(
        "wall",
        (wall_x + 0.02, 0.0, floor_z + 1.25),
        (0.02, 2.0, 1.25),
        col,
        _texture(rng, col, ("noise",), 0.6),
    )


def make_table(rng: np.random.Generator, workspace_size: float = 1.0) -> Environment:
    top_z = rng.uniform(0.0, 0.25)
    floor_z = top_z - rng.uniform(0.65, 0.8)
    sx, sy = rng.uniform(0.6, 1.0), rng.uniform(0.7, 1.4)
    cx = rng.uniform(-0.1, 0.05)
    b = _Builder(rng)
    _floor(b, rng, floor_z)
    _table(b, rng, top_z, cx + 0.05, sx, sy, floor_z)  # the table reaches past the region
    hy = min(0.22, sy / 2 - 0.08)
    # Objects may roll up to 12 cm beyond where they were dropped but must stay on the table.
    keep_lo = (max(cx - 0.32, cx + 0.05 - sx / 2 + 0.02), max(-hy - 0.12, -sy / 2 + 0.02))
    keep_hi = (min(cx + 0.27, cx + 0.05 + sx / 2 - 0.02), min(hy + 0.12, sy / 2 - 0.02))
    region = Region((cx - 0.2, -hy), (cx + 0.15, hy), top_z, keep_lo=keep_lo, keep_hi=keep_hi)
    center = (cx, 0.0, top_z + 0.5 * workspace_size - 0.1)
    return Environment(
        "table",
        tuple(b.parts),
        (region,),
        center,
        (workspace_size,) * 3,
        (cx, 0.0, top_z + 0.05),
        (np.pi - 1.2, np.pi + 1.2),
        (0.5, 1.25),
        (0.55, 1.0),
        {"top_z": top_z},
    )


def make_shelf(rng: np.random.Generator, workspace_size: float = 1.0) -> Environment:
    n_boards = int(rng.integers(1, 4))
    bottom_z = rng.uniform(0.0, 0.25) if n_boards < 3 else rng.uniform(0.0, 0.1)
    gap = rng.uniform(0.24, 0.34) if n_boards < 3 else rng.uniform(0.24, 0.28)
    depth = rng.uniform(0.26, 0.32)
    width = rng.uniform(0.5, 0.75)
    front_x = -0.55 + rng.uniform(0.38, 0.45)
    thick = rng.uniform(0.015, 0.03)
    floor_z = min(bottom_z - 0.45, -0.3)
    col = _wood(rng) if rng.random() < 0.5 else _colour(rng, 0.35, 0.9)
    tex = _texture(rng, col, ("wood", "noise"), 0.7)
    b = _Builder(rng)
    _floor(b, rng, floor_z)
    cx = front_x + depth / 2
    top_z = bottom_z + n_boards * gap
    # Boards (support) and a top; base block under the lowest board down to the floor.
    b.box(
        "wall",
        (cx, 0, (floor_z + bottom_z - thick) / 2),
        (depth / 2, width / 2, (bottom_z - thick - floor_z) / 2),
        col,
        tex,
    )
    for k in range(n_boards):
        z = bottom_z + k * gap
        b.box("support", (cx, 0, z - thick / 2), (depth / 2, width / 2, thick / 2), col, tex)
    b.box("wall", (cx, 0, top_z + thick / 2), (depth / 2, width / 2 + thick, thick / 2), col, tex)
    # Side walls, back wall.
    hz = (top_z + thick - floor_z) / 2
    for s in (-1, 1):
        b.box(
            "wall",
            (cx, s * (width / 2 + thick / 2), floor_z + hz),
            (depth / 2, thick / 2, hz),
            col,
            tex,
        )
    b.box(
        "wall",
        (front_x + depth + thick / 2, 0, floor_z + hz),
        (thick / 2, width / 2 + thick, hz),
        col,
        tex,
    )
    regions = []
    for k in range(n_boards):
        z = bottom_z + k * gap
        regions.append(
            Region(
                (front_x + 0.04, -width / 2 + 0.04),
                (front_x + depth - 0.03, width / 2 - 0.04),
                z,
                gap - thick - 0.03,
            )
        )
    # Content is centred on the boards in reach (the lowest two).
    zc = bottom_z + 0.5 * min(n_boards, 2) * gap
    center = (cx, 0.0, zc)
    return Environment(
        "shelf",
        tuple(b.parts),
        tuple(regions),
        center,
        (workspace_size,) * 3,
        (cx, 0.0, zc - 0.05),
        (np.pi - 0.6, np.pi + 0.6),
        (0.05, 0.6),
        (0.8, 1.3),
        {"n_boards": n_boards, "gap": gap, "bottom_z": bottom_z},
    )


def make_container(rng: np.random.Generator, workspace_size: float = 1.0) -> Environment:
    top_z = rng.uniform(0.0, 0.15)
    floor_z = top_z - rng.uniform(0.65, 0.8)
    b = _Builder(rng)
    _floor(b, rng, floor_z)
    cx = rng.uniform(-0.1, 0.0)
    _table(b, rng, top_z, cx + 0.1, rng.uniform(0.6, 0.9), rng.uniform(0.7, 1.2), floor_z)
    ix, iy = rng.uniform(0.26, 0.38), rng.uniform(0.3, 0.45)
    wall_h = rng.uniform(0.08, 0.18)
    t = rng.uniform(0.008, 0.02)
    col = _colour(rng, 0.2, 0.9)
    tex = _texture(rng, col, ("noise",), 0.4)
    bz = top_z
    b.box("support", (cx, 0, bz + t / 2), (ix / 2 + t, iy / 2 + t, t / 2), col, tex)
    zc = bz + t + wall_h / 2
    for s in (-1, 1):
        b.box("wall", (cx + s * (ix / 2 + t / 2), 0, zc), (t / 2, iy / 2 + t, wall_h / 2), col, tex)
        b.box("wall", (cx, s * (iy / 2 + t / 2), zc), (ix / 2, t / 2, wall_h / 2), col, tex)
    region = Region(
        (cx - ix / 2 + 0.02, -iy / 2 + 0.02), (cx + ix / 2 - 0.02, iy / 2 - 0.02), bz + t
    )
    center = (cx, 0.0, bz + 0.5 * workspace_size - 0.1)
    return Environment(
        "container",
        tuple(b.parts),
        (region,),
        center,
        (workspace_size,) * 3,
        (cx, 0.0, bz + 0.05),
        (np.pi - 1.3, np.pi + 1.3),
        (0.8, 1.35),
        (0.55, 0.95),
        {"top_z": top_z, "wall_h": wall_h},
    )


_MAKERS = {"table": make_table, "shelf": make_shelf, "container": make_container}


def make_environment(
    layout: str, rng: np.random.Generator, workspace_size: float = 1.0
) -> Environment:
    """Sample one environment of ``layout`` ("table", "shelf", "container")."""
    if layout not in _MAKERS:
        raise InputError(f"Unknown layout {layout!r}. Available: {sorted(_MAKERS)} (or 'mixed').")
    return _MAKERS[layout](rng, workspace_size)
