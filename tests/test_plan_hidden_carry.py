"""The held target's unseen back after a short pull-out (tiny synthetic inputs).

When the straight pull-out stops before the target's hedged back is out of the shelf, the held
target carries its hidden extent as deep as the pull-out allowed for (``carry_short_pull``), not
only ``carry_hidden``: reconstructions whose K samples agree on a back that is too shallow
(coda's, on the hidden-family benchmark) otherwise let the true back swing into a neighbour.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from planners.grasp_attempt import carry_depth, sample_retreat_distance
from planners.held_target import HeldTarget
from planners.pull_out import hedged_depths, pull_axis
from planners.retrieval import RetrievalConfig, build_retrieval
from planners.robot import load_robot
from planners.shelf_demo import shelf_scene_xml
from planners.world import scene_from_model

TARGET = "object_00"


@pytest.fixture(scope="module")
def shelf():
    robot = load_robot("panda")
    sample = scene_from_model(mujoco.MjModel.from_xml_string(shelf_scene_xml()), "s")
    return robot, sample


def _problem(shelf, **kw):
    robot, sample = shelf
    p = build_retrieval(robot, [sample], TARGET, RetrievalConfig(**kw))
    g = p.grasps[0]
    return p, g, sample_retreat_distance(p, pull_axis(g.pose[:3, 2]))


def test_a_short_pull_out_carries_the_whole_hedged_back(shelf):
    p, g, exit_d = _problem(shelf)
    cfg = p.config
    assert carry_depth(p, g, exit_d) == pytest.approx(cfg.carry_hidden)  # out: as before
    assert carry_depth(p, g, exit_d + 0.05) == pytest.approx(cfg.carry_hidden)
    assert carry_depth(p, g, exit_d - 0.05) == pytest.approx(cfg.carry_short_pull)
    assert cfg.carry_short_pull > cfg.carry_hidden


def test_carry_short_pull_is_capped_by_hidden_depth_and_can_be_off(shelf):
    p, g, exit_d = _problem(shelf, hidden_depth=0.06)
    assert carry_depth(p, g, exit_d - 0.05) == pytest.approx(0.06)
    p, g, exit_d = _problem(shelf, carry_short_pull=0.0)
    assert carry_depth(p, g, exit_d - 0.05) == pytest.approx(p.config.carry_hidden)


def test_the_deeper_carry_makes_the_held_targets_hidden_extent_longer(shelf):
    """object_00 of the demo shelf has free space behind it: its hidden extent grows from 4 cm
    to as far as that space (at most 10 cm, less 5 mm kept clear) when carried deeper."""
    _robot, sample = shelf
    p, g, _ = _problem(shelf)
    a = pull_axis(g.pose[:3, 2])
    ck = p.checker
    tv = np.vstack([x.world_vertices() for x in sample.object_geoms(TARGET)])
    behind = min(
        (v @ a).min()
        for v in (x.world_vertices() for x in sample.other_geoms(TARGET))
        if (v @ a).min() > (tv @ a).max() - 1e-6
        and v[:, 1].min() < tv[:, 1].max()
        and v[:, 1].max() > tv[:, 1].min()
        and v[:, 2].min() < tv[:, 2].max()
        and v[:, 2].max() > tv[:, 2].min()
    )
    room = behind - (tv @ a).max()
    assert room > 0.05  # the scene leaves room for the rule to matter

    def length(depth):
        held = HeldTarget(
            [sample], TARGET, g.pose, 0.0, 0.002, ck.obstacle_layers, (a, depth, 0.005)
        )
        (half,) = held.ghost_boxes[0]
        return 2 * float(np.abs(half @ np.abs(a)))  # the extent's length along the pull axis

    depth_of_target = float((tv @ a).max() - (tv @ a).min())
    short, deep = length(0.04), length(0.10)
    np.testing.assert_allclose(short, depth_of_target + 0.04 - 0.005, atol=2e-3)
    np.testing.assert_allclose(deep, depth_of_target + min(0.10, room) - 0.005, atol=2e-3)


def test_hedged_depths_reach_one_far_plane():
    a = np.array([1.0, 0.0, 0.0])
    box = np.array([[0.0, 0, 0], [0.06, 0.02, 0.1]])
    deeper, shallower = box + [0.03, 0, 0], box - [0.02, 0, 0]
    np.testing.assert_allclose(hedged_depths([box], a, 0.10), [0.10])
    np.testing.assert_allclose(
        hedged_depths([box, deeper, shallower, box + [0.2, 0, 0]], a, 0.10),
        [0.10, 0.07, 0.12, 0.0],
    )


def test_a_deeper_sample_carries_its_extent_to_sample_0s_far_plane(shelf):
    """Sample 1 says object_00 reaches 3 cm deeper along the pull axis: its hidden extent ends
    where sample 0's does (one far plane, ``pull_out.hedged_depths``), not 3 cm further."""
    robot, sample = shelf
    g = _problem(shelf)[1]
    a = pull_axis(g.pose[:3, 2])
    assert a[0] > 0.99  # the pull axis is +x, into the shelf: the +x faces are the back
    xml = shelf_scene_xml()
    i = xml.index('<mesh name="object_00_c00" vertex="')
    j = xml.index('"/>', i)
    head, verts = xml[:i], xml[i:j].split('vertex="')[1].split()
    v = np.array(verts, float).reshape(-1, 3)
    v[v[:, 0] > 0, 0] += 0.03
    deep_xml = (
        head + '<mesh name="object_00_c00" vertex="' + " ".join(map(str, v.ravel())) + xml[j:]
    )
    deep = scene_from_model(mujoco.MjModel.from_xml_string(deep_xml), "deep")
    layers = build_retrieval(
        robot, [sample, deep], TARGET, RetrievalConfig()
    ).checker.obstacle_layers
    held = HeldTarget([sample, deep], TARGET, g.pose, 0.0, 0.002, layers, (a, 0.05, 0.005))

    def far_end(k):
        (_o, T_tcp_part, _r), (half,) = held.ghost[k][0], held.ghost_boxes[k]
        c = (g.pose @ T_tcp_part)[:3, 3]
        return float(c @ a + np.abs(half) @ np.abs(a))

    backs = [
        float((np.vstack([x.world_vertices() for x in s.object_geoms(TARGET)]) @ a).max())
        for s in (sample, deep)
    ]
    assert backs[1] - backs[0] == pytest.approx(0.03, abs=1e-3)
    np.testing.assert_allclose(far_end(0), backs[0] + 0.05 - 0.005, atol=2e-3)
    np.testing.assert_allclose(far_end(1), far_end(0), atol=2e-3)
