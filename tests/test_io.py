"""Loaders: the three layouts, world-frame estimation, and every bad-input case."""

import json
import shutil

import cv2
import numpy as np
import pytest
from synthetic_capture import render_boxes, write_capture

from real2sim.camera import rigidity_error
from real2sim.errors import InputError
from real2sim.io import load_bop_frame, load_loose, load_observation, load_rgbd_folder


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    return write_capture(tmp_path_factory.mktemp("cap") / "rgbd")


def _copy(capture, tmp_path):
    d = tmp_path / "c"
    shutil.copytree(capture, d)
    return d


def _edit_camera(folder, **changes):
    cam = json.loads((folder / "camera.json").read_text())
    for k, v in changes.items():
        if v is None:
            cam.pop(k, None)
        else:
            cam[k] = v
    (folder / "camera.json").write_text(json.dumps(cam))


def test_folder_loads_with_given_pose(capture):
    obs = load_rgbd_folder(capture)
    rgb, depth, _K, T_wc, _ = render_boxes()
    assert obs.T_wc_source == "given"
    np.testing.assert_allclose(obs.T_wc, T_wc, atol=1e-9)
    np.testing.assert_allclose(obs.depth, depth, atol=1e-4)  # 0.1 mm quantisation
    assert obs.rgb.shape == rgb.shape and obs.rgb.dtype == np.uint8


def test_npy_depth_and_float_metres(tmp_path):
    f = write_capture(tmp_path / "n", depth_format="npy")
    obs = load_rgbd_folder(f)
    np.testing.assert_allclose(obs.depth, render_boxes()[1])


def test_estimated_frame_puts_table_at_z0_with_z_up(tmp_path):
    f = write_capture(tmp_path / "e", with_pose=False)
    obs = load_rgbd_folder(f)
    assert obs.T_wc_source == "estimated"
    assert rigidity_error(obs.T_wc) < 1e-9
    _, depth, _K, T_true, inst = render_boxes()
    pw = obs.points_world()
    table = (depth > 0) & (inst == 0)
    np.testing.assert_allclose(pw[table][:, 2], 0, atol=2e-3)
    # the camera is above the table
    assert obs.T_wc[2, 3] > 0.3
    # the true camera height above the table is preserved
    assert abs(obs.T_wc[2, 3] - T_true[2, 3]) < 5e-3
    assert obs.workspace.contains(pw[depth > 0]).mean() > 0.9


def test_loose_files(capture):
    cam = json.loads((capture / "camera.json").read_text())
    obs = load_loose(
        capture / "color.png",
        capture / "depth.png",
        f"{cam['fx']},{cam['fy']},{cam['cx']},{cam['cy']}",
        depth_scale=0.0001,
    )
    assert obs.T_wc_source == "estimated"
    np.testing.assert_allclose(obs.depth, render_boxes()[1], atol=1e-4)


def test_bop_frame(tmp_path, capture):
    rgb, depth, K, T_wc, _ = render_boxes()
    scene = tmp_path / "bop" / "000001"
    (scene / "rgb").mkdir(parents=True)
    (scene / "depth").mkdir()
    cv2.imwrite(str(scene / "rgb" / "000012.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(scene / "depth" / "000012.png"), np.round(depth * 10000).astype(np.uint16))
    T_cw = np.linalg.inv(T_wc)
    (scene / "scene_camera.json").write_text(
        json.dumps(
            {
                "12": {
                    "cam_K": K.ravel().tolist(),
                    "depth_scale": 0.1,
                    "cam_R_w2c": T_cw[:3, :3].ravel().tolist(),
                    "cam_t_w2c": (T_cw[:3, 3] * 1000).tolist(),
                }
            }
        )
    )
    obs = load_bop_frame(scene, 12)
    np.testing.assert_allclose(obs.T_wc, T_wc, atol=1e-9)
    np.testing.assert_allclose(obs.depth, depth, atol=1e-4)
    with pytest.raises(InputError, match="Frame 3 not in"):
        load_bop_frame(scene, 3)
    with pytest.raises(InputError, match="--frame"):
        load_observation(scene)


# ---- bad input: each case names the file and the fix --------------------------------------


def test_missing_folder(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_rgbd_folder(tmp_path / "nope")


def test_missing_camera_json(capture, tmp_path):
    d = _copy(capture, tmp_path)
    (d / "camera.json").unlink()
    with pytest.raises(InputError, match="camera.json"):
        load_rgbd_folder(d)


def test_unparsable_camera_json(capture, tmp_path):
    d = _copy(capture, tmp_path)
    (d / "camera.json").write_text("{fx: 1")
    with pytest.raises(InputError, match="valid JSON"):
        load_rgbd_folder(d)


def test_missing_color(capture, tmp_path):
    d = _copy(capture, tmp_path)
    (d / "color.png").unlink()
    with pytest.raises(InputError, match="color.png"):
        load_rgbd_folder(d)


def test_missing_depth(capture, tmp_path):
    d = _copy(capture, tmp_path)
    (d / "depth.png").unlink()
    with pytest.raises(InputError, match="No depth image"):
        load_rgbd_folder(d)


def test_unreadable_color(capture, tmp_path):
    d = _copy(capture, tmp_path)
    (d / "color.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="Cannot read colour"):
        load_rgbd_folder(d)


def test_8bit_depth_rejected(capture, tmp_path):
    d = _copy(capture, tmp_path)
    cv2.imwrite(str(d / "depth.png"), np.full((120, 160), 100, np.uint8))
    with pytest.raises(InputError, match="8-bit"):
        load_rgbd_folder(d)


def test_size_mismatch(capture, tmp_path):
    d = _copy(capture, tmp_path)
    cv2.imwrite(str(d / "color.png"), np.zeros((60, 80, 3), np.uint8))
    with pytest.raises(InputError, match="Register"):
        load_rgbd_folder(d)


def test_camera_json_size_disagrees(capture, tmp_path):
    d = _copy(capture, tmp_path)
    _edit_camera(d, width=640)
    with pytest.raises(InputError, match="width/height"):
        load_rgbd_folder(d)


def test_depth_all_invalid(capture, tmp_path):
    d = _copy(capture, tmp_path)
    cv2.imwrite(str(d / "depth.png"), np.zeros((120, 160), np.uint16))
    with pytest.raises(InputError, match="no valid pixel"):
        load_rgbd_folder(d)


def test_depth_inf_rejected_nan_is_invalid(tmp_path):
    d = write_capture(tmp_path / "f", depth_format="npy")
    depth = np.load(d / "depth.npy")
    depth[0, 0] = np.nan
    np.save(d / "depth.npy", depth)
    obs = load_rgbd_folder(d)
    assert obs.depth[0, 0] == 0
    depth[0, 1] = np.inf
    np.save(d / "depth.npy", depth)
    with pytest.raises(InputError, match="infinite"):
        load_rgbd_folder(d)


def test_depth_in_millimetres_given_as_metres(tmp_path):
    d = write_capture(tmp_path / "mm", depth_format="npy")
    np.save(d / "depth.npy", np.load(d / "depth.npy") * 1000)
    with pytest.raises(InputError, match="millimetres"):
        load_rgbd_folder(d)


def test_wrong_depth_scale(capture, tmp_path):
    d = _copy(capture, tmp_path)
    _edit_camera(d, depth_scale=1.0)
    with pytest.raises(InputError, match="depth_scale"):
        load_rgbd_folder(d)


@pytest.mark.parametrize(
    "fx,msg", [(-100.0, "positive"), (0.5, "implausible"), (1e7, "implausible")]
)
def test_bad_intrinsics(capture, tmp_path, fx, msg):
    d = _copy(capture, tmp_path)
    _edit_camera(d, fx=fx, fy=fx)
    with pytest.raises(InputError, match=msg):
        load_rgbd_folder(d)


def test_principal_point_outside_image(capture, tmp_path):
    d = _copy(capture, tmp_path)
    _edit_camera(d, cx=900.0)
    with pytest.raises(InputError, match="principal point"):
        load_rgbd_folder(d)


def test_missing_intrinsic_key(capture, tmp_path):
    d = _copy(capture, tmp_path)
    _edit_camera(d, fy=None)
    with pytest.raises(InputError, match="lacks 'fy'"):
        load_rgbd_folder(d)


def test_non_rigid_T_wc(capture, tmp_path):
    d = _copy(capture, tmp_path)
    T = np.array(json.loads((d / "camera.json").read_text())["T_wc"])
    T[:3, :3] *= 1.1
    _edit_camera(d, T_wc=T.tolist())
    with pytest.raises(InputError, match="not a rigid"):
        load_rgbd_folder(d)


def test_no_support_plane(tmp_path):
    # a random point cloud (no dominant plane), no T_wc
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 1.5, (120, 160)).astype(np.float32)
    d = tmp_path / "noplane"
    d.mkdir()
    np.save(d / "depth.npy", depth)
    cv2.imwrite(str(d / "color.png"), np.zeros((120, 160, 3), np.uint8))
    (d / "camera.json").write_text(
        json.dumps({"fx": 150, "fy": 150, "cx": 80, "cy": 60, "width": 160, "height": 120})
    )
    with pytest.raises(InputError, match="no support plane"):
        load_rgbd_folder(d)


def test_no_points_inside_workspace(capture, tmp_path):
    d = _copy(capture, tmp_path)
    _edit_camera(d, B={"center": [10.0, 10.0, 10.0], "size": [0.5, 0.5, 0.5]})
    with pytest.raises(InputError, match="inside the workspace"):
        load_rgbd_folder(d)


def test_bad_workspace_spec(capture, tmp_path):
    d = _copy(capture, tmp_path)
    _edit_camera(d, B={"center": [0, 0], "size": -1})
    with pytest.raises(InputError, match="workspace B"):
        load_rgbd_folder(d)


def test_bad_intrinsics_string():
    with pytest.raises(InputError, match="fx,fy,cx,cy"):
        load_loose("a.png", "b.png", "1,2,3")
