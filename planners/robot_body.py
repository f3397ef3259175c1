"""The robot's collision geometry as FCL objects: poses, bounding spheres, self-collision.

``RobotBody(robot)`` holds one ``fcl.CollisionObject`` per robot geometry (``objs``, in a
broad-phase manager ``mgr``), the bounding spheres the pairwise prefilter uses (``sph_c`` (G, 3)
centres in the geometry frames, ``sph_r`` (G,) radii [m]) and boxes about the same centres
(``box_h`` (G, 3) half extents in the geometry frames), and the indices of the links that are
not rigid with the tool frame (``nonhand``: the ones the held target can hit). ``hand_collides_at``
places the open hand alone at a tool pose (no IK).
"""

from __future__ import annotations

import numpy as np

from planners.fcl_util import manager, set_pose
from planners.prefilter import Obstacles, bounding_sphere, box_half_extents
from planners.robot import Robot


class RobotBody:
    """Collision objects and bounding volumes of ``robot``'s geometries."""

    def __init__(self, robot: Robot):
        import fcl

        self.robot = robot
        self.objs = [fcl.CollisionObject(g.geometry, fcl.Transform()) for g in robot.geoms]
        self.mgr = manager(self.objs)
        self.radius = np.array([g.radius for g in robot.geoms])  # (G,) about the origin [m]
        sph = [bounding_sphere(g.kind, g.size, g.radius) for g in robot.geoms]
        self.sph_c = np.array([c for c, _ in sph])  # (G, 3) sphere centres, geometry frames
        self.sph_r = np.array([r for _, r in sph])  # (G,) radii [m]
        # (G, 3) half extents [m] of boxes about the sphere centres, geometry frames
        self.box_h = np.array([box_half_extents(g.kind, g.size, g.radius) for g in robot.geoms])
        pairs = robot.self_pairs.reshape(-1, 2)
        self.pairs = pairs  # (P, 2) SRDF-enabled self-collision pairs
        self.pair_r2 = (self.sph_r[pairs[:, 0]] + self.sph_r[pairs[:, 1]]) ** 2
        hand = set(robot.spec.hand_links)
        self.nonhand = np.array(
            [i for i, g in enumerate(robot.geoms) if g.link not in hand], dtype=int
        )
        self._hand_rel = None  # hand geometry relative to the tool frame (hand_collides_at)

    def place(self, P: np.ndarray) -> None:
        """Set every object to the (G, 4, 4) geometry poses ``P`` and update the manager."""
        for o, T in zip(self.objs, P):
            set_pose(o, T)
        self.mgr.update()

    def self_collides(self, P: np.ndarray, held_parts: list[list] | None) -> bool:
        """True if any SRDF-enabled link pair collides at the placed poses ``P`` (G, 4, 4), or
        (``held_parts``: ``HeldTarget.parts``, placed) a held part collides with a non-hand
        link."""
        import fcl

        pairs = self.robot.self_pairs
        c = P[:, :3, 3]
        d = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1)
        near = pairs[d < self.radius[pairs[:, 0]] + self.radius[pairs[:, 1]]]
        req = fcl.CollisionRequest()
        for a, b in near:
            if fcl.collide(self.objs[a], self.objs[b], req, fcl.CollisionResult()):
                return True
        for items in held_parts or ():
            for o, _, rad in items:
                pos = o.getTranslation()
                dd = np.linalg.norm(c[self.nonhand] - pos, axis=1)
                for i in self.nonhand[dd < self.radius[self.nonhand] + rad]:
                    if fcl.collide(o, self.objs[i], req, fcl.CollisionResult()):
                        return True
        return False

    def hand_collides_at(self, T_tcp: np.ndarray, obstacles: Obstacles) -> bool:
        """True when the open hand (the links rigid with the tool frame: ``hand_links``) placed
        with its tool frame at ``T_tcp`` (4, 4, world) collides with ``obstacles``."""
        import fcl

        robot = self.robot
        if self._hand_rel is None:
            P = robot.geom_poses(robot.home)
            inv = np.linalg.inv(robot.tcp_pose_of_geom_poses())
            hand = set(robot.spec.hand_links)
            idx = np.array([i for i, g in enumerate(robot.geoms) if g.link in hand], int)
            objs = [fcl.CollisionObject(robot.geoms[i].geometry, fcl.Transform()) for i in idx]
            self._hand_rel = (idx, inv @ P[idx], objs)
        idx, rel, objs = self._hand_rel
        P = np.asarray(T_tcp, np.float64) @ rel  # (H, 4, 4) hand geometry poses, world
        centres = np.einsum("gij,gj->gi", P[:, :3, :3], self.sph_c[idx]) + P[:, :3, 3]
        req = fcl.CollisionRequest()
        placed = set()
        for i, o in obstacles.near(centres, self.sph_r[idx]):
            if i not in placed:
                set_pose(objs[i], P[i])
                placed.add(i)
            if fcl.collide(objs[i], o, req, fcl.CollisionResult()) > 0:
                return True
        return False
