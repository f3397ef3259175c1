"""Convex parts split where they bridge into a neighbour (real2sim.sim.trim)."""

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from real2sim.sim.trim import _depth_inside, split_parts, surface_points


def _box(lo, hi) -> trimesh.Trimesh:
    return trimesh.creation.box(bounds=np.array([lo, hi], float))


def _u_and_box():
    """A U open to the top (10 cm base, 5 cm posts; its one convex part spans its mouth) and a
    box standing in the mouth, 3-10 mm clear of the U: the meshes do not touch."""
    u = trimesh.boolean.union(
        [
            _box([-0.05, -0.02, 0.0], [0.05, 0.02, 0.01]),
            _box([-0.05, -0.02, 0.0], [-0.04, 0.02, 0.05]),
            _box([0.04, -0.02, 0.0], [0.05, 0.02, 0.05]),
        ],
        engine="manifold",
    )
    box = _box([-0.03, -0.015, 0.013], [0.03, 0.015, 0.043])
    return u, box


def _deepest(parts, pts) -> float:
    return max(float(_depth_inside(ConvexHull(p.vertices).equations, pts).max()) for p in parts)


def test_a_part_spanning_a_neighbour_is_split_around_it():
    u, box = _u_and_box()
    parts = [[u.convex_hull], [box]]
    before = _deepest(parts[0], surface_points(box))
    assert before > 0.01  # the hull of the U holds the whole box
    out, n = split_parts(parts, [u, box])
    assert n == 1 and len(out[0]) > 1
    assert _deepest(out[0], surface_points(box)) < 0.002  # nothing of the box inside any more
    assert out[1][0] is box  # a part nothing reaches into is kept as it is
    # the pieces still cover the U: every surface point of it is in (or on) some piece
    own = surface_points(u)
    eqs = [ConvexHull(p.vertices).equations for p in out[0]]
    cover = np.max([_depth_inside(e, own) for e in eqs], axis=0)
    assert cover.min() > -0.0025
    again, _ = split_parts(parts, [u, box])  # deterministic
    assert all(np.array_equal(a.vertices, b.vertices) for a, b in zip(again[0], out[0]))


def test_meshes_that_overlap_are_not_split():
    """Where the meshes themselves overlap, no split parts them: the parts stay as they are
    (the separation step moves the bodies)."""
    a = _box([0.0, 0.0, 0.0], [0.05, 0.05, 0.08])
    b = _box([0.035, 0.0, 0.0], [0.085, 0.05, 0.08])
    out, n = split_parts([[a], [b]], [a, b])
    assert n == 0 and out[0][0] is a and out[1][0] is b


def test_a_part_reaching_into_the_environment_is_split():
    """An L lying over a fixed box that stands in its corner: the L's one hull reaches into
    the box; after the split it does not, and the environment is not changed."""
    ell = trimesh.boolean.union(
        [_box([0.0, 0.0, 0.0], [0.10, 0.04, 0.01]), _box([0.0, 0.0, 0.0], [0.01, 0.04, 0.10])],
        engine="manifold",
    )
    wall = _box([0.04, 0.0, 0.04], [0.2, 0.04, 0.2])
    out, n = split_parts([[ell.convex_hull]], [ell], fixed=[wall])
    assert n == 1
    grid = np.stack(np.meshgrid(*[np.linspace(a, b, 12) for a, b in zip(*wall.bounds)]), -1)
    inside_wall = grid.reshape(-1, 3)
    assert _deepest(out[0], inside_wall) < 0.003
