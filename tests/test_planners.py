"""Planners: kinematics, collision world, IK, grasps, OMPL, robust validity, retrieval, CLI.

Scenes are built inline (planners.shelf_demo and small MJCF strings), no generated data needed.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from planners.collision import CheckerConfig, CollisionChecker
from planners.compose import compose_robot_scene
from planners.errors import PlanningError, TargetError
from planners.grasps import sample_grasps
from planners.ik import IKProblem, build_ik, pose_error, solve_ik
from planners.ompl_plan import MotionConfig, build_motion_problem, path_valid, solve_motion
from planners.robot import load_robot
from planners.shelf_demo import write_shelf_scene
from planners.smoothing import path_length, shortcut
from planners.timing import TimingConfig, time_parameterize
from planners.world import load_scene, scene_from_model


@pytest.fixture(scope="module")
def robot():
    return load_robot("panda")


@pytest.fixture(scope="module")
def shelf(tmp_path_factory):
    d = tmp_path_factory.mktemp("shelf")
    scene = write_shelf_scene(d / "scene.xml")
    composed = compose_robot_scene(scene, d / "composed.xml")
    return scene, composed


def _set_arm(model, data, robot, q, finger=0.04):
    for n, v in zip(robot.spec.arm_joints, q):
        data.qpos[model.jnt_qposadr[model.joint(n).id]] = v
    for n in robot.spec.gripper_joints:
        data.qpos[model.jnt_qposadr[model.joint(n).id]] = finger


def test_fk_matches_mujoco(robot, shelf):
    model = mujoco.MjModel.from_xml_path(str(shelf[1]))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    err = 0.0
    for _ in range(50):
        q = robot.random_q(rng)
        _set_arm(model, data, robot, q)
        mujoco.mj_kinematics(model, data)
        for link in (
            "panda_link1",
            "panda_link4",
            "panda_link7",
            "panda_hand",
            "panda_hand_tcp",
            "panda_rightfinger",
        ):
            T = robot.frame_pose(q, link)
            b = model.body(link).id
            err = max(
                err,
                np.abs(T[:3, 3] - data.xpos[b]).max(),
                np.abs(T[:3, :3] - data.xmat[b].reshape(3, 3)).max(),
            )
    assert err < 1e-6


def test_jacobian_finite_differences(robot):
    q = robot.home + 0.1
    J = robot.tcp_jacobian(q)
    eps = 1e-6
    T0 = robot.tcp_pose(q)
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = eps
        e = pose_error(T0, robot.tcp_pose(q + dq)) / eps
        np.testing.assert_allclose(J[:, j], e, atol=1e-4)


def test_ik_reaches_fk_pose(robot):
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = robot.random_q(rng)
        T = robot.tcp_pose(q)
        res = solve_ik(robot, build_ik(robot, T, rng=rng))
        assert res.success and robot.within_limits(res.q)
        assert np.linalg.norm(robot.tcp_pose(res.q)[:3, 3] - T[:3, 3]) < 2e-4
    far = np.eye(4)
    far[:3, 3] = [3.0, 0, 0]
    assert not solve_ik(robot, IKProblem(far, robot.home[None])).success


def test_fcl_agrees_with_mujoco_on_robot_scene_contacts(robot, shelf):
    """Robot-vs-scene collision: FCL world (from the compiled scene) vs MuJoCo's contacts."""
    model = mujoco.MjModel.from_xml_path(str(shelf[1]))
    data = mujoco.MjData(model)
    sample = scene_from_model(mujoco.MjModel.from_xml_path(str(shelf[0])))
    ck = CollisionChecker(robot, [sample], target=None)
    robot_bodies = {
        model.body(n).id
        for n in [model.body(i).name for i in range(model.nbody)]
        if n.startswith("panda_")
    }
    rng = np.random.default_rng(2)
    agree, n_coll, total = 0, 0, 300
    for _ in range(total):
        q = robot.random_q(rng)
        q[0] = rng.uniform(-0.9, 0.9)  # face the shelf: more contacts
        _set_arm(model, data, robot, q)
        mujoco.mj_forward(model, data)
        mj = any(
            (model.geom_bodyid[c.geom1] in robot_bodies)
            != (model.geom_bodyid[c.geom2] in robot_bodies)
            and c.dist < 0
            for c in data.contact[: data.ncon]
        )
        fc = bool(ck.sample_collisions(q)[0]) if not ck.self_collision(q) else None
        if fc is None:  # self-collision: MuJoCo does not model the SRDF pairs; skip
            total -= 1
            continue
        n_coll += fc
        agree += fc == mj
    assert n_coll > 20, "the test should see collisions"
    assert agree / total > 0.98, f"agreement {agree}/{total}"


def test_world_builds_every_geom_type():
    xml = """<mujoco><asset><mesh name="m" vertex="0 0 0 0.1 0 0 0 0.1 0 0 0 0.1"/></asset><worldbody>
      <body name="env_00"><geom name="env_00_c00" type="box" size="0.1 0.2 0.05" pos="0.5 0 0" euler="0 0 0.4"/>
        <geom name="env_00_c01" type="sphere" size="0.07" pos="0 0.5 0"/>
        <geom name="env_00_c02" type="cylinder" size="0.05 0.1" pos="-0.5 0 0" euler="0.5 0 0"/>
        <geom name="env_00_c03" type="capsule" size="0.04 0.1" pos="0 -0.5 0"/>
        <geom name="env_00_c04" type="ellipsoid" size="0.05 0.08 0.1" pos="0.5 0.5 0"/>
        <geom name="env_00_v" type="box" size="1 1 1" contype="0" conaffinity="0"/></body>
      <body name="object_00" pos="-0.5 -0.5 0"><freejoint/><geom name="object_00_c00" type="mesh" mesh="m"/></body>
      <body name="probe" mocap="true"><geom name="probe" type="sphere" size="0.03" contype="0" conaffinity="0"/></body>
    </worldbody></mujoco>"""
    import fcl

    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    s = scene_from_model(model)
    names = sorted(g.name for g in s.geoms)
    assert (
        "env_00_v" not in names and "object_00_c00" in names and len(names) == 6
    )  # the probe has contype 0
    geoms = list(s.geoms)
    probe = fcl.CollisionObject(fcl.Sphere(0.03), fcl.Transform())
    rng = np.random.default_rng(3)
    pid = model.geom("probe").id
    agree = total = 0
    for g in geoms:
        gid = model.geom(g.name).id
        obj = fcl.CollisionObject(g.geometry, fcl.Transform(g.pose[:3, :3], g.pose[:3, 3]))
        for _ in range(40):
            p = g.pose[:3, 3] + rng.normal(0, 0.08, 3)
            data.mocap_pos[0] = p
            mujoco.mj_forward(model, data)
            d_mj = mujoco.mj_geomDistance(model, data, gid, pid, 0.5, None)
            probe.setTranslation(p)
            hit = fcl.collide(probe, obj, fcl.CollisionRequest(), fcl.CollisionResult()) > 0
            if abs(d_mj) > 1e-3:
                total += 1
                agree += hit == (d_mj < 0)
    assert agree == total and total > 200


def test_grasps_on_box_are_antipodal():
    import trimesh

    box = trimesh.creation.box((0.05, 0.06, 0.15))
    box.apply_translation([0.0, 0.0, 0.3])
    gs = sample_grasps(box.vertices, np.array([-0.55, 0, 0]), rng=np.random.default_rng(0))
    assert gs
    for g in gs[:10]:
        R = g.pose[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) > 0
        assert any(abs(g.width - w) < 1e-6 for w in (0.05, 0.06))
        assert g.pose[0, 2] > 0.3  # approach from the robot side (+x), pitched at most 1.2 rad


def test_ompl_plans_around_obstacle_and_seeded_setup():
    def valid(q):  # a wall at |q0| < 0.2 unless q1 > 0.8
        return not (abs(q[0]) < 0.2 and q[1] < 0.8)

    lo, hi = -np.ones(2), np.ones(2)
    pb = build_motion_problem(
        [-0.6, 0], [0.6, 0], lo, hi, valid, MotionConfig(time_limit=2.0, resolution=0.01)
    )
    W = solve_motion(pb)
    assert (
        path_valid(valid, W, 0.01) and np.allclose(W[0], [-0.6, 0]) and np.allclose(W[-1], [0.6, 0])
    )
    S = shortcut(W, valid, 0.01, 50, np.random.default_rng(0))
    assert path_valid(valid, S, 0.01) and path_length(S) <= path_length(W) + 1e-9
    with pytest.raises(PlanningError):
        build_motion_problem([0, 0], [0.6, 0], lo, hi, valid)  # start in collision
    with pytest.raises(PlanningError, match="Available planners"):
        MotionConfig(planner="nope")


def test_time_parameterization_respects_limits():
    P = np.array([[0.0, 0.0], [1.0, 0.5], [1.0, 2.0]])
    vmax = np.array([1.0, 2.0])
    cfg = TimingConfig(velocity_scale=1.0, acceleration=3.0, dt=0.005)
    t, Q = time_parameterize([P[:2], P[1:]], vmax, cfg)
    v = np.diff(Q, axis=0) / np.diff(t)[:, None]
    assert np.all(np.abs(v) <= vmax * 1.001)
    a = np.diff(v, axis=0) / np.diff(t)[1:, None]
    assert np.abs(a).max() <= 3.0 * 1.05
    np.testing.assert_allclose(Q[-1], P[-1])
    assert np.any(np.all(np.isclose(Q, P[1]), axis=1))  # the corner is reached exactly


def test_robust_validity_and_chance_constraint(robot, shelf):
    a = load_scene(shelf[0])
    # sample B: one extra box at the wrist of the home configuration
    q = robot.home.copy()
    p = robot.frame_pose(q, "panda_link6")[:3, 3]
    xml = (
        Path(shelf[0])
        .read_text()
        .replace(
            "</worldbody>",
            f'<body name="env_01"><geom name="env_01_c00" type="box" size="0.03 0.03 0.03" '
            f'pos="{p[0]} {p[1]} {p[2]}"/></body></worldbody>',
        )
    )
    b = scene_from_model(mujoco.MjModel.from_xml_string(xml.replace('meshdir="assets"', "")), "B")
    assert CollisionChecker(robot, [a]).state_valid(q)
    robust = CollisionChecker(robot, [a, b])
    assert not robust.state_valid(q)
    assert robust.sample_collisions(q).tolist() == [False, True]
    assert CollisionChecker(robot, [a, b], config=CheckerConfig(delta=0.5)).state_valid(q)
    assert CollisionChecker(robot, [a, a, b], config=CheckerConfig(delta=0.34)).state_valid(q)
    assert not CollisionChecker(robot, [a, a, b], config=CheckerConfig(delta=0.3)).state_valid(q)


def test_unknown_target_lists_names(robot, shelf):
    from planners.retrieval import build_retrieval

    with pytest.raises(TargetError, match=r"Objects in this scene: \['object_00', 'object_01'"):
        build_retrieval(robot, [load_scene(shelf[0])], "object_99")


def test_cli_unknown_target_exit_code(shelf, tmp_path):
    out = tmp_path / "plan.json"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "real2sim.cli",
            "plan",
            str(shelf[0]),
            "--target",
            "mug",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    assert "Unknown target 'mug'" in r.stderr and "object_01" in r.stderr
    assert not out.exists()


def test_resolve_scene_files(tmp_path):
    from planners.world import resolve_scene_files

    for k in range(3):
        (tmp_path / f"scene_{k:02d}.xml").write_text("<mujoco/>")
    (tmp_path / "scene.xml").write_text("<mujoco/>")
    (tmp_path / "scene_panda.xml").write_text("<mujoco/>")
    assert [f.name for f in resolve_scene_files(tmp_path)] == [
        "scene_00.xml",
        "scene_01.xml",
        "scene_02.xml",
    ]
    assert [f.name for f in resolve_scene_files(tmp_path / "scene.xml")] == ["scene.xml"]
    assert len(resolve_scene_files(tmp_path / "scene.xml", ["scene_0*.xml"])) == 3
    (tmp_path / "scene.json").write_text(
        json.dumps({"samples": [{"xml": "scene_01.xml", "seed": 1}]})
    )
    assert [f.name for f in resolve_scene_files(tmp_path)] == ["scene_01.xml"]
    with pytest.raises(PlanningError, match="No scene files match"):
        resolve_scene_files(tmp_path, ["nothing_*.xml"])


def test_cli_enclosed_target_is_unreachable(tmp_path):
    """A target inside a closed box: exit 3 with a clear message, and a plan.json that says
    why (per stage, with what collides) instead of a motion."""
    scene = write_shelf_scene(tmp_path / "scene.xml")
    xml = scene.read_text().replace(
        "</worldbody>",
        """<body name="env_01">
      <geom name="env_01_c00" type="box" pos="0.02 0 0.225" size="0.045 0.045 0.002" euler="0 1.5708 0"/>
      <geom name="env_01_c01" type="box" pos="0.02 0 0.30" size="0.05 0.05 0.002"/>
      <geom name="env_01_c02" type="box" pos="0.02 0.045 0.225" size="0.05 0.002 0.075"/>
      <geom name="env_01_c03" type="box" pos="0.02 -0.045 0.225" size="0.05 0.002 0.075"/></body></worldbody>""",
    )
    scene.write_text(xml)
    out = tmp_path / "plan.json"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "real2sim.cli",
            "plan",
            str(scene),
            "--target",
            "object_01",
            "--out",
            str(out),
            "--time-limit",
            "5",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode in (3, 4), r.stderr[-1500:]
    assert "object_01 cannot be retrieved" in r.stderr and "Traceback" not in r.stderr
    p = json.loads(out.read_text())
    assert p["status"] == "unreachable" and p["target"] == "object_01" and "positions" not in p
    reason = p["reason"]
    assert reason["grasps_tried"] >= 1 and reason["stages"]
    assert reason["code"] in {s["code"] for s in reason["stages"]}
    if r.returncode == 3:  # the box's walls are what the hand hits
        walls = [w for s in reason["stages"] for w in s["details"].get("with", [])]
        assert any(w["obstacle"] == "env_01" for w in walls), reason


def test_generic_robot_from_urdf_and_srdf():
    """The robot layer is generic: the Panda's URDF + SRDF by path give the same robot."""
    from planners.robot import get_robot_spec, load_robot

    ref = get_robot_spec("panda")
    spec = get_robot_spec(ref.urdf)
    assert spec.arm_joints == ref.arm_joints and spec.tcp_frame == "panda_hand_tcp"
    assert "panda_leftfinger" in spec.hand_links and spec.home is not None
    a, b = load_robot(spec), load_robot(ref)
    q = np.full(7, 0.3) - np.array([0, 0, 0, 2.0, 0, -1.5, 0])
    np.testing.assert_allclose(a.tcp_pose(q), b.tcp_pose(q), atol=1e-12)
    assert len(a.self_pairs) == len(b.self_pairs)
    with pytest.raises(PlanningError, match="Available robots"):
        get_robot_spec("ur5")


def _touch_scene(wall_gap: float) -> str:
    """A 4 cm box target (object_00) 2 mm above a board, a wall ``wall_gap`` behind it, 3 m
    away from the robot (so only the held target can collide)."""
    x0 = 3.0
    return f"""<mujoco><worldbody>
      <body name="env_00"><geom name="env_00_c00" type="box" size="0.2 0.2 0.01" pos="{x0} 0 -0.01"/></body>
      <body name="env_01"><geom name="env_01_c00" type="box" size="0.01 0.2 0.2"
        pos="{x0 + 0.02 + wall_gap + 0.01} 0 0.2"/></body>
      <body name="object_00" pos="{x0} 0 0.022"><freejoint/>
        <geom name="object_00_c00" type="box" size="0.02 0.02 0.02"/></body>
    </worldbody></mujoco>"""


def test_held_target_margin_only_from_what_it_does_not_touch_at_the_grasp(robot):
    """A padded target (1 cm) whose support and back wall are closer than the padding at the
    grasp is checked exactly against them (the grasp state has no more margin to give), and a
    real overlap is still a collision."""
    free = scene_from_model(mujoco.MjModel.from_xml_string(_touch_scene(0.005)))
    ck = CollisionChecker(robot, [free], "object_00", CheckerConfig(attached_padding=0.01))
    q = robot.home
    ck.attach(q)
    assert ck._touch[0] == {"env_00_c00", "env_01_c00"}
    ck.set_mode("attached")
    assert not ck.sample_collisions(q)[0]
    ck.set_mode("lift")
    assert not ck.sample_collisions(q)[0]
    overlap = scene_from_model(mujoco.MjModel.from_xml_string(_touch_scene(-0.002)))
    ck = CollisionChecker(robot, [overlap], "object_00", CheckerConfig(attached_padding=0.01))
    ck.attach(q)
    ck.set_mode("attached")
    assert ck.sample_collisions(q)[0]


def _hidden_scene(neighbour: str) -> str:
    """A 4 cm box target (object_00) on a board, a wall 8 cm behind it, and a neighbour:
    "beside" the free space behind the target, 1.5 cm off the line of its side; or "diagonal",
    turned 45 degrees, starting beside the target (so not behind it) and reaching into that
    space. 3 m from the robot, so only the held target can collide."""
    x0 = 3.0
    side = {
        "beside": f'<body name="object_01" pos="{x0 + 0.06} 0.05 0.02"><freejoint/>'
        '<geom name="object_01_c00" type="box" size="0.02 0.015 0.015"/></body>',
        "diagonal": f'<body name="object_01" pos="{x0 + 0.045} 0.035 0.02" euler="0 0 45">'
        '<freejoint/><geom name="object_01_c00" type="box" size="0.02 0.02 0.015"/></body>',
    }[neighbour]
    return f"""<mujoco><worldbody>
      <body name="env_00"><geom name="env_00_c00" type="box" size="0.2 0.2 0.01" pos="{x0} 0 -0.01"/></body>
      <body name="env_01"><geom name="env_01_c00" type="box" size="0.01 0.2 0.2"
        pos="{x0 + 0.02 + 0.08 + 0.01} 0 0.2"/></body>
      <body name="object_00" pos="{x0} 0 0.0205"><freejoint/>
        <geom name="object_00_c00" type="box" size="0.02 0.02 0.02"/></body>{side}
    </worldbody></mujoco>"""


def test_held_target_carries_its_hidden_extent_in_attached_mode(robot):
    """With ``attach(q, hidden=...)`` the held target is checked, in "attached" mode only,
    together with the space behind its believed back up to what stands behind it (the wall, 8 cm
    back): a turn that swings that space into a neighbour collides, though the believed target
    stays clear of it; the same turn is free in "lift" mode and without the hidden extent."""
    from planners.pull_out import hidden_extent

    scene = scene_from_model(mujoco.MjModel.from_xml_string(_hidden_scene("beside")))
    a = np.array([1.0, 0.0, 0.0])
    tv = np.vstack([g.world_vertices() for g in scene.object_geoms("object_00")])
    others = [g.world_vertices() for g in scene.other_geoms("object_00")]
    pts = hidden_extent(tv, others, a, 0.10, 0.005)
    np.testing.assert_allclose(pts.max(0), [3.095, 0.015, 0.0355], atol=1e-6)
    np.testing.assert_allclose(pts.min(0), [2.98, -0.015, 0.0055], atol=1e-6)
    assert hidden_extent(tv, others, a, 0.0, 0.005) is None  # no hidden depth allowed
    q = robot.home.copy()
    turned = q.copy()
    turned[0] += 0.012  # the target, 3 m out, moves ~36 mm to +y
    cfg = CheckerConfig(attached_padding=0.005, object_padding=0.0)
    for hidden, expect in ((None, False), ((a, 0.10, 0.005), True)):
        ck = CollisionChecker(robot, [scene], "object_00", cfg)
        ck.attach(q, hidden)
        assert len(ck.held.ghost[0]) == (hidden is not None)  # built clear of board and wall
        ck.set_mode("attached")
        assert not ck.sample_collisions(q)[0] and ck.state_valid(q)
        assert ck.sample_collisions(turned)[0] == expect
        assert ck.state_valid(turned) == (not expect)  # the pairwise prefilter agrees
        if expect:
            hits = ck.collisions(turned)
            assert {h["robot"] for h in hits} == {"held object_00 (hidden extent)"}, hits
        ck.set_mode("lift")
        assert not ck.sample_collisions(turned)[0] and ck.state_valid(turned)
    # a hidden extent that would collide at the grasp is not carried
    diagonal = scene_from_model(mujoco.MjModel.from_xml_string(_hidden_scene("diagonal")))
    ck = CollisionChecker(robot, [diagonal], "object_00", cfg)
    ck.attach(q, (a, 0.10, 0.005))
    assert ck.held.ghost[0] == []
    ck.set_mode("attached")
    assert ck.state_valid(q)


def test_robust_union_check_agrees_with_per_sample_checks(robot, shelf):
    """Robust mode checks the robot once against the union of the samples' obstacles; that must
    give exactly what checking each sample does, free and with a held target."""
    a = load_scene(shelf[0])
    xml = Path(shelf[0]).read_text()
    rng = np.random.default_rng(5)
    extra = "".join(
        f'<body name="env_9{i}"><geom name="env_9{i}_c00" type="box" size="0.05 0.05 0.05" '
        f'pos="{x:.3f} {y:.3f} {z:.3f}"/></body>'
        for i, (x, y, z) in enumerate(rng.uniform([0.2, -0.4, 0.1], [0.6, 0.4, 0.8], (4, 3)))
    )
    b = scene_from_model(
        mujoco.MjModel.from_xml_string(
            xml.replace("</worldbody>", extra + "</worldbody>").replace('meshdir="assets"', "")
        ),
        "B",
    )
    target = next(g.body for g in a.geoms if g.body.startswith("object_"))
    ck = CollisionChecker(robot, [a, b], target)
    n_hit = 0
    for mode in ("free", "attached"):
        if mode == "attached":
            ck.attach(robot.home)
            ck.set_mode("attached")
        for _ in range(150):
            q = robot.random_q(rng)
            q[0] = rng.uniform(-0.9, 0.9)
            per_sample = ck.sample_collisions(q)
            n_hit += per_sample.any()
            assert ck.state_valid(q) == (not per_sample.any())
    assert n_hit > 20, "the test should see collisions"


def test_ik_fused_pass_gives_the_robot_pose_and_jacobian_bit_for_bit(robot):
    from planners.ik import _tcp_pose_jacobian

    rng = np.random.default_rng(2)
    for _ in range(20):
        q = robot.random_q(rng)
        T, J = _tcp_pose_jacobian(robot, robot.full_q(q))
        np.testing.assert_array_equal(T, robot.tcp_pose(q))
        np.testing.assert_array_equal(J, robot.tcp_jacobian(q))


def test_pose_error_rotation_part_is_the_rotation_vector():
    from scipy.spatial.transform import Rotation

    for rv in ([0, 0, 0], [1e-10, 0, 0], [0.3, -0.2, 0.1], [0, 0, np.pi - 1e-8], [np.pi, 0, 0]):
        G = np.eye(4)
        G[:3, :3] = Rotation.from_rotvec(rv).as_matrix()
        G[:3, 3] = [0.1, 0.2, 0.3]
        e = pose_error(np.eye(4), G)
        np.testing.assert_allclose(e[:3], [0.1, 0.2, 0.3])
        np.testing.assert_allclose(np.abs(e[3:]), np.abs(rv), atol=1e-6)  # the sign at pi


def test_grasp_contacts_straddle_the_tool_centre_and_grasps_are_distinct():
    import trimesh

    box = trimesh.creation.box((0.05, 0.06, 0.15))
    box.apply_translation([0.0, 0.0, 0.3])
    why: dict = {}
    gs = sample_grasps(
        box.vertices, np.array([-0.55, 0, 0]), rng=np.random.default_rng(1), rejected=why
    )
    assert len(gs) == 60 and why["points"] == 300
    keys = set()
    for g in gs:
        c, y = g.pose[:3, 3], g.pose[:3, 1]
        np.testing.assert_allclose(g.contacts, [c - g.width / 2 * y, c + g.width / 2 * y])
        keys.add(tuple(np.round(np.r_[c / 0.01, y * 4, g.pose[:3, 2] * 4]).astype(int)))
    assert len(keys) == len(gs)


def test_objects_other_than_the_target_are_checked_grown_by_the_padding(robot):
    """``pad_objects`` grows every free object but the target by the padding (a box, a thin
    slab across its thin side too, exactly); the environment is unchanged. The
    checker sees the grown objects: a neighbour d away from the robot collides with a padding
    above d and not with one well below it."""
    from planners.world import pad_objects

    x, y, z = robot.tcp_pose(robot.home)[:3, 3]
    xml = f"""<mujoco><worldbody>
      <body name="env_00"><geom type="box" size="0.1 0.1 0.01" pos="{x + 0.5} {y} {z}"/></body>
      <body name="object_00" pos="{x + 0.3} {y} {z - 0.3}"><freejoint/>
        <geom type="box" size="0.02 0.02 0.02"/></body>
      <body name="object_01" pos="{x} {y} {z - 0.05}"><freejoint/>
        <geom type="box" size="0.05 0.05 0.005"/></body>
    </worldbody></mujoco>"""
    s = scene_from_model(mujoco.MjModel.from_xml_string(xml))
    p = pad_objects(s, 0.005, keep="object_00")
    box = {g.body: g.world_vertices() for g in s.geoms}
    grown = {g.body: g.world_vertices() for g in p.geoms}
    np.testing.assert_array_equal(grown["env_00"], box["env_00"])
    np.testing.assert_array_equal(grown["object_00"], box["object_00"])
    lo, hi = box["object_01"].min(0), box["object_01"].max(0)
    growth = np.r_[grown["object_01"].max(0) - hi, lo - grown["object_01"].min(0)]
    np.testing.assert_allclose(growth, 0.005, atol=1e-9)  # 5 mm across the slab too
    assert pad_objects(s, 0.0) is s
    d = CollisionChecker(robot, [s], "object_00", CheckerConfig(object_padding=0.0)).clearance(
        robot.home
    )[0]
    assert 0.005 < d < 0.1  # the slab is just below the fingers
    for pad, collides in ((d - 0.001, False), (d + 0.001, True)):
        ck = CollisionChecker(robot, [s], "object_00", CheckerConfig(object_padding=pad))
        assert ck.sample_collisions(robot.home)[0] == collides
        assert ck.state_valid(robot.home) != collides
