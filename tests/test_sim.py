"""Conversion to simulation: repair, decomposition, masses, MJCF, settling."""

import numpy as np
import pytest
import trimesh
from synthetic_capture import write_capture

from real2sim.backends import get_backend
from real2sim.errors import ConversionError
from real2sim.io import load_rgbd_folder
from real2sim.reconstruction import EnvironmentPart, ReconstructedObject, Reconstruction
from real2sim.sim.convert import SimConfig, build_sim_scene
from real2sim.sim.decompose import CoacdConfig, decompose_all
from real2sim.sim.mass import mass_properties
from real2sim.sim.repair import repair_mesh
from real2sim.sim.settle import settle


def _table_and_box(z_offset=0.0):
    move = trimesh.transformations.translation_matrix
    table = trimesh.creation.box((0.6, 0.6, 0.04), transform=move([0, 0, -0.02]))
    box = trimesh.creation.box((0.05, 0.05, 0.08), transform=move([0, 0, 0.04 + z_offset]))
    return Reconstruction(
        [EnvironmentPart("env_00", table, "support")],
        [ReconstructedObject("object_00", box)],
        "test",
        0,
    )


def test_repair_closes_a_mesh_with_a_hole():
    m = trimesh.creation.box((0.1, 0.1, 0.1))
    m = trimesh.Trimesh(m.vertices, m.faces[2:], process=False)  # drop a face pair
    assert not m.is_watertight
    r = repair_mesh(m)
    assert r.is_watertight and r.volume > 0
    assert abs(r.volume - 1e-3) < 2e-4


def test_repair_rejects_nan_and_empty():
    m = trimesh.creation.box((0.1, 0.1, 0.1))
    m.vertices[0] = np.nan
    with pytest.raises(ConversionError, match="NaN"):
        repair_mesh(m)
    with pytest.raises(ConversionError, match="empty"):
        repair_mesh(trimesh.Trimesh())


def test_repair_respects_face_budget():
    s = trimesh.creation.icosphere(subdivisions=5, radius=0.05)
    r = repair_mesh(s, face_budget=500)
    assert len(r.faces) <= 600 and r.is_watertight


def test_mass_properties_of_a_box():
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    mp = mass_properties(box, 1000.0)
    assert mp.mass == pytest.approx(6.0)
    np.testing.assert_allclose(
        np.diag(mp.inertia),
        6.0 / 12 * np.array([0.2**2 + 0.3**2, 0.1**2 + 0.3**2, 0.1**2 + 0.2**2]),
    )


def test_a_folded_thin_mesh_gets_an_inertia_mujoco_accepts():
    """A 4 mm thin plate with a third of its top vertices folded through its bottom (what a
    noisy seen surface can do to a pen): its moment tensor breaks the triangle inequality, and
    MuJoCo refuses "inertia must satisfy A + B >= C" unless the mass properties repair it."""
    import mujoco

    box = trimesh.creation.box((0.056, 0.028, 0.004))
    v, f = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, 0.004)
    rng = np.random.default_rng(0)
    for _ in range(10):  # the 10th fold of this seed breaks the inequality
        vv = v.copy()
        top = np.nonzero(vv[:, 2] > 0.0019)[0]
        sel = rng.choice(top, len(top) // 3, replace=False)
        vv[sel, 2] -= rng.uniform(0.004, 0.008, len(sel))
    mesh = trimesh.Trimesh(vv, f, process=False)
    raw = np.linalg.eigvalsh(mesh.moment_inertia)
    assert raw[0] + raw[1] < raw[2]  # the case this test is about
    mp = mass_properties(mesh, 700.0)
    a, b, c = np.linalg.eigvalsh(mp.inertia)
    assert a + b >= c * (1 + 1e-6)
    I = mp.inertia
    full = " ".join(f"{x:.9g}" for x in (I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]))
    xml = (
        f'<mujoco><worldbody><body><freejoint/><inertial pos="0 0 0" mass="{mp.mass:.9g}" '
        f'fullinertia="{full}"/><geom type="box" size=".03 .01 .002" density="0"/></body>'
        "</worldbody></mujoco>"
    )
    mujoco.MjModel.from_xml_string(xml)


def test_convex_mesh_gets_one_hull_concave_gets_several():
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    outer = trimesh.creation.box((0.1, 0.1, 0.1))
    inner = trimesh.creation.box(
        (0.08, 0.08, 0.1), transform=trimesh.transformations.translation_matrix([0, 0, 0.02])
    )
    from real2sim.geometry.manifold import from_manifold, to_manifold

    cup = from_manifold(to_manifold(outer) - to_manifold(inner))
    parts = decompose_all([box, cup], CoacdConfig(), workers=1)
    assert len(parts[0]) == 1
    assert len(parts[1]) >= 3
    # the decomposition does not fill the cavity
    assert sum(p.volume for p in parts[1]) < 1.6 * cup.volume


def test_decomposition_cache_returns_identical_parts():
    cup = trimesh.creation.annulus(0.03, 0.05, 0.06)
    a = decompose_all([cup], workers=1)[0]
    b = decompose_all([cup], workers=1)[0]
    assert len(a) == len(b)
    for p, q in zip(a, b):
        np.testing.assert_allclose(p.vertices, q.vertices)


def test_mjcf_layout_and_a_resting_box_stays_put():
    import mujoco

    sim = build_sim_scene(_table_and_box())
    try:
        m = sim.model
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object_00") > 0
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object_00_joint") >= 0
        assert m.njnt == 1  # the environment has no joint
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object_00_visual")
        assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object_00")
        assert m.body_mass[b] == pytest.approx(500.0 * 0.05 * 0.05 * 0.08, rel=1e-3)
        res = settle(m, 2.0)
        assert res.retention == 1.0 and res.max_translation < 0.003
    finally:
        sim.cleanup()


def test_floating_object_is_not_retained():
    sim = build_sim_scene(_table_and_box(z_offset=0.05))
    try:
        res = settle(sim.model, 2.0)
        assert res.retention == 0.0 and res.objects[0].translation > 0.04
    finally:
        sim.cleanup()


def test_reconstructed_capture_compiles_and_settles(tmp_path):
    obs = load_rgbd_folder(write_capture(tmp_path / "rgbd"))
    rec = get_backend("geometric").reconstruct(obs)[0]
    sim = build_sim_scene(rec, SimConfig(workers=1))
    try:
        res = settle(sim.model, 2.0)
        assert len(res.objects) == 3
        assert res.retention == 1.0, [(o.name, o.translation, o.rotation) for o in res.objects]
    finally:
        sim.cleanup()


def test_bundles_of_killed_processes_are_swept(tmp_path, monkeypatch):
    import subprocess
    import sys
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    ).stdout.strip()
    stale = tmp_path / f"real2sim-bundle-{dead}-abc123"
    (stale / "assets").mkdir(parents=True)
    unrelated = tmp_path / "real2sim-bundle-xyz"  # not ours to judge: no pid in the name
    unrelated.mkdir()
    sim = build_sim_scene(_table_and_box(), SimConfig(workers=1))
    try:
        assert sim.bundle_dir.parent == tmp_path and not stale.exists() and unrelated.exists()
    finally:
        sim.cleanup()
    assert not sim.bundle_dir.exists()


def _two_overlapping_boxes(tray: bool) -> Reconstruction:
    """Two 5 x 5 x 8 cm boxes overlapping by 1.5 cm along x, standing on a table, or with
    ``tray`` on a free 1 cm tray on the table."""
    z = 0.01 if tray else 0.0  # the boxes' bottoms [m]
    T = trimesh.transformations.translation_matrix
    table = trimesh.creation.box((0.6, 0.6, 0.04), transform=T([0, 0, -0.02]))
    objs = [
        ReconstructedObject(
            f"object_0{k}", trimesh.creation.box((0.05, 0.05, 0.08), transform=T([x, 0, z + 0.04]))
        )
        for k, x in enumerate((0.0, 0.035))
    ]
    if tray:
        objs.append(
            ReconstructedObject(
                "object_02", trimesh.creation.box((0.3, 0.2, 0.01), transform=T([0, 0, 0.005]))
            )
        )
    return Reconstruction([EnvironmentPart("env_00", table, "support")], objs, "test", 0)


def _settle_motion(sim, names, steps=500) -> float:
    """Largest centre-of-mass motion [m] of bodies ``names`` over ``steps`` steps of the written
    scene."""
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(sim.xml_path))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    ids = [model.body(n).id for n in names]
    p0 = data.xipos[ids].copy()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return float(np.linalg.norm(data.xipos[ids] - p0, axis=1).max())


def test_overlapping_objects_are_pushed_apart_before_writing():
    """Two boxes whose convex parts overlap by 1.5 cm on a free tray: the conversion separates
    them, records the moves, and the written scene holds still."""
    sim = build_sim_scene(_two_overlapping_boxes(tray=True), SimConfig(workers=1))
    try:
        dx = sim.separated["object_01"][0] - sim.separated["object_00"][0]
        assert 0.012 < dx < 0.016
        assert _settle_motion(sim, ("object_00", "object_01")) < 0.005
        gap = sim.objects[1].mesh.bounds[0, 0] - sim.objects[0].mesh.bounds[1, 0]
        assert gap > -0.0025  # the written meshes moved with the bodies
    finally:
        sim.cleanup()
    sim = build_sim_scene(
        _two_overlapping_boxes(tray=True), SimConfig(workers=1, separate_overlaps=False)
    )
    try:
        assert sim.separated == {}
    finally:
        sim.cleanup()


def test_overlapping_objects_standing_on_the_table_stay_where_they_were_seen():
    """The same two boxes standing on the (fixed) table are written where they were seen, and
    MuJoCo's soft contact parts them in place: each moves under the 1 cm retention limit."""
    sim = build_sim_scene(_two_overlapping_boxes(tray=False), SimConfig(workers=1))
    try:
        assert sim.separated == {}
        assert _settle_motion(sim, ("object_00", "object_01"), steps=1000) < 0.01
    finally:
        sim.cleanup()


def test_conversion_imports_no_backend_model_or_planner():
    """``real2sim.sim`` sits under the backends: importing the conversion (and the main job's
    module, ``real2sim.scene``) loads no backend, no torch and no planners."""
    import subprocess
    import sys

    code = (
        "import sys, real2sim.sim.convert, real2sim.scene; print(sorted(m for m in sys.modules "
        "if m.split('.')[0] in ('torch', 'planners', 'coda_model') "
        "or m.startswith('real2sim.backends')))"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]", p.stdout


def test_a_degenerate_coacd_part_is_skipped_not_a_crash(monkeypatch):
    """CoACD can return a part that merges down to 3 points (hidden_016 of the planning
    benchmark): its hull has no volume; the other parts are kept and the scene builds."""
    import coacd

    from real2sim.sim.decompose import _decompose_one

    flat = (
        np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [1e-13, 0, 0]]),
        np.array([[0, 1, 2], [0, 2, 3]]),
    )
    cube = trimesh.creation.box((0.05, 0.05, 0.05))
    monkeypatch.setattr(coacd, "run_coacd", lambda *a, **k: [flat, (cube.vertices, cube.faces)])
    ring = trimesh.creation.annulus(0.03, 0.06, 0.05)  # far from convex: CoACD runs
    parts = _decompose_one((ring.vertices, ring.faces, CoacdConfig()))
    assert len(parts) == 1 and np.allclose(np.ptp(parts[0][0], axis=0), 0.05)


def test_box_parts_are_written_as_box_primitives_without_files():
    """A concave fixed part's voxel boxes become ``type="box"`` geoms of the same bounds (no
    mesh file each); an object standing in the U stays put."""
    import mujoco

    from real2sim.geometry.boxes import box_bounds, mesh_boxes

    move = trimesh.transformations.translation_matrix
    walls = [
        trimesh.creation.box(e, transform=move(t))
        for e, t in (
            ((0.3, 0.02, 0.1), (0, -0.14, 0.05)),
            ((0.3, 0.02, 0.1), (0, 0.14, 0.05)),
            ((0.02, 0.3, 0.1), (-0.14, 0, 0.05)),
        )
    ]
    u = trimesh.boolean.union(walls, engine="manifold")
    boxes = mesh_boxes(u, pitch=0.01)
    recon = _table_and_box()
    recon.environment.append(EnvironmentPart("env_01", u, "mesh", collision=boxes))
    sim = build_sim_scene(recon)
    try:
        m = sim.model
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "env_01")
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == body and m.geom_group[g] == 3]
        assert len(geoms) == len(boxes)
        assert all(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX for g in geoms)
        want = sorted(map(tuple, np.round([box_bounds(b).mean(axis=0) for b in boxes], 6)))
        got = sorted(map(tuple, np.round([m.geom_pos[g] for g in geoms], 6)))
        assert got == want
        assert not list((sim.bundle_dir / "assets").glob("env_01_c*"))
        res = settle(m, 2.0)
        assert res.retention == 1.0 and res.max_translation < 0.003
    finally:
        sim.cleanup()


def test_box_bounds_only_of_axis_aligned_boxes():
    from real2sim.geometry.boxes import box_bounds

    b = trimesh.creation.box(bounds=[[0.0, 0.1, 0.2], [0.3, 0.5, 0.4]])
    np.testing.assert_allclose(box_bounds(b), [[0.0, 0.1, 0.2], [0.3, 0.5, 0.4]])
    turned = b.copy().apply_transform(trimesh.transformations.rotation_matrix(0.3, [0, 0, 1]))
    assert box_bounds(turned) is None
    assert box_bounds(trimesh.creation.icosphere(1)) is None
    wedge = trimesh.convex.convex_hull(np.asarray(b.vertices)[:7])  # a corner cut off
    assert box_bounds(wedge) is None
