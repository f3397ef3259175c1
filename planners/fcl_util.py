"""Small FCL helpers of the collision modules: transforms, broad-phase managers, padded hulls.

Every function imports ``fcl`` where it is used (the plan extra); arrays are numpy, float64,
metres, world frame unless said otherwise.
"""

from __future__ import annotations

import numpy as np

from planners.geometry import convex_from_vertices
from planners.world import SceneGeom


def transform(T: np.ndarray):
    """The ``fcl.Transform`` of a (4, 4) homogeneous transform."""
    import fcl

    return fcl.Transform(T[:3, :3], T[:3, 3])


def inflated(vertices: np.ndarray, pad: float):
    """fcl.Convex of (N, 3) geom-frame vertices pushed out by ``pad`` [m] from their centroid."""
    c = vertices.mean(0)
    d = vertices - c
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return convex_from_vertices(c + d * (1 + pad / np.maximum(n, 1e-9)))[0]


def geom_key(g: SceneGeom) -> tuple:
    """A hashable identity of a scene geom (name, kind, pose and vertices to 1 um): the same key
    in two samples means the same geometry, checked once."""
    return (g.name, g.kind, np.round(g.pose, 6).tobytes(), np.round(g.vertices, 6).tobytes())


def manager(objs):
    """A set-up ``fcl.DynamicAABBTreeCollisionManager`` of the given collision objects."""
    import fcl

    m = fcl.DynamicAABBTreeCollisionManager()
    m.registerObjects(list(objs))
    m.setup()
    return m


def managers_collide(a, b) -> bool:
    """True when anything in broad-phase manager ``a`` collides with anything in ``b``."""
    import fcl

    cd = fcl.CollisionData(request=fcl.CollisionRequest(num_max_contacts=1))
    a.collide(b, cd, fcl.defaultCollisionCallback)
    return bool(cd.result.is_collision)


def set_pose(obj, T: np.ndarray) -> None:
    """Place an ``fcl.CollisionObject`` at the (4, 4) pose ``T``."""
    obj.setRotation(T[:3, :3])
    obj.setTranslation(T[:3, 3])
