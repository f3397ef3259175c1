"""The installed ``real2sim`` command end to end, and the no-partial-output guarantees."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from synthetic_capture import write_capture


def run(*args, check=True, env=None):
    exe = shutil.which("real2sim")
    cmd = [exe, *map(str, args)] if exe else [sys.executable, "-m", "real2sim.cli", *map(str, args)]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if check and p.returncode != 0:
        raise AssertionError(f"{cmd} failed ({p.returncode}):\n{p.stdout}\n{p.stderr}")
    return p


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    return write_capture(tmp_path_factory.mktemp("cli") / "rgbd")


def test_installed_command_exists():
    assert shutil.which("real2sim"), "real2sim is not installed as a console script (pip install -e .)"


def test_scene_then_settle(capture, tmp_path):
    out = tmp_path / "out" / "scene.xml"
    p = run("scene", capture, "--out", out, "--preview", tmp_path / "out" / "preview.png")
    assert "3 objects" in p.stdout
    man = json.loads((tmp_path / "out" / "scene.json").read_text())
    assert man["format"] == "real2sim-scene" and man["input"]["T_wc_source"] == "given"
    assert [o["name"] for o in man["objects"]] == ["object_00", "object_01", "object_02"]
    assert all(o["mass"] > 0 and o["convex_parts"] >= 1 for o in man["objects"])
    assert (tmp_path / "out" / "preview.png").stat().st_size > 1000
    assert not [f for f in os.listdir(tmp_path / "out") if f.startswith(".")]  # no temp/lock left
    p = run("settle", out, "--json")
    res = json.loads(p.stdout)
    assert res["retention"] == 1.0


def test_samples_write_one_mjcf_each(capture, tmp_path):
    out = tmp_path / "s" / "scene.xml"
    run("scene", capture, "--out", out, "--samples", "2")
    man = json.loads((tmp_path / "s" / "scene.json").read_text())
    assert [s["xml"] for s in man["samples"]] == ["scene_00.xml", "scene_01.xml"]
    for s in man["samples"]:
        assert (tmp_path / "s" / s["xml"]).exists()
    run("settle", tmp_path / "s" / "scene_01.xml")


def test_bad_input_exits_2_and_writes_nothing(capture, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(capture, bad)
    (bad / "depth.png").unlink()
    out = tmp_path / "never" / "scene.xml"
    p = run("scene", bad, "--out", out, check=False)
    assert p.returncode == 2
    assert "No depth image" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "never").exists()


def test_failed_run_keeps_previous_output(capture, tmp_path):
    out = tmp_path / "keep" / "scene.xml"
    run("scene", capture, "--out", out)
    before = out.read_text()
    p = run("scene", capture, "--out", out, "--backend", "nope", check=False)
    assert p.returncode == 2 and "Available backends" in p.stderr
    assert out.read_text() == before


def test_rerun_replaces_samples_with_single_scene(capture, tmp_path):
    out = tmp_path / "re" / "scene.xml"
    run("scene", capture, "--out", out, "--samples", "2")
    run("scene", capture, "--out", out)
    names = sorted(os.listdir(tmp_path / "re"))
    assert names == ["assets", "scene.json", "scene.xml"]  # stale samples removed with the old output


def test_concurrent_writer_refused(capture, tmp_path):
    out_dir = tmp_path / "lock"
    out_dir.mkdir()
    (out_dir / ".scene.lock").write_text(str(os.getpid()))  # a live writer holds the lock
    p = run("scene", capture, "--out", out_dir / "scene.xml", check=False)
    assert p.returncode == 2 and "Another real2sim process" in p.stderr
    assert not (out_dir / "scene.xml").exists()


def test_out_must_be_xml(capture, tmp_path):
    p = run("scene", capture, "--out", tmp_path / "x.txt", check=False)
    assert p.returncode == 2 and ".xml" in p.stderr


def test_settle_missing_file(tmp_path):
    p = run("settle", tmp_path / "none.xml", check=False)
    assert p.returncode == 2 and "not found" in p.stderr


def test_user_masks_drive_the_instances(capture, tmp_path):
    import cv2
    import numpy as np

    from synthetic_capture import render_boxes

    inst = render_boxes()[4].astype(np.uint16)
    inst[inst == 3] = 0  # the user masked only two of the three boxes
    cv2.imwrite(str(tmp_path / "masks.png"), inst * 7)  # arbitrary ids
    out = tmp_path / "m" / "scene.xml"
    p = run("scene", capture, "--out", out, "--masks", tmp_path / "masks.png")
    assert "2 objects" in p.stdout
    cv2.imwrite(str(tmp_path / "small.png"), inst[:50, :50])
    p = run("scene", capture, "--out", tmp_path / "m2" / "scene.xml", "--masks",
            tmp_path / "small.png", check=False)
    assert p.returncode == 2 and "image's size" in p.stderr
    assert not (tmp_path / "m2").exists()


def test_robot_composed_scene_loads_with_actuators(capture, tmp_path):
    import mujoco

    out = tmp_path / "r" / "scene.xml"
    run("scene", capture, "--out", out, "--robot", "panda")
    man = json.loads((tmp_path / "r" / "scene.json").read_text())
    assert "scene_panda.xml" in man["files"]
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "r" / "scene_panda.xml"))
    assert m.nu >= 8  # 7 arm joints + gripper, position actuators
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object_00") >= 0
