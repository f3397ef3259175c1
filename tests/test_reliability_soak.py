"""Failures found by the soak (benchmarks/soak.py), kept as tests.

* ``visible-only`` returns no environment, so every object of its scenes falls freely (19.6 m
  in 2 s): its ``reconstruct`` uses ``environment_model(...).parts``, which is always empty
  (the slabs come from ``build_slabs``). Owner: real2sim/eval/baselines/visible_only.py.
* ``geometric`` on generated shelves missed upper boards: objects standing on them fell to the
  board below or off the shelf (9-15 m). Fixed: boards seen edge-on are inferred from their
  front edge, side-panel sheets are no longer objects, and the plane point threshold scales
  with the image size (320x240 soak views have a quarter of the points).
* ``geometric`` on generated bins (MuJoCo 4.1): supports inferred inside a bin or heap segmented
  as one free object threw it and its contents off the table (container 10, 14, 80). Fixed: the
  stacking test looks down from the object's base, and no support is inferred where other
  objects fill the slab. Owner: real2sim/backends/geometric/support.py.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from synthetic_capture import write_capture

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def test_visible_only_scene_has_its_environment(tmp_path):
    import real2sim.eval.baselines  # noqa: F401  (registers visible-only)
    from real2sim.backends.registry import get_backend
    from real2sim.io import load_observation

    obs = load_observation(write_capture(tmp_path / "cap"))
    assert len(get_backend("geometric").reconstruct(obs)[0].environment) >= 1
    assert len(get_backend("visible-only").reconstruct(obs)[0].environment) >= 1


def test_soak_simulation_measures_motion(tmp_path):
    """The soak's 2 s check (compile, NaN, max displacement) on a scene written by the CLI."""
    from soak import simulate

    cap = write_capture(tmp_path / "cap")
    out = tmp_path / "out" / "scene.xml"
    exe = shutil.which("real2sim") or "real2sim"
    subprocess.run(
        [exe, "scene", str(cap), "--out", str(out), "--backend", "geometric"],
        check=True,
        capture_output=True,
    )
    r = simulate(out)
    assert r["compiles"] and not r["nan"] and r["objects"] == 3
    assert r["max_disp_m"] < 0.01 and not r["explode"]
    assert r["penetration_env_mm"] < 2 and r["penetration_objects_mm"] < 2
    from soak import anchors

    assert anchors(out.with_suffix(".json")) == {"anchored": 0, "anchored_max_moved_m": None}
    bad = tmp_path / "bad.xml"
    bad.write_text(
        "<mujoco><worldbody><body><freejoint/><geom type='box' size='.1 .1 .1'/>"
        "</body></worldbody></mujoco>"
    )  # nothing under it: falls 19.6 m in 2 s
    r = simulate(bad)
    assert r["explode"] and abs(r["max_disp_m"] - 0.5 * 9.81 * 4) < 0.3
    assert r["fell_below_environment"] == 1
    sunk = tmp_path / "sunk.xml"  # a box 3 cm into the floor, and one 1 cm into it
    sunk.write_text(
        "<mujoco><worldbody><geom type='plane' size='1 1 .1'/>"
        "<body pos='0 0 .07'><freejoint/><geom type='box' size='.1 .1 .1'/></body>"
        "<body pos='0 0 .26'><freejoint/><geom type='box' size='.1 .1 .1'/></body>"
        "</worldbody></mujoco>"
    )
    r = simulate(sunk)
    assert r["penetration_env_mm"] == pytest.approx(30, abs=0.5)
    assert r["penetration_objects_mm"] == pytest.approx(10, abs=0.5)


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["shelf", "container"])
def test_generated_shelves_and_bins_hold_still(tmp_path, layout):
    from soak import generate, run_scene, simulate

    views = generate(layout, 8, 0, tmp_path / "data", "320x240", log=lambda *_: None)
    worst = []
    for v in views:
        out = tmp_path / "scenes" / v.name / "scene.xml"
        r = run_scene(v, "geometric", out, tmp_path / "cache")
        assert r["rc"] == 0, r["stderr"]
        s = simulate(out)
        assert s["compiles"] and not s["nan"]
        worst.append(s["max_disp_m"])
    assert np.max(worst) <= 0.5, worst


@pytest.mark.slow
@pytest.mark.parametrize("index", [10, 14, 80])
def test_soak_bins_get_no_support_inside_them(tmp_path, index):
    """Container scenes 10, 14 and 80 of the soak (seed 0, 320x240), where a bin or a heap was
    segmented as one free object: supports were inferred under objects standing in it (its top,
    not its floor, was taken as what they stood on) or leaning on it, inside it, and its convex
    parts started 105 / 14 / 57 mm deep in them; it was thrown off the table, and with it its
    contents (9-15 m in 2 s). Now no free body starts 10 mm inside the environment (an object's
    convex parts on the table reach ~7 mm into it), and in 14 and 80 nothing moves 0.5 m even
    unanchored. (In 10 a bin wall segmented as a thin free slab still topples off: anchored.)"""
    from soak import anchors, run_scene, simulate

    data = tmp_path / "data"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "real2sim.cli",
            "synth",
            "--layout",
            "container",
            "--n",
            str(index + 1),
            "--shard",
            f"{index}/{index + 1}",
            "--seed",
            "0",
            "--views",
            "1",
            "--flat",
            "--resolution",
            "320x240",
            "--out",
            str(data),
            "--workers",
            "1",
            "--no-progress",
        ],
        check=True,
        capture_output=True,
    )
    view = data / f"scene_{index:06d}"
    out = tmp_path / "scene" / "scene.xml"
    r = run_scene(view, "geometric", out, tmp_path / "cache")
    assert r["rc"] == 0, r["stderr"]
    s = simulate(out)
    assert s["compiles"] and not s["nan"] and not s["explode"]
    assert s["penetration_env_mm"] < 10, s
    if index != 10:
        assert (anchors(out.with_suffix(".json"))["anchored_max_moved_m"] or 0) < 0.5
