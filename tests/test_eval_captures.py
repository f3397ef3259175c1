"""Captures without ground truth: the depth scores, the captures reader, ``real2sim eval`` on them.

Tiny data made here: a fronto-parallel plane for the hand-computed scores, one-box MJCF scenes
for the renderer, and the analytic table-and-boxes capture of tests/synthetic_capture.py
written as loose frames for the CLI.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from synthetic_capture import render_boxes

from real2sim.camera import intrinsics_matrix
from real2sim.errors import InputError
from real2sim.eval.capture_eval import (
    aggregate_captures,
    body_counts,
    depth_coverage,
    depth_fscores,
    median_depth_error,
    render_scene_depth,
    scored_mask,
)
from real2sim.eval.captures import has_captures, list_captures
from real2sim.observation import Observation, Workspace

W, H = 40, 30
K = intrinsics_matrix(40.0, 40.0, 19.5, 14.5)


def plane(z: float = 0.5) -> np.ndarray:
    """(H, W) depth [m] of a fronto-parallel plane at ``z``."""
    return np.full((H, W), z)


# ---------------------------------------------------------------- hand-computed scores


def test_identical_depth_scores_perfectly():
    d = plane()
    f5, f10 = depth_fscores(d, d, K)
    assert (f5.f, f10.f) == (1.0, 1.0)
    assert f5.n_pred == f5.n_ref == W * H
    assert depth_coverage(d, d) == 1.0
    assert median_depth_error(d, d) == 0.0


def test_depth_shifted_by_20mm_scores_zero():
    obs, ren = plane(0.5), plane(0.52)  # planes 20 mm apart: every point is >= 20 mm off
    f5, f10 = depth_fscores(ren, obs, K)
    assert (f5.f, f10.f) == (0.0, 0.0)
    assert depth_coverage(ren, obs, tol=0.010) == 0.0
    assert median_depth_error(ren, obs) == pytest.approx(0.020)
    # 6 mm apart (points <= 7.3 mm off at this pixel spacing): within F@10 and coverage only
    ren5 = plane(0.506)
    f5, f10 = depth_fscores(ren5, obs, K)
    assert f5.f == 0.0 and f10.f == 1.0
    assert depth_coverage(ren5, obs) == 1.0


def test_half_the_pixels_missing():
    obs, ren = plane(), plane()
    ren[:, : W // 2] = 0.0
    assert depth_coverage(ren, obs) == 0.5
    assert median_depth_error(ren, obs) == 0.0  # on pixels valid in both
    # pixels 12.5 mm apart on the plane: the missing half is > 10 mm from every rendered point
    f5, f10 = depth_fscores(ren, obs, K)
    assert f5.precision == 1.0 and f5.n_pred == W * H // 2 and f5.n_ref == W * H
    assert f5.recall == f10.recall == 0.5
    assert f5.f == pytest.approx(2 / 3)


def test_mask_and_invalid_pixels():
    obs, ren = plane(), plane(0.52)
    ren[:, : W // 2] = obs[:, : W // 2]  # left half exact, right half 20 mm off
    left = np.zeros((H, W), bool)
    left[:, : W // 2] = True
    assert depth_coverage(ren, obs, mask=left) == 1.0
    assert depth_coverage(ren, obs) == 0.5
    obs2 = obs.copy()
    obs2[:, W // 2 :] = 0.0  # unobserved pixels are not scored
    assert depth_coverage(ren, obs2) == 1.0
    assert depth_fscores(ren, obs2, K)[0].f == 1.0
    empty = np.zeros((H, W))
    assert depth_coverage(empty, obs) == 0.0
    assert np.isnan(median_depth_error(empty, obs))
    assert depth_fscores(empty, obs, K)[1].f == 0.0
    assert np.isnan(depth_coverage(ren, empty))


def test_scored_mask_keeps_the_workspace():
    d = plane(0.5)
    d[:, :10] = 2.0  # background far behind B
    d[0, 0] = 0.0
    obs = Observation(
        rgb=np.zeros((H, W, 3), np.uint8),
        depth=d.astype(np.float32),
        K=K,
        T_wc=np.eye(4),
        T_wc_source="given",
        workspace=Workspace([0, 0, 0.5], [1.0, 1.0, 0.4]),
    )
    m = scored_mask(obs)
    assert m.sum() == H * (W - 10)
    assert scored_mask(obs, workspace_only=False).sum() == H * W - 1


# ---------------------------------------------------------------- rendering the written scene


def _box_scene(tmp_path: Path, z_top: float) -> Path:
    """An MJCF in the conversion's layout: a free box (mesh geom, visual group 2) whose top
    face is at world z = ``z_top``, and a fixed board, seen by a camera looking down -z."""
    import trimesh

    (tmp_path / "assets").mkdir()
    trimesh.creation.box([0.2, 0.2, 0.1]).export(tmp_path / "assets" / "box.obj")
    trimesh.creation.box([2.0, 2.0, 0.02]).export(tmp_path / "assets" / "board.obj")
    xml = f"""<mujoco><compiler meshdir="assets"/>
      <default><default class="visual"><geom group="2" contype="0" conaffinity="0"/></default>
      </default>
      <asset><mesh name="box" file="box.obj"/><mesh name="board" file="board.obj"/></asset>
      <worldbody>
        <body name="env_00" pos="0 0 -0.01"><geom class="visual" type="mesh" mesh="board"/></body>
        <body name="object_00" pos="0.0 0.0 {z_top - 0.05}"><freejoint/>
          <geom class="visual" type="mesh" mesh="box" mass="1"/></body>
      </worldbody></mujoco>"""
    (tmp_path / "scene.xml").write_text(xml)
    return tmp_path / "scene.xml"


def test_render_scene_depth_uses_the_camera_conventions(tmp_path):
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(_box_scene(tmp_path, 0.1)))
    T_wc = np.diag([1.0, -1.0, -1.0, 1.0])  # OpenCV camera: x right, y down, z forward = -z_w
    T_wc[2, 3] = 1.0  # 1 m above the board, looking down
    depth, label = render_scene_depth(model, K, T_wc, W, H)
    assert depth[H // 2, W // 2] == pytest.approx(0.9)  # the box top, 0.1 m up
    assert label[H // 2, W // 2] == 1  # a free body
    assert depth[0, 0] == pytest.approx(1.0) and label[0, 0] == 0  # the board
    assert body_counts(model) == (1, 1)


# ---------------------------------------------------------------- the captures reader


def write_loose(folder: Path, camera: str | None = "camera_params.json", n: int = 1) -> Path:
    """Loose NNNNNN-color.png / NNNNNN-depth.png frames (uint16 mm) of the box capture."""
    rgb, depth, Kb, _, _ = render_boxes()
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        cv2.imwrite(str(folder / f"{i:06d}-color.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(folder / f"{i:06d}-depth.png"), np.round(depth * 1000).astype(np.uint16))
    if camera == "camera_params.json":  # the UCN / RealSense names
        cam = {"fx": Kb[0, 0], "fy": Kb[1, 1], "x_offset": Kb[0, 2], "y_offset": Kb[1, 2]}
        cam.update(img_width=rgb.shape[1], img_height=rgb.shape[0])
        (folder / camera).write_text(json.dumps(cam))
    elif camera == "intrinsics.txt":
        (folder / camera).write_text(" ".join(str(v) for v in Kb.ravel()))
    return folder


def test_loose_frames_with_a_camera_file(tmp_path):
    _, _, Kb, _, _ = render_boxes()
    caps = list_captures(write_loose(tmp_path / "a", n=2))
    assert [c.capture_id for c in caps] == ["000000", "000001"]
    obs = caps[0].load()
    np.testing.assert_allclose(obs.K, Kb)
    assert obs.T_wc_source == "estimated" and obs.depth.max() < 1.0
    obs = list_captures(write_loose(tmp_path / "b", "intrinsics.txt"))[0].load()
    np.testing.assert_allclose(obs.K, Kb)
    K2 = intrinsics_matrix(150.0, 150.0, 80.0, 60.0)
    obs = list_captures(tmp_path / "b", intrinsics=K2)[0].load()
    np.testing.assert_allclose(obs.K, K2)


def test_camera_file_with_a_wrong_size(tmp_path):
    d = write_loose(tmp_path / "a")
    cam = json.loads((d / "camera_params.json").read_text())
    (d / "camera_params.json").write_text(json.dumps(dict(cam, img_width=640)))
    with pytest.raises(InputError, match="640x120"):
        list_captures(d)[0].load()
    (d / "camera_params.json").write_text(json.dumps({"fx": 1.0}))
    with pytest.raises(InputError, match="--intrinsics"):
        list_captures(d)


def test_depth_without_intrinsics_and_empty_folders(tmp_path):
    d = write_loose(tmp_path / "a", camera=None)
    assert has_captures(d)
    with pytest.raises(InputError, match="--intrinsics fx,fy,cx,cy"):
        list_captures(d)
    (tmp_path / "empty").mkdir()
    assert not has_captures(tmp_path / "empty")
    with pytest.raises(InputError, match="No captures under"):
        list_captures(tmp_path / "empty")
    with pytest.raises(InputError, match="no such folder"):
        list_captures(tmp_path / "missing")


def test_rgbd_folders_and_synthetic_views_ignore_ground_truth(tmp_path):
    from synthetic_capture import write_capture

    from real2sim.eval.cli import _captures_only

    write_capture(tmp_path / "scene_0" / "view_00")
    write_loose(tmp_path / "scene_0" / "view_00" / "gt")  # never read: gt/ is skipped
    caps = list_captures(tmp_path)
    assert [c.capture_id for c in caps] == ["scene_0__view_00"]
    assert caps[0].load().T_wc_source == "given"
    assert _captures_only(tmp_path)  # no ground truth: captures by themselves
    (tmp_path / "scene_0" / "view_00" / "gt" / "view.json").write_text("{}")
    assert not _captures_only(tmp_path)  # a synthetic view: GT unless --captures
    assert len(list_captures(tmp_path)) == 1


def test_pose_retention_is_pooled_over_free_bodies():
    from real2sim.eval.capture_eval import CaptureResult

    def res(flags, warmup=False, build=1.0):
        return CaptureResult(
            "c",
            "",
            "b",
            1,
            "given",
            W,
            H,
            1,
            1,
            f5=0.5,
            n_free=len(flags),
            settled=[{"retained": f} for f in flags],
            timings={"build": build},
            warmup=warmup,
        )

    a = aggregate_captures([res([True, False, False], True, 9.0), res([True])], "b")
    assert a["retention"] == 0.5 and a["retained"] == 2 and a["n_free"] == 4
    assert a["runtime"]["build"] == 1.0  # the warm-up capture is left out
    assert a["f5"] == 0.5


# ---------------------------------------------------------------- the CLI


def _eval(argv, capsys):
    from real2sim.cli import main

    rc = main(["eval", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_cli_on_a_capture_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    data, out = write_loose(tmp_path / "caps"), tmp_path / "res"
    rc, stdout, err = _eval(
        ["--data", str(data), "--backend", "geometric", "--out", str(out)], capsys
    )
    assert rc == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "captures" and summary["captures"] == 1
    agg = summary["aggregates"][0]
    assert agg["backend"] == "geometric" and agg["n_free"] >= 1 and agg["n_fixed"] >= 1
    assert agg["f10"] > 0.9 and agg["coverage"] > 0.9 and agg["depth_error_mm"] < 5
    one = summary["per_capture"]["geometric"][0]
    assert 0.05 < one["free_share"] < 0.5 and one["fixed_kinds"].get("support") == 1
    assert (out / "geometric" / "scenes" / "000000" / "scene.xml").is_file()
    assert (out / "geometric" / "captures" / "000000.json").is_file()
    assert "| 000000 |" in stdout and (out / "table.md").read_text() in stdout + "\n"
    # resumed: the stored result is reused, the scene is not rebuilt
    mtime = os.stat(out / "geometric" / "captures" / "000000.json").st_mtime_ns
    rc, _, _ = _eval(["--data", str(data), "--backend", "geometric", "--out", str(out)], capsys)
    assert rc == 0
    assert os.stat(out / "geometric" / "captures" / "000000.json").st_mtime_ns == mtime


def test_cli_bad_inputs_exit_nonzero_with_a_message(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    out = str(tmp_path / "res")
    cases = [
        (["--data", str(tmp_path / "empty")], "no RGB-D captures"),
        (["--data", str(tmp_path / "empty"), "--captures"], "No captures under"),
        (["--data", str(write_loose(tmp_path / "noK", camera=None))], "--intrinsics"),
        (["--data", str(tmp_path / "noK"), "--intrinsics", "1,2"], "four comma-separated"),
        (["--data", str(write_loose(tmp_path / "ok")), "--backend", "oracle"], "ground truth"),
    ]
    for argv, msg in cases:
        if "--backend" not in argv:
            argv = [*argv, "--backend", "geometric"]
        rc, _, err = _eval([*argv, "--out", out], capsys)
        assert rc == 2, argv
        assert msg in err and "Traceback" not in err, err
