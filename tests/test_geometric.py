"""The geometric backend on an analytic capture: environment, instances, completion rule."""

import numpy as np
import pytest
import trimesh
from synthetic_capture import DEFAULT_BOXES, render_boxes, write_capture

from real2sim.backends import get_backend
from real2sim.backends.geometric.completion import (
    CompletionConfig,
    ObjectEvidence,
    candidate_voxels,
    complete_objects,
    faceon_extension,
    reflected_footprint,
)
from real2sim.io import load_rgbd_folder


@pytest.fixture(scope="module")
def recon(tmp_path_factory):
    obs = load_rgbd_folder(write_capture(tmp_path_factory.mktemp("g") / "rgbd"))
    return obs, get_backend("geometric").reconstruct(obs, seed=0)[0]


def _match(mesh):
    """GT box whose centre is nearest the mesh's bounding-box centre."""
    c = mesh.bounds.mean(axis=0)
    return min(DEFAULT_BOXES, key=lambda b: np.linalg.norm(np.array(b[0]) - c))


def test_environment_is_the_table(recon):
    _, rec = recon
    assert [p.kind for p in rec.environment] == ["support"]
    table = rec.environment[0].mesh
    assert table.is_watertight
    assert abs(table.bounds[1, 2]) < 2e-3  # top surface at z = 0
    assert table.bounds[1, 2] - table.bounds[0, 2] > 0.02  # a solid slab, not a sheet


def test_each_box_is_one_object_with_its_pixels(recon):
    _obs, rec = recon
    assert len(rec.objects) == len(DEFAULT_BOXES)
    inst = render_boxes()[4]
    matched = set()
    for o in rec.objects:
        ids, counts = np.unique(inst[o.pixel_mask], return_counts=True)
        dominant = ids[counts.argmax()]
        assert dominant > 0 and counts.max() / counts.sum() > 0.9
        matched.add(int(dominant))
    assert matched == {1, 2, 3}


def test_completion_recovers_box_extent_and_volume(recon):
    _, rec = recon
    for o in rec.objects:
        c, s = _match(o.mesh)
        lo, hi = np.array(c) - np.array(s) / 2, np.array(c) + np.array(s) / 2
        assert o.mesh.is_watertight
        np.testing.assert_allclose(o.mesh.bounds, [lo, hi], atol=0.008)
        assert abs(o.mesh.volume / np.prod(s) - 1) < 0.25


def test_objects_rest_on_the_support_and_do_not_overlap(recon):
    _, rec = recon
    from real2sim.geometry.manifold import to_manifold

    top = rec.environment[0].mesh.bounds[1, 2]
    for o in rec.objects:
        assert abs(o.mesh.bounds[0, 2] - top) < 1e-4  # bottom on the table top
    ms = [to_manifold(o.mesh) for o in rec.objects]
    for i in range(len(ms)):
        for j in range(i + 1, len(ms)):
            assert (ms[i] ^ ms[j]).volume() < 1e-7


def test_carving_removes_seen_free_space_and_keeps_hidden_space():
    """Rule (3): a voxel in front of the observed surface is carved; one behind it is kept."""
    _rgb, depth, K, T_wc, inst = render_boxes(boxes=(DEFAULT_BOXES[0],))
    from real2sim.camera import backproject_depth, transform_points

    pw = transform_points(T_wc, backproject_depth(depth, K).reshape(-1, 3)).reshape(
        depth.shape + (3,)
    )
    pts = pw[inst == 1]
    cfg = CompletionConfig(voxel=0.005)
    occ, origin, vox = candidate_voxels(ObjectEvidence(pts, 0.0), depth, K, T_wc, cfg)
    centres = origin + vox * np.stack(np.nonzero(occ), axis=-1)
    c, s = DEFAULT_BOXES[0]
    inside = np.all(np.abs(centres - c) <= np.array(s) / 2 + vox, axis=1)
    assert inside.mean() > 0.97  # nothing survives outside the box (+1 voxel)
    # the back half of the box (hidden from a camera at -x) is filled
    back = centres[:, 0] > c[0] + s[0] / 4
    assert back.sum() > 0.9 * (s[0] / 4 / vox) * (s[1] / vox) * (s[2] / vox)


def test_voronoi_split_between_touching_objects():
    """Rule (4): contested hidden space goes to the nearest object's visible points."""
    a = trimesh.creation.box((0.05, 0.05, 0.05)).sample(2000, seed=1) + [0, 0, 0.025]
    b = a + [0.06, 0, 0]
    depth = np.zeros((10, 10), np.float32)  # no carving evidence at all
    T_wc = np.eye(4)
    T_wc[:3, 3] = [0, 0, 5]
    meshes = complete_objects(
        [ObjectEvidence(a, 0.0), ObjectEvidence(b, 0.0)],
        depth,
        np.diag([10.0, 10.0, 1.0]),
        T_wc,
        CompletionConfig(voxel=0.005),
    )
    assert meshes[0].bounds[1, 0] < meshes[1].bounds[0, 0] + 0.011


def test_samples_vary_only_the_hidden_geometry(recon):
    from scipy.spatial import cKDTree

    obs, rec = recon
    recs = get_backend("geometric").reconstruct(obs, seed=0, samples=4)
    assert len(recs) == 4 and recs[0].info.get("hidden_scales") is None
    for o1, o2 in zip(rec.objects, recs[0].objects):  # sample 0 is the point estimate
        np.testing.assert_array_equal(o1.mesh.vertices, o2.mesh.vertices)
    volumes = {o.name: [] for o in rec.objects}
    for r in recs[1:]:
        assert len(r.info["hidden_scales"]) == len(rec.objects)
        assert r.environment is recs[0].environment  # the environment is shared
        assert [o.name for o in r.objects] == [o.name for o in rec.objects]
        for o, o0 in zip(r.objects, rec.objects):
            volumes[o.name].append(o.mesh.volume)
            # the visible surface is kept: every visible point lies on or in the sample's mesh
            seen = np.asarray(o0.mesh.vertices)
            top = seen[seen[:, 2] > seen[:, 2].max() - 0.005]  # the (visible) top face
            d, _ = cKDTree(o.mesh.vertices).query(top)
            assert np.percentile(d, 90) < 0.01
    assert any(np.ptp(v) > 1e-6 for v in volumes.values())  # some hidden extent varies
    again = get_backend("geometric").reconstruct(obs, seed=0, samples=4)  # same seed, same samples
    for r1, r2 in zip(recs, again):
        for o1, o2 in zip(r1.objects, r2.objects):
            np.testing.assert_array_equal(o1.mesh.vertices, o2.mesh.vertices)


def test_hidden_scales_follow_the_measured_quantiles():
    from real2sim.backends.geometric.completion import reflected_footprint
    from real2sim.backends.geometric.posterior import (
        HIDDEN_SCALE_QUANTILES,
        hidden_scales,
        sample_levels,
    )

    s = hidden_scales(sample_levels(0, 3, 20000))  # one sample's scales over 20000 objects
    lo, hi = HIDDEN_SCALE_QUANTILES[0][0], HIDDEN_SCALE_QUANTILES[-1][0]  # drawn within 5-95 %
    for level, value in HIDDEN_SCALE_QUANTILES[1:-1]:
        assert abs(np.mean(s <= value) - (level - lo) / (hi - lo)) < 0.02
    # the scale stretches the reflection about the centre: 1 is the point reflection
    xy = np.array([[1.0, -0.1], [0.95, 0.0], [1.0, 0.1]])
    r1 = reflected_footprint(xy, np.zeros(2), grazing_fraction=0.34)
    r2 = reflected_footprint(xy, np.zeros(2), grazing_fraction=0.34, scale=2.0)
    centre = (xy + r1) / 2
    np.testing.assert_allclose(r2 - centre, 2 * (r1 - centre))


def test_same_seed_same_output(recon):
    obs, rec = recon
    again = get_backend("geometric").reconstruct(obs, seed=0)[0]
    for o1, o2 in zip(rec.objects, again.objects):
        np.testing.assert_array_equal(o1.mesh.vertices, o2.mesh.vertices)


def test_reflection_restores_the_hidden_back_of_a_disc_and_a_corner_on_box():
    """Rule (1)'s prior: the visible footprint reflected through the grazing points' midpoint."""
    cam = np.array([-1.0, 0.2])
    c, r = np.array([0.1, 0.05]), 0.04
    # the arc of a disc's rim a camera at ``cam`` sees (normals facing it)
    a = np.linspace(0, 2 * np.pi, 721)[:-1]
    rim = c + r * np.stack([np.cos(a), np.sin(a)], -1)
    seen = rim[np.einsum("ij,ij->i", rim - c, cam - rim) > 0]
    back = reflected_footprint(seen, cam)
    allp = np.concatenate([seen, back])
    # the union covers the whole rim: every rim point within 5 mm of it (r = 4 cm; the tangent
    # points sit r^2 / distance = 1.5 mm in front of the centre, which doubles on reflection)
    d = np.linalg.norm(rim[:, None] - allp[None], axis=-1).min(1)
    assert d.max() < 5e-3
    # a 6 x 4 cm box rotated 30 degrees, seen corner-on: two faces visible -> the opposite two
    R = np.array([[np.cos(0.5), -np.sin(0.5)], [np.sin(0.5), np.cos(0.5)]])
    corners = c + np.array([[-0.03, -0.02], [0.03, -0.02], [0.03, 0.02], [-0.03, 0.02]]) @ R.T
    edges = [np.linspace(corners[i], corners[(i + 1) % 4], 60) for i in range(4)]
    outward = [(corners[i] + corners[(i + 1) % 4]) / 2 - c for i in range(4)]
    faces = [e for e, n in zip(edges, outward) if n @ (cam - e.mean(0)) > 0]
    assert len(faces) == 2
    seen = np.concatenate(faces)
    back = reflected_footprint(seen, cam, grazing_fraction=0.01)
    hidden = np.concatenate([e for e, n in zip(edges, outward) if n @ (cam - e.mean(0)) <= 0])
    d = np.linalg.norm(hidden[:, None] - back[None], axis=-1).min(1)
    assert d.max() < 3e-3


def test_reflection_adds_no_volume_where_the_camera_sees_the_support():
    """A box whose whole top is visible is not grown: its reflected cells in front of it have
    a visible foot (the table), so they stay empty (also without carving's margin)."""
    _rgb, depth, K, T_wc, inst = render_boxes(boxes=(DEFAULT_BOXES[0],))
    from real2sim.camera import backproject_depth, transform_points

    pw = transform_points(T_wc, backproject_depth(depth, K).reshape(-1, 3)).reshape(
        depth.shape + (3,)
    )
    ev = ObjectEvidence(pw[inst == 1], 0.0)
    with_r, o1, v = candidate_voxels(ev, depth, K, T_wc, CompletionConfig(reflect=True))
    without, o2, _ = candidate_voxels(ev, depth, K, T_wc, CompletionConfig(reflect=False))
    c1 = o1 + v * np.stack(np.nonzero(with_r), -1)
    c2 = o2 + v * np.stack(np.nonzero(without), -1)
    np.testing.assert_allclose(c1.min(0), c2.min(0), atol=v + 1e-9)
    np.testing.assert_allclose(c1.max(0), c2.max(0), atol=v + 1e-9)
    assert abs(len(c1) - len(c2)) < 0.03 * len(c2)


def _face(width: float, height: float, n: int = 40) -> np.ndarray:
    """(n*n, 3) points of an upright face at x = 0 facing -x (centred on y = 0, on z = 0)."""
    y, z = np.meshgrid(np.linspace(-width / 2, width / 2, n), np.linspace(0, height, n))
    return np.column_stack([np.zeros(y.size), y.ravel(), z.ravel()])


def test_a_face_seen_head_on_gets_a_hidden_back_as_deep_as_its_smaller_side():
    """A box seen face-on from a low camera (no top, no sides) is its front face only; the
    reflection adds nothing, so the prior gives it a back as deep as the smaller of its visible
    width and height (times the sample's scale). A pen lying flat stays shallow; a box whose top
    the camera sees (a deep footprint) gets nothing."""
    cam = np.array([-1.0, 0.0])
    face = _face(0.05, 0.12)
    ref = reflected_footprint(face[:, :2], cam)
    back = faceon_extension(face, 0.0, ref, cam, ratio=0.35, depth=1.0)
    np.testing.assert_allclose(back[:, 0], 0.05, atol=2e-3)  # width 5 cm < height 12 cm
    np.testing.assert_allclose(back[:, 1], face[:, 1])
    deeper = faceon_extension(face, 0.0, ref, cam, ratio=0.35, depth=1.0, scale=2.0)
    np.testing.assert_allclose(deeper[:, 0], 0.10, atol=4e-3)
    pen = _face(0.14, 0.012)
    assert faceon_extension(pen, 0.0, pen[:0, :2], cam, 0.35, 1.0)[:, 0].max() < 0.013
    x, y = np.meshgrid(np.linspace(0, 0.08, 40), np.linspace(-0.025, 0.025, 40))
    top = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 0.12)])
    seen_top = np.concatenate([face, top])
    assert len(faceon_extension(seen_top, 0.0, seen_top[:0, :2], cam, 0.35, 1.0)) == 0
    assert len(faceon_extension(face, 0.0, ref, cam, ratio=0.0, depth=1.0)) == 0


def test_a_face_seen_head_on_completes_as_a_box_not_a_sheet():
    """End to end through rules (1)-(3): the front face of a 5 x 12 cm box, seen by a camera 1 m
    in front of it (every pixel sees the face's plane), completes as a 5 cm deep solid behind the
    face; with the prior off it is a sheet."""
    from real2sim.camera import intrinsics_matrix, look_at

    K = intrinsics_matrix(280.0, 280.0, 160.0, 120.0)
    T_wc = look_at(np.array([-1.0, 0.0, 0.06]), np.array([0.0, 0.0, 0.06]))
    depth = np.full((240, 320), 1.0, np.float32)  # the plane x = 0, perpendicular to the view
    ev = ObjectEvidence(_face(0.05, 0.12), 0.0)
    mesh = complete_objects([ev], depth, K, T_wc)[0]
    assert mesh is not None and mesh.is_watertight
    assert 0.04 < mesh.extents[0] < 0.06  # depth along the view (5 mm voxels)
    assert mesh.bounds[0, 0] > -0.006  # nothing grows in front of the face (seen free)
    sheet = complete_objects([ev], depth, K, T_wc, CompletionConfig(faceon_ratio=0.0))[0]
    assert sheet is None or sheet.extents[0] < 0.015
    deep = complete_objects([ObjectEvidence(ev.points, 0.0, faceon_scale=2.4)], depth, K, T_wc)
    assert 0.11 < deep[0].extents[0] < 0.13  # a posterior sample 2.4 times as deep


def test_faceon_depth_factors_are_log_uniform_in_their_range():
    from real2sim.backends.geometric.posterior import (
        FACEON_DEPTH_RANGE,
        faceon_scales,
        sample_levels,
    )

    f = faceon_scales(sample_levels(0, 5, 20000, stream=1))
    lo, hi = FACEON_DEPTH_RANGE
    assert f.min() >= lo and f.max() <= hi
    assert abs(np.median(f) - np.sqrt(lo * hi)) < 0.03
    np.testing.assert_array_equal(f[:5], faceon_scales(sample_levels(0, 5, 5, stream=1)))


def test_posterior_levels_are_stratified_per_object():
    from real2sim.backends.geometric.posterior import sample_levels, van_der_corput

    assert [van_der_corput(k) for k in range(1, 8)] == [0.5, 0.25, 0.75, 0.125, 0.625, 0.375, 0.875]
    lv = np.stack([sample_levels(4, k, 1000) for k in range(1, 8)])  # (7 samples, 1000 objects)
    eighths = (lv - lv[0]) * 8  # 7 distinct points of one lattice 1/8 apart, whatever the shift
    np.testing.assert_allclose(eighths, np.round(eighths), atol=1e-9)
    assert (np.diff(np.sort(np.round(eighths) % 8, axis=0), axis=0) > 0).all()
    top = lv.max(axis=0)  # each object's deepest sample: above 3/4 always, above 7/8 in 7 of 8
    assert top.min() >= 0.75 - 1e-12 and abs(np.mean(top >= 0.875) - 0.875) < 0.03
    # (7 independent draws: 0.875^7 = 39 % of the objects below 7/8); each level alone is
    # uniform, and the objects' shifts are independent of each other and of the stream
    assert abs(np.mean(lv[0] < 0.3) - 0.3) < 0.05
    assert abs(np.corrcoef(lv[0, :-1], lv[0, 1:])[0, 1]) < 0.1
    assert not np.allclose(sample_levels(4, 1, 5), sample_levels(4, 1, 5, stream=1))
    np.testing.assert_array_equal(sample_levels(4, 2, 3), sample_levels(4, 2, 10)[:3])


def _board(half_x=0.15, half_y=0.33):
    from real2sim.backends.geometric.planes import EnvPlane
    from real2sim.geometry.plane import Plane

    corners = np.array(
        [[-half_x, -half_y, 0], [half_x, -half_y, 0], [half_x, half_y, 0], [-half_x, half_y, 0]],
        float,
    )
    return EnvPlane(
        Plane(np.array([0, 0, 1.0]), 0.0, np.zeros(0, bool)), "support", corners, np.zeros(0, int)
    )


def test_structure_pieces_are_told_from_objects():
    """Panels seen in pieces (a sheet along the back edge; an L of a side panel's front edge and
    inner face at the board's side; a long bin wall) are structure; a box face seen head-on in
    the middle of the board or beside its side panel, an object's front crescent at the front
    edge and the side panel's L moved to the middle of the board are not."""
    from real2sim.backends.geometric.config import GeometricConfig
    from real2sim.backends.geometric.structure import is_structure_piece

    cfg, board, cam = GeometricConfig(), _board(), np.array([-0.9, 0.0])
    rng = np.random.default_rng(0)

    def sheet(x, y0, width, height=0.15, n=600):
        u, v = rng.uniform(size=(2, n))
        pts = np.stack([np.full(n, x), y0 + width * u, height * v], -1)
        return pts + rng.normal(0, 0.001, pts.shape)

    back = sheet(0.14, -0.05, 0.1)  # back panel between two objects, facing the camera
    assert is_structure_piece(back, board, cam, cfg)
    assert not is_structure_piece(back - [0.2, 0, 0], board, cam, cfg)  # a box face mid-board
    assert not is_structure_piece(sheet(-0.06, 0.25, 0.06), board, cam, cfg)  # box by the side
    assert not is_structure_piece(back, None, cam, cfg)  # no support: only long sheets
    assert is_structure_piece(sheet(0.0, -0.1, 0.25), None, cam, cfg)  # a bin's wall
    assert not is_structure_piece(
        sheet(0.0, -0.1, 0.16, height=0.24), None, cam, cfg
    )  # a cereal box
    # L: front edge (2.5 cm, facing -x) and inner face (6 cm deep, facing -y) of a side panel
    z = 0.2 * rng.uniform(size=400)
    front = np.stack([np.full(400, -0.15), 0.305 + 0.025 * rng.uniform(size=400), z], -1)
    inner = np.stack([-0.15 + 0.06 * rng.uniform(size=400), np.full(400, 0.305), z], -1)
    post = np.concatenate([front, inner]) + rng.normal(0, 0.001, (800, 3))
    assert is_structure_piece(post, board, cam, cfg)
    assert not is_structure_piece(post - [-0.1, 0.3, 0], board, cam, cfg)  # middle of the board
    # a 6 cm cylinder's visible crescent at the front edge: thin in plan, but at the front
    a = np.linspace(np.pi / 2, 3 * np.pi / 2, 200)
    arc = np.stack([-0.11 + 0.03 * np.cos(a), 0.03 * np.sin(a)], -1)
    crescent = np.concatenate(
        [np.column_stack([arc, np.full(200, h)]) for h in np.linspace(0, 0.12, 10)]
    )
    assert not is_structure_piece(crescent, board, cam, cfg)
    # too low to be a panel (a flat lid lying on the board seen edge-on)
    assert not is_structure_piece(back * [1, 1, 0.2], board, cam, cfg)


def test_an_object_cut_by_a_board_keeps_its_larger_piece():
    """A segment straddling a board (a board seen edge-on merged into an object) is cut by the
    board's slab; the larger piece stays, as one watertight body (two pieces would get convex
    parts spanning the board)."""
    from real2sim.backends.geometric.clearance import clear_of_environment
    from real2sim.reconstruction import EnvironmentPart, ReconstructedObject

    T = trimesh.transformations.translation_matrix
    board = trimesh.creation.box((0.3, 0.3, 0.02), transform=T((0, 0, 0.20)))
    obj = trimesh.creation.box((0.05, 0.05, 0.12), transform=T((0, 0, 0.23)))  # 0.17 .. 0.29
    objs = [ReconstructedObject("object_00", obj)]
    clear_of_environment(objs, [EnvironmentPart("env_00", board, "support")])
    assert len(objs) == 1
    m = objs[0].mesh
    assert m.is_watertight and m.body_count == 1
    np.testing.assert_allclose(m.bounds[:, 2], [0.21, 0.29], atol=1e-6)  # the part above the board


def test_small_pieces_next_to_an_object_join_it_and_isolated_small_objects_stay():
    from real2sim.backends.geometric.config import FragmentConfig
    from real2sim.backends.geometric.fragments import join_fragments
    from real2sim.reconstruction import ReconstructedObject

    def box(extents, centre, name):
        mesh = trimesh.creation.box(
            extents, transform=trimesh.transformations.translation_matrix(centre)
        )
        mask = np.zeros((4, 4), bool)
        mask[int(name[-1]), 0] = True
        return ReconstructedObject(name, mesh, pixel_mask=mask)

    big = box((0.1, 0.1, 0.1), (0, 0, 0.05), "object_0")
    piece = box((0.015, 0.015, 0.015), (0.0625, 0, 0.05), "object_1")  # 5 mm off its face
    alone = box((0.015, 0.015, 0.015), (0.3, 0, 0.0075), "object_2")  # 3.4 cm3, 24 cm away
    bigger_piece = box((0.02, 0.02, 0.02), (-0.065, 0, 0.05), "object_3")  # 8 cm3: an object
    out = join_fragments([big, piece, alone, bigger_piece], FragmentConfig(volume=5e-6, gap=0.01))
    assert [o.name for o in out] == ["object_0", "object_2", "object_3"]
    assert out[0].mesh.is_watertight
    assert out[0].mesh.volume == pytest.approx(0.1**3 + 0.015**3)
    assert out[0].pixel_mask[1, 0] and out[0].pixel_mask[0, 0] and out[0].pixels == 2

    # a rider: 8 cm3 on no support of its own (its base 6 cm above the table), 1.5 cm above
    # the object it was cut from, joins it; the same piece standing on the table stays
    def scene(rider_z=0.125):
        return [
            box((0.1, 0.1, 0.1), (0, 0, 0.05), "object_0"),
            box((0.02, 0.02, 0.02), (0, 0, rider_z), "object_1"),
            box((0.02, 0.02, 0.02), (0.065, 0, 0.01), "object_2"),  # 5 mm off object_0's face
        ]

    support_z = {"object_0": 0.0, "object_1": 0.0, "object_2": 0.0}
    cfg = FragmentConfig(volume=5e-6, gap=0.01, rider_volume=25e-6, rider_gap=0.02)
    out = join_fragments(scene(), cfg, support_z)
    assert [o.name for o in out] == ["object_0", "object_2"]
    assert out[0].mesh.volume == pytest.approx(0.1**3 + 0.02**3)
    assert len(join_fragments(scene(), cfg)) == 3  # no support heights: no riders
    assert len(join_fragments(scene(rider_z=0.135), cfg, support_z)) == 3  # 2.5 cm above it


def _bin_points(rng, lo=(0.0, 0.0), size=(0.3, 0.24), height=0.12, yaw=0.4):
    """Visible points of a bin seen from above: its four walls and its floor (z 0), yawed."""
    pts = []
    w, d = size
    for _ in range(1500):
        u, z = rng.uniform(0, 1), rng.uniform(0, height)
        edge = rng.integers(4)
        p = [(u * w, 0.0), (u * w, d), (0.0, u * d), (w, u * d)][edge]
        pts.append((*p, z))
    for _ in range(500):
        pts.append((rng.uniform(0, w), rng.uniform(0, d), rng.uniform(0, 0.01)))
    p = np.array(pts)
    c, s = np.cos(yaw), np.sin(yaw)
    p[:, :2] = (p[:, :2] - [w / 2, d / 2]) @ np.array([[c, s], [-s, c]]) + lo
    return p


def test_a_bin_segment_is_a_container_and_a_heap_of_objects_is_not():
    from real2sim.backends.geometric.config import GeometricConfig
    from real2sim.backends.geometric.structure import is_container

    cfg = GeometricConfig()
    rng = np.random.default_rng(0)
    assert is_container(_bin_points(rng), 0.0, cfg)
    # a small box (walls 12 cm apart) is too small to be a bin
    assert not is_container(_bin_points(rng, size=(0.12, 0.2)), 0.0, cfg)
    # a heap: the tops and faces of objects spread over a 30 x 24 cm footprint
    heap = np.c_[
        rng.uniform(0, 0.3, 2000), rng.uniform(0, 0.24, 2000), rng.uniform(0.05, 0.15, 2000)
    ]
    assert not is_container(heap, 0.0, cfg)


def _open_bin(size=(0.3, 0.24, 0.12), wall=0.01, floor=0.01):
    """A free bin as one watertight mesh (walls and floor), standing on z = 0."""
    from real2sim.geometry.manifold import from_manifold, to_manifold

    T = trimesh.transformations.translation_matrix
    w, d, h = size
    outer = trimesh.creation.box((w, d, h), transform=T((0, 0, h / 2)))
    inner = trimesh.creation.box(
        (w - 2 * wall, d - 2 * wall, h), transform=T((0, 0, floor + h / 2))
    )
    return from_manifold(to_manifold(outer) - to_manifold(inner))


def test_an_object_inside_a_free_bin_stands_on_its_floor_not_on_its_top():
    """The stacking test looks straight down from the object's base: a box on a bin's floor (1 cm
    up, far below the bin's 12 cm top) stands on the bin; one hovering 4 cm over the floor, or
    standing beside the bin, does not."""
    from real2sim.backends.geometric.config import SupportConfig
    from real2sim.backends.geometric.support import rests_on_other_object
    from real2sim.reconstruction import ReconstructedObject

    cfg = SupportConfig(stack_gap=0.015)

    T = trimesh.transformations.translation_matrix
    bin_ = ReconstructedObject("object_00", _open_bin())

    def box(centre):
        return ReconstructedObject(
            "object_01", trimesh.creation.box((0.06, 0.06, 0.06), transform=T(centre))
        )

    on_floor = box((0.05, 0.02, 0.01 + 0.03))
    hovering = box((0.05, 0.02, 0.05 + 0.03))
    beside = box((0.3, 0.0, 0.03))
    assert rests_on_other_object(on_floor, [bin_, on_floor], cfg)
    assert not rests_on_other_object(hovering, [bin_, hovering], cfg)
    assert not rests_on_other_object(beside, [bin_, beside], cfg)
    # on top of another box: its top is within the gap under the base
    below = ReconstructedObject(
        "object_02", trimesh.creation.box((0.1, 0.1, 0.05), transform=T((0.3, 0, 0.025)))
    )
    above = box((0.3, 0.0, 0.055 + 0.03))
    assert rests_on_other_object(above, [below, above], cfg)


def test_occupied_fraction_measures_the_volume_other_objects_fill():
    from real2sim.backends.geometric.support import occupied_fraction
    from real2sim.reconstruction import ReconstructedObject

    T = trimesh.transformations.translation_matrix
    slab = trimesh.creation.box((0.2, 0.1, 0.02), transform=T((0, 0, -0.01)))
    half = ReconstructedObject(
        "a", trimesh.creation.box((0.1, 0.1, 0.1), transform=T((0.05, 0, 0)))
    )
    far = ReconstructedObject("b", trimesh.creation.box((0.1, 0.1, 0.1), transform=T((1.0, 0, 0))))
    assert occupied_fraction(slab, [far]) == 0.0
    assert occupied_fraction(slab, [half, far]) == pytest.approx(0.5, abs=1e-6)


def test_no_support_is_inferred_inside_other_objects():
    """A floating object whose space below other objects fill (a box leaning on the wall of a bin
    that was segmented as one free object) gets no inferred slab there: a fixed slab inside the
    bin would throw it off the table. One over free space gets its slab."""
    from real2sim.backends.geometric.config import GeometricConfig
    from real2sim.backends.geometric.support import inferred_support
    from real2sim.reconstruction import ReconstructedObject

    T = trimesh.transformations.translation_matrix
    bin_ = [ReconstructedObject("object_00", _open_bin())]  # walls at x = +-0.15 (1 cm)
    leaning = trimesh.creation.box(
        (0.1, 0.06, 0.06), transform=T((-0.15, 0.0, 0.10))
    )  # on the wall
    assert inferred_support(leaning, [], GeometricConfig(), bin_) is None
    alone = inferred_support(leaning, [], GeometricConfig())
    assert alone.mesh.bounds[1, 2] == pytest.approx(0.07)  # top at the object's base
    free = trimesh.creation.box((0.1, 0.06, 0.06), transform=T((0.5, 0.0, 0.10)))
    support = inferred_support(free, [], GeometricConfig(), bin_)
    np.testing.assert_allclose(
        support.mesh.bounds, [[0.44, -0.04, 0.05], [0.56, 0.04, 0.07]], atol=1e-9
    )


def test_the_slab_continues_under_an_object_at_the_workspace_edge():
    """A table slab is clipped to B, except under the objects resting on it: a cup standing
    across B's edge keeps the slab under its footprint (a real capture's cup fell off the cut
    table), and nowhere else does the slab leave B."""
    from real2sim.backends.geometric.config import EnvironmentConfig
    from real2sim.backends.geometric.slabs import grow_under, slab_mesh
    from real2sim.geometry.manifold import from_manifold, to_manifold
    from real2sim.observation import Workspace

    board = _board(half_x=0.5, half_y=0.5)
    B = Workspace(center=np.array([0.0, 0.0, 0.2]), size=np.array([0.6, 0.6, 0.6]))  # x, y in +-0.3
    rng = np.random.default_rng(0)
    cup = np.c_[
        rng.uniform(0.27, 0.35, 200), rng.uniform(-0.04, 0.04, 200), rng.uniform(0, 0.1, 200)
    ]
    cfg = EnvironmentConfig()
    plain = slab_mesh(grow_under(board, cup), B, cfg)
    kept = slab_mesh(grow_under(board, cup), B, cfg, keep=[cup])
    assert plain.bounds[1, 0] == pytest.approx(0.3)
    assert kept.is_watertight and kept.bounds[1, 0] == pytest.approx(cup[:, 0].max() + 0.01)
    past = trimesh.creation.box(
        bounds=[[0.31, -1, -1], [1, 1, 1]]
    )  # past B's edge: the cup's footprint
    beyond = from_manifold(to_manifold(kept) ^ to_manifold(past))
    np.testing.assert_allclose(
        beyond.bounds[:, 1], [cup[:, 1].min() - 0.01, cup[:, 1].max() + 0.01], atol=1e-6
    )
    assert slab_mesh(board, None, cfg).bounds[1, 0] == pytest.approx(0.51)


def test_a_piece_of_a_wall_outside_its_rectangle_is_a_fixed_slab_not_dropped():
    """A side panel's front edge seen between the boards lies on the plane of a wall found
    lower down (a cabinet's front), outside that wall's rectangle. It is not an object (it
    would stand on edge and fall) and not nothing (the planners would reach through it): the
    segment goes to the sheets, and its slab is the wall's thickness behind the 2 cm cells of
    the plane that hold its points."""
    from real2sim.backends.geometric.backend import _visible_segments
    from real2sim.backends.geometric.config import GeometricConfig
    from real2sim.backends.geometric.environment import EnvironmentModel
    from real2sim.backends.geometric.planes import EnvPlane
    from real2sim.backends.geometric.slabs import sheet_slab
    from real2sim.geometry.plane import Plane

    cfg = GeometricConfig()
    front = np.array([[0.3, -0.3, 0.0], [0.3, 0.1, 0.0], [0.3, 0.1, 0.1], [0.3, -0.3, 0.1]])
    wall = EnvPlane(Plane(np.array([-1.0, 0, 0]), -0.3, None), "wall", front, np.zeros(0, int))
    h, w = 40, 20
    v, u = np.meshgrid(np.linspace(0.6, 0.1, h), np.linspace(0.28, 0.3, w), indexing="ij")
    rng = np.random.default_rng(0)
    pw = np.stack([0.3 + rng.normal(0, 0.002, (h, w)), u, v], axis=-1)  # the edge, x = 0.3
    pw[:, :4, 0] += 0.05  # ... and a column of the box beside it, 5 cm in front
    env = EnvironmentModel([wall], [], pw, np.ones((h, w), bool), np.zeros((h, w), bool))
    edge, box = np.zeros((h, w), bool), np.zeros((h, w), bool)
    edge[:, 4:], box[:, :4] = True, True
    segments, sheets = _visible_segments(env, [box, edge], cfg)
    assert [s.mask.sum() for s in segments] == [box.sum()]  # the box is completed
    ((mask, points, plane),) = sheets
    assert plane is wall and (mask == edge).all() and len(points) == edge.sum()
    e = cfg.environment
    slab = sheet_slab(points, wall, None, e)
    lo, hi = points.min(axis=0), points.max(axis=0)
    assert slab.is_watertight
    np.testing.assert_allclose(slab.bounds[:, 0], [0.3, 0.3 + e.wall_thickness], atol=1e-6)
    np.testing.assert_allclose(slab.bounds[0, 1:], lo[1:], atol=1e-6)  # the cells holding them
    top = slab.bounds[1, 1:]
    assert (top >= hi[1:] - 1e-6).all() and (top <= hi[1:] + e.cell + 1e-6).all()
    # the front edges of two side panels and the board between them, seen as one segment (a
    # U): the slab covers the three, not the opening between them
    y, z = np.meshgrid(np.arange(-0.3, 0.3, 0.004), np.arange(0.1, 0.6, 0.004), indexing="ij")
    u = (np.abs(y) > 0.27) | (z < 0.13)
    slab = sheet_slab(np.c_[np.full(u.sum(), 0.3), y[u], z[u]], wall, None, e)
    probe = np.array([[0.31, 0.0, 0.4], [0.31, -0.29, 0.4], [0.31, 0.0, 0.11]])
    assert slab.contains(probe).tolist() == [False, True, True]


def test_classify_segment_applies_the_rules_in_order():
    """Structure first ("wall", even when thinner than min_thickness), then container, then
    size (fixed "mesh" only when not resting on its support like an object, or larger than
    max_free_size), then the thickness test (dropped; flat objects lying down may be
    thinner); anything else is a free object."""
    from real2sim.backends.geometric.config import GeometricConfig
    from real2sim.backends.geometric.structure import classify_segment

    cfg, cam = GeometricConfig(), np.array([-0.9, 0.0])
    T = trimesh.transformations.translation_matrix
    rng = np.random.default_rng(0)

    def box(extents, centre=(0.0, 0.0, 0.0)):
        return trimesh.creation.box(extents, transform=T(centre))

    assert classify_segment(np.zeros((100, 3)), None, None, cam, cfg) is None  # nothing completed
    # a 6 cm cube seen whole: points on all its faces
    cube = box((0.06, 0.06, 0.06), (0, 0, 0.03))
    assert classify_segment(cube.sample(500, seed=1), cube, None, cam, cfg) == "object"
    # a 5 mm lid lying flat, 10 cm across: a thin flat object; a 2 mm film is not
    lid = box((0.1, 0.1, 0.005), (0, 0, 0.0025))
    assert classify_segment(lid.sample(500, seed=2), lid, None, cam, cfg) == "object"
    film = box((0.1, 0.1, 0.002), (0, 0, 0.001))
    assert classify_segment(film.sample(500, seed=2), film, None, cam, cfg) is None
    # a 5 mm sliver standing on edge, 3 cm tall: too low for structure, thinner than 1 cm
    sliver = box((0.005, 0.03, 0.03), (0, 0, 0.015))
    assert classify_segment(sliver.sample(500, seed=3), sliver, None, cam, cfg) is None
    # a long, low sheet (a bin's wall, 25 x 15 cm, 5 mm thick): structure before thickness
    u, v = rng.uniform(size=(2, 600))
    sheet = np.stack([np.zeros(600), -0.1 + 0.25 * u, 0.15 * v], -1)
    wall = box((0.005, 0.25, 0.15), (0, 0.025, 0.075))
    assert classify_segment(sheet, wall, None, cam, cfg) == "wall"
    # a bin seen from above (30 x 24 x 12 cm) is a container, also when completed into a mesh
    # over max_object_size (0.45 m): what it is, not its size
    bin_pts = _bin_points(rng)
    assert classify_segment(bin_pts, _open_bin(), None, cam, cfg) == "container"
    big = box((0.5, 0.3, 0.12), (0, 0, 0.06))
    assert classify_segment(bin_pts, big, None, cam, cfg) == "container"
    # a 50 cm box standing on the board is a free object; with no support seen under it, or
    # reaching past the board's patch, it is fixed structure; 0.9 m is never free
    board = _board(half_x=0.4, half_y=0.4)
    pts = big.sample(800, seed=4)
    assert classify_segment(pts, big, board, cam, cfg) == "object"
    assert classify_segment(pts, big, None, cam, cfg) == "mesh"
    assert (
        classify_segment(
            pts + [0.3, 0, 0], big.copy().apply_translation([0.3, 0, 0]), board, cam, cfg
        )
        == "mesh"
    )
    huge = box((0.9, 0.3, 0.12), (0, 0, 0.06))
    assert classify_segment(huge.sample(800, seed=5), huge, _board(0.6, 0.6), cam, cfg) == "mesh"


def test_geometric_config_rejects_bad_values_and_keeps_replace_working():
    from dataclasses import replace

    from real2sim.backends.geometric.config import (
        EnvironmentConfig,
        FilterConfig,
        GeometricConfig,
        SupportConfig,
    )
    from real2sim.errors import InputError

    with pytest.raises(
        InputError,
        match=r"SupportConfig.max_occupied = 1.5: expected a number "
        r"in \[0, 1\]",
    ):
        GeometricConfig(support=SupportConfig(max_occupied=1.5))
    with pytest.raises(InputError, match=r"EnvironmentConfig.cell = 0: expected a number > 0"):
        EnvironmentConfig(cell=0)
    with pytest.raises(InputError, match=r"FilterConfig.min_pixels = 2.5: expected an integer"):
        FilterConfig(min_pixels=2.5)
    with pytest.raises(InputError, match=r"GeometricConfig.support = None"):
        GeometricConfig(support=None)
    cfg = GeometricConfig()
    assert replace(cfg, environment=replace(cfg.environment, seed=3)).environment.seed == 3
    with pytest.raises(InputError, match="EnvironmentConfig.min_fill"):
        replace(cfg.environment, min_fill=float("nan"))


def test_a_wall_rectangle_ends_where_the_camera_saw_past_it():
    """A wall patch whose rectangle reaches 5 cm into observed free space at its top (a cabinet
    front joined with the side walls' front edges, seen by a low camera) is cut back to the
    free space's start (no 1 cm slab margin beyond it); the sides with no free space stay."""
    import cv2

    from real2sim.backends.geometric.config import EnvironmentConfig
    from real2sim.backends.geometric.planes import _trim_seen_through

    cfg = EnvironmentConfig()
    free_from = 0.20  # in-plane v [m] above which the camera saw past the plane

    def seen_fraction(rect):
        pts = cv2.boxPoints(rect)
        lo, hi = pts[:, 1].min(), pts[:, 1].max()
        return float(np.clip((hi - max(lo, free_from)) / (hi - lo), 0.0, 1.0))

    for angle, size in ((0.0, (0.7, 0.45)), (90.0, (0.45, 0.7))):  # either side along v
        rect = ((0.0, 0.025), size, angle)  # v from -0.2 to 0.25: 5 cm past the free space
        (cx, cy), (w, h), _ = _trim_seen_through(rect, seen_fraction, cfg)
        pts = cv2.boxPoints(((cx, cy), (w, h), angle))
        assert pts[:, 1].max() + cfg.slab_margin == pytest.approx(free_from, abs=cfg.cell / 2)
        assert pts[:, 1].min() == pytest.approx(-0.2, abs=1e-6)
        np.testing.assert_allclose([pts[:, 0].min(), pts[:, 0].max()], [-0.35, 0.35], atol=1e-6)
    assert _trim_seen_through(((0, 0), (0.7, 0.4), 0.0), lambda r: 0.0, cfg) == (
        (0.0, 0.0),
        (0.7, 0.4),
        0.0,
    )
