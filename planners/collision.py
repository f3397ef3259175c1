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

The pieces: ``planners.robot_body`` (the robot's FCL objects, self-collision, the hand alone),
``planners.obstacle_layers`` (each mode's obstacles per sample, shared and cached),
``planners.held_target`` (the held target of each sample), ``planners.collision_report`` (what
collides with what, for messages); this module answers the validity queries with them.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from planners.collision_report import list_collisions
from planners.errors import PlanningError
from planners.fcl_util import managers_collide, set_pose
from planners.held_target import HeldTarget
from planners.obstacle_layers import ObstacleLayers
from planners.robot import Robot
from planners.robot_body import RobotBody
from planners.world import SceneSample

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
        if not samples:
            raise PlanningError("At least one scene sample is needed.")
        self.robot, self.samples, self.target, self.config = robot, samples, target, config
        self.K = len(samples)
        self.allowed = math.floor(config.delta * self.K + 1e-9)
        self.body = RobotBody(robot)
        self.obstacle_layers = ObstacleLayers(samples, target)
        self.held: HeldTarget | None = None  # set by attach
        self.mode = "free"
        self.n_checks = 0
        self.check_seconds = 0.0  # wall time inside state_valid / sample_collisions [s]
        self._geom_poses = None

    @property
    def _touch(self) -> list[set]:
        """Per sample, the names of the geoms the held target touched at the grasp."""
        return self.obstacle_layers.touch

    # ------------------------------------------------------------------ obstacle layers
    def layers(self, mode: str) -> list[list]:
        """Per sample, the broad-phase managers to check in ``mode`` ([common, own] or fewer)."""
        return self.obstacle_layers.layers(mode)

    def union_layers(self, mode: str) -> list:
        """The managers whose union is every sample's obstacles in ``mode`` (shared geometry
        once, plus every sample's own geometry): the robot is collision-free in all K samples
        iff it is free of these."""
        return self.obstacle_layers.union_layers(mode)

    # ------------------------------------------------------------------ attach / detach
    def attach(self, q_grasp: np.ndarray) -> None:
        """Attach each sample's target rigidly to the tool frame at grasp configuration q_grasp."""
        if self.target is None:
            raise PlanningError("No target to attach: the checker was built without one.")
        c = self.config
        self.held = HeldTarget(
            self.samples,
            self.target,
            self.robot.tcp_pose(q_grasp),
            c.attached_padding,
            c.touch_margin,
            self.obstacle_layers,
        )
        self.obstacle_layers.set_touch(self.held.touch)
        log.debug("attached %s; touching at grasp: %s", self.target, self.held.touch)
        self.mode = "attached"

    def detach(self) -> None:
        self.held, self.mode = None, "free"

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise PlanningError(f"Unknown checker mode {mode!r}. Modes: {list(MODES)}")
        if mode != "free" and self.held is None:
            raise PlanningError(
                f"Mode {mode!r} needs an attached target: call attach(q_grasp) first."
            )
        self.mode = mode

    # ------------------------------------------------------------------ queries
    def _update(self, q: np.ndarray) -> None:
        P = self.robot.geom_poses(q)
        self.body.place(P)
        self._geom_poses = P
        if self.mode != "free":
            self.held.place(self.robot.tcp_pose_of_geom_poses(), exact=self.mode == "attached")

    def self_collision(self, q: np.ndarray | None = None) -> bool:
        """True if any SRDF-enabled link pair collides (at q, or at the last updated state)."""
        if q is not None:
            self._update(q)
        held = self.held.parts if self.mode != "free" and self.held is not None else None
        return self.body.self_collides(self._geom_poses, held)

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
        memo: dict[int, bool] = {}
        layers = self.layers(self.mode)
        target_layers = self._target_layers()
        for k in range(self.K):
            for m in layers[k]:
                if id(m) not in memo:
                    memo[id(m)] = managers_collide(self.body.mgr, m)
                if memo[id(m)]:
                    hit[k] = True
                    break
            if not hit[k] and self.mode != "free":
                hit[k] = self.held.collides(k, target_layers[k], self.mode)
            if stop_after is not None and hit.sum() >= stop_after:
                break
        return hit

    def _target_layers(self) -> list[list]:
        """Per sample, what the padded held target is checked against in the current mode:
        in "attached" mode everything but what it touched at the grasp (the "lift" layers)."""
        return self.layers("lift" if self.mode == "attached" else self.mode)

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

    def _free_everywhere(self, q: np.ndarray) -> bool:
        """True when the robot (and the held target) at ``q`` collides in no sample: the same
        answer as ``state_valid_managers`` with ``delta`` = 0 (joint limits aside), found
        pair by pair. Bounding spheres of the robot's geometries (and of the held target's
        parts) are tested against the obstacles' AABBs first; only the pairs they cannot
        separate go to FCL's narrow phase, and only those geometries' poses are set."""
        import fcl

        self.n_checks += 1
        body = self.body
        P = self.robot.geom_poses(q)
        self._geom_poses = P
        centres = np.einsum("gij,gj->gi", P[:, :3, :3], body.sph_c) + P[:, :3, 3]
        objs, synced = body.objs, set()

        def robot_obj(i):
            if i not in synced:
                set_pose(objs[i], P[i])
                synced.add(i)
            return objs[i]

        req = fcl.CollisionRequest()
        hit = lambda a, b: fcl.collide(a, b, req, fcl.CollisionResult()) > 0
        pairs = body.pairs
        d = centres[pairs[:, 0]] - centres[pairs[:, 1]]
        for a, b in pairs[np.einsum("pk,pk->p", d, d) <= body.pair_r2].tolist():
            if hit(robot_obj(a), robot_obj(b)):
                return False
        for i, o in self.obstacle_layers.obstacle_set(self.mode, None).near(centres, body.sph_r):
            if hit(robot_obj(i), o):
                return False
        if self.mode == "free":
            return True
        return not self._held_collides(centres, robot_obj, hit)

    def hand_collides_at(self, T_tcp: np.ndarray) -> bool:
        """True when the open hand (the links rigid with the tool frame: ``hand_links``) placed
        with its tool frame at ``T_tcp`` (4, 4, world) collides with the obstacles of any sample
        ("free" mode: the target included). Needs no IK: a grasp whose hand collides fails at
        every arm configuration that reaches it. Not counted in ``n_checks``."""
        return self.body.hand_collides_at(T_tcp, self.obstacle_layers.obstacle_set("free", None))

    def _held_collides(self, centres, robot_obj, hit) -> bool:
        """The held target of any sample (at the robot poses of ``_free_everywhere``: sphere
        ``centres`` (G, 3)) against the arm's non-hand links and that sample's obstacles:
        padded against what it did not touch at the grasp, exact (in "attached" mode) against
        what it touched. All samples' parts are prefiltered at once (bounding spheres against
        AABBs, masked per sample)."""
        h = self.held.arrays(self.mode, self.obstacle_layers)
        T = self.robot.tcp_pose_of_geom_poses() @ h["T_rel"]  # (S, 4, 4) part poses, world
        ctr = np.einsum("sij,sj->si", T[:, :3, :3], h["centre"]) + T[:, :3, 3]
        placed = set()

        def part(s, objs):
            if (s, id(objs)) not in placed:
                set_pose(objs[s], T[s])
                placed.add((s, id(objs)))
            return objs[s]

        nh, sph_r = self.body.nonhand, self.body.sph_r
        d = ctr[:, None, :] - centres[nh][None]
        close = np.einsum("sgk,sgk->sg", d, d) <= (h["r_pad"][:, None] + sph_r[nh]) ** 2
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
        if any(managers_collide(self.body.mgr, m) for m in self.union_layers(self.mode)):
            return False
        if self.mode != "free":
            target_layers = self._target_layers()
            return not any(
                self.held.collides(k, target_layers[k], self.mode) for k in range(self.K)
            )
        return True

    def collisions(self, q: np.ndarray) -> list[dict]:
        """What collides at ``q`` in the current mode, for messages (not a validity check: it
        does not count in ``n_checks``, and is slower): ``planners.collision_report``."""
        return list_collisions(self, q)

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
            movers = [self.body.mgr] + ([self.held.mgrs[k]] if mode != "free" else [])
            for mv in movers:
                for m in layers[k]:
                    dd = fcl.DistanceData()
                    mv.distance(m, dd, fcl.defaultDistanceCallback)
                    out[k] = min(out[k], max(0.0, dd.result.min_distance))
        return out
