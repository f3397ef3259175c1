"""Property-based tests (hypothesis) of the geometry core.

* back-projection and projection, and rigid frame transforms, round-trip;
* RANSAC plane fitting does not depend on point order and moves with rigid motions;
* mesh repair always yields a watertight, positive-volume mesh within the face budget, or a
  ConversionError (never another exception);
* MJCF writing always yields a model MuJoCo compiles, whatever the meshes, names and numbers.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from real2sim.camera import (
    backproject_depth,
    backproject_pixels,
    intrinsics_matrix,
    invert_rigid,
    look_at,
    project_points,
    rigidity_error,
    transform_points,
)
from real2sim.errors import ConversionError
from real2sim.geometry.plane import fit_plane_ransac
from real2sim.observation import Workspace

FAST = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
finite = {"allow_nan": False, "allow_infinity": False}


@st.composite
def rotations(draw):
    """A uniformly distributed rotation (3, 3) from a random unit quaternion."""
    q = np.array(draw(st.lists(st.floats(-1, 1, **finite), min_size=4, max_size=4)))
    assume(np.linalg.norm(q) > 0.1)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@st.composite
def rigid_transforms(draw, max_t=5.0):
    T = np.eye(4)
    T[:3, :3] = draw(rotations())
    T[:3, 3] = draw(st.lists(st.floats(-max_t, max_t, **finite), min_size=3, max_size=3))
    return T


@st.composite
def intrinsics(draw):
    w = draw(st.integers(16, 1280))
    h = draw(st.integers(16, 960))
    f = draw(st.floats(0.3 * w, 3.0 * w))
    aspect = draw(st.floats(0.8, 1.25))
    cx = draw(st.floats(0, w))
    cy = draw(st.floats(0, h))
    return intrinsics_matrix(f, f * aspect, cx, cy), w, h


points3 = lambda n_min=1, n_max=50, lim=10.0: arrays(
    np.float64,
    st.tuples(st.integers(n_min, n_max), st.just(3)),
    elements=st.floats(-lim, lim, **finite),
)


# ---- camera and frames ---------------------------------------------------------------------


@FAST
@given(intrinsics(), st.data())
def test_backproject_project_round_trip(cam, data):
    K, w, h = cam
    n = data.draw(st.integers(1, 40))
    u = np.array(data.draw(st.lists(st.floats(0, w - 1, **finite), min_size=n, max_size=n)))
    v = np.array(data.draw(st.lists(st.floats(0, h - 1, **finite), min_size=n, max_size=n)))
    z = np.array(data.draw(st.lists(st.floats(0.05, 20.0, **finite), min_size=n, max_size=n)))
    p = backproject_pixels(u, v, z, K)
    uv, z2 = project_points(p, K)
    np.testing.assert_allclose(uv[:, 0], u, atol=1e-6)
    np.testing.assert_allclose(uv[:, 1], v, atol=1e-6)
    np.testing.assert_allclose(z2, z, rtol=1e-12)


@FAST
@given(intrinsics(), st.integers(0, 2**32 - 1))
def test_backproject_depth_matches_pixels_and_reprojects(cam, seed):
    K, w, h = cam
    w, h = min(w, 64), min(h, 48)
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.1, 5.0, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.2] = 0
    pm = backproject_depth(depth, K)
    v, u = np.nonzero(depth > 0)
    np.testing.assert_allclose(pm[v, u], backproject_pixels(u, v, depth[v, u], K), atol=1e-12)
    np.testing.assert_array_equal(pm[depth == 0], 0)
    uv, _ = project_points(pm[v, u], K)
    np.testing.assert_allclose(uv, np.stack([u, v], -1), atol=1e-6)


@FAST
@given(rigid_transforms(), points3())
def test_rigid_transform_round_trip(T, p):
    assert rigidity_error(T) < 1e-9
    Ti = invert_rigid(T)
    np.testing.assert_allclose(Ti @ T, np.eye(4), atol=1e-9)
    np.testing.assert_allclose(transform_points(Ti, transform_points(T, p)), p, atol=1e-9)
    # distances are preserved
    q = transform_points(T, p)
    np.testing.assert_allclose(
        np.linalg.norm(q - q[:1], axis=1), np.linalg.norm(p - p[:1], axis=1), atol=1e-9
    )


@FAST
@given(rigid_transforms(), intrinsics(), st.data())
def test_world_camera_round_trip(T_wc, cam, data):
    """pixel + depth -> camera -> world -> camera -> pixel + depth."""
    K, w, h = cam
    u, v = data.draw(st.floats(0, w - 1, **finite)), data.draw(st.floats(0, h - 1, **finite))
    z = data.draw(st.floats(0.05, 20.0, **finite))
    pw = transform_points(T_wc, backproject_pixels(np.array([u]), np.array([v]), np.array([z]), K))
    uv, z2 = project_points(transform_points(invert_rigid(T_wc), pw), K)
    np.testing.assert_allclose(uv[0], [u, v], atol=1e-6)
    np.testing.assert_allclose(z2[0], z, rtol=1e-9)


@FAST
@given(points3(2, 2, 3.0), st.floats(-np.pi, np.pi, **finite))
def test_look_at_is_rigid_and_looks_at_target(ends, roll):
    eye, target = ends
    d = target - eye
    assume(np.linalg.norm(d) > 1e-2)
    assume(np.linalg.norm(np.cross(d / np.linalg.norm(d), [0, 0, 1])) > 1e-2)
    T = look_at(eye, target, roll=roll)
    assert rigidity_error(T) < 1e-9
    pc = transform_points(invert_rigid(T), target[None])[0]
    np.testing.assert_allclose(pc[:2], 0, atol=1e-9)
    assert pc[2] > 0


@FAST
@given(points3(1, 3, 5.0), arrays(np.float64, 3, elements=st.floats(0.01, 10, **finite)), points3())
def test_workspace_normalize_round_trip(center, size, p):
    B = Workspace(center[0], size)
    q = B.normalize(p)
    np.testing.assert_allclose(B.denormalize(q), p, atol=1e-9)
    inside = B.contains(p)
    assert np.all(np.abs(q[inside]) <= 0.5 + 1e-9)


# ---- plane fitting -------------------------------------------------------------------------


@st.composite
def plane_clouds(draw):
    """A dominant plane (1 mm noise) plus outliers at least 5 cm off it."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n_in = draw(st.integers(60, 400))
    n_out = draw(st.integers(0, n_in // 2))
    R = draw(rotations())
    xy = rng.uniform(-0.5, 0.5, (n_in, 2))
    inl = np.column_stack([xy, rng.normal(0, 0.001, n_in).clip(-0.003, 0.003)])
    out = np.column_stack(
        [
            rng.uniform(-0.5, 0.5, (n_out, 2)),
            rng.choice([-1, 1], n_out) * rng.uniform(0.05, 0.5, n_out),
        ]
    )
    pts = np.vstack([inl, out]) @ R.T + rng.uniform(-2, 2, 3)
    return pts, R[:, 2], seed


@FAST
@given(plane_clouds(), st.randoms(use_true_random=False))
def test_plane_fit_order_invariant(cloud, rnd):
    pts, normal, seed = cloud
    perm = np.arange(len(pts))
    rnd.shuffle(perm)
    a = fit_plane_ransac(pts, seed=seed)
    b = fit_plane_ransac(pts[perm], seed=seed)
    assert a is not None and b is not None
    np.testing.assert_allclose(b.normal, a.normal, atol=1e-12)
    np.testing.assert_allclose(b.offset, a.offset, atol=1e-12)
    np.testing.assert_array_equal(b.inliers, a.inliers[perm])
    assert abs(abs(a.normal @ normal) - 1) < 1e-4


@FAST
@given(plane_clouds(), rigid_transforms())
def test_plane_fit_moves_with_rigid_motion(cloud, T):
    pts, _normal, seed = cloud
    a = fit_plane_ransac(pts, seed=seed)
    b = fit_plane_ransac(transform_points(T, pts), seed=seed)
    assert a is not None and b is not None
    na = T[:3, :3] @ a.normal
    sign = np.sign(na @ b.normal)
    np.testing.assert_allclose(sign * b.normal, na, atol=1e-9)
    np.testing.assert_allclose(sign * b.offset, a.offset + na @ T[:3, 3], atol=1e-9)
    np.testing.assert_array_equal(b.inliers, a.inliers)


# ---- mesh repair ---------------------------------------------------------------------------


@st.composite
def messy_meshes(draw):
    """Triangle meshes of every kind of damage: holes, flipped/duplicate/degenerate faces,
    soups, flat and tiny and huge ones."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    kind = draw(
        st.sampled_from(
            [
                "hull",
                "box_holes",
                "flipped",
                "soup",
                "flat",
                "duplicate",
                "two_boxes",
                "sphere_holes",
                "tiny",
                "huge",
            ]
        )
    )
    scale = {"tiny": 1e-4, "huge": 50.0}.get(kind, draw(st.floats(0.01, 1.0)))
    if kind in ("hull", "tiny", "huge"):
        m = trimesh.convex.convex_hull(rng.normal(size=(draw(st.integers(4, 60)), 3)))
    elif kind == "box_holes":
        m = trimesh.creation.box((1, 0.7, 0.4))
        keep = rng.random(len(m.faces)) > draw(st.floats(0, 0.6))
        m = trimesh.Trimesh(m.vertices, m.faces[keep], process=False)
    elif kind == "flipped":
        m = trimesh.creation.icosphere(subdivisions=2)
        f = m.faces.copy()
        flip = rng.random(len(f)) < 0.3
        f[flip] = f[flip][:, ::-1]
        m = trimesh.Trimesh(m.vertices, f, process=False)
    elif kind == "soup":
        n = draw(st.integers(1, 40))
        m = trimesh.Trimesh(
            rng.normal(size=(3 * n, 3)), np.arange(3 * n).reshape(n, 3), process=False
        )
    elif kind == "flat":
        v = np.column_stack([rng.normal(size=(20, 2)), np.zeros(20)])
        m = trimesh.Trimesh(v, rng.integers(0, 20, (30, 3)), process=False)
    elif kind == "duplicate":
        m = trimesh.creation.box((1, 1, 1))
        m = trimesh.Trimesh(m.vertices, np.vstack([m.faces, m.faces[:5]]), process=False)
    elif kind == "two_boxes":
        a = trimesh.creation.box((1, 1, 1))
        b = trimesh.creation.box((1, 1, 1))
        b.apply_translation(rng.uniform(-1, 1, 3))
        m = trimesh.util.concatenate([a, b])
    else:
        m = trimesh.creation.icosphere(subdivisions=3)
        keep = rng.random(len(m.faces)) > 0.05
        m = trimesh.Trimesh(m.vertices, m.faces[keep], process=False)
    return trimesh.Trimesh(np.asarray(m.vertices) * scale, m.faces, process=False)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(messy_meshes(), st.sampled_from([50, 200, 2000]))
def test_repair_yields_watertight_or_clear_error(mesh, budget):
    from real2sim.sim.repair import repair_mesh

    try:
        out = repair_mesh(mesh, budget, "fuzzed")
    except ConversionError as e:
        assert "fuzzed" in str(e)
        return
    assert out.is_watertight and out.is_winding_consistent
    assert out.volume > 0
    if out.metadata["repair"] == "manifold":
        assert len(out.faces) <= budget * 1.2, (len(out.faces), budget)
    assert np.isfinite(out.vertices).all()


@pytest.mark.parametrize("bad", ["nan", "inf", "empty", "none", "one_triangle", "flat"])
def test_repair_rejects_unusable_meshes(bad):
    """Found by the property above: a lone triangle made qhull raise (not a ConversionError)."""
    from real2sim.sim.repair import repair_mesh

    m = trimesh.creation.box((1, 1, 1))
    if bad == "one_triangle":
        m = trimesh.Trimesh(np.eye(3), [[0, 1, 2]], process=False)
    elif bad == "flat":
        v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.5, 0.5, 0]], float)
        m = trimesh.Trimesh(v, [[0, 1, 2], [1, 3, 2], [0, 4, 1], [2, 4, 3]], process=False)
    elif bad == "nan":
        v = m.vertices.copy()
        v[0, 0] = np.nan
        m = trimesh.Trimesh(v, m.faces, process=False)
    elif bad == "inf":
        v = m.vertices.copy()
        v[3, 2] = np.inf
        m = trimesh.Trimesh(v, m.faces, process=False)
    elif bad == "empty":
        m = trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), int), process=False)
    else:
        m = None
    with pytest.raises(ConversionError, match="obj_x"):
        repair_mesh(m, 2000, "obj_x")


# ---- MJCF writing --------------------------------------------------------------------------

NAME_CHARS = st.text("abcXYZ019_-.<>&\"' ", min_size=1, max_size=12)


@st.composite
def reconstructions(draw):
    from real2sim.reconstruction import EnvironmentPart, ReconstructedObject, Reconstruction

    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)

    def convex(n_pts, scale, centre):
        return trimesh.convex.convex_hull(rng.normal(size=(n_pts, 3)) * scale + centre)

    env = [
        EnvironmentPart(
            f"env_{i:02d}",
            trimesh.creation.box(
                rng.uniform(0.05, 1.0, 3),
                trimesh.transformations.translation_matrix(rng.uniform(-1, 1, 3)),
            ),
            kind=draw(NAME_CHARS),
            rgba=rng.uniform(0, 1, 4),
        )
        for i in range(draw(st.integers(0, 3)))
    ]
    objs = []
    for i in range(draw(st.integers(0, 5))):
        scale = draw(st.floats(0.002, 0.3))
        objs.append(
            ReconstructedObject(
                f"object_{i:02d}",
                convex(draw(st.integers(4, 40)), scale, rng.uniform(-1, 1, 3)),
                rgba=rng.uniform(0, 1, 4),
            )
        )
    return Reconstruction(
        env, objs, backend=draw(NAME_CHARS), seed=seed, info={"note": draw(NAME_CHARS)}
    )


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(reconstructions(), st.floats(1.0, 20000.0), st.floats(0.05, 3.0))
def test_mjcf_always_compiles(recon, density, friction):
    import mujoco

    from real2sim.sim.convert import SimConfig, build_sim_scene
    from real2sim.sim.mjcf import ContactConfig

    cfg = SimConfig(
        density=density, contact=ContactConfig(friction=(friction, 0.005, 1e-4)), workers=1
    )
    try:
        sim = build_sim_scene(recon, cfg)
    except ConversionError as e:
        assert str(e)
        return
    try:
        m = sim.model
        assert m.nbody == 1 + len(recon.environment) + len(recon.objects)
        # the files on disk compile too, and every object is free with positive mass
        m2 = mujoco.MjModel.from_xml_path(str(sim.xml_path))
        assert m2.nbody == m.nbody and m2.ngeom == m.ngeom
        assert m.njnt == len(recon.objects)
        for o in recon.objects:
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, o.name)
            assert m.body_mass[b] > 0 and np.isfinite(m.body_inertia[b]).all()
    finally:
        sim.cleanup()


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(
            NAME_CHARS,
            st.booleans(),
            st.floats(1e-4, 100.0),
            arrays(np.float64, 3, elements=st.floats(1e-7, 1.0, **finite)),
            arrays(np.float64, 4, elements=st.floats(0, 1, **finite)),
        ),
        min_size=1,
        max_size=6,
        unique_by=lambda t: t[0],
    )
)
def test_mjcf_tree_with_odd_names_compiles(bodies):
    """Names with XML metacharacters, tiny and large masses and inertias: still compiles."""
    import xml.etree.ElementTree as ET

    import mujoco

    from real2sim.sim import mjcf

    root = mjcf.new_mjcf('fuzz <&> "model"', "assets")
    for name, free, mass, inertia_diag, rgba in bodies:
        body = mjcf.add_body(
            root,
            name,
            np.zeros(3),
            [],
            None,
            rgba,
            free=free,
            mass=mass,
            inertia=np.eye(3) * inertia_diag.max(),
        )
        ET.SubElement(body, "geom", type="box", size="0.05 0.05 0.05", rgba=mjcf._fmt(rgba))
    m = mujoco.MjModel.from_xml_string(mjcf.to_string(root))
    assert m.nbody == len(bodies) + 1
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(1, m.nbody)}
    assert names == {b[0] for b in bodies}
