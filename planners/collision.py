"""State validity of a robot against K scene samples at once (robust and chance-constrained).

A state is valid when the robot is free of self-collision and, in at least ``min_valid`` of the
K samples, free of collision with that sample's geometry (all K by default). Geometry shared by
every sample (same name, shape and pose) is checked once in a common broad-phase manager; only
what differs is checked per sample, so K identical samples cost about as much as one.

Robust queries (``delta`` = 0: ``state_valid``, and ``sample_collisions`` whenever nothing
collides) go pair by pair instead: bounding spheres of the robot's geometries and of the held
target's parts (all K samples' at once) are tested against the obstacles' AABBs in a few array
operations, and only the pairs they cannot separate go to FCL's narrow phase (only those
geometries' poses are set). The answer is the managers' (``state_valid_managers``,
``sample_collisions_managers``; tests check they agree); most states near a shelf leave 0-5
pairs to test. ``hand_collides_at`` checks the open hand alone at a tool pose (no IK).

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
import time
from dataclasses import dataclass

import numpy as np

from planners.errors import PlanningError
from planners.geometry import convex_from_vertices
from planners.prefilter import Obstacles, bounding_sphere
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
        sph = [bounding_sphere(g.kind, g.size, g.radius) for g in robot.geoms]
        self._sph_c = np.array([c for c, _ in sph])  # (G, 3) sphere centres, geometry frames
        self._sph_r = np.array([r for _, r in sph])  # (G,) radii [m]
        pairs = robot.self_pairs.reshape(-1, 2)
        self._pair_r2 = (self._sph_r[pairs[:, 0]] + self._sph_r[pairs[:, 1]]) ** 2
        self._obstacle_sets: dict[tuple, Obstacles] = {}
        self._attached_sph: list[list] = []  # per sample: (centre (3,) geom frame, r padded, r)
        self._touch_geoms: list = []  # per sample: the scene geoms the target touched
        self._held_cache: dict = {}
        self._hand_rel = None  # hand geometry relative to the tool frame (hand_collides_at)
        self._touch_key = None  # what the target touched at the grasp, as a layer key
        self._attachments = 0  # attach() calls: keys the cache of the held target's arrays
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
        self.check_seconds = 0.0  # wall time inside state_valid / sample_collisions [s]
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
        if mode != "lift":
            return (mode, ())
        if self._touch_key is None:  # reset by attach
            self._touch_key = tuple(sorted(map(frozenset, self._touch)))
        return (mode, self._touch_key)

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
        self._attached_sph, self._touch_geoms = [], []
        self._touch_key, self._attachments = None, self._attachments + 1
        for k, s in enumerate(self.samples):
            items, exact, spheres = [], [], []
            for g in s.object_geoms(self.target):
                geom = g.geometry
                if self.config.attached_padding > 0 and len(g.vertices) >= 4:
                    geom = _inflated(g.vertices, self.config.attached_padding)
                o = fcl.CollisionObject(geom, _tf(g.pose))
                rad = float(np.linalg.norm(g.vertices, axis=1).max()) + self.config.attached_padding
                items.append((o, inv @ g.pose, rad))
                exact.append((fcl.CollisionObject(g.geometry, _tf(g.pose)), inv @ g.pose))
                v = np.asarray(g.vertices, np.float64).reshape(-1, 3)
                c = (v.min(0) + v.max(0)) / 2 if len(v) else np.zeros(3)
                r = float(np.linalg.norm(v - c, axis=1).max()) + 1e-6 if len(v) else np.inf
                spheres.append((c, r + self.config.attached_padding, r))
            self._attached.append(items)
            self._attached_sph.append(spheres)
            self._attached_mgrs.append(_manager(o for o, _, _ in items))
            self._exact.append(exact)
            self._exact_mgrs.append(_manager(o for o, _ in exact))
            touch, touched, touched_geoms = set(), [], []
            for g in s.other_geoms(self.target):
                for o, _, _ in items:  # inflated: what is within the padding counts as touching
                    d = fcl.distance(o, self._obj(g), fcl.DistanceRequest(), fcl.DistanceResult())
                    if d < self.config.touch_margin:
                        touch.add(g.name)
                        touched.append(self._obj(g))
                        touched_geoms.append(g)
                        break
            self._touch.append(touch)
            self._touch_geoms.append(touched_geoms)
            self._touch_mgrs.append(_manager(touched) if touched else None)
        log.debug("attached %s; touching at grasp: %s", self.target, self._touch)
        self.mode = "attached"

    def detach(self) -> None:
        self._attached, self._attached_mgrs, self.mode = [], [], "free"
        self._exact, self._exact_mgrs, self._touch_mgrs = [], [], []
        self._attached_sph, self._touch_geoms = [], []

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
        t = time.perf_counter()
        try:
            return self._sample_collisions(q, stop_after)
        finally:
            self.check_seconds += time.perf_counter() - t

    def _sample_collisions(self, q: np.ndarray, stop_after: int | None) -> np.ndarray:
        if self._free_everywhere(q):  # free of every sample's obstacles: no sample collides
            return np.zeros(self.K, dtype=bool)
        return self.sample_collisions_managers(q, stop_after)

    def sample_collisions_managers(
        self, q: np.ndarray, stop_after: int | None = None
    ) -> np.ndarray:
        """``sample_collisions`` through the broad-phase managers, sample by sample (the
        reference the pairwise prefiltered check must agree with)."""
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
        t = time.perf_counter()
        try:
            return self._state_valid(q)
        finally:
            self.check_seconds += time.perf_counter() - t

    def _state_valid(self, q: np.ndarray) -> bool:
        if not self.robot.within_limits(q):
            return False
        if self.allowed == 0:
            return self._free_everywhere(q)
        return self.state_valid_managers(q)

    def _obstacle_set(self, mode: str, k: int | None) -> Obstacles:
        """The obstacles of sample ``k`` in ``mode`` (``k`` None: of all samples, each geom
        shared by several samples once) as an ``Obstacles`` prefilter set (cached; "lift"
        depends on what the target touched at the grasp)."""
        key = (self._layer_key(mode), k)
        if key not in self._obstacle_sets:
            ks = range(self.K) if k is None else (k,)
            geoms = {_geom_key(g): g for i in ks for g in self._obstacles(i, mode)}
            self._obstacle_sets[key] = Obstacles(
                [(geoms[c], self._obj(geoms[c])) for c in sorted(geoms)]
            )
        return self._obstacle_sets[key]

    def _free_everywhere(self, q: np.ndarray) -> bool:
        """True when the robot (and the held target) at ``q`` collides in no sample: the same
        answer as ``state_valid_managers`` with ``delta`` = 0 (joint limits aside), found
        pair by pair. Bounding spheres of the robot's geometries (and of the held target's
        parts) are tested against the obstacles' AABBs first; only the pairs they cannot
        separate go to FCL's narrow phase, and only those geometries' poses are set."""
        import fcl

        self.n_checks += 1
        P = self.robot.geom_poses(q)
        self._geom_poses = P
        centres = np.einsum("gij,gj->gi", P[:, :3, :3], self._sph_c) + P[:, :3, 3]
        objs, synced = self.robot_objs, set()

        def robot_obj(i):
            if i not in synced:
                objs[i].setRotation(P[i, :3, :3])
                objs[i].setTranslation(P[i, :3, 3])
                synced.add(i)
            return objs[i]

        req = fcl.CollisionRequest()
        hit = lambda a, b: fcl.collide(a, b, req, fcl.CollisionResult()) > 0
        pairs = self.robot.self_pairs.reshape(-1, 2)
        d = centres[pairs[:, 0]] - centres[pairs[:, 1]]
        for a, b in pairs[np.einsum("pk,pk->p", d, d) <= self._pair_r2].tolist():
            if hit(robot_obj(a), robot_obj(b)):
                return False
        for i, o in self._obstacle_set(self.mode, None).near(centres, self._sph_r):
            if hit(robot_obj(i), o):
                return False
        if self.mode == "free":
            return True
        return not self._held_collides(P, centres, robot_obj, hit)

    def hand_collides_at(self, T_tcp: np.ndarray) -> bool:
        """True when the open hand (the links rigid with the tool frame: ``hand_links``) placed
        with its tool frame at ``T_tcp`` (4, 4, world) collides with the obstacles of any sample
        ("free" mode: the target included). Needs no IK: a grasp whose hand collides fails at
        every arm configuration that reaches it. Not counted in ``n_checks``."""
        import fcl

        if self._hand_rel is None:
            P = self.robot.geom_poses(self.robot.home)
            inv = np.linalg.inv(self.robot.tcp_pose_of_geom_poses())
            hand = set(self.robot.spec.hand_links)
            idx = np.array([i for i, g in enumerate(self.robot.geoms) if g.link in hand], int)
            objs = [fcl.CollisionObject(self.robot.geoms[i].geometry, fcl.Transform()) for i in idx]
            self._hand_rel = (idx, inv @ P[idx], objs)
        idx, rel, objs = self._hand_rel
        P = np.asarray(T_tcp, np.float64) @ rel  # (H, 4, 4) hand geometry poses, world
        centres = np.einsum("gij,gj->gi", P[:, :3, :3], self._sph_c[idx]) + P[:, :3, 3]
        req = fcl.CollisionRequest()
        placed = set()
        for i, o in self._obstacle_set("free", None).near(centres, self._sph_r[idx]):
            if i not in placed:
                objs[i].setRotation(P[i, :3, :3])
                objs[i].setTranslation(P[i, :3, 3])
                placed.add(i)
            if fcl.collide(objs[i], o, req, fcl.CollisionResult()) > 0:
                return True
        return False

    def _held_arrays(self, mode: str) -> dict:
        """The held target's parts of all samples stacked for ``_held_collides`` (cached per
        attachment and mode): T_rel (S, 4, 4) part-to-tool transforms, centre (S, 3) sphere
        centres in the part frames, r_pad / r (S,) padded / exact radii [m], the FCL objects,
        and per part the obstacles it is checked against as masks over the union sets
        (``world``: what it did not touch at the grasp; ``touched``: what it touched)."""
        key = (mode, self._attachments)
        if self._held_cache.get("key") == key:
            return self._held_cache
        parts = [
            (k, it, sp, ex)
            for k in range(self.K)
            for it, sp, ex in zip(self._attached[k], self._attached_sph[k], self._exact[k])
        ]
        target_mode = "lift" if mode == "attached" else mode
        world = self._obstacle_set(target_mode, None)
        own = [set(map(id, self._obstacle_set(target_mode, k).objs)) for k in range(self.K)]
        touched = Obstacles(
            [(g, self._obj(g)) for k in range(self.K) for g in self._touch_geoms[k]]
        )
        t_own = [{id(self._obj(g)) for g in self._touch_geoms[k]} for k in range(self.K)]
        self._held_cache = {
            "key": key,
            "T_rel": np.array([it[1] for _, it, _, _ in parts]).reshape(-1, 4, 4),
            "centre": np.array([sp[0] for _, _, sp, _ in parts]).reshape(-1, 3),
            "r_pad": np.array([sp[1] for _, _, sp, _ in parts]),
            "r": np.array([sp[2] for _, _, sp, _ in parts]),
            "objs": [it[0] for _, it, _, _ in parts],
            "exact": [ex[0] for _, _, _, ex in parts],
            "world": world,
            "world_mask": np.array(
                [[id(o) in own[k] for o in world.objs] for k, _, _, _ in parts], bool
            ).reshape(len(parts), -1),
            "touched": touched,
            "touched_mask": np.array(
                [[id(o) in t_own[k] for o in touched.objs] for k, _, _, _ in parts], bool
            ).reshape(len(parts), -1),
        }
        return self._held_cache

    def _held_collides(self, P, centres, robot_obj, hit) -> bool:
        """The held target of any sample (at the poses ``P`` of ``_free_everywhere``) against
        the arm's non-hand links and that sample's obstacles: padded against what it did not
        touch at the grasp, exact (in "attached" mode) against what it touched. All samples'
        parts are prefiltered at once (bounding spheres against AABBs, masked per sample)."""
        h = self._held_arrays(self.mode)
        T = self.robot.tcp_pose_of_geom_poses() @ h["T_rel"]  # (S, 4, 4) part poses, world
        ctr = np.einsum("sij,sj->si", T[:, :3, :3], h["centre"]) + T[:, :3, 3]
        placed = set()

        def part(s, objs):
            if (s, id(objs)) not in placed:
                objs[s].setRotation(T[s, :3, :3])
                objs[s].setTranslation(T[s, :3, 3])
                placed.add((s, id(objs)))
            return objs[s]

        nh = self._nonhand
        d = ctr[:, None, :] - centres[nh][None]
        close = np.einsum("sgk,sgk->sg", d, d) <= (h["r_pad"][:, None] + self._sph_r[nh]) ** 2
        for s, g in zip(*np.nonzero(close)):
            if hit(part(s, h["objs"]), robot_obj(nh[g])):
                return True
        for s, o in h["world"].near(ctr, h["r_pad"], h["world_mask"]):
            if hit(part(s, h["objs"]), o):
                return True
        if self.mode == "attached":
            for s, o in h["touched"].near(ctr, h["r"], h["touched_mask"]):
                if hit(part(s, h["exact"]), o):
                    return True
        return False

    def state_valid_managers(self, q: np.ndarray) -> bool:
        """``state_valid`` through the broad-phase managers (the reference the pairwise
        ``_free_everywhere`` must agree with; used when ``delta`` > 0)."""
        if not self.robot.within_limits(q):
            return False
        if self.allowed > 0:
            hit = self._sample_collisions(q, stop_after=self.allowed + 1)
            return int(hit.sum()) <= self.allowed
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
