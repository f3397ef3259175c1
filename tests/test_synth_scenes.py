"""End-to-end checks of generated scenes: determinism, rest, masks, projection, loading, resume."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import hashlib
from pathlib import Path

import mujoco
import numpy as np
import pytest

from real2sim.camera import invert_rigid, project_points, transform_points
from real2sim.synth.config import SensorConfig, SynthConfig
from real2sim.synth.dataset import run_synth
from real2sim.synth.ground_truth import load_ground_truth, scene_spec, view_dirs
from real2sim.synth.physics import displacement_after

CFG = SynthConfig(
    layout="mixed",
    width=160,
    height=120,
    views=2,
    min_objects=5,
    max_objects=7,
    occupancy_resolution=32,
)
N = 3


def _tree_digest(root: Path) -> dict:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.name.startswith("synth_")
    }


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("synth")
    res = list(run_synth(CFG, d, N, seed=3, workers=1))
    assert [r.status for r in res] == ["written"] * N
    return d


@pytest.fixture(scope="module")
def views(out):
    v = view_dirs(out)
    assert len(v) == N * CFG.views
    return [load_ground_truth(p) for p in v], v


def test_same_seed_same_bytes(out, tmp_path):
    # Regenerate two of the scenes (with a different shard split) and compare every file.
    list(run_synth(CFG, tmp_path, N, seed=3, shard=(1, 2), workers=1))
    a, b = _tree_digest(out), _tree_digest(tmp_path)
    assert b and set(b) <= set(a)
    assert all(a[k] == b[k] for k in b), [k for k in b if a[k] != b[k]][:5]
    c = tmp_path / "other"
    list(run_synth(CFG, c, 1, seed=4, workers=1))
    assert _tree_digest(c)["scene_000000/gt/scene.json"] != a["scene_000000/gt/scene.json"]


def test_settled_objects_stay_at_rest(views):
    _gts, dirs = views
    for d in dirs[:: CFG.views]:
        m = scene_spec(d, 64, 64).compile()
        data = mujoco.MjData(m)
        gt = load_ground_truth(d)
        local = []
        for o in gt.objects:
            mesh = o.mesh.copy()
            mesh.apply_transform(invert_rigid(o.pose))
            local.append(mesh)
        moved, _ = displacement_after(m, data, len(local), 1.0, local)
        assert moved.max() < 0.002, (d, moved)  # no mesh vertex moves more than 2 mm


def test_object_counts_and_watertight_meshes(views):
    for gt in views[0]:
        assert CFG.min_objects <= len(gt.objects) <= CFG.max_objects
        assert [o.name for o in gt.objects] == [f"object_{k:02d}" for k in range(len(gt.objects))]
        assert all(o.mesh.is_watertight for o in gt.objects)
        assert all(m.is_watertight for m in gt.environment)
        assert gt.layout in ("table", "shelf", "container")


def test_masks_consistent_with_depth(views):
    for gt in views[0]:
        inst, dc = gt.instance_mask, gt.depth_clean
        assert inst.max() <= len(gt.objects)
        assert (dc[inst > 0] > 0).all()  # every object pixel has depth
        for o in gt.objects:
            vis = inst == o.instance_id
            assert (o.amodal_mask | ~vis).all()  # visible part inside amodal mask
            area = o.amodal_mask.sum()
            expect = vis.sum() / area if area else 0.0
            assert abs(o.visible_fraction - expect) < 1e-6
            if vis.sum() < 10:
                continue
            # Visible pixels back-project (clean depth) onto the object's GT surface.
            obs = gt.observation
            v, u = np.nonzero(vis)
            z = dc[v, u].astype(np.float64)
            pc = np.stack(
                [(u - obs.K[0, 2]) / obs.K[0, 0] * z, (v - obs.K[1, 2]) / obs.K[1, 1] * z, z], 1
            )
            pw = transform_points(obs.T_wc, pc)
            dist = np.abs(o.mesh.nearest.signed_distance(pw[:200]))
            assert np.median(dist) < 0.003, (o.name, np.median(dist))


def test_gt_meshes_project_onto_their_masks(views):
    import cv2

    for gt in views[0]:
        obs = gt.observation
        for o in gt.objects:
            if o.amodal_mask.sum() < 30:
                continue
            pc = transform_points(invert_rigid(obs.T_wc), o.mesh.vertices)
            uv, _z = project_points(pc, obs.K)
            sil = np.zeros(o.amodal_mask.shape, np.uint8)
            for tri in np.round(uv[o.mesh.faces] * 16).astype(np.int32):
                cv2.fillConvexPoly(sil, tri, 1, lineType=cv2.LINE_8, shift=4)
            a, b = sil > 0, o.amodal_mask
            assert (o.visible_mask & ~a).sum() <= 2, o.name  # instance pixels on the mesh
            # The rendered silhouette lies inside the projected mesh (boundary pixels included),
            # and the projection's interior lies inside the silhouette.
            assert (a & b).sum() / b.sum() > 0.97, o.name
            inner = cv2.erode(sil, np.ones((3, 3), np.uint8)) > 0
            if inner.sum() > 10:
                assert (inner & b).sum() / inner.sum() > 0.97, o.name
            vb, ub = np.nonzero(b)
            va, ua = np.nonzero(a)
            assert abs(ua.mean() - ub.mean()) < 1.0 and abs(va.mean() - vb.mean()) < 1.0


def test_noisy_depth_is_close_to_clean_depth(views):
    for gt in views[0]:
        d, c = gt.observation.depth, gt.depth_clean
        both = (d > 0) & (c > 0)
        assert both.mean() > 0.5
        err = np.abs(d[both] - c[both])
        assert np.median(err) < 0.01
        assert (d > 0).sum() < (c > 0).sum()  # the sensor model drops pixels


def test_occupancy_covers_objects_and_loader_workspace(views):
    for gt in views[0][:: CFG.views]:
        ws = gt.observation.workspace
        R = gt.occupancy.shape[0]
        for o in gt.objects:
            c = o.pose[:3, 3]
            idx = np.floor((c - ws.lower) / ws.size * R).astype(int)
            if ws.contains(c[None])[0]:
                lab = gt.occupancy_labels[tuple(idx)]
                # the centre voxel is this object unless the mesh is hollow there (bowl, ring)
                near = gt.occupancy_labels[tuple(np.clip(idx - 1, 0, R - 1))]
                assert (
                    gt.occupancy[tuple(idx)] or near > 0 or o.family in ("bowl", "torus", "mug")
                ), o.family
                assert lab in (0, 1, 1 + o.instance_id) or lab > 1
        assert gt.occupancy.mean() < 0.5


def test_loads_with_the_foundation_loader(views):
    from real2sim.io import load_rgbd_folder

    _, dirs = views
    obs = load_rgbd_folder(dirs[0])
    assert obs.T_wc_source == "given"
    assert obs.rgb.shape == (CFG.height, CFG.width, 3)
    np.testing.assert_allclose(obs.workspace.size, CFG.workspace_size)


def test_resume_skips_finished_scenes(out):
    res = list(run_synth(CFG, out, N, seed=3, workers=1))
    assert [r.status for r in res] == ["skipped"] * N


def test_no_half_written_scene_survives(tmp_path, monkeypatch):
    from real2sim.synth import writer

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(writer, "write_view", boom)
    res = list(run_synth(CFG, tmp_path, 1, seed=3, workers=1))
    assert res[0].status == "failed" and "disk full" in res[0].message
    assert list(tmp_path.iterdir()) == []  # the temp folder was removed


def test_sensor_model_can_be_disabled(tmp_path):
    cfg = SynthConfig(
        layout="table",
        width=96,
        height=72,
        views=1,
        min_objects=5,
        max_objects=5,
        occupancy_resolution=16,
        sensor=SensorConfig(enabled=False),
    )
    list(run_synth(cfg, tmp_path, 1, seed=0, workers=1, flat=True))
    gt = load_ground_truth(tmp_path / "scene_000000")
    np.testing.assert_allclose(gt.observation.depth, gt.depth_clean, atol=6e-4)


def test_worker_processes_give_the_same_bytes_and_stale_temp_folders_go(out, tmp_path):
    (tmp_path / ".tmp_scene_000000_99999").mkdir()  # left by a killed run
    (tmp_path / ".tmp_scene_000000_99999" / "color.png").write_bytes(b"half")
    res = list(run_synth(CFG, tmp_path, 2, seed=3, workers=2))
    assert sorted(r.status for r in res) == ["written", "written"]
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_dir()) == [
        "scene_000000",
        "scene_000001",
    ]
    a, b = _tree_digest(out), _tree_digest(tmp_path)
    assert all(a[k] == b[k] for k in b)
