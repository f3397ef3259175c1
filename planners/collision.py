"""State validity of a robot against K scene samples at once (robust and chance-constrained).

A state is valid when the robot is free of self-collision and, in at least ``min_valid`` of the
K samples, free of collision with that sample's geometry (all K by default). Geometry shared by
every sample (same name, shape and pose) is checked once in a common broad-phase manager; only
what differs is checked per sample, so K identical samples cost about as much as one.

Robust queries (``delta`` = 0: ``state_valid``, ``first_invalid`` and ``free_mask`` for many
states at once, and ``sample_collisions`` whenever nothing collides) go pair by pair instead:
for all the states of a query at once (the states of a motion, a chunk at a time), forward
kinematics (``planners.batch_fk``) and bounding spheres of the robot's geometries and of the held
target's parts (all K samples' at once) are tested against each other and the obstacles' AABBs
in array operations; only the pairs they cannot separate go to FCL's narrow phase, state by
state (only those geometries' poses are set). The answer is the managers'
(``state_valid_managers``, ``sample_collisions_managers``; tests check they agree); most states
near a shelf leave 0-5 pairs to test. ``hand_collides_at`` checks the open hand alone at a tool
pose (no IK).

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

from planners.batch_fk import BatchFK
from planners.collision_report import list_collisions
from planners.errors import PlanningError
from planners.fcl_util import managers_collide
from planners.held_target import HeldTarget
from planners.obstacle_layers import ObstacleLayers
from planners.prefilter import boxes_apart, world_half_extents
from planners.robot import Robot
from planners.robot_body import RobotBody
from planners.world import SceneSample, pad_objects

log = logging.getLogger(__name__)

MODES = ("free", "attached", "lift")
#: the narrow phase's request (read only; FCL's defaults: is there a contact)
_REQUEST = None
#: with more candidate pairs than this (all tests of a query), ``_free_states`` also drops the
#: pairs whose world boxes are apart (``_box_filtered``; below, that costs more than it saves)
BOX_PAIRS = 24
#: most states whose geometry ``_free_states`` computes at once (memory: ~N x 17 x M floats)
BATCH = 128


def _chunk_sizes(n: int) -> list[int]:
    """Chunks of the first ``n`` states for ``first_invalid``: small first (a motion that
    collides mostly does so in its first, coarsest states), then ``BATCH`` at a time."""
    out, size = [], 8
    while n > 0:
        out.append(min(size, n))
        n -= out[-1]
        size = min(4 * size, BATCH)
    return out


@dataclass(frozen=True)
class CheckerConfig:
    """Validity settings.

    Attributes:
        delta: allowed fraction of samples in collision (chance constraint); 0 = robust in all K.
        touch_margin: distance [m] below which a world geom counts as supporting / touching the
            target at grasp time (those contacts are allowed in "lift" mode only).
        attached_padding: the held target is checked inflated by this much [m] (each hull vertex
            pushed out from the centre): margin for its unseen shape and for slip in the grasp.
        object_padding: the free objects other than the target are checked grown by this much
            [m] (``world.pad_objects``), by the robot and by the held target alike: a
            reconstruction puts their seen surfaces only to a few millimetres (5 mm voxels),
            and on the hidden-family benchmark plans that passed a neighbour 0.3-4.5 mm away in
            every sample hit it in the ground truth. Clearances are to the grown objects.
    """

    delta: float = 0.0
    touch_margin: float = 0.002
    attached_padding: float = 0.01
    object_padding: float = 0.005

    def __post_init__(self):
        if not 0.0 <= self.delta < 1.0:
            raise PlanningError(f"delta must be in [0, 1), got {self.delta}.")


def _placement_arrays(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (N, G, 4, 4) poses ``P`` as FCL wants them: (N, G, 3, 3) the transposed rotations
    (``[k, i].T`` is then a Fortran-ordered view, which FCL copies without a gather) and
    (N, G, 3) contiguous translations [m]. The same values as ``P``'s blocks."""
    return np.ascontiguousarray(P[..., :3, :3].swapaxes(-1, -2)), np.ascontiguousarray(
        P[..., :3, 3]
    )


def _box_filtered(tests: list, body, P: np.ndarray, C: np.ndarray, T, ctr, h, obs) -> list:
    """``tests`` (``CollisionChecker._free_states``: (name, state, a, b) index arrays) less
    the pairs whose world boxes are apart: boxes about the bounding spheres' centres (``C``
    (N, G, 3) the robot geometries', ``ctr`` (N, S, 3) the held parts') with half extents
    ``prefilter.world_half_extents`` at the poses ``P`` (N, G, 4, 4) and ``T`` (N, S, 4, 4),
    padded parts against the world and the arm, exact ones against what they touched, and
    the obstacles' AABBs. Each box holds its geometry, so FCL's narrow phase would find
    those pairs free: the answer is the same. ``h``: ``HeldTarget.arrays`` (None in "free"
    mode); ``obs``: the robot's obstacles."""
    we = world_half_extents(P, body.box_h)  # (N, G, 3)
    pe = world_half_extents(T, h["box_pad"]) if T is not None else None  # (N, S, 3)
    out = []
    for name, n, a, b in tests:
        if len(n) == 0:
            out.append((name, n, a, b))
            continue
        if name == "self":
            apart = boxes_apart(C[n, a], we[n, a], C[n, b], we[n, b])
        elif name == "world":
            apart = obs.boxes_apart(C[n, a], we[n, a], b)
        elif name == "held_arm":
            apart = boxes_apart(ctr[n, a], pe[n, a], C[n, b], we[n, b])
        elif name == "held_world":
            apart = h["world"].boxes_apart(ctr[n, a], pe[n, a], b)
        else:  # held_touched: the exact parts
            apart = h["touched"].boxes_apart(ctr[n, a], world_half_extents(T, h["box"])[n, a], b)
        keep = ~apart
        out.append((name, n[keep], a[keep], b[keep]))
    return out


def _narrow_phase(k: int, poses: dict, tests: list, bounds: list, sides: list) -> bool:
    """True when a pair of state ``k`` that the bounding spheres could not separate collides in
    FCL's narrow phase (``CollisionChecker._free_states``: ``tests``, their per-state
    ``bounds``, and per test the objects and poses its two indices name, ``sides``: ((objects,
    whose poses or None), (objects, whose)); ``poses[whose]`` = (Rt (G, 3, 3) transposed
    rotations, t (G, 3) translations) of state k, ``_placement_arrays``); only the geometries
    tested are placed, each once. Any pair order gives the same answer (the first collision
    found ends the search)."""
    import fcl

    global _REQUEST
    if _REQUEST is None:
        _REQUEST = fcl.CollisionRequest()
    placed = set()
    req, res, collide = _REQUEST, fcl.CollisionResult(), fcl.collide  # res: only hits add to it
    for (_, _, xs, ys), bd, ((objs_a, wa), (objs_b, wb)) in zip(tests, bounds, sides):
        lo, hi = bd[k], bd[k + 1]
        if lo == hi:
            continue
        ida, idb = id(objs_a), id(objs_b)
        for x, y in zip(xs[lo:hi].tolist(), ys[lo:hi].tolist()):
            a, b = objs_a[x], objs_b[y]
            if wa is not None and (ida, x) not in placed:
                Rt, t = poses[wa]
                a.setRotation(Rt[x].T)
                a.setTranslation(t[x])
                placed.add((ida, x))
            if wb is not None and (idb, y) not in placed:
                Rt, t = poses[wb]
                b.setRotation(Rt[y].T)
                b.setTranslation(t[y])
                placed.add((idb, y))
            if collide(a, b, req, res) > 0:
                return True
    return False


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
        samples = [pad_objects(s, config.object_padding, target) for s in samples]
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
        self._fk: BatchFK | None = None  # built on the first batched query
        self._attached: tuple | None = None  # (attach arguments, HeldTarget) of the last attach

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
    def attach(self, q_grasp: np.ndarray, hidden: tuple | None = None) -> None:
        """Attach each sample's target rigidly to the tool frame at grasp configuration q_grasp;
        ``hidden`` = (pull axis (3,), max_hidden [m], inset [m]) also attaches each target's
        hidden extent, checked in "attached" mode (``planners.held_target``). Attaching again
        with the same arguments reuses the last ``HeldTarget`` (it depends on nothing else)."""
        if self.target is None:
            raise PlanningError("No target to attach: the checker was built without one.")
        c = self.config
        q_grasp = np.asarray(q_grasp, np.float64)
        key = (q_grasp.tobytes(), None if hidden is None else repr(tuple(np.ravel(hidden[0]))))
        key += () if hidden is None else (float(hidden[1]), float(hidden[2]))
        if self._attached is not None and self._attached[0] == key:
            self.held = self._attached[1]  # the same grasp again (the dense re-check): reuse it
        else:
            self.held = HeldTarget(
                self.samples,
                self.target,
                self.robot.tcp_pose(q_grasp),
                c.attached_padding,
                c.touch_margin,
                self.obstacle_layers,
                hidden,
            )
            self._attached = (key, self.held)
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
        held = None
        if self.mode != "free" and self.held is not None:
            held = self.held.arm_parts(self.mode)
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

    def __call__(self, q: np.ndarray) -> bool:
        """``state_valid``: the checker is the validity callable of the motion planners (which
        also use its ``first_invalid`` for the states of a motion at once)."""
        return self.state_valid(q)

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
        answer as ``state_valid_managers`` with ``delta`` = 0 (joint limits aside)."""
        return bool(self._free_states(q[None], stop=True)[0])

    def hand_collides_at(self, T_tcp: np.ndarray) -> bool:
        """True when the open hand (the links rigid with the tool frame: ``hand_links``) placed
        with its tool frame at ``T_tcp`` (4, 4, world) collides with the obstacles of any sample
        ("free" mode: the target included). Needs no IK: a grasp whose hand collides fails at
        every arm configuration that reaches it. Not counted in ``n_checks``."""
        return self.body.hand_collides_at(T_tcp, self.obstacle_layers.obstacle_set("free", None))

    def first_invalid(self, Q: np.ndarray) -> int:
        """Index of the first state of ``Q`` ((N, n_arm), in the order given) that
        ``state_valid`` rejects; -1 when all are valid (each state examined counts in
        ``n_checks``, as with ``state_valid``). Robust mode checks the states in chunks, each
        chunk's geometry at once (``_free_states``), stopping at the first invalid state."""
        Q = np.atleast_2d(np.asarray(Q, np.float64))
        if self.allowed > 0:
            return next((i for i, q in enumerate(Q) if not self.state_valid(q)), -1)
        t = time.perf_counter()
        try:
            lim = self.robot.within_limits_many(Q)
            stop = int(np.argmin(lim)) if not lim.all() else len(Q)  # first out of limits
            i = 0
            for size in _chunk_sizes(stop):
                ok = self._free_states(Q[i : i + size], stop=True)
                if not ok.all():
                    return i + int(np.argmin(ok))
                i += size
            return stop if stop < len(Q) else -1
        finally:
            self.check_seconds += time.perf_counter() - t

    def free_mask(self, Q: np.ndarray) -> np.ndarray:
        """(N,) bool: the robot (and the held target) at each state of ``Q`` (N, n_arm) collides
        in no sample (joint limits aside), every state answered."""
        Q = np.atleast_2d(np.asarray(Q, np.float64))
        t = time.perf_counter()
        try:
            out = [self._free_states(Q[i : i + BATCH], stop=False) for i in range(0, len(Q), BATCH)]
            return np.concatenate(out) if out else np.zeros(0, dtype=bool)
        finally:
            self.check_seconds += time.perf_counter() - t

    def _poses(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, G, 4, 4) geometry poses and (N, 4, 4) tool poses [world] at (N, n_arm) ``Q``:
        pinocchio for one or two states, ``BatchFK`` for more (same poses to ~1e-15 m)."""
        if len(Q) > 2:
            if self._fk is None:
                self._fk = BatchFK(self.robot)
            return self._fk.poses(Q)
        P, T = [], []
        for q in Q:
            P.append(self.robot.geom_poses(q))
            T.append(self.robot.tcp_pose_of_geom_poses())  # of the FK just done
        return np.stack(P), np.stack(T)

    def _spheres(self, Q: np.ndarray) -> tuple:
        """The bounding-sphere geometry at the (N, n_arm) states ``Q``: (N, G, 4, 4) robot
        geometry poses, (N, G, 3) their sphere centres [m, world]; and, with a held target (not
        in "free" mode), its parts' (N, S, 4, 4) poses, (N, S, 3) sphere centres and
        ``HeldTarget.arrays`` (else three None)."""
        body = self.body
        P, T_tcp = self._poses(Q)
        C = np.einsum("ngij,gj->ngi", P[..., :3, :3], body.sph_c) + P[..., :3, 3]
        if self.mode == "free":
            return P, C, None, None, None
        h = self.held.arrays(self.mode, self.obstacle_layers)
        T = T_tcp[:, None] @ h["T_rel"]
        ctr = np.einsum("nsij,sj->nsi", T[..., :3, :3], h["centre"]) + T[..., :3, 3]
        return P, C, T, ctr, h

    def _free_states(self, Q: np.ndarray, stop: bool) -> np.ndarray:
        """(N,) bool: collision-free in every sample at each state of ``Q`` (N, n_arm), joint
        limits aside; with ``stop``, the states after the first collision are left False.

        The geometry of all N states comes first, in array operations: forward kinematics,
        bounding spheres of the robot's geometries (and of the held target's parts, all K
        samples' at once) against each other and against the obstacles' AABBs. Then, state by
        state, only the pairs the spheres cannot separate go to FCL's narrow phase, with only
        those geometries' poses set; most states near a shelf leave 0-5 pairs."""
        N = len(Q)
        self.n_checks += 0 if stop else N  # with stop: counted below, each state examined
        body, held = self.body, self.mode != "free"
        P, C, T, ctr, h = self._spheres(Q)
        d = C[:, body.pairs[:, 0]] - C[:, body.pairs[:, 1]]
        tests = []  # (state, a, b) arrays and how to test them, in the order tested
        sn, sp = np.nonzero(np.einsum("npk,npk->np", d, d) <= body.pair_r2)
        tests.append(("self", sn, body.pairs[sp, 0], body.pairs[sp, 1]))
        obs = self.obstacle_layers.obstacle_set(self.mode, None)
        tests.append(("world", *obs.near_many(C, body.sph_r)))
        if held:
            nh = body.nonhand
            dd = ctr[:, :, None, :] - C[:, None, nh, :]
            r2 = (h["r_pad"][:, None] + body.sph_r[nh]) ** 2
            hn, hs, hg = np.nonzero(np.einsum("nsgk,nsgk->nsg", dd, dd) <= r2)
            tests.append(("held_arm", hn, hs, nh[hg]))
            tests.append(("held_world", *h["world"].near_many(ctr, h["r_pad"], h["world_mask"])))
            if self.mode == "attached":
                tn, ts, to = h["touched"].near_many(ctr, h["r"], h["touched_mask"])
                tests.append(("held_touched", tn, ts, to))
        if sum(len(t[1]) for t in tests) > BOX_PAIRS:
            tests = _box_filtered(tests, body, P, C, T, ctr, h, obs)
        ok = np.ones(N, dtype=bool)
        busy = np.zeros(N, dtype=bool)  # states with a pair the spheres cannot separate
        for t in tests:
            busy[t[1]] = True
        todo = np.flatnonzero(busy)
        if len(todo) == 0:
            self.n_checks += N if stop else 0
            return ok
        bounds = [np.searchsorted(t[1], np.arange(N + 1)) for t in tests]
        # what each test's indices name: (objects, whose poses: robot "P", held parts "T")
        sides = {
            "self": ((body.objs, "P"), (body.objs, "P")),
            "world": ((body.objs, "P"), (obs.all_objs, None)),
        }
        if held:
            sides["held_arm"] = ((h["objs"], "T"), (body.objs, "P"))
            sides["held_world"] = ((h["objs"], "T"), (h["world"].all_objs, None))
            sides["held_touched"] = ((h["exact"], "T"), (h["touched"].all_objs, None))
        sides = [sides[t[0]] for t in tests]
        PR, PT = _placement_arrays(P[todo])  # of the busy states only
        TR, TT = _placement_arrays(T[todo]) if held else (None, None)
        for j, k in enumerate(todo.tolist()):
            poses = {"P": (PR[j], PT[j]), "T": (TR[j], TT[j]) if held else None}
            if _narrow_phase(k, poses, tests, bounds, sides):
                ok[k] = False
                if stop:
                    ok[k:] = False
                    self.n_checks += k + 1  # with stop: each state examined
                    return ok
        self.n_checks += N if stop else 0
        return ok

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

    def _clearance_layer_mode(self) -> str:
        """The obstacles ``clearance`` measures against in the current mode: everything but the
        target (in "lift" mode also not what it stood on)."""
        if self.target is None:
            return "free"
        return "lift" if self.mode == "lift" else "attached"

    def clearance(self, q: np.ndarray, samples=None) -> np.ndarray:
        """(K,) minimum distance [m] of the robot (and the attached target) to everything in each
        sample except the target itself (and, in "lift" mode, what the target stood on); 0 where
        in collision. With ``samples`` (indices), only those are measured (the others: inf)."""
        import fcl

        mode = self.mode
        self._update(q)
        layers = self.layers(self._clearance_layer_mode())
        out = np.full(self.K, np.inf)
        memo: dict[tuple[int, int], float] = {}  # a layer shared by samples is measured once
        for k in range(self.K) if samples is None else samples:
            movers = [self.body.mgr] + ([self.held.mgrs[k]] if mode != "free" else [])
            for mv in movers:
                for m in layers[k]:
                    key = (id(mv), id(m))
                    if key not in memo:
                        dd = fcl.DistanceData()
                        mv.distance(m, dd, fcl.defaultDistanceCallback)
                        memo[key] = max(0.0, dd.result.min_distance)
                    out[k] = min(out[k], memo[key])
        return out

    def clearance_bounds(self, Q: np.ndarray) -> np.ndarray:
        """(N, K) lower bounds [m] of ``clearance`` at the (N, n_arm) states ``Q`` in the current
        mode: the gaps between the bounding spheres of the robot's geometries (and of the held
        target's padded parts) and the obstacles' AABBs (half-spaces), each sphere holding its
        geometry and each box its obstacle."""
        Q = np.atleast_2d(np.asarray(Q, np.float64))
        _, C, _, ctr, h = self._spheres(Q)
        out = np.empty((len(Q), self.K))
        lm = self._clearance_layer_mode()
        for k in range(self.K):
            obs = self.obstacle_layers.obstacle_set(lm, k)
            out[:, k] = obs.gaps(C, self.body.sph_r)
            if h is not None:
                mine = h["sample"] == k
                out[:, k] = np.minimum(out[:, k], obs.gaps(ctr[:, mine], h["r_pad"][mine]))
        return out

    def min_clearance(self, Q: np.ndarray, modes: list[str]) -> np.ndarray:
        """(K,) the smallest ``clearance`` over the (N, n_arm) states ``Q``, each in its checker
        mode (``modes``), per sample: the same minimum as measuring every state, with the states
        whose lower bound (``clearance_bounds``) cannot beat the minimum so far not measured.
        Leaves the checker in its mode."""
        out, mode0 = np.full(self.K, np.inf), self.mode
        of_mode = np.array(modes)
        for mode in dict.fromkeys(modes):
            self.set_mode(mode)
            Qm = Q[of_mode == mode]
            lb = self.clearance_bounds(Qm)
            for j in np.argsort(lb.min(axis=1), kind="stable"):  # the most promising first
                need = np.flatnonzero(lb[j] < out)
                if len(need):
                    out = np.minimum(out, self.clearance(Qm[j], need))
        self.set_mode(mode0)
        return out
