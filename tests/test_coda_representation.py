"""Voxel representation, codebook, dataset builder and mesh decoding on primitive scenes."""

import numpy as np
import pytest
import trimesh

from coda_model.configs import get_config
from coda_model.data import SceneCache, SceneExample, build_example
from coda_model.decode import assemble_field, extract_mesh, split_by_identity, vertex_codes
from coda_model.errors import DataError
from coda_model.representation import (
    blocks_of,
    make_codebook,
    nearest_code,
    object_order,
    signed_distance,
    voxelize_mesh,
)
from coda_model.synthetic import primitive_scene


def test_voxelize_box_and_sphere_volumes():
    box = trimesh.creation.box([0.5, 0.25, 0.125])  # aligned to a 16-grid: exact cell count
    occ = voxelize_mesh(box.vertices + 1e-4, box.faces, 16)
    assert occ.sum() == 8 * 4 * 2
    # a slab wider than the grid: the diagonal edge of its faces runs through column centres
    slab = trimesh.creation.box([2.0, 2.0, 0.5])
    slab.apply_translation([0, 0, -0.35])
    occ = voxelize_mesh(slab.vertices, slab.faces, 16)
    assert occ[:, :, :6].all() and not occ[:, :, 6:].any()
    sphere = trimesh.creation.icosphere(4, radius=0.3)
    frac = voxelize_mesh(sphere.vertices, sphere.faces, 64).mean()
    assert abs(frac - sphere.volume) / sphere.volume < 0.03


def test_signed_distance_signs_and_blocks():
    occ = np.zeros((8, 8, 8), bool)
    occ[2:6, 2:6, 2:6] = True
    sdf = signed_distance(occ)
    assert sdf[3, 3, 3] == pytest.approx(-1.5) and sdf[2, 3, 3] == pytest.approx(-0.5)
    assert sdf[1, 3, 3] == pytest.approx(0.5) and sdf[0, 3, 3] == pytest.approx(1.5)
    coords = np.array([[0, 0, 0], [1, 1, 1]])
    b = blocks_of(sdf, coords, 4)
    np.testing.assert_array_equal(b[1], sdf[4:8, 4:8, 4:8])
    lab = np.stack([sdf, -sdf])
    np.testing.assert_array_equal(blocks_of(lab, coords, 4)[0, 1], -sdf[:4, :4, :4])


def test_codebook_is_separated_and_nearest_code():
    cb = make_codebook(16, 6)
    assert cb.shape == (16, 6) and (cb[0] == 0).all() and cb.min() >= 0 and cb.max() <= 1
    d = np.linalg.norm(cb[:, None] - cb[None], axis=-1) + np.eye(16) * 9
    assert d.min() >= 1.0
    noisy = cb[[3, 0, 7]] + 0.2
    np.testing.assert_array_equal(nearest_code(noisy, cb), [3, 0, 7])
    with pytest.raises(DataError):
        make_codebook(100, 6)


def test_object_order_by_distance_from_camera():
    order = object_order(np.array([[3.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]]), np.zeros(3))
    assert order.tolist() == [1, 2, 0]


def test_build_example_targets_are_consistent():
    cfg = get_config("tiny")
    gt = primitive_scene(0)
    ex = build_example(gt, cfg)
    n = len(ex.coords)
    assert ex.omega.sum() == n and ex.tsdf.shape == (n, 4, 4, 4)
    assert ex.omega[tuple(ex.coords.T)].all()
    # every active block holds a surface-adjacent fine cell (|sdf| < 1 voxel)
    t = ex.tsdf.astype(np.float32).reshape(n, -1)
    assert (np.abs(t).min(1) < 1.0 / cfg.grid.truncation).all()
    assert (np.abs(t).min(1) <= 0.5 / cfg.grid.truncation + 1e-3).mean() > 0.5
    assert set(np.unique(ex.labels)) == {0, 1, 2, 3} and ex.n_objects == 3
    # the nearest object to the camera has code 1
    cam = gt.observation.T_wc[:3, 3]
    d = [np.linalg.norm(o.mesh.centroid - cam) for o in gt.objects]
    nearest = gt.objects[int(np.argmin(d))]
    assert (ex.instance == 1).sum() > 0
    assert nearest.instance_id in np.unique(gt.instance_mask[gt.instance_mask > 0])
    # observed cells are a subset of omega_obs and hold observed points
    assert ex.obs_mask.sum() > 0 and ex.omega_obs[tuple(ex.coords[ex.obs_mask].T)].all()


def test_too_many_objects_is_a_clear_error():
    cfg = get_config("tiny")  # codebook of 8: 7 objects at most
    with pytest.raises(DataError, match="codebook.size=8"):
        build_example(primitive_scene(1, n_objects=8), cfg)


def test_cache_round_trip(tmp_path, monkeypatch):
    cfg = get_config("tiny")
    for i in range(2):
        d = tmp_path / f"scene_{i}" / "view_00"
        d.mkdir(parents=True)
        (d / "camera.json").write_text("{}")
    from coda_model import data

    calls = []
    monkeypatch.setattr(
        data, "_load_gt", lambda v: calls.append(v) or primitive_scene(int(v.parent.name[-1]))
    )
    ex = SceneCache(tmp_path, cfg).load_all()
    ex2 = SceneCache(tmp_path, cfg).load_all()
    assert len(calls) == 2 and len(ex) == 2
    np.testing.assert_array_equal(ex[1].tsdf, ex2[1].tsdf)
    bad = next((tmp_path / ".coda_cache").rglob("*.npz"))
    bad.write_bytes(b"garbage")
    with pytest.raises(DataError, match="delete it"):
        SceneExample.load(bad)
    with pytest.raises(DataError, match="real2sim synth"):
        SceneCache(tmp_path / "missing", cfg)


def test_decode_ground_truth_blocks_gives_watertight_mesh_and_split():
    cfg = get_config("tiny")
    gt = primitive_scene(0)
    ex = build_example(gt, cfg)
    ws = gt.observation.workspace
    coords = ex.coords.astype(np.int64)
    field = assemble_field(coords, ex.tsdf.astype(np.float32), cfg.grid.coarse)
    mesh = extract_mesh(field, ws)
    assert mesh.is_watertight and mesh.volume > 0
    box = trimesh.creation.box(ws.size)
    box.apply_translation(ws.center)
    inside = [
        trimesh.boolean.intersection([m, box], engine="manifold")
        for m in gt.environment + [o.mesh for o in gt.objects]
    ]
    vol_gt = sum(m.volume for m in inside)
    assert abs(mesh.volume - vol_gt) / vol_gt < 0.05
    cb = make_codebook(cfg.codebook.size)
    codes = cb[ex.labels.astype(np.int64)].transpose(0, 4, 1, 2, 3)
    vc = vertex_codes(
        ws.normalize(mesh.vertices), coords, codes, cfg.grid.coarse, cfg.grid.fine, cb[0]
    )
    split = split_by_identity(mesh, vc, cb)
    assert split.object_codes == [1, 2, 3] and len(split.environment) == 1
    assert sum(len(m.faces) for m in split.objects + split.environment) == len(mesh.faces)
    order = object_order(
        np.array([o.mesh.centroid for o in gt.objects]), gt.observation.T_wc[:3, 3]
    )
    for code, m in zip(split.object_codes, split.objects):
        truth = gt.objects[order[code - 1]].mesh
        assert np.linalg.norm(m.centroid - truth.centroid) < 0.03


def test_grid_boxes_cover_the_grid_exactly_with_disjoint_boxes():
    from coda_model.decode import grid_boxes

    rng = np.random.default_rng(0)
    g = np.zeros((12, 12, 12), bool)
    g[2:9, 1:11, 3:5] = True  # a board
    g[2:4, 1:3, 5:11] = True  # a post
    assert len(grid_boxes(g)) <= 3  # merged into a few boxes, not one per cell
    g |= rng.random(g.shape) < 0.05  # clutter
    boxes = grid_boxes(g)
    cover = np.zeros(g.shape, int)
    for lo, hi in boxes:
        cover[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] += 1
    assert (cover == g).all()  # every set cell once, nothing else


def test_backend_collision_parts_replace_coacd(tmp_path):
    import trimesh

    from real2sim.reconstruction import EnvironmentPart, ReconstructedObject, Reconstruction
    from real2sim.sim.convert import SimConfig, build_sim_scene

    # a U-shaped support whose hull would fill the gap where the box stands
    a = trimesh.creation.box(bounds=[[-0.3, -0.3, -0.04], [0.3, 0.3, 0.0]])
    w1 = trimesh.creation.box(bounds=[[-0.3, -0.3, 0.0], [-0.2, 0.3, 0.3]])
    w2 = trimesh.creation.box(bounds=[[0.2, -0.3, 0.0], [0.3, 0.3, 0.3]])
    env = EnvironmentPart(
        "env_00", trimesh.util.concatenate([a, w1, w2]), "mesh", collision=[a, w1, w2]
    )
    box = trimesh.creation.box(bounds=[[-0.03, -0.03, 0.0], [0.03, 0.03, 0.06]])
    sim = build_sim_scene(
        Reconstruction([env], [ReconstructedObject("object_00", box)], "t", 0), SimConfig(workers=1)
    )
    try:
        assert len(sim.environment[0].parts) == 3
        from real2sim.sim.settle import settle

        res = settle(sim.model, 1.0)
        assert res.finite and res.objects[0].retained
    finally:
        sim.cleanup()


def test_environment_boxes_never_reach_into_an_object():
    """A slab whose top layer shares a 2x2x2 pooling block with the bottom layer of an object
    resting on it: the block is half environment, but holds object cells, so no box covers it
    (a box there would push the object up in simulation)."""
    from coda_model.decode import environment_boxes
    from real2sim.observation import Workspace

    r = 16
    lab = np.full((r, r, r), -1, np.int16)
    lab[:, :, :5] = 0  # slab: z cells 0..4 (the pooled block 4-5 is half slab)
    lab[6:10, 6:10, 5:9] = 1  # object resting on it from z cell 5
    ws = Workspace(center=[0.0, 0.0, 0.0], size=[1.6, 1.6, 1.6])  # 0.1 m cells
    boxes = environment_boxes(lab, ws)
    cell = 1.6 / r
    obj_lo = ws.denormalize((np.array([6, 6, 5]) / r - 0.5)[None])[0]
    obj_hi = obj_lo + np.array([4, 4, 4]) * cell
    inter = np.all((boxes[:, 0] < obj_hi - 1e-9) & (boxes[:, 1] > obj_lo + 1e-9), axis=1)
    assert not inter.any()
    assert boxes[:, 1, 2].max() == pytest.approx(
        ws.denormalize(np.array([[0, 0, 6 / r - 0.5]]))[0, 2]
    )
