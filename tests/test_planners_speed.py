"""Planner speed-ups keep the answers: the pairwise prefiltered validity check against the
broad-phase managers, the hand-only grasp check against the full configuration, the stage
clock, the replay frames and the hidden-geometry task family.

Scenes are built inline (planners.shelf_demo plus boxes), no generated data needed.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from planners.collision import CollisionChecker
from planners.grasps import sample_grasps
from planners.ik import build_ik, solve_ik
from planners.robot import load_robot
from planners.shelf_demo import write_shelf_scene
from planners.shelf_tasks import FAMILIES, HIDDEN_KINDS, make_family_task, make_hidden_task
from planners.stage_clock import StageClock
from planners.world import load_scene, scene_from_model

TARGET = "object_01"


@pytest.fixture(scope="module")
def robot():
    return load_robot("panda")


@pytest.fixture(scope="module")
def shelf(tmp_path_factory):
    return write_shelf_scene(tmp_path_factory.mktemp("speed") / "scene.xml")


def _with_boxes(scene_xml, centres, half=0.03, name="B"):
    """The scene plus boxes ``env_9N`` at ``centres`` [(x, y, z), ...] (half size ``half``)."""
    extra = "".join(
        f'<body name="env_9{i}"><geom name="env_9{i}_c00" type="box" size="{half} {half} {half}" '
        f'pos="{x:.3f} {y:.3f} {z:.3f}"/></body>'
        for i, (x, y, z) in enumerate(centres)
    )
    xml = Path(scene_xml).read_text().replace("</worldbody>", extra + "</worldbody>")
    return scene_from_model(
        mujoco.MjModel.from_xml_string(xml.replace('meshdir="assets"', "")), name
    )


def _target_centre(sample) -> np.ndarray:
    return np.vstack([g.world_vertices() for g in sample.object_geoms(TARGET)]).mean(0)


def _two_samples_and_a_grasp(robot, shelf, seed: int):
    """A robust checker over the shelf and the shelf plus 4 random boxes, a grasp configuration
    of the target in the first, and the random generator (seeded ``seed``) that placed them."""
    a = load_scene(shelf)
    rng = np.random.default_rng(seed)
    b = _with_boxes(shelf, rng.uniform([0.2, -0.4, 0.1], [0.6, 0.4, 0.8], (4, 3)))
    ck = CollisionChecker(robot, [a, b], TARGET)
    g = sample_grasps(
        np.vstack([x.world_vertices() for x in a.object_geoms(TARGET)]),
        robot.base[:3, 3],
        rng=np.random.default_rng(0),
    )[0]
    return ck, solve_ik(robot, build_ik(robot, g.pose, [robot.home]), first=False).q, rng


def _each_mode(ck, q_grasp):
    """The checker set to "free", "lift" and "attached" (the target held at ``q_grasp``) in
    turn, yielding each mode's name."""
    for mode in ("free", "lift", "attached"):
        if mode == "free":
            ck.detach()
        else:
            ck.attach(q_grasp)
            ck.set_mode(mode)
        yield mode


def test_pairwise_check_agrees_with_the_broadphase_managers(robot, shelf):
    """The prefiltered pair-by-pair check (bounding spheres against AABBs, then FCL's narrow
    phase) gives exactly the managers' answer, free, lifting and carrying the target, in
    robust mode over two samples that differ."""
    ck, q_grasp, rng = _two_samples_and_a_grasp(robot, shelf, 3)
    seen = {True: 0, False: 0}
    for mode in _each_mode(ck, q_grasp):
        for i in range(200):
            q = q_grasp + rng.normal(0, 0.25, 7) if i % 2 else robot.random_q(rng)
            q = np.clip(q, robot.lower, robot.upper)
            fast = ck.state_valid(q)
            assert fast == ck.state_valid_managers(q), (mode, q)
            assert fast == (not ck.sample_collisions_managers(q).any()), (mode, q)
            seen[fast] += 1
    assert min(seen.values()) > 50, f"the test should see both answers: {seen}"


def test_batched_forward_kinematics_matches_pinocchio(robot):
    """``BatchFK`` gives pinocchio's geometry and tool poses for many configurations at once."""
    from planners.batch_fk import BatchFK

    Q = np.array([robot.random_q(np.random.default_rng([5, i])) for i in range(50)])
    P, T = BatchFK(robot).poses(Q)
    assert P.shape == (50, len(robot.geoms), 4, 4) and T.shape == (50, 4, 4)
    for q, Pq, Tq in zip(Q, P, T):
        np.testing.assert_allclose(Pq, robot.geom_poses(q), atol=1e-12)
        np.testing.assert_allclose(Tq, robot.tcp_pose(q), atol=1e-12)


def test_batched_queries_agree_with_the_managers_state_by_state(robot, shelf):
    """``first_invalid`` and ``free_mask`` (a motion's states at once) give, for every state,
    the managers' answer, free, lifting and carrying the target, over two samples that differ,
    with states outside the joint limits among them; the OMPL motion validator and
    ``motion_valid`` use them."""
    from planners.ompl_plan import first_invalid, motion_valid

    ck, q_grasp, rng = _two_samples_and_a_grasp(robot, shelf, 8)
    seen, all_valid = {True: 0, False: 0}, 0
    for mode in _each_mode(ck, q_grasp):
        for trial in range(12):  # random walks: runs of valid and invalid states
            q0 = q_grasp if trial % 2 else robot.home
            Q = q0 + np.cumsum(rng.normal(0, 0.04 if trial % 2 else 0.005, (60, 7)), axis=0)
            Q[rng.integers(0, 60, 2)] += 3.0 * (trial % 3 == 0)  # some out of the limits
            ref = np.array([ck.state_valid_managers(q) for q in Q])
            free = ck.free_mask(Q)
            lim = robot.within_limits_many(Q)
            np.testing.assert_array_equal(free[lim], ref[lim])
            bad = np.flatnonzero(~ref)
            assert ck.first_invalid(Q) == (bad[0] if len(bad) else -1)
            assert first_invalid(ck.state_valid, Q) == ck.first_invalid(Q)
            assert motion_valid(ck, Q[0], Q[1], 0.01) == motion_valid(
                ck.state_valid, Q[0], Q[1], 0.01
            )
            seen[True] += int(ref.sum())
            seen[False] += int((~ref).sum())
            all_valid += bool(ref.all())
    assert min(seen.values()) > 100 and all_valid >= 3, f"both answers should occur: {seen}"


def test_min_clearance_is_the_minimum_over_the_states(robot, shelf):
    """``min_clearance`` (states skipped by their lower bounds) gives per sample the minimum of
    ``clearance`` over every state, each in its mode; the bounds are below the distances."""
    ck, q_grasp, rng = _two_samples_and_a_grasp(robot, shelf, 9)
    ck.attach(q_grasp)
    Q = np.vstack([q_grasp + np.cumsum(rng.normal(0, 0.03, (40, 7)), axis=0), robot.home])
    Q = np.clip(Q, robot.lower, robot.upper)
    modes = ["lift"] * 10 + ["attached"] * 21 + ["free"] * 10
    ref = np.full(ck.K, np.inf)
    for q, m in zip(Q, modes):
        ck.set_mode(m)
        d = ck.clearance(q)
        assert (ck.clearance_bounds(q[None])[0] <= d + 1e-9).all()
        ref = np.minimum(ref, d)
    ck.set_mode("attached")
    np.testing.assert_allclose(ck.min_clearance(Q, modes), ref, atol=1e-9)
    assert ck.mode == "attached" and (ref < np.inf).all()


def test_hand_check_at_a_grasp_means_its_configuration_collides(robot, shelf):
    """A grasp whose open hand collides at the grasp pose (checked without IK) collides at the
    arm configuration that reaches it, with a hand link; boxes beside the target make some."""
    a = load_scene(shelf)
    c = _target_centre(a)
    b = _with_boxes(shelf, [c + [0.0, 0.075, 0.0], c + [0.0, -0.075, 0.0]], half=0.02)
    ck = CollisionChecker(robot, [b], TARGET)
    pts = np.vstack([x.world_vertices() for x in b.object_geoms(TARGET)])
    grasps = sample_grasps(pts, robot.base[:3, 3], rng=np.random.default_rng(1))
    hand = set(robot.spec.hand_links)
    n_checked = 0
    for g in grasps:
        if not ck.hand_collides_at(g.pose):
            continue
        sol = solve_ik(robot, build_ik(robot, g.pose, [robot.home]), first=False)
        if not sol.success:
            continue
        ck.detach()
        assert not ck.state_valid(sol.q)
        assert any(f["robot"] in hand for f in ck.collisions(sol.q))
        n_checked += 1
    assert n_checked >= 3, "the boxes beside the target should block some grasps"
    free = CollisionChecker(robot, [a], TARGET)
    assert not all(free.hand_collides_at(g.pose) for g in grasps)


def test_stage_clock_counts_time_and_checks():
    n = [0]
    clock = StageClock(counter=lambda: n[0])
    clock.enter("a")
    n[0] += 3
    clock.enter("b")
    n[0] += 2
    clock.stop()
    clock.stop()  # a second stop adds nothing
    with clock("a"):
        n[0] += 1
    assert clock.counts == {"a": 4, "b": 2}
    assert clock.calls == {"a": 2, "b": 1}
    assert all(v >= 0 for v in clock.seconds.values())
    m = clock.merged(clock)
    assert m.counts == {"a": 8, "b": 4}
    assert m.seconds["a"] == pytest.approx(2 * clock.seconds["a"])


def test_hidden_family_is_seeded_and_hides_every_top(tmp_path):
    """The hidden family: same seed, same task; targets of the listed kinds; the camera below
    every object's top (no depth is seen from above); unknown families listed."""
    t1 = make_hidden_task(np.random.default_rng([4, 1]))
    t2 = make_family_task("hidden", np.random.default_rng([4, 1]))
    assert [o["name"] for o in t1["objects"]] == [o["name"] for o in t2["objects"]]
    for o1, o2 in zip(t1["objects"], t2["objects"]):
        np.testing.assert_allclose(o1["vertices"], o2["vertices"])
    n_targets = 0
    for i in range(4):
        t = make_hidden_task(np.random.default_rng([i, 1]))
        cam_z = t["T_wc"][2, 3]
        for o in t["objects"]:
            assert o["vertices"][:, 2].max() > cam_z + 0.005
        assert set(t["kinds"]) == set(t["front"])
        assert set(t["kinds"].values()) <= set(HIDDEN_KINDS)
        for name in t["front"]:
            assert len(t["observed"][name][0]) >= 150
        n_targets += len(t["front"])
    assert n_targets >= 4
    assert set(FAMILIES) == {"open", "hidden"}
    with pytest.raises(ValueError, match="Families"):
        make_family_task("closed", np.random.default_rng(0))


def test_replay_frames_and_contact_sheet(tmp_path):
    """FrameRecorder renders during an execution, labels phases, writes PNGs and a grid."""
    import cv2

    from planners.frames import FrameConfig, FrameRecorder

    xml = (
        '<mujoco><visual><global offwidth="64" offheight="48"/></visual><worldbody>'
        '<light pos="0 0 2"/><geom type="plane" size="1 1 0.1"/>'
        '<body pos="0 0 0.2"><freejoint/><geom type="box" size="0.05 0.05 0.05"/></body>'
        "</worldbody></mujoco>"
    )
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    cfg = FrameConfig(every_s=0.1, size=(64, 48), columns=3, max_sheet_frames=5)
    rec = FrameRecorder(np.zeros(3), [("transit", 0.0, 0.25), ("grasp", 0.25, 0.5)], cfg)
    t = 0.0
    while t < 0.6:
        mujoco.mj_step(model, data)
        t += model.opt.timestep
        rec(model, data, t)
    rec.close()
    assert 5 <= len(rec.frames) <= 7
    assert rec.phase_at(0.1) == "transit" and rec.phase_at(0.3) == "grasp"
    assert rec.phase_at(0.9) == "hold"
    paths = rec.write(tmp_path / "frames")
    assert paths[-1].name == "contact_sheet.png" and len(paths) == len(rec.frames) + 1
    sheet = cv2.imread(str(paths[-1]))
    assert sheet.shape == (2 * 48, 3 * 64, 3)  # 5 frames on a 3-column grid: 2 rows
    assert sheet.std() > 1.0  # something was rendered


def test_ik_prefers_the_given_seeds_and_cartesian_paths_keep_the_line(robot):
    """``preferred``: a success from the given seeds is kept without solving the random ones;
    ``cartesian_path`` (batched slerp) follows the straight line and ends at the goal pose,
    rotating or not."""
    from planners.cartesian import cartesian_path
    from planners.ik import pose_error

    T = robot.tcp_pose(robot.home)
    T[:3, 3] += [0.1, 0.05, -0.05]
    ik = build_ik(robot, T, [robot.home, robot.home], rng=np.random.default_rng(0))
    sol = solve_ik(robot, ik, first=False, preferred=2)
    assert sol.success and sol.seed_index < 2
    full = solve_ik(robot, ik, first=False)
    assert full.success
    q0 = robot.home
    for turn in (0.0, 0.3):
        G = robot.tcp_pose(q0)
        G[:3, 3] += [0.08, 0.0, 0.04]
        c, s = np.cos(turn), np.sin(turn)
        G[:3, :3] = G[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        path = cartesian_path(robot, q0, G, step=0.005)
        assert path is not None and len(path) > 10
        np.testing.assert_allclose(pose_error(robot.tcp_pose(path[-1]), G), 0, atol=2e-3)
        p0, p1 = robot.tcp_pose(q0)[:3, 3], G[:3, 3]
        u = (p1 - p0) / np.linalg.norm(p1 - p0)
        for q in path[:: max(1, len(path) // 8)]:
            p = robot.tcp_pose(q)[:3, 3] - p0
            assert np.linalg.norm(p - (p @ u) * u) < 1e-3  # on the line


def test_first_invalid_edge_matches_the_edges_one_by_one():
    """``first_invalid_edge`` (every edge's states in one query) finds the edge that checking
    the edges one by one (``motion_valid``) stops at, and ``valid_prefix`` the same prefix,
    with and without the ends, for a validity region that cuts some edges between states."""
    from planners.grasp_attempt import valid_prefix
    from planners.ompl_plan import first_invalid_edge, motion_valid

    centre = np.array([0.5, -0.2, 0.1])

    def valid(q):  # a ball of invalid configurations (rad) in the first three joints
        return bool(np.linalg.norm(q[:3] - centre) > 0.6)

    rng = np.random.default_rng(4)
    seen = {True: 0, False: 0}
    for trial in range(60):
        path = np.cumsum(rng.normal(0, 0.15, (8, 7)), axis=0) + rng.normal(0, 0.6, 7)
        for ends in (False, True):
            ref = next(
                (
                    i
                    for i in range(len(path) - 1)
                    if not motion_valid(valid, path[i], path[i + 1], 0.01, check_ends=ends)
                ),
                -1,
            )
            assert first_invalid_edge(valid, path, 0.01, check_ends=ends) == ref
            seen[ref < 0] += 1
        old = next(
            (
                path[:i]
                for i in range(1, len(path))
                if not motion_valid(valid, path[i - 1], path[i], 0.01, check_ends=True)
            ),
            path,
        )
        np.testing.assert_array_equal(valid_prefix(valid, path, 0.01), old)
    assert first_invalid_edge(valid, np.zeros((1, 7)), 0.01) == -1
    assert min(seen.values()) > 10, f"both answers should occur: {seen}"


def test_touched_geoms_once_and_attach_again_reuses_the_held_target(robot, shelf):
    """The held target's touched set holds each FCL object once (a support shared by the
    samples was listed once per sample), and attaching at the same grasp again reuses the
    held target while another grasp builds a new one; the answers stay the managers'."""
    ck, q_grasp, rng = _two_samples_and_a_grasp(robot, shelf, 3)
    ck.attach(q_grasp)
    held = ck.held
    touched = held.arrays("attached", ck.obstacle_layers)["touched"]
    ids = [id(o) for o in touched.all_objs]
    assert len(ids) == len(set(ids)) >= 1
    assert set(ids) == {id(ck.obstacle_layers.obj(g)) for gs in held.touch_geoms for g in gs}
    ck.detach()
    ck.attach(q_grasp.copy())
    assert ck.held is held and ck.mode == "attached"
    ck.attach(q_grasp + 1e-3)
    assert ck.held is not held
    ck.attach(q_grasp)
    for i in range(60):
        q = np.clip(q_grasp + rng.normal(0, 0.2, 7), robot.lower, robot.upper)
        assert ck.state_valid(q) == ck.state_valid_managers(q), q


def test_geometry_poses_are_pinocchios_geometry_placements(robot):
    """``Robot.geom_poses`` (all joint placements read out at once) is pinocchio's own
    placement of every collision geometry, in the world frame."""
    import pinocchio as pin

    gdata = pin.GeometryData(robot.collision_model)
    for i in range(20):
        q = robot.random_q(np.random.default_rng([9, i]))
        P = robot.geom_poses(q)
        pin.updateGeometryPlacements(robot.model, robot.data, robot.collision_model, gdata)
        for g, Pg in enumerate(P):
            np.testing.assert_allclose(Pg, robot.base @ gdata.oMg[g].homogeneous, atol=1e-12)


def _ik_one_by_one(robot, problem, first, preferred, min_margin=0.03):
    """``solve_ik`` as it was before the seeds were batched: each seed alone (``_solve_one``),
    in order, the same choice among the results."""
    from planners.ik import IKResult, _limit_margin, _solve_one

    cfg, ref = problem.config, problem.seeds[0]
    best = best_ok = near = None
    for si, q0 in enumerate(problem.seeds):
        if not first and preferred and si == preferred and near is not None:
            break
        q, pe, re, it = _solve_one(robot, problem.target, q0, cfg)
        res = IKResult(q, pe < cfg.pos_tol and re < cfg.rot_tol, pe, re, it, si)
        if res.success:
            if first:
                return res
            if best_ok is None or _limit_margin(robot, q) > _limit_margin(robot, best_ok.q):
                best_ok = res
            if _limit_margin(robot, q) >= min_margin and (
                near is None or np.abs(q - ref).sum() < np.abs(near.q - ref).sum()
            ):
                near = res
        elif best is None or pe + 0.1 * re < best.pos_err + 0.1 * best.rot_err:
            best = res
    return near if near is not None else best_ok if best_ok is not None else best


def _ik_targets(robot):
    """Tool poses (4, 4) for the IK tests: reachable ones, one out of reach, one the seed's own
    orientation (rotation error ~0) and one turned by pi about the tool's x axis."""
    rng = np.random.default_rng(3)
    out = []
    for _ in range(3):
        T = robot.tcp_pose(robot.random_q(rng))
        T[:3, 3] += rng.normal(0, 0.05, 3)
        out.append(T)
    far = robot.tcp_pose(robot.home)
    far[0, 3] += 0.9
    same = robot.tcp_pose(robot.home)
    same[:3, 3] += [0.05, 0.0, -0.03]
    flip = robot.tcp_pose(robot.home)
    flip[:3, :3] = flip[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    return [*out, far, same, flip]


@pytest.mark.parametrize("serial_below", [0, 3])
def test_batched_ik_seeds_give_the_one_by_one_floats(robot, monkeypatch, serial_below):
    """``_solve_seeds`` (all seeds in lockstep; ``serial_below`` 0: in arrays to the last seed)
    gives each seed's q, errors and iteration count bit for bit as solving it alone, with and
    without the posture term, rotation errors near 0 and pi included."""
    from planners import ik

    monkeypatch.setattr(ik, "SERIAL_BELOW", serial_below)
    for posture in (0.0, 0.2):
        cfg = ik.IKConfig(posture_gain=posture, n_random_seeds=6)
        for i, T in enumerate(_ik_targets(robot)):
            seeds = build_ik(robot, T, [robot.home], cfg, np.random.default_rng(i)).seeds
            got = ik._solve_seeds(robot, T, seeds, cfg)
            for s, (q, pe, re, it) in zip(seeds, got):
                q1, pe1, re1, it1 = ik._solve_one(robot, T, s, cfg)
                assert q.tobytes() == q1.tobytes() and (pe, re, it) == (pe1, re1, it1)


def test_solve_ik_batched_keeps_the_choice_among_seeds(robot):
    """``solve_ik`` (seeds in batches) returns what solving the seeds one by one returns, for
    ``first``, ``preferred`` and all seeds, success or not; the unreachable pose fails."""
    for i, T in enumerate(_ik_targets(robot)):
        ik = build_ik(robot, T, [robot.home, robot.home], rng=np.random.default_rng(i))
        for first, preferred in ((True, 0), (False, 2), (False, 0)):
            a = solve_ik(robot, ik, first=first, preferred=preferred)
            b = _ik_one_by_one(robot, ik, first, preferred)
            assert a.q.tobytes() == b.q.tobytes()
            assert (a.success, a.pos_err, a.rot_err, a.iterations, a.seed_index) == (
                b.success,
                b.pos_err,
                b.rot_err,
                b.iterations,
                b.seed_index,
            )
            if i == 3:
                assert not a.success and a.pos_err > 0.1


class _Wall:
    """A validity check ``q -> bool`` (the tool's x below ``x_max``) with ``first_invalid``
    over many states, as a ``CollisionChecker`` has; counts the states it is asked about."""

    def __init__(self, robot, x_max):
        self.robot, self.x_max, self.asked = robot, x_max, 0

    def __call__(self, q):
        self.asked += 1
        return bool(self.robot.tcp_pose(q)[0, 3] < self.x_max)

    def first_invalid(self, Q):
        for i, q in enumerate(Q):
            if not self(q):
                return i
        return -1


@pytest.mark.parametrize("x_max", [9.0, 0.0, 0.03, 0.1, 0.2])
def test_cartesian_path_checks_waypoints_in_chunks_with_the_same_answer(robot, x_max):
    """``cartesian_path`` with a validity object that has ``first_invalid`` (waypoints checked
    a chunk at a time) returns the path that the waypoint-by-waypoint check returns, a wall in
    the first chunk, in a later one or nowhere; ``partial`` False gives None at the wall, and
    no state is asked about twice."""
    from planners.cartesian import cartesian_path

    q0 = robot.home
    x0 = robot.tcp_pose(q0)[0, 3]
    G = robot.tcp_pose(q0)
    G[0, 3] += 0.25  # 50 waypoints of 5 mm along +x
    one = _Wall(robot, x0 + x_max)
    ref = cartesian_path(robot, q0, G, step=0.005, valid=lambda q: one(q), partial=True)
    wall = _Wall(robot, x0 + x_max)
    got = cartesian_path(robot, q0, G, step=0.005, valid=wall, partial=True)
    assert got.tobytes() == ref.tobytes()
    assert wall.asked == one.asked == min(len(ref), 50)  # up to the first invalid one
    whole = cartesian_path(robot, q0, G, step=0.005, valid=_Wall(robot, x0 + x_max))
    assert (whole is None) == (len(ref) < 51)
    if x_max > 1:
        assert len(ref) == 51
    elif x_max > 0.05:
        assert 1 < len(ref) < 51


_BOX_OBJ = "".join(f"v {x} {y} {z}\n" for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)) + (
    "f 1 2 4 3\nf 5 7 8 6\nf 1 5 6 2\nf 3 4 8 7\nf 1 3 7 5\nf 2 6 8 4\n"
)


def _mesh_scene(folder: Path, sub: str, shift: float) -> Path:
    """A scene in ``folder`` with meshes in ``assets/<sub>``: a fixed part and a free object,
    each a collision mesh (box OBJs scaled 3 cm / 2 cm; the object's file differs with
    ``shift`` [m]) plus a visual-only mesh, a mesh used by a collision and a visual geom, a
    box primitive, and an unnamed collision geom."""
    (folder / "assets" / sub).mkdir(parents=True, exist_ok=True)
    obj = "".join(
        f"v {0.02 * x + shift} {0.02 * y} {0.02 * z}\n"
        for x in (-1, 1)
        for y in (-1, 1)
        for z in (-1, 1)
    )
    files = {"env_c00": _BOX_OBJ, "env_vis": _BOX_OBJ.replace("v -1", "v -2"), "obj_c00": obj}
    for name, text in files.items():
        (folder / "assets" / sub / f"{name}.obj").write_text(text)
    xml = f"""<mujoco><compiler meshdir="assets/{sub}"/>
<default><default class="vis"><geom contype="0" conaffinity="0" density="0"/></default></default>
<asset><mesh name="env_c00" file="env_c00.obj" scale="0.03 0.03 0.03"/>
<mesh name="env_vis" file="env_vis.obj" scale="0.05 0.05 0.05"/>
<mesh name="obj_c00" file="obj_c00.obj"/></asset>
<worldbody>
<body name="env_00" pos="0.5 0 0.2" euler="0 0 0.3">
<geom name="env_00_c00" type="mesh" mesh="env_c00"/>
<geom name="env_00_visual" class="vis" type="mesh" mesh="env_vis"/>
<geom type="box" size="0.01 0.02 0.03" pos="0 0.1 0"/></body>
<body name="object_00" pos="0.5 0.2 0.3"><freejoint/>
<geom name="object_00_c00" type="mesh" mesh="obj_c00" pos="0.01 0 0"/>
<geom name="object_00_visual" class="vis" type="mesh" mesh="obj_c00"/></body>
</worldbody></mujoco>"""
    path = folder / f"scene_{sub}.xml"
    path.write_text(xml)
    return path


def test_collision_model_gives_the_geoms_of_the_file_compiled_as_is(tmp_path):
    from planners import world

    paths = [_mesh_scene(tmp_path, "s00", 0.0), _mesh_scene(tmp_path, "s01", 0.001)]
    for p in paths:
        fast, full = load_scene(p), load_scene(p, visual=True)
        assert fast.objects == full.objects == ("object_00",)
        assert [g.name for g in fast.geoms] == [g.name for g in full.geoms]
        assert len(fast.geoms) == 3  # the visual geoms are not collision geoms
        for a, b in zip(fast.geoms, full.geoms):
            assert (a.body, a.kind) == (b.body, b.kind)
            assert np.array_equal(a.pose, b.pose) and np.array_equal(a.vertices, b.vertices)
        m, mf = fast.model, full.model
        assert m.ngeom == mf.ngeom and m.nbody == mf.nbody and m.nq == mf.nq
        vis = m.mesh("env_vis").id
        assert m.mesh_vertnum[vis] == 4 and mf.mesh_vertnum[vis] == 8  # a placeholder
        shared = m.mesh("obj_c00").id  # used by a collision geom too: the real mesh
        assert m.mesh_vertnum[shared] == mf.mesh_vertnum[shared] == 8
    # the second sample's byte-identical file is read from the first's path, the other not
    a, b = (str(tmp_path / "assets" / s / "env_c00.obj") for s in ("s00", "s01"))
    assert world._shared_mesh_path(b) == a
    c = str(tmp_path / "assets" / "s01" / "obj_c00.obj")
    assert world._shared_mesh_path(c) == c
    # a first file changed since: each its own path again
    Path(a).write_text(_BOX_OBJ + "\n")
    assert world._shared_mesh_path(b) == b
    assert world._shared_mesh_path(str(tmp_path / "missing.obj")) is None


def test_load_scene_falls_back_to_the_file_as_is(tmp_path, monkeypatch):
    from planners import world

    p = _mesh_scene(tmp_path, "s00", 0.0)

    def broken(path):
        raise ValueError("no spec")

    monkeypatch.setattr(world, "collision_model", broken)
    s = load_scene(p)
    assert s.model.mesh_vertnum[s.model.mesh("env_vis").id] == 8  # compiled as is
    assert len(s.geoms) == 3


def test_tool_pose_with_the_base_folded_in_is_the_products_value(robot, monkeypatch):
    """With a base that only translates, ``_tcp_pose_jacobian`` adds the translation instead
    of multiplying by the base: the same values as ``base @ H`` (and ``tcp_pose`` /
    ``tcp_jacobian``), and IK (one seed, and all seeds in lockstep) the same floats, bit for
    bit; a rotated base takes the products."""
    from planners import ik

    shift = ik._base_shift(robot)
    assert shift is not None and np.array_equal(shift, robot.base[:3, 3])
    rng = np.random.default_rng(7)
    for q in [robot.home, *(robot.random_q(rng) for _ in range(50))]:
        qf = robot.full_q(q)
        T0, J0 = ik._tcp_pose_jacobian(robot, qf, None)
        T1, J1 = ik._tcp_pose_jacobian(robot, qf, shift)
        assert np.array_equal(T0, T1) and np.array_equal(J0, J1)  # +0 == -0
        assert np.allclose(T1, robot.tcp_pose(q), atol=1e-12)
        assert np.allclose(J1, robot.tcp_jacobian(q), atol=1e-12)
    cfg = ik.IKConfig(n_random_seeds=6)
    problems = [
        build_ik(robot, T, [robot.home], cfg, np.random.default_rng(i))
        for i, T in enumerate(_ik_targets(robot))
    ]

    def solve_all():
        return [
            (r.q.tobytes(), r.success, r.pos_err, r.rot_err, r.iterations, r.seed_index)
            for p in problems
            for r in (solve_ik(robot, p, first=True), solve_ik(robot, p, first=False))
        ]

    folded = solve_all()
    monkeypatch.setattr(ik, "_base_shift", lambda robot: None)
    assert solve_all() == folded
    monkeypatch.undo()
    turned = robot.base.copy()
    turned[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    monkeypatch.setattr(robot, "base", turned)
    assert ik._base_shift(robot) is None
    T, J = ik._tcp_pose_jacobian(robot, robot.full_q(robot.home))
    assert np.allclose(T, robot.tcp_pose(robot.home), atol=1e-12)
    assert np.allclose(J, robot.tcp_jacobian(robot.home), atol=1e-12)


def test_valid_prefix_of_valid_waypoints_checks_fewer_states_with_the_same_answer():
    """``valid_prefix(..., waypoints_valid=True)`` on polylines whose waypoints path[1:] are
    valid (path[0] valid or not) returns the prefix of checking every edge with its ends,
    asking about fewer states."""
    from planners.grasp_attempt import valid_prefix

    centre = np.array([0.5, -0.2, 0.1])
    asked = [0]

    def valid(q):  # a ball of invalid configurations (rad) in the first three joints
        asked[0] += 1
        return bool(np.linalg.norm(q[:3] - centre) > 0.6)

    rng = np.random.default_rng(11)
    seen, trials = {"full": 0, "cut": 0, "start": 0}, 0
    while min(seen.values()) < 5:
        trials += 1
        assert trials < 5000, seen
        path = np.cumsum(rng.normal(0, 0.2, (6, 7)), axis=0) + rng.normal(0, 0.6, 7)
        if not all(valid(q) for q in path[1:]):
            continue
        asked[0] = 0
        ref = valid_prefix(valid, path, 0.04)
        n_ref, asked[0] = asked[0], 0
        got = valid_prefix(valid, path, 0.04, waypoints_valid=True)
        np.testing.assert_array_equal(got, ref)
        assert asked[0] <= n_ref - (len(path) - 1) or len(ref) < len(path)
        seen["start" if not valid(path[0]) else "full" if len(ref) == len(path) else "cut"] += 1


def test_collision_report_prefilters_the_pairs_with_the_same_list(robot, shelf, monkeypatch):
    """``list_collisions`` with its array prefilter (``_maybe_near``) lists what the pair by
    pair loop lists (every pair handed to the exact test), in every mode, colliding or not;
    the prefilter keeps every pair the exact test accepts."""
    from planners import collision_report as cr

    ck, q_grasp, rng = _two_samples_and_a_grasp(robot, shelf, 5)
    qs = [q_grasp, robot.home] + [robot.random_q(rng) for _ in range(6)]
    every = lambda layers, geoms, c, r: np.ones((len(geoms), len(r)), dtype=bool)
    hits = 0
    for mode in _each_mode(ck, q_grasp):
        for q in qs:
            got = cr.list_collisions(ck, q)
            with monkeypatch.context() as m:
                m.setattr(cr, "_maybe_near", every)
                assert cr.list_collisions(ck, q) == got, mode
            hits += bool(got)
    assert hits >= 3
    layers = ck.obstacle_layers
    geoms = layers.obstacles(0, "free")
    c, r = rng.uniform([0.0, -0.6, 0.0], [0.9, 0.6, 1.0], (300, 3)), rng.uniform(0, 0.1, 300)
    maybe = cr._maybe_near(layers, geoms, c, r)
    for gi, g in enumerate(geoms):
        lo, hi = layers.aabb(g)
        exact = np.linalg.norm(np.clip(c, lo, hi) - c, axis=1) <= r
        assert not (exact & ~maybe[gi]).any()
    assert 0 < maybe.sum() < maybe.size


def test_grasp_hulls_are_cached_by_the_points():
    """``hull_of`` the same points twice gives one hull, equal to trimesh's hull of them;
    other points another."""
    import trimesh

    from planners.grasps import hull_of

    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.03, 0.03, (40, 3))
    a, b = hull_of(pts), hull_of(pts.copy())
    ref = trimesh.convex.convex_hull(pts)
    assert a is b
    np.testing.assert_array_equal(a.vertices, ref.vertices)
    np.testing.assert_array_equal(a.faces, ref.faces)
    assert hull_of(pts + 0.01) is not a


def _dls_reference(robot, target, q, cfg):
    """Damped least squares as the module docstring states it, from ``robot.tcp_pose`` /
    ``robot.tcp_jacobian`` and ``np.linalg.inv``: (q, pos_err, rot_err, iterations)."""
    from planners.ik import _error_norms, pose_error

    q = np.clip(q, robot.lower, robot.upper)
    for it in range(cfg.max_iters):
        e = pose_error(robot.tcp_pose(q), target)
        pe, re = _error_norms(e)
        if pe < cfg.pos_tol and re < cfg.rot_tol:
            return q, pe, re, it
        J = robot.tcp_jacobian(q)
        Jp = J.T @ np.linalg.inv(J @ J.T + cfg.damping**2 * np.eye(6))
        h = robot.home - q
        dq = Jp @ e + cfg.posture_gain * (h - Jp @ (J @ h))
        dq *= min(1.0, cfg.max_step / np.abs(dq).max())
        q = np.clip(q + dq, robot.lower, robot.upper)
    pe, re = _error_norms(pose_error(robot.tcp_pose(q), target))
    return q, pe, re, cfg.max_iters - 1


def test_cholesky_ik_step_follows_the_inverse_formula(robot):
    """``_solve_one`` (a Cholesky solve per step, pinocchio's arrays read once, the arm's
    columns as a view) follows the plain formula with ``np.linalg.inv`` to rounding: the same
    iterations and q to 1e-9 rad, converging or not, with and without the posture term; the
    step alone agrees to 1e-12."""
    from planners import ik

    rng = np.random.default_rng(4)
    for _ in range(20):
        J, e, h = rng.normal(0, 0.5, (6, 7)), rng.normal(0, 0.1, 6), rng.normal(0, 1, 7)
        Jp = J.T @ np.linalg.inv(J @ J.T + 0.01 * np.eye(6))
        ref = Jp @ e + 0.3 * (h - Jp @ (J @ h))
        np.testing.assert_allclose(ik._dls_step(J, e, 0.01 * np.eye(6), 0.3, h), ref, atol=1e-12)
    assert ik._columns(np.arange(2, 9)) == slice(2, 9)
    assert isinstance(ik._columns(np.array([0, 1, 3])), np.ndarray)
    for posture in (0.0, 0.2):
        cfg = ik.IKConfig(posture_gain=posture)
        for i, T in enumerate(_ik_targets(robot)):
            q0 = robot.random_q(np.random.default_rng(i)) if i % 2 else robot.home
            q, pe, re, it = ik._solve_one(robot, T, q0, cfg)
            q1, pe1, re1, it1 = _dls_reference(robot, T, q0, cfg)
            assert it == it1
            np.testing.assert_allclose(q, q1, atol=1e-9)
            np.testing.assert_allclose([pe, re], [pe1, re1], atol=1e-9)


def test_link_boxes_hold_the_links_and_drop_only_pairs_fcl_finds_apart(robot, shelf):
    """The robot geometries' world boxes (about the bounding spheres' centres, half extents
    ``prefilter.world_half_extents`` of ``RobotBody.box_h``) hold every vertex of the geometry, and every robot pair or robot-obstacle pair
    they find apart (``boxes_apart``) is one FCL's narrow phase finds free, over states where
    some pairs collide; they find a good share of the pairs apart."""
    import fcl

    from planners.prefilter import boxes_apart, world_half_extents

    ck, q_grasp, rng = _two_samples_and_a_grasp(robot, shelf, 6)
    body = ck.body
    obs = ck.obstacle_layers.obstacle_set("free", None)
    req = fcl.CollisionRequest()
    dropped = kept = hits = 0
    for i in range(60):
        q = np.clip(q_grasp + rng.normal(0, 0.4, 7), robot.lower, robot.upper)
        P = robot.geom_poses(q)
        body.place(P)
        wc = np.einsum("gij,gj->gi", P[:, :3, :3], body.sph_c) + P[:, :3, 3]
        we = world_half_extents(P, body.box_h)
        for g, geom in enumerate(robot.geoms):
            if geom.kind == "mesh":
                v = np.asarray(geom.size, np.float64)
            else:  # a box: its corners
                v = np.array(np.meshgrid(*[[-s / 2, s / 2] for s in geom.size])).reshape(3, -1).T
            w = v @ P[g, :3, :3].T + P[g, :3, 3]
            assert (np.abs(w - wc[g]) <= we[g]).all()
        pairs = [(a, b, body.objs[b]) for a, b in body.pairs]
        lo, hi = obs.lo, obs.hi
        ca, ea = wc[body.pairs[:, 0]], we[body.pairs[:, 0]]
        apart = boxes_apart(ca, ea, wc[body.pairs[:, 1]], we[body.pairs[:, 1]]).tolist()
        for g in range(len(robot.geoms)):
            gap = boxes_apart(
                wc[[g]].repeat(len(lo), 0), we[[g]].repeat(len(lo), 0), (lo + hi) / 2, (hi - lo) / 2
            )
            pairs += [(g, m, o) for m, o in enumerate(obs.objs)]
            apart += gap.tolist()
        for (a, _, o), sep in zip(pairs, apart):
            if sep:
                assert fcl.collide(body.objs[a], o, req, fcl.CollisionResult()) == 0
                dropped += 1
            else:
                kept += 1
                hits += fcl.collide(body.objs[a], o, req, fcl.CollisionResult()) > 0
    assert dropped > 0.3 * (dropped + kept) and hits > 0


def test_held_part_boxes_drop_only_pairs_fcl_finds_apart(robot, shelf):
    """The held parts' world boxes (about their spheres' centres, half extents from
    ``HeldTarget.arrays``' ``box_pad`` / ``box`` at the tool pose) found apart from an obstacle's AABB or a link's box leave pairs FCL's narrow phase
    finds free (padded parts against the world and the arm, exact parts against what they
    touched), carrying the target near the grasp; many pairs are dropped, some collide."""
    import fcl

    from planners.prefilter import boxes_apart, world_half_extents

    ck, q_grasp, rng = _two_samples_and_a_grasp(robot, shelf, 7)
    ck.attach(q_grasp)
    h = ck.held.arrays("attached", ck.obstacle_layers)
    req = fcl.CollisionRequest()
    counts = {"dropped": 0, "kept": 0, "hits": 0}
    for _ in range(40):
        q = np.clip(q_grasp + rng.normal(0, 0.15, 7), robot.lower, robot.upper)
        P = robot.geom_poses(q)
        ck.body.place(P)
        T = robot.tcp_pose(q) @ h["T_rel"]
        wc = np.einsum("gij,gj->gi", P[:, :3, :3], ck.body.sph_c) + P[:, :3, 3]
        we = world_half_extents(P, ck.body.box_h)
        pc = np.einsum("sij,sj->si", T[:, :3, :3], h["centre"]) + T[:, :3, 3]
        sides = [
            (h["objs"], (pc, world_half_extents(T, h["box_pad"])), h["world"].objs, h["world"]),
            (h["exact"], (pc, world_half_extents(T, h["box"])), h["touched"].objs, h["touched"]),
        ]
        for objs, (pc, pe), others, obs in sides:
            for s, o in enumerate(objs):
                o.setRotation(T[s, :3, :3])
                o.setTranslation(T[s, :3, 3])
                m, near = len(others), list(others)
                apart = boxes_apart(
                    pc[[s]].repeat(m, 0),
                    pe[[s]].repeat(m, 0),
                    (obs.lo + obs.hi) / 2,
                    (obs.hi - obs.lo) / 2,
                ).tolist()
                if objs is h["objs"]:
                    nh = ck.body.nonhand
                    near += [ck.body.objs[g] for g in nh]
                    apart += boxes_apart(
                        pc[[s]].repeat(len(nh), 0), pe[[s]].repeat(len(nh), 0), wc[nh], we[nh]
                    ).tolist()
                for b, sep in zip(near, apart):
                    hit = fcl.collide(o, b, req, fcl.CollisionResult()) > 0
                    assert not (sep and hit)
                    counts["dropped" if sep else "kept"] += 1
                    counts["hits"] += hit
    assert counts["dropped"] > counts["kept"] > 0 and counts["hits"] > 0, counts
