"""The planning benchmark's failure classes: one per failed row, from the planner's reasons."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from bench_planning import FAILURES, failure_class, failure_table


def test_failure_class_of_each_kind_of_row():
    assert failure_class({"planned": True, "success": True}) is None
    gone = {"planned": False, "success": False, "reason": "target object_00 was not reconstructed"}
    assert (
        failure_class({**gone, "reason": gone["reason"] + " as an object"}) == "not_reconstructed"
    )
    failed = {
        "planned": False,
        "success": False,
        "reason": "no scene for geometric8: the reconstruction failed",
    }
    assert failure_class(failed) == "reconstruction_failed"
    for stage, cls in (("grasp", "no_grasp"), ("ik", "ik"), ("transfer", "ompl"), ("time", "time")):
        assert failure_class({"planned": False, "success": False, "reason_stage": stage}) == cls
    judged = {"planned": True, "success": False, "extracted": True}
    assert failure_class({**judged, "gt_collision_phase": "transfer"}) == "gt_collision"
    assert failure_class({**judged, "extracted": False}) == "mujoco_dropped"
    held = {**judged, "extracted": False, "in_hand": True}
    assert failure_class(held) == "mujoco_not_pulled_back"
    assert failure_class(judged) == "mujoco_moved_others"
    assert set(FAILURES) >= {"not_reconstructed", "no_grasp", "ik", "ompl", "gt_collision"}


def test_failure_table_counts_per_condition():
    rows = [
        {"family": "hidden", "condition": "gt", "planned": True, "success": True},
        {
            "family": "hidden",
            "condition": "gt",
            "planned": True,
            "success": False,
            "extracted": False,
        },
        {
            "family": "hidden",
            "condition": "geometric8",
            "planned": False,
            "success": False,
            "reason": "target x was not reconstructed as an object",
        },
    ]
    t = failure_table(rows)
    assert "| hidden | gt | 2 | 1 (50%) |" in t
    assert t.splitlines()[0].endswith("| not_reconstructed | mujoco_dropped |")
    assert "| hidden | geometric8 | 1 | 0 (0%) | 1 | 0 |" in t
