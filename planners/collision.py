"""State validity of a robot against K scene samples at once (robust and chance-constrained).

A state is valid when the robot is free of self-collision and, in at least ``min_valid`` of the
K samples, free of collision with that sample's geometry (all K by default). Geometry shared by
every sample (same name, shape and pose) is checked once in a common broad-phase manager; only
what differs is checked per sample, so K identical samples cost about as much as one.

Modes: "free" (the target is an obstacle; the hand is open), "attached" (the target moves with
the tool frame and is checked against everything else), "lift" (attached, but contacts between the
target and what it rested on at the grasp are allowed: used for the first centimetres of lift).

The held target is checked inflated by ``attached_padding``, except against the geometry that the
inflated target already touches at the grasp (its support, a back wall or a neighbour closer than
the padding): the grasp state cannot give it a margin it does not have, so against those the
target is checked as it is (in "attached" mode; in "lift" mode not at all).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from planners.errors import PlanningError
from planners.geometry import convex_from_vertices
from planners.robot import Robot
from planners.world import SceneGeom, SceneSample

log = logging.getLogger(__name__)

MODES = ("free", "attached", "lift")


@dataclass(frozen=True)
class CheckerConfig:
    """Validity settings.

    Attributes:
        delta: allowed fraction of samples in collision (chance constraint); 0 = robust in all K.
        touch_margin: distance [m] below which a world geom counts as supporting / touching the
            target at grasp time (those contacts are allowed in "lift" mode only).
        attached_padding: the held target is checked inflated by this much [m] (each hull vertex
            pushed out from the centre): margin for its unseen shape and for slip in the grasp.
    """

    delta: float = 0.0
    touch_margin: float = 0.002
    attached_padding: float = 0.01

    def __post_init__(self):
        if not 0.0 <= self.delta < 1.0:
            raise PlanningError(f"delta must be in [0, 1), got {self.delta}.")


def _tf(T: np.ndarray):
    import fcl

    return fcl.Transform(T[:3, :3], T[:3, 3])


def _inflated(vertices: np.ndarray, pad: float):
    """fcl.Convex of (N, 3) geom-frame vertices pushed out by ``pad`` [m] from their centroid."""
    c = vertices.mean(0)
    d = vertices - c
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return convex_from_vertices(c + d * (1 + pad / np.maximum(n, 1e-9)))[0]


def _geom_key(g: SceneGeom) -> tuple:
    return (g.name, g.kind, np.round(g.pose, 6).tobytes(), np.round(g.vertices, 6).tobytes())


def _manager(objs):
    import fcl

    m = fcl.DynamicAABBTreeCollisionManager()
    m.registerObjects(list(objs))
    m.setup()
    return m


class CollisionChecker:
    """Collision and clearance queries of ``robot`` in K ``samples`` with one named ``target``.

    ``state_valid(q)`` is what the planners call; ``sample_collisions(q)`` gives the (K,) bool
    per-sample result; ``clearance(q)`` the (K,) distances [m] to everything but the target.
    """

    def __init__(
        self,
        robot: Robot,
        samples: list[SceneSample],
        target: str | None = None,
        config: CheckerConfig = CheckerConfig(),
    ):
        import fcl

        if not samples:
            raise PlanningError("At least one scene sample is needed.")
        self.robot, self.samples, self.target, self.config = robot, samples, target, config
        self.K = len(samples)
        self.allowed = math.floor(config.delta * self.K + 1e-9)
        self.robot_objs = [fcl.CollisionObject(g.geometry, fcl.Transform()) for g in robot.geoms]
        self.robot_mgr = _manager(self.robot_objs)
        self._radius = np.array([g.radius for g in robot.geoms])
        hand = set(robot.spec.hand_links)
        self._nonhand = np.array(
            [i for i, g in enumerate(robot.geoms) if g.link not in hand], dtype=int
        )
        self._objs: dict[tuple, object] = {}
        self._layer_cache: dict[tuple, list] = {}
        self._union_cache: dict[tuple, list] = {}
        self.mode = "free"
        self._attached: list[list] = []  # per sample: list of (CollisionObject, T_tcp_geom, radius)
        self._attached_mgrs: list = []
        self._exact: list[
            list
        ] = []  # per sample: the unpadded target, (CollisionObject, T_tcp_geom)
        self._exact_mgrs: list = []
        self._touch_mgrs: list = []  # per sample: manager of the geoms touched at the grasp
        self._touch: list[set] = [set() for _ in samples]
        self.n_checks = 0
        self._geom_poses = None
        self._aabbs: dict[tuple, tuple] = {}

    # ------------------------------------------------------------------ obstacle layers
    def _obj(self, g: SceneGeom):
        import fcl

        k = _geom_key(g)
        if k not in self._objs:
            self._objs[k] = fcl.CollisionObject(g.geometry, _tf(g.pose))
        return self._objs[k]

    def _obstacles(self, k: int, mode: str) -> list[SceneGeom]:
        s = self.samples[k]
        if mode == "free" or self.target is None:
            return list(s.geoms)
        gs = [g for g in s.geoms if g.body != self.target]
        if mode == "lift":
            gs = [g for g in gs if g.name not in self._touch[k]]
        return gs

    def _layer_key(self, mode: str) -> tuple:
        return (mode, tuple(sorted(map(frozenset, self._touch))) if mode == "lift" else ())

    def layers(self, mode: str) -> list[list]:
        """Per sample, the broad-phase managers to check in ``mode`` ([common, own] or fewer)."""
        key = self._layer_key(mode)
        if key in self._layer_cache:
            return self._layer_cache[key]
        sets = [{_geom_key(g): g for g in self._obstacles(k, mode)} for k in range(self.K)]
        common = set.intersection(*(set(s) for s in sets)) if sets else set()
        common_mgr = _manager(self._obj(sets[0][c]) for c in sorted(common)) if common else None
        own_cache: dict[frozenset, object] = {}
        out = []
        union: dict[tuple, SceneGeom] = {}
        for s in sets:
            own = frozenset(set(s) - common)
            if own and own not in own_cache:
                own_cache[own] = _manager(self._obj(s[c]) for c in sorted(own))
            out.append([m for m in (common_mgr, own_cache.get(own)) if m is not None])
            union.update({c: s[c] for c in own})
        self._layer_cache[key] = out
        # robust mode: the robot is free in every sample iff it is free of the union of them
        union_mgr = _manager(self._obj(union[c]) for c in sorted(union)) if union else None
        self._union_cache[key] = [m for m in (common_mgr, union_mgr) if m is not None]
        return out

    def union_layers(self, mode: str) -> list:
        """The managers whose union is every sample's obstacles in ``mode`` (shared geometry
        once, plus every sample's own geometry): the robot is collision-free in all K samples
        iff it is free of these."""
        key = self._layer_key(mode)
        if key not in self._union_cache:
            self.layers(mode)
        return self._union_cache[key]

    # ------------------------------------------------------------------ attach / detach
    def attach(self, q_grasp: np.ndarray) -> None:
        """Attach each sample's target rigidly to the tool frame at grasp configuration q_grasp."""
        import fcl

        if self.target is None:
            raise PlanningError("No target to attach: the checker was built without one.")
        T_w_tcp = self.robot.tcp_pose(q_grasp)
        inv = np.linalg.inv(T_w_tcp)
        self._attached, self._attached_mgrs, self._touch = [], [], []
        self._exact, self._exact_mgrs, self._touch_mgrs = [], [], []
        for k, s in enumerate(self.samples):
            items, exact = [], []
            for g in s.object_geoms(self.target):
                geom = g.geometry
                if self.config.attached_padding > 0 and len(g.vertices) >= 4:
                    geom = _inflated(g.vertices, self.config.attached_padding)
                o = fcl.CollisionObject(geom, _tf(g.pose))
                rad = float(np.linalg.norm(g.vertices, axis=1).max()) + self.config.attached_padding
                items.append((o, inv @ g.pose, rad))
                exact.append((fcl.CollisionObject(g.geometry, _tf(g.pose)), inv @ g.pose))
            self._attached.append(items)
            self._attached_mgrs.append(_manager(o for o, _, _ in items))
            self._exact.append(exact)
            self._exact_mgrs.append(_manager(o for o, _ in exact))
            touch, touched = set(), []
            for g in s.other_geoms(self.target):
                for o, _, _ in items:  # inflated: what is within the padding counts as touching
                    d = fcl.distance(o, self._obj(g), fcl.DistanceRequest(), fcl.DistanceResult())
                    if d < self.config.touch_margin:
                        touch.add(g.name)
                        touched.append(self._obj(g))
                        break
            self._touch.append(touch)
            self._touch_mgrs.append(_manager(touched) if touched else None)
        log.debug("attached %s; touching at grasp: %s", self.target, self._touch)
        self.mode = "attached"

    def detach(self) -> None:
        self._attached, self._attached_mgrs, self.mode = [], [], "free"
        self._exact, self._exact_mgrs, self._touch_mgrs = [], [], []

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise PlanningError(f"Unknown checker mode {mode!r}. Modes: {list(MODES)}")
        if mode != "free" and not self._attached:
            raise PlanningError(
                f"Mode {mode!r} needs an attached target: call attach(q_grasp) first."
            )
        self.mode = mode

    # ------------------------------------------------------------------ queries
    def _update(self, q: np.ndarray) -> None:
        P = self.robot.geom_poses(q)
        for o, T in zip(self.robot_objs, P):
            o.setRotation(T[:3, :3])
            o.setTranslation(T[:3, 3])
        self.robot_mgr.update()
        self._geom_poses = P
        if self.mode != "free":
            T_tcp = self.robot.tcp_pose_of_geom_poses()
            for items, mgr in zip(self._attached, self._attached_mgrs):
                for o, T_rel, _ in items:
                    T = T_tcp @ T_rel
                    o.setRotation(T[:3, :3])
                    o.setTranslation(T[:3, 3])
                mgr.update()
            if self.mode == "attached":  # the exact target only where it touched something
                for items, mgr, touch in zip(self._exact, self._exact_mgrs, self._touch_mgrs):
                    if touch is None:
                        continue
                    for o, T_rel in items:
                        T = T_tcp @ T_rel
                        o.setRotation(T[:3, :3])
                        o.setTranslation(T[:3, 3])
                    mgr.update()

    def self_collision(self, q: np.ndarray | None = None) -> bool:
        """True if any SRDF-enabled link pair collides (at q, or at the last updated state)."""
        import fcl

        if q is not None:
            self._update(q)
        P, pairs = self._geom_poses, self.robot.self_pairs
        c = P[:, :3, 3]
        d = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1)
        near = pairs[d < self._radius[pairs[:, 0]] + self._radius[pairs[:, 1]]]
        req = fcl.CollisionRequest()
        for a, b in near:
            if fcl.collide(self.robot_objs[a], self.robot_objs[b], req, fcl.CollisionResult()):
                return True
        if self.mode != "free" and self._attached:
            for items in self._attached:
                for o, _, rad in items:
                    pos = o.getTranslation()
                    dd = np.linalg.norm(c[self._nonhand] - pos, axis=1)
                    for i in self._nonhand[dd < self._radius[self._nonhand] + rad]:
                        if fcl.collide(o, self.robot_objs[i], req, fcl.CollisionResult()):
                            return True
        return False

    def _collides(self, a, b) -> bool:
        import fcl

        cd = fcl.CollisionData(request=fcl.CollisionRequest(num_max_contacts=1))
        a.collide(b, cd, fcl.defaultCollisionCallback)
        return bool(cd.result.is_collision)

    def sample_collisions(self, q: np.ndarray, stop_after: int | None = None) -> np.ndarray:
        """(K,) bool: robot (and attached target) in collision in each sample at q.

        Self-collision marks every sample. With ``stop_after``, stops once that many samples
        collide (the rest are left False).
        """
        self.n_checks += 1
        self._update(q)
        hit = np.zeros(self.K, dtype=bool)
        if self.self_collision():
            hit[:] = True
            return hit
        memo: dict[tuple[int, int], bool] = {}
        layers = self.layers(self.mode)
        target_layers = self._target_layers()
        for k in range(self.K):
            for m in layers[k]:
                key = (id(self.robot_mgr), id(m))
                if key not in memo:
                    memo[key] = self._collides(self.robot_mgr, m)
                if memo[key]:
                    hit[k] = True
                    break
            if not hit[k] and self.mode != "free":
                hit[k] = self._target_collides(k, target_layers[k])
            if stop_after is not None and hit.sum() >= stop_after:
                break
        return hit

    def _target_layers(self) -> list[list]:
        """Per sample, what the padded held target is checked against in the current mode:
        in "attached" mode everything but what it touched at the grasp (the "lift" layers)."""
        return self.layers("lift" if self.mode == "attached" else self.mode)

    def _target_collides(self, k: int, layers_k: list) -> bool:
        """The held target of sample k (updated by ``_update``) against that sample's obstacles:
        padded against ``layers_k``, exact against what it touched at the grasp."""
        am = self._attached_mgrs[k]
        if any(self._collides(am, m) for m in layers_k):
            return True
        if self.mode == "attached" and self._touch_mgrs[k] is not None:
            return self._collides(self._exact_mgrs[k], self._touch_mgrs[k])
        return False

    def state_valid(self, q: np.ndarray) -> bool:
        """Valid when at most ``floor(delta K)`` samples collide (all K collision-free by default).

        Robust mode (``delta`` = 0) checks the robot once against the union of the samples'
        obstacles (``union_layers``) instead of K times; the held target, whose shape differs
        between samples, is still checked per sample against that sample's obstacles."""
        if not self.robot.within_limits(q):
            return False
        if self.allowed > 0:
            return int(self.sample_collisions(q, stop_after=self.allowed + 1).sum()) <= self.allowed
        self.n_checks += 1
        self._update(q)
        if self.self_collision():
            return False
        if any(self._collides(self.robot_mgr, m) for m in self.union_layers(self.mode)):
            return False
        if self.mode != "free":
            target_layers = self._target_layers()
            return not any(self._target_collides(k, target_layers[k]) for k in range(self.K))
        return True

    def _aabb(self, g: SceneGeom) -> tuple[np.ndarray, np.ndarray]:
        """World AABB of a scene geom (infinite for a plane)."""
        k = _geom_key(g)
        box = self._aabbs.get(k)
        if box is None:
            v = g.world_vertices()
            box = (v.min(0), v.max(0)) if len(v) else (np.full(3, -np.inf), np.full(3, np.inf))
            self._aabbs[k] = box
        return box

    def collisions(self, q: np.ndarray) -> list[dict]:
        """What collides at ``q`` in the current mode, for messages (not a validity check: it
        does not count in ``n_checks``, and is slower). One entry per colliding pair:
        ``{"robot": link | "held <target>", "obstacle": body (or link, for self-collision),
        "geom": scene geom name or None, "samples": [k, ...], "partial_samples": bool}``,
        in the order robot links, held target; self-collisions first."""
        import fcl

        self._update(q)
        req = fcl.CollisionRequest()
        hit = lambda a, b: fcl.collide(a, b, req, fcl.CollisionResult()) > 0
        found: dict[tuple, list[int]] = {}
        every = list(range(self.K))
        links = [g.link for g in self.robot.geoms]
        held = f"held {self.target}"
        for a, b in self.robot.self_pairs:
            if hit(self.robot_objs[a], self.robot_objs[b]):
                found.setdefault((links[a], links[b], None), []).extend(every)
        if self.mode != "free":
            for k, items in enumerate(self._attached):
                for o, _, _ in items:
                    for i in self._nonhand:
                        if hit(o, self.robot_objs[i]):
                            found.setdefault((held, links[i], None), []).append(k)
        P = self._geom_poses
        centres, radii = P[:, :3, 3], self._radius

        def near(c, r, g):
            lo, hi = self._aabb(g)
            return np.linalg.norm(np.clip(c, lo, hi) - c) <= r

        for k in range(self.K):
            for g in self._obstacles(k, self.mode):
                o = self._obj(g)
                for i in range(len(self.robot_objs)):
                    if near(centres[i], radii[i], g) and hit(self.robot_objs[i], o):
                        found.setdefault((links[i], g.body, g.name), []).append(k)
            if self.mode == "free":
                continue
            # the padded target against what it did not touch at the grasp; in "attached"
            # mode the exact target against what it touched
            against = [(self._attached[k], self._obstacles(k, "lift"))]
            if self.mode == "attached":
                touched = [
                    g for g in self.samples[k].other_geoms(self.target) if g.name in self._touch[k]
                ]
                against.append(([(o, T, 0.0) for o, T in self._exact[k]], touched))
            for items, geoms in against:
                for o, _, rad in items:
                    c = np.asarray(o.getTranslation())
                    for g in geoms:
                        if (rad == 0.0 or near(c, rad, g)) and hit(o, self._obj(g)):
                            found.setdefault((held, g.body, g.name), []).append(k)
        return [
            {
                "robot": r,
                "obstacle": ob,
                "geom": gn,
                "samples": sorted(set(ks)),
                "partial_samples": len(set(ks)) < self.K,
            }
            for (r, ob, gn), ks in found.items()
        ]

    def clearance(self, q: np.ndarray) -> np.ndarray:
        """(K,) minimum distance [m] of the robot (and the attached target) to everything in each
        sample except the target itself (and, in "lift" mode, what the target stood on); 0 where
        in collision."""
        import fcl

        mode = self.mode
        self._update(q)
        layers = self.layers(
            ("lift" if mode == "lift" else "attached") if self.target is not None else "free"
        )
        out = np.full(self.K, np.inf)
        for k in range(self.K):
            movers = [self.robot_mgr] + ([self._attached_mgrs[k]] if mode != "free" else [])
            for mv in movers:
                for m in layers[k]:
                    dd = fcl.DistanceData()
                    mv.distance(m, dd, fcl.defaultDistanceCallback)
                    out[k] = min(out[k], max(0.0, dd.result.min_distance))
        return out
