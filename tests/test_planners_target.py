"""Choosing the target by a pixel of the capture, and why a target is unreachable.

Scene folders are built inline: the demo shelf (planners.shelf_demo) with a scene.json manifest
and a labels.png made by casting the camera's rays into the scene (the label image of the
object each pixel sees), as ``real2sim scene`` writes them.
"""

from __future__ import annotations

import json
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from planners.errors import NoPlanError, PlanningError, TargetError, UnreachableError
from planners.ompl_plan import MotionConfig
from planners.pixel import object_at_pixel, parse_pixel
from planners.reasons import StageFailure, Unreachable, merge
from planners.retrieval import RetrievalConfig, build_retrieval, solve_retrieval
from planners.robot import load_robot
from planners.shelf_demo import ShelfObject, default_objects, write_shelf_scene
from planners.world import load_scene

W, H = 64, 48
WIDE = ShelfObject((0.02, -0.15), (0.15, 0.15, 0.10))  # wider than the 74 mm opening
# a camera 0.55 m in front of the shelf, looking along +x (OpenCV axes: x right, y down)
K = np.array([[55.0, 0, W / 2], [0, 55.0, H / 2], [0, 0, 1]])
T_WC = np.eye(4)
T_WC[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
T_WC[:3, 3] = [-0.55, 0.0, 0.28]


def _ray_bodies(xml):
    """(H, W) int: the top-level body each pixel's camera ray hits first (-1: nothing)."""
    model = mujoco.MjModel.from_xml_path(str(xml))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    out = np.full((H, W), -1)
    gid = np.zeros(1, np.int32)
    for v in range(H):
        for u in range(W):
            d = T_WC[:3, :3] @ np.linalg.solve(K, [u, v, 1.0])
            d /= np.linalg.norm(d)
            if mujoco.mj_ray(model, data, T_WC[:3, 3].copy(), d, None, 1, -1, gid) >= 0:
                b = int(model.geom_bodyid[gid[0]])
                while model.body_parentid[b]:
                    b = int(model.body_parentid[b])
                out[v, u] = b
    return model, out


def _scene_folder(d, objects):
    """scene.xml, scene.json (real2sim-scene manifest) and labels.png in ``d``."""
    import cv2

    xml = write_shelf_scene(d / "scene.xml", objects, [0] * len(objects))
    names = [f"object_{k:02d}" for k in range(len(objects))]
    model, bodies = _ray_bodies(xml)
    labels = np.zeros((H, W), np.uint16)
    for k, n in enumerate(names):
        labels[bodies == model.body(n).id] = k + 1
    cv2.imwrite(str(d / "labels.png"), labels)
    man = {
        "format": "real2sim-scene",
        "input": {"K": K.tolist(), "width": W, "height": H, "T_wc": T_WC.tolist()},
        "scene": "scene.xml",
        "samples": [],
        "environment": [{"name": "env_00", "kind": "support"}],
        "objects": [
            {"name": n, "pixels": int((labels == k + 1).sum())} for k, n in enumerate(names)
        ],
        "labels": "labels.png",
        "files": ["scene.xml", "labels.png", "scene.json"],
    }
    (d / "scene.json").write_text(json.dumps(man))
    return xml, labels, np.argwhere(bodies == model.body("env_00").id)


def _pixel_of(labels, k):
    v, u = np.nonzero(labels == k + 1)
    i = np.argmin((u - u.mean()) ** 2 + (v - v.mean()) ** 2)
    return int(u[i]), int(v[i])


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("pixel")
    objects = [WIDE, *default_objects()[1:3]]  # object_00 wide, object_01 cylinder, object_02
    xml, labels, env_px = _scene_folder(d, objects)
    assert all((labels == k + 1).sum() > 5 for k in range(3)), "each object must be seen"
    assert len(env_px), "the shelf must be seen"
    return d, xml, labels, env_px


@pytest.fixture(scope="module")
def robot():
    return load_robot("panda")


def _plan_cli(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "real2sim.cli", "plan", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_pixel_picks_the_object_under_it(folder):
    d, xml, labels, _ = folder
    for k in range(3):
        u, v = _pixel_of(labels, k)
        assert object_at_pixel(d, u, v)[0] == f"object_{k:02d}"
        assert object_at_pixel(xml, u, v)[0] == f"object_{k:02d}"  # the MJCF works too
    assert parse_pixel("12,7") == (12, 7)
    with pytest.raises(ValueError, match="U,V"):
        parse_pixel("12")


def test_pixel_on_the_environment_or_outside_the_image_exits_2(folder, tmp_path):
    d, _xml, _labels, env_px = folder
    v, u = env_px[len(env_px) // 2]  # a pixel on the shelf (board or wall)
    out = tmp_path / "plan.json"
    r = _plan_cli(d, "--pixel", f"{u},{v}", "--out", out)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "Traceback" not in r.stderr and not out.exists()
    assert f"Pixel ({u}, {v}) shows no object" in r.stderr
    assert "hits env_00 (support)" in r.stderr and "Nearest objects: object_" in r.stderr
    assert "--target NAME" in r.stderr and "object_01 at --pixel" in r.stderr
    with pytest.raises(TargetError, match=rf"outside the {W}x{H} image"):
        object_at_pixel(d, W, 3)
    with pytest.raises(TargetError, match="outside"):
        object_at_pixel(d, 5, -1)
    from real2sim.cli import main

    assert main(["plan", str(d), "--pixel", "500,3", "--out", str(out)]) == 2
    for both_or_neither in (["--pixel", "1,2", "--target", "object_00"], []):
        with pytest.raises(SystemExit) as e:
            main(["plan", str(d), *both_or_neither, "--out", str(out)])
        assert e.value.code == 2
    assert not out.exists()


def test_pixel_without_labels_says_how_to_choose(tmp_path):
    write_shelf_scene(tmp_path / "scene.xml")
    with pytest.raises(TargetError, match="--target NAME"):
        object_at_pixel(tmp_path, 3, 3)  # no manifest
    man = {"format": "real2sim-scene", "scene": "scene.xml", "input": {"width": 4, "height": 4}}
    (tmp_path / "scene.json").write_text(json.dumps({**man, "objects": [{"name": "object_00"}]}))
    with pytest.raises(TargetError, match=r"re-run real2sim scene.*--target.*object_00"):
        object_at_pixel(tmp_path, 3, 3)  # an output written before labels.png


def test_too_wide_object_by_pixel_no_grasp_fits(folder, tmp_path):
    """--pixel on the 15 cm box: exit 3, and the plan JSON says no grasp fits, measured."""
    d, _xml, labels, _ = folder
    u, v = _pixel_of(labels, 0)
    out = tmp_path / "plan.json"
    r = _plan_cli(d, "--pixel", f"{u},{v}", "--out", out)
    assert r.returncode == 3, r.stderr[-2000:]
    assert "target object_00: the object under pixel" in r.stdout
    assert "no grasp fits" in r.stderr and "150 mm" in r.stderr and "74 mm" in r.stderr
    p = json.loads(out.read_text())
    assert p["status"] == "unreachable" and p["target"] == "object_00"
    assert p["pixel"] == [u, v]
    reason = p["reason"]
    assert reason["code"] == "no_grasp_fits" and reason["stage"] == "grasp"
    assert reason["details"]["narrowest_horizontal_m"] == pytest.approx(0.15, abs=1e-3)
    assert reason["details"]["max_opening_m"] == pytest.approx(0.074)
    assert [s["code"] for s in reason["stages"]] == ["no_grasp_fits"]


def test_target_out_of_reach_has_a_no_ik_reason(robot, tmp_path):
    far = ShelfObject((2.5, 0.0), (0.05, 0.05, 0.12))
    xml = write_shelf_scene(tmp_path / "scene.xml", [*default_objects()[:2], far], [0, 0, 0])
    cfg = RetrievalConfig(motion=MotionConfig(time_limit=20.0), max_grasps=8)
    with pytest.raises(UnreachableError) as e:
        solve_retrieval(build_retrieval(robot, [load_scene(xml)], "object_02", cfg))
    r = e.value.reason
    assert isinstance(r, Unreachable) and r.primary.code == "no_ik" and r.primary.stage == "ik"
    assert r.grasps_tried == 8 and r.primary.grasps == 8 and len(r.stages) == 1
    det = r.primary.details
    assert det["distance_from_shoulder_m"] > 2.5 and 0.9 < det["reach_m"] < 1.2
    assert det["ik_position_error_m"] > 1.0
    assert "beyond the arm's reach" in str(e.value)
    json.dumps(r.to_dict())


def test_reasons_merge_and_pick_the_furthest_stage():
    hit = {"robot": "panda_hand", "obstacle": "env_00", "geom": "env_00_c01", "samples": [0]}
    hit2 = {**hit, "robot": "panda_link7"}
    fs = [
        StageFailure("lift", "lift_collides", "a", {"with": [hit]}),
        StageFailure("ik", "no_ik", "b"),
        StageFailure("lift", "lift_collides", "c", {"with": [hit, hit2]}),
    ]
    m = merge(fs)
    assert [(f.stage, f.grasps) for f in m] == [("ik", 1), ("lift", 2)]
    assert m[1].message == "a" and m[1].details["with"] == [hit, hit2]
    r = Unreachable.of("object_01", fs, grasps_tried=3, grasp_candidates=5)
    assert r.primary.stage == "lift" and not r.timed_out
    timed = Unreachable.of("o", [*fs, StageFailure("transit", "planner_timeout", "t")])
    assert timed.primary.code == "planner_timeout" and timed.timed_out
    assert issubclass(NoPlanError, PlanningError) and NoPlanError("x").reason is None
    with pytest.raises(ValueError):
        StageFailure("nowhere", "no_ik", "x")


def test_execute_refuses_an_unreachable_plan():
    from planners.execute import execute_plan

    plan = {"status": "unreachable", "target": "object_00", "reason": {"message": "too wide"}}
    with pytest.raises(PlanningError, match="holds no motion.*too wide"):
        execute_plan("never_loaded.xml", plan)


def test_collision_report_agrees_with_state_validity(robot, tmp_path):
    """``CollisionChecker.collisions`` (what the reasons name) finds something exactly where
    ``state_valid`` says a state collides, free, with the target held and while lifting; it
    names the held target and the scene geoms, and is not counted as a planning check."""
    from planners.collision import CollisionChecker

    sample = load_scene(write_shelf_scene(tmp_path / "scene.xml"))
    ck = CollisionChecker(robot, [sample], "object_01")
    rng = np.random.default_rng(1)
    hits = 0
    for mode in ("free", "attached", "lift"):
        if mode != "free":
            ck.attach(robot.home)
            ck.set_mode(mode)
        for _ in range(80):
            q = robot.random_q(rng)
            q[0] = rng.uniform(-0.9, 0.9)  # face the shelf
            valid, n = ck.state_valid(q), ck.n_checks
            found = ck.collisions(q)
            assert ck.n_checks == n and valid == (not found), (mode, found)
            hits += bool(found)
            for c in found:
                assert c["samples"] == [0] and not c["partial_samples"]
                assert c["robot"].startswith(("panda_", "held object_01"))
    assert hits > 30, "the test should see collisions"
