"""Rules for targets whose unseen side is uncertain: the pull-out hedge, grasps across K samples
that disagree, and samples under which no grasp can hold the target (tiny synthetic inputs)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from planners.grasp_attempt import sample_retreat_distance
from planners.grasps import GraspConfig, fits_hull, fits_hull_each, hull_of, sample_grasps
from planners.pull_out import hidden_back, pull_axis, retreat_distance
from planners.retrieval import RetrievalConfig, build_retrieval
from planners.robot import load_robot
from planners.robust_grasps import (
    distinct_samples,
    grasp_support,
    graspable,
    hull_intersection,
    sample_robust_grasps,
)
from planners.shelf_demo import SHELF_FRONT_X, ShelfObject, default_objects, shelf_scene_xml
from planners.world import scene_from_model

X = np.array([1.0, 0.0, 0.0])  # pull axis: +x into the shelf
BASE = np.array([-0.6, 0.0, 0.0])


def box(lo, hi) -> np.ndarray:
    """(8, 3) corners of the axis-aligned box [lo, hi] [m]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return np.array(
        [[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])]
    )


TARGET = box([0.0, -0.02, 0.0], [0.02, 0.02, 0.1])  # seen 2 cm deep
WALL = box([0.10, -0.3, -0.05], [0.12, 0.3, 0.3])  # back wall, 8 cm behind the believed back
BOARD = box([-0.2, -0.3, -0.04], [0.3, 0.3, 0.0])  # what the target stands on
ASIDE = box([0.04, 0.05, 0.0], [0.06, 0.09, 0.1])  # beside the target, not behind it


def test_hidden_back_reaches_the_first_surface_behind_at_most_max_hidden():
    assert hidden_back(TARGET, [WALL, BOARD, ASIDE], X, 0.0) == pytest.approx(0.02)
    assert hidden_back(TARGET, [WALL, BOARD, ASIDE], X, 0.2) == pytest.approx(0.10)
    assert hidden_back(TARGET, [WALL, BOARD, ASIDE], X, 0.05) == pytest.approx(0.07)
    assert hidden_back(TARGET, [BOARD, ASIDE], X, 0.05) == pytest.approx(0.07)  # nothing behind


def test_retreat_distance_pulls_the_hedged_back_past_the_board_front():
    # the board starts 20 cm in front of the target: the back must pass x = -0.2 (+ 3 cm)
    d0 = retreat_distance(TARGET, [WALL, BOARD, ASIDE], X, 0.03, 0.1, 0.0)
    assert d0 == pytest.approx(0.02 + 0.2 + 0.03)
    d1 = retreat_distance(TARGET, [WALL, BOARD, ASIDE], X, 0.03, 0.1, 0.2)
    assert d1 == pytest.approx(0.10 + 0.2 + 0.03)  # as if the target reached the wall
    assert retreat_distance(TARGET, [WALL], X, 0.03, 0.1, 0.2) == pytest.approx(0.1)  # minimum


def test_pull_axis_snaps_to_the_world_axis():
    np.testing.assert_allclose(pull_axis(np.array([0.95, 0.2, -0.3])), X)
    a = pull_axis(np.array([0.7, 0.7, 0.0]))
    np.testing.assert_allclose(a, [np.sqrt(0.5), np.sqrt(0.5), 0.0])


# two samples that agree on the seen front (x = 0) but put the hidden side 2 cm apart
# sideways: each 6 cm wide, their union 8 cm (wider than the 7.4 cm the jaws open)
A = box([0.0, -0.04, 0.0], [0.06, 0.02, 0.1])
B = box([0.0, -0.02, 0.0], [0.06, 0.04, 0.1])


def test_hull_intersection_of_two_boxes_is_their_common_box():
    v = hull_intersection([A, B])
    np.testing.assert_allclose(v.min(0), [0.0, -0.02, 0.0], atol=1e-6)
    np.testing.assert_allclose(v.max(0), [0.06, 0.02, 0.1], atol=1e-6)
    far = box([0.5, 0.5, 0.5], [0.6, 0.6, 0.6])
    assert hull_intersection([A, far]) is None


def test_grasps_across_disagreeing_samples_fit_every_sample():
    cfg = GraspConfig()
    assert sample_grasps(np.vstack([A, B]), BASE, cfg, np.random.default_rng(0)) == []
    grasps, support = sample_robust_grasps([A, B], BASE, cfg, np.random.default_rng(0))
    assert grasps and support[0] == pytest.approx(1.0)
    assert np.all(np.diff(support) <= 1e-12)  # best supported first
    for h in (hull_of(A), hull_of(B)):
        assert fits_hull(h, grasps[0].pose, cfg)


def test_grasp_support_counts_the_samples_a_grasp_holds():
    cfg = GraspConfig()
    wide = box([0.0, -0.045, 0.0], [0.09, 0.045, 0.1])  # 9 cm: no jaw opening holds it
    g = sample_grasps(A, BASE, cfg, np.random.default_rng(0))[0]
    s = grasp_support([g], [hull_of(A), hull_of(wide)], np.array([3, 1]), cfg)
    np.testing.assert_allclose(s, [0.75])
    assert graspable(A, BASE, cfg) and not graspable(wide, BASE, cfg)
    # 4 cm deep, 9 cm wide: seen from the side, the jaws close along its 4 cm
    shallow = box([0.0, -0.045, 0.0], [0.04, 0.045, 0.1])
    assert graspable(shallow, np.array([0.02, -0.6, 0.0]), cfg)
    assert not graspable(box([0, 0, 0], [0.09, 0.09, 0.09]), np.array([0.02, -0.6, 0.0]), cfg)


def test_one_distinct_sample_gives_the_union_grasps_unchanged():
    cfg = GraspConfig()
    ref = sample_grasps(np.vstack([A, A]), BASE, cfg, np.random.default_rng(3))
    got, support = sample_robust_grasps([A, A.copy()], BASE, cfg, np.random.default_rng(3))
    assert len(got) == len(ref) and np.all(support == 1.0)
    for a, b in zip(got, ref):
        np.testing.assert_array_equal(a.pose, b.pose)
    assert distinct_samples([A, A.copy(), B])[1].tolist() == [2, 1]


@pytest.fixture(scope="module")
def robot():
    return load_robot("panda")


def _sample(objects, name):
    return scene_from_model(mujoco.MjModel.from_xml_string(shelf_scene_xml(objects)), name)


def test_samples_where_the_target_is_wider_than_the_gripper_are_left_out(robot):
    """Sample 1 makes object_01 a 10 cm box: no grasp can hold it there. The robust problem is
    built on sample 0 alone (and says so); without the rule both stay and no grasp fits both."""
    objs = default_objects()
    wide = list(objs)
    wide[1] = ShelfObject(objs[1].xy, (0.10, 0.10, 0.14))
    s0, s1 = _sample(objs, "s0"), _sample(wide, "s1")
    p = build_retrieval(robot, [s0, s1], "object_01")
    assert p.dropped_samples == (1,) and [s.path for s in p.samples] == ["s0"]
    assert p.checker.K == 1 and p.grasps
    both = build_retrieval(robot, [s0, s1], "object_01", RetrievalConfig(drop_ungraspable=False))
    assert both.checker.K == 2 and max(both.grasp_support) == pytest.approx(0.5)


def test_pull_out_allows_for_unseen_depth_up_to_the_back_wall(robot):
    """The shelf's object_00 is seen 6 cm deep; with hidden_depth the pull-out grows by the
    free space behind it (at most hidden_depth), never less."""
    objs = default_objects()
    s = _sample(objs, "s")
    a = X
    d0 = sample_retreat_distance(
        build_retrieval(robot, [s], "object_00", RetrievalConfig(hidden_depth=0.0)), a
    )
    d1 = sample_retreat_distance(
        build_retrieval(robot, [s], "object_00", RetrievalConfig(hidden_depth=0.1)), a
    )
    assert d0 < d1 <= d0 + 0.1 + 1e-9
    assert SHELF_FRONT_X < 0.5  # the demo shelf's front is in reach (sanity of the scene)


def test_benchmark_and_demo_scenes_simulate_with_the_physics_of_written_scenes():
    """The planning benchmark judges plans in its ground-truth scenes and the demo replays them
    on its shelf: both must use the solver options of the scenes ``real2sim scene`` writes
    (elliptic cones, impratio), or a held box slips out of the fingers there and not in a user's
    scene."""
    import xml.etree.ElementTree as ET

    from planners.shelf_tasks import make_hidden_task, scene_xml
    from real2sim.sim.mjcf import new_mjcf

    written = mujoco.MjModel.from_xml_string(ET.tostring(new_mjcf("m"), encoding="unicode")).opt
    task = make_hidden_task(np.random.default_rng(0))
    objs = [(o["name"], o["vertices"], o["density"], o["rgba"]) for o in task["objects"]]
    for xml in (scene_xml(task["env"], objs), shelf_scene_xml()):
        opt = mujoco.MjModel.from_xml_string(xml).opt
        assert opt.cone == written.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
        assert opt.impratio == written.impratio > 1
        assert opt.integrator == written.integrator


def test_fits_hull_each_is_fits_hull_per_pose():
    cfg = GraspConfig()
    wide = box([0.0, -0.045, 0.0], [0.09, 0.045, 0.1])
    poses = np.stack([g.pose for g in sample_grasps(A, BASE, cfg, np.random.default_rng(0))])
    for h in (hull_of(A), hull_of(B), hull_of(wide)):
        each = fits_hull_each(h, poses, cfg)
        assert each.tolist() == [fits_hull(h, p, cfg) for p in poses]
    assert fits_hull_each(hull_of(A), poses, cfg).all()
    assert not fits_hull_each(hull_of(wide), poses, cfg).any()
