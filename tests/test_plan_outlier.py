"""Robust planning with one outlier sample: when no plan fits all K samples because one sample
blocks every grasp, ``plan_retrieval`` may leave that sample out (``outlier_samples``)."""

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
from planners.errors import UnreachableError
from planners.ompl_plan import MotionConfig
from planners.reasons import StageFailure, sample_blame
from planners.retrieval import RetrievalConfig, plan_retrieval
from planners.robot import load_robot
from planners.shelf_demo import write_shelf_scene
from planners.world import load_scene, scene_from_model

TARGET = "object_01"


def _with_box(scene_xml: Path, center: np.ndarray, half: np.ndarray) -> str:
    """The scene's MJCF with a fixed box (half extents ``half`` [m]) at ``center`` (world)."""
    c, h = np.round(center, 4), np.round(half, 4)
    geom = (
        f'<body name="env_09"><geom name="env_09_c00" type="box" size="{h[0]} {h[1]} {h[2]}" '
        f'pos="{c[0]} {c[1]} {c[2]}"/></body></worldbody>'
    )
    return Path(scene_xml).read_text().replace("</worldbody>", geom)


@pytest.fixture(scope="module")
def shelf(tmp_path_factory):
    d = tmp_path_factory.mktemp("outlier")
    scene = write_shelf_scene(d / "scene.xml")
    robot = load_robot("panda")
    sample = load_scene(scene)
    v = np.vstack([g.world_vertices() for g in sample.object_geoms(TARGET)])
    lo, hi = v.min(0), v.max(0)
    # a slab standing in front of the target, across its whole face (the robot stands at -x):
    # every grasp's approach passes through it, in that sample only
    front = lo[0] - 0.03
    center = np.array([front, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2 + 0.01])
    half = np.array([0.01, (hi[1] - lo[1]) / 2 + 0.06, (hi[2] - lo[2]) / 2 + 0.02])
    xml = _with_box(scene, center, half)
    (d / "scene_blocked.xml").write_text(xml)
    blocked = scene_from_model(mujoco.MjModel.from_xml_string(xml), "blocked")
    return robot, sample, blocked, d


def test_sample_blame_counts_partial_collisions_only():
    f = [
        StageFailure(
            "ik", "grasp_in_collision", "m", {"with": [{"samples": [2], "partial_samples": True}]}
        ),
        StageFailure(
            "ik",
            "grasp_in_collision",
            "m",
            {"with": [{"samples": [0, 1, 2], "partial_samples": False}]},
        ),
        StageFailure("recheck", "recheck_collides", "m", {"samples": [1, 2]}),
        StageFailure("approach", "approach_blocked", "m", {}),
    ]
    assert sample_blame(f, 3) == (0, 1, 2)


def test_outlier_sample_left_out_when_it_blocks_every_grasp(shelf):
    robot, sample, blocked, _d = shelf
    samples = [sample, sample, blocked, sample]
    cfg = RetrievalConfig(motion=MotionConfig(time_limit=20.0), outlier_samples=0)
    with pytest.raises(UnreachableError) as e:  # robust in all four: the slab blocks it
        plan_retrieval(robot, samples, TARGET, cfg)
    blame = e.value.reason.sample_blame
    assert blame[2] > 0 and max(blame[:2] + blame[3:]) == 0, blame
    plan = plan_retrieval(
        robot,
        samples,
        TARGET,
        RetrievalConfig(motion=MotionConfig(time_limit=20.0), outlier_samples=1),
    )
    assert plan.stats["outlier_samples"] == [2] and plan.stats["samples_dropped"] == [2]
    assert "cannot be retrieved" in plan.stats["robust_failure"]
    assert len(plan.sample_files) == 3 and not plan.collides.any()
    # the plan is one the slab's sample refuses: it was left out, not planned around
    ck = CollisionChecker(robot, [blocked], TARGET)
    grasp_q = plan.phases[2].path[0]
    approach = plan.phases[1].path
    assert not all(ck.state_valid(q) for q in approach) or not ck.state_valid(grasp_q)


def test_outlier_needs_enough_samples(shelf):
    robot, sample, blocked, _d = shelf
    cfg = RetrievalConfig(motion=MotionConfig(time_limit=20.0), outlier_samples=1)
    with pytest.raises(UnreachableError):  # 3 < outlier_min_k = 4: nothing is left out
        plan_retrieval(robot, [sample, blocked, sample], TARGET, cfg)


def test_cli_plan_leaves_out_the_outlier_and_says_so(shelf, tmp_path):
    """``real2sim plan`` over four sample files, one of them blocked: planned by default
    (the blocked one left out, named in the message and the plan JSON), refused with
    ``--outlier-samples 0``."""
    _robot, _sample, _blocked, d = shelf
    files = ["scene.xml", "scene.xml", "scene_blocked.xml", "scene.xml"]
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))

    def plan(*extra):
        out = tmp_path / f"plan{len(extra)}.json"
        cmd = [sys.executable, "-m", "real2sim.cli", "plan", str(d), "--target", TARGET]
        cmd += ["--samples", *files, "--out", str(out), "--time-limit", "20", *extra]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
        return r, json.loads(out.read_text()) if out.exists() else None

    r, p = plan()
    assert r.returncode == 0, r.stderr[-2000:]
    assert "left out sample(s) [2]" in r.stdout, r.stdout
    assert p["status"] == "planned" and p["stats"]["outlier_samples"] == [2]
    r, p = plan("--outlier-samples", "0")
    assert r.returncode != 0 and p["status"] == "unreachable", r.stdout
    assert p["reason"]["sample_blame"][2] > 0
