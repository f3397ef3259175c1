"""Evaluation baselines (visible-only, object-first) and the BOP reader on tiny inputs."""

import json
import os

import cv2
import numpy as np
import pytest
import trimesh

os.environ.setdefault("MUJOCO_GL", "egl")

import real2sim.eval.baselines  # noqa: F401  (registers oracle, visible-only, object-first)
from real2sim.backends.registry import get_backend
from real2sim.camera import intrinsics_matrix, invert_rigid, look_at
from real2sim.errors import InputError
from real2sim.eval.baselines.visible_only import VisibleOnlyConfig, thickened_surface
from real2sim.eval.bop import list_bop_views
from real2sim.eval.dataset import is_bop_dataset, list_views
from real2sim.eval.fscore import point_fscore, sample_surface
from real2sim.eval.raster import rasterize
from real2sim.observation import Observation, Workspace

W, H = 160, 120
K = intrinsics_matrix(150.0, 150.0, 79.5, 59.5)


def test_thickened_surface_is_watertight_and_on_the_observation():
    T = look_at([0.0, -0.5, 0.4], [0, 0, 0.05])
    box = trimesh.creation.box((0.1, 0.1, 0.1)).apply_translation([0, 0, 0.05])
    r = rasterize([box], [0], K, T, W, H)
    mask = r.label == 0
    for stride in (1, 2):
        m = thickened_surface(r.depth, mask, K, T, VisibleOnlyConfig(stride=stride))
        assert m.is_watertight and m.is_winding_consistent and m.volume > 0
        # the front sheet lies on the box surface
        pts = sample_surface(m)
        d = np.abs(trimesh.proximity.signed_distance(box, pts[::50]))
        assert np.median(d) < 0.002
        # thin: volume ~ visible area x thickness (well below the box's volume)
        assert m.volume < 0.2 * box.volume
    assert thickened_surface(r.depth, np.zeros_like(mask), K, T) is None
    with pytest.raises(InputError):
        VisibleOnlyConfig(thickness=0)


def test_gt_backends_require_ground_truth():
    obs = Observation(
        np.zeros((H, W, 3), np.uint8),
        np.zeros((H, W), np.float32),
        K,
        np.eye(4),
        "given",
        Workspace([0, 0, 1], [1, 1, 1]),
        source="x.png",
    )
    for name in ("object-first", "oracle"):
        with pytest.raises(InputError, match="obs.extras\\['ground_truth'\\]"):
            get_backend(name).reconstruct(obs)


# ---------------------------------------------------------------- BOP
def _write_bop(root, with_masks):
    (root / "models").mkdir(parents=True)
    box = trimesh.creation.box((80.0, 60.0, 100.0))  # millimetres, model frame
    box.export(root / "models" / "obj_000001.ply")
    sd = root / "test" / "000001"
    for sub in ("rgb", "depth", "mask_visib"):
        (sd / sub).mkdir(parents=True)
    T_wc = look_at([0.0, -0.5, 0.4], [0, 0, 0.05])
    T_cw = invert_rigid(T_wc)
    T_wm = np.eye(4)
    T_wm[:3, 3] = [0.02, 0.0, 0.05]
    T_cm = T_cw @ T_wm
    floor = trimesh.creation.box((1.0, 1.0, 0.02)).apply_translation([0, 0, -0.01])
    obj_w = trimesh.creation.box((0.08, 0.06, 0.1)).apply_transform(T_wm)
    r = rasterize([floor, obj_w], [0, 1], K, T_wc, W, H)
    cv2.imwrite(str(sd / "rgb" / "000000.png"), np.full((H, W, 3), 100, np.uint8))
    cv2.imwrite(str(sd / "depth" / "000000.png"), np.round(r.depth * 1e4).astype(np.uint16))
    if with_masks:
        cv2.imwrite(
            str(sd / "mask_visib" / "000000_000000.png"), (r.label == 1).astype(np.uint8) * 255
        )
    (sd / "scene_camera.json").write_text(
        json.dumps(
            {
                "0": {
                    "cam_K": K.ravel().tolist(),
                    "depth_scale": 0.1,
                    "cam_R_w2c": T_cw[:3, :3].ravel().tolist(),
                    "cam_t_w2c": (T_cw[:3, 3] * 1e3).tolist(),
                }
            }
        )
    )
    (sd / "scene_gt.json").write_text(
        json.dumps(
            {
                "0": [
                    {
                        "obj_id": 1,
                        "cam_R_m2c": T_cm[:3, :3].ravel().tolist(),
                        "cam_t_m2c": (T_cm[:3, 3] * 1e3).tolist(),
                    }
                ]
            }
        )
    )
    return obj_w, r.label == 1


@pytest.mark.parametrize("with_masks", [True, False])
def test_bop_reader_places_models_in_the_world(tmp_path, with_masks):
    obj_w, vis = _write_bop(tmp_path, with_masks)
    assert is_bop_dataset(tmp_path)
    refs = list_views(tmp_path)
    assert [r.view_id for r in refs] == ["test__000001__000000"]
    v = refs[0].load()
    (o,) = v.reference.objects
    np.testing.assert_allclose(o.mesh.bounds, obj_w.bounds, atol=1e-6)
    assert np.count_nonzero(o.visible_mask ^ vis) <= 2
    assert 0.95 <= o.visible_fraction <= 1.0
    # the placed model agrees with the depth image (input-view F@5 of the oracle surface)
    pts = v.observation.points_world()[o.visible_mask & v.observation.valid]
    assert point_fscore(sample_surface(o.mesh), pts, 0.005).precision > 0.3
    assert point_fscore(sample_surface(o.mesh), pts, 0.005).recall > 0.99


def test_bop_errors_name_the_problem(tmp_path):
    (tmp_path / "models").mkdir()
    with pytest.raises(InputError, match="No annotated frames"):
        list_bop_views(tmp_path)
