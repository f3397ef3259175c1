"""Retrieval end to end on the inline demo shelf: plan, dense re-check, robust refusal, MuJoCo run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from planners.collision import CollisionChecker
from planners.compose import compose_robot_scene
from planners.execute import execute_plan
from planners.ompl_plan import MotionConfig, path_valid
from planners.retrieval import RetrievalConfig, build_retrieval, solve_retrieval
from planners.robot import load_robot
from planners.shelf_demo import write_shelf_scene
from planners.world import load_scene, scene_from_model

TARGET = "object_01"


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("retrieval")
    scene = write_shelf_scene(d / "scene.xml")
    robot = load_robot("panda")
    sample = load_scene(scene)
    cfg = RetrievalConfig(motion=MotionConfig(time_limit=20.0))
    plan = solve_retrieval(build_retrieval(robot, [sample], TARGET, cfg))
    return d, scene, robot, sample, plan


def _with_box(scene_xml, p, half=0.04):
    xml = (
        Path(scene_xml)
        .read_text()
        .replace(
            "</worldbody>",
            f'<body name="env_09"><geom name="env_09_c00" type="box" size="{half} {half} {half}" '
            f'pos="{p[0]} {p[1]} {p[2]}"/></body></worldbody>',
        )
    )
    return scene_from_model(mujoco.MjModel.from_xml_string(xml), "with_box")


def test_plan_is_complete_and_dense_recheck_is_free(setup):
    _d, _scene, robot, sample, plan = setup
    names = [p.name for p in plan.phases]
    assert names == ["transit", "approach", "grasp", "lift", "retreat", "transfer"]
    assert np.all(np.diff(plan.times) > 0)
    v = np.diff(plan.positions, axis=0) / np.diff(plan.times)[:, None]
    assert np.all(np.abs(v) <= robot.velocity_limit * 1.01)
    assert not plan.collides.any() and plan.clearance.shape == (1,)
    np.testing.assert_allclose(plan.positions[0], robot.home)
    # independent dense re-check (fresh checker, 2 mrad) of the timed path, phase by phase
    ck = CollisionChecker(robot, [sample], TARGET)
    grasp_q = plan.phases[2].path[0]
    ck.attach(grasp_q)
    spans = {n: (a, b) for n, a, b in plan.phase_times}
    for i in range(1, len(plan.times)):
        t = plan.times[i]
        phase = next(n for n, (a, b) in spans.items() if a < t <= b + 1e-9)
        ck.set_mode(
            {"transit": "free", "approach": "free", "grasp": "lift", "lift": "lift"}.get(
                phase, "attached"
            )
        )
        a, b = plan.positions[i - 1], plan.positions[i]
        n = max(1, int(np.ceil(np.abs(b - a).max() / 0.002)))
        for k in range(n + 1):
            assert not ck.sample_collisions(a + (b - a) * k / n)[0], (
                f"collision in {phase} at t={t:.2f}"
            )
    json.dumps(plan.to_dict())  # serialisable


def test_robust_planner_refuses_path_colliding_in_one_sample(setup):
    _d, scene, robot, sample, plan = setup
    transit = plan.phases[0].path
    # an obstacle on an arm link of the single-sample plan's transit motion, clear of the
    # transit's ends and as far from the shelf's target as such a place is (near the shelf it
    # blocks the grasps too); which plan is found first depends on the machine's load, so the
    # place is searched for, not fixed
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(transit, axis=0), axis=1))]
    target = np.vstack([g.world_vertices() for g in sample.object_geoms(TARGET)]).mean(0)
    spots = []
    for f in (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8):
        mid = np.array([np.interp(f * s[-1], s, transit[:, j]) for j in range(transit.shape[1])])
        for link in ("panda_link3", "panda_link4", "panda_link5", "panda_link6", "panda_link7"):
            p = robot.frame_pose(mid, link)[:3, 3]
            spots.append((-float(np.linalg.norm(p - target)), f, link, p))
    for _d, _f, _link, p in sorted(spots, key=lambda x: x[0]):
        other = _with_box(scene, p, half=0.03)
        ck_b = CollisionChecker(robot, [other], TARGET)
        if ck_b.state_valid(transit[0]) and ck_b.state_valid(transit[-1]):
            break
    else:
        pytest.fail("no place on the transit for the test obstacle clear of its ends")
    assert not path_valid(ck_b.state_valid, transit, 0.01), (
        "the test obstacle must block the first plan"
    )
    robust = CollisionChecker(robot, [sample, other], TARGET)
    assert not path_valid(robust.state_valid, transit, 0.01)
    # without the short pull-out's deeper carry (tests/test_plan_hidden_carry.py): its longer
    # held target leaves this target few grasps whose transfer is found in time on a loaded
    # machine, and the subject here is the refusal
    cfg = RetrievalConfig(motion=MotionConfig(time_limit=20.0), carry_short_pull=0.0)
    plan2 = solve_retrieval(build_retrieval(robot, [sample, other], TARGET, cfg))
    assert plan2.collides.tolist() == [False, False] and plan2.clearance.shape == (2,)
    assert path_valid(ck_b.state_valid, plan2.phases[0].path, 0.005)


def test_execution_in_mujoco_extracts_target(setup):
    d, scene, _robot, _sample, plan = setup
    composed = compose_robot_scene(scene, d / "composed.xml")
    res = execute_plan(str(composed), plan.to_dict())
    assert res.target_in_hand and res.extracted, res
    assert res.max_other_motion < 0.005, res.others_moved
    assert res.tracking_error < 0.02


def test_cli_writes_plan_and_preview(setup, tmp_path):
    _d, scene, robot, _sample, _plan = setup
    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "real2sim.cli",
            "plan",
            str(scene),
            "--target",
            TARGET,
            "--out",
            str(out),
            "--preview",
            str(png),
            "--time-limit",
            "20",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    p = json.loads(out.read_text())
    assert p["joint_names"] == list(robot.spec.arm_joints) and len(p["times"]) == len(
        p["positions"]
    )
    assert p["target"] == TARGET and len(p["clearance_per_sample"]) == 1 and "grasp" in p
    assert png.exists() and png.stat().st_size > 10_000


@pytest.mark.slow
def test_same_seed_same_plan_and_planner_choice(setup, tmp_path):
    """Two processes, same seed: identical plans (OMPL seeded once per process). RRT* also plans."""
    _d, scene, _robot, _sample, _plan = setup
    outs = []
    for k, planner in enumerate(("rrtconnect", "rrtconnect", "rrtstar")):
        out = tmp_path / f"plan_{k}.json"
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "real2sim.cli",
                "plan",
                str(scene),
                "--target",
                TARGET,
                "--out",
                str(out),
                "--seed",
                "3",
                "--planner",
                planner,
                "--time-limit",
                "30",
            ],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert r.returncode == 0, r.stderr[-1500:]
        outs.append(json.loads(out.read_text()))
    np.testing.assert_array_equal(
        np.asarray(outs[0]["positions"]), np.asarray(outs[1]["positions"])
    )
    assert outs[2]["stats"]["planner"] == "rrtstar"


def test_a_target_flush_with_a_wall_slides_off_it_before_the_pull_out(setup):
    """A wall 1 mm into the target's back (a completion cut at a back wall, decomposed): lifting
    does not leave it, so every grasp used to fail "still touching"; the lift now goes on along
    the pull-out direction, contacts with the wall still allowed, until the target is clear."""
    from planners.errors import UnreachableError

    _d, scene, robot, sample, _plan = setup
    v = np.vstack([g.world_vertices() for g in sample.object_geoms(TARGET)])
    lo, hi = v.min(0), v.max(0)
    half = 0.04
    wall = _with_box(scene, [hi[0] + half - 0.001, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2], half)
    cfg = RetrievalConfig(motion=MotionConfig(time_limit=20.0))
    plan = solve_retrieval(build_retrieval(robot, [wall], TARGET, cfg))
    assert not plan.collides.any()
    lift = plan.phases[3].path
    ck = CollisionChecker(robot, [wall], TARGET)
    ck.attach(plan.phases[2].path[0])
    ck.set_mode("attached")
    assert not ck.state_valid(lift[0]) and ck.state_valid(lift[-1])
    moved = robot.tcp_pose(lift[-1])[:3, 3] - robot.tcp_pose(lift[0])[:3, 3]
    assert moved[0] < -0.0005 and np.linalg.norm(moved[:2]) <= cfg.release_distance + 1e-3
    with pytest.raises(UnreachableError) as e:
        solve_retrieval(
            build_retrieval(  # time enough for all 40 grasps on a loaded machine
                robot, [wall], TARGET, RetrievalConfig(cfg.motion, release_distance=0.0)
            )
        )
    assert "still_touching" in {f.code for f in e.value.reason.stages}


def test_grasps_whose_motion_is_not_found_quickly_are_retried_after_the_others(setup, monkeypatch):
    """First pass: every grasp with ``first_motion_time`` per OMPL motion; then, with
    ``motion_time``, only the grasps whose motion timed out, and their second failure is the
    one reported."""
    from planners import retrieval
    from planners.errors import UnreachableError
    from planners.reasons import StageFailure

    _d, _scene, robot, sample, _plan = setup
    cfg = RetrievalConfig(motion=MotionConfig(time_limit=20.0), max_grasps=3)
    problem = build_retrieval(robot, [sample], TARGET, cfg)
    index = {id(g): i for i, g in enumerate(problem.grasps)}
    calls = []

    def fake(problem, g, rng, deadline, diag, clock, motion_time):
        i = index[id(g)]
        calls.append((i, motion_time))
        if i == 1:  # not a motion failure: not retried
            return StageFailure("approach", "approach_blocked", "blocked")
        code = "planner_timeout" if motion_time < 1.0 else "motion_in_collision"
        return StageFailure("transfer", code, f"grasp {i} at {motion_time:g} s")

    monkeypatch.setattr(retrieval, "try_grasp", fake)
    with pytest.raises(UnreachableError) as e:
        solve_retrieval(problem)
    assert calls == [(0, 0.25), (1, 0.25), (2, 0.25), (0, 1.0), (2, 1.0)]
    codes = {f.code for f in e.value.reason.stages}
    assert "motion_in_collision" in codes and "planner_timeout" not in codes
    assert e.value.reason.grasps_tried == 3
