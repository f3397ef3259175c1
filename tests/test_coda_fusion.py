"""The observed surface fused into a sampled field (coda_model/fusion.py), on a plane seen from
above: its zero crossing lands at the measured depth, seen free space is carved, hidden cells
keep the sample's value."""

from types import SimpleNamespace

import numpy as np

from coda_model.configs import get_config
from coda_model.fusion import fuse_observation
from coda_model.representation import projective_tsdf_evidence
from real2sim.camera import intrinsics_matrix, invert_rigid
from real2sim.observation import Workspace


def _looking_down(height: float, depth_m: float, size=(64, 64)):
    """A camera ``height`` m above the origin looking straight down (-z), seeing a flat surface
    ``depth_m`` m away everywhere."""
    w, h = size
    K = intrinsics_matrix(40.0, 40.0, w / 2, h / 2)
    T_wc = np.eye(4)
    T_wc[:3, :3] = np.diag([1.0, -1.0, -1.0])  # camera z = world -z
    T_wc[:3, 3] = [0.0, 0.0, height]
    depth = np.full((h, w), depth_m, np.float32)
    return K, T_wc, depth


def test_projective_tsdf_is_the_distance_to_the_measured_surface_along_the_ray():
    K, T_wc, depth = _looking_down(1.0, 0.8)  # surface at world z = 0.2
    pts = np.array([[0.0, 0.0, 0.23], [0.0, 0.0, 0.2], [0.0, 0.0, 0.17], [0.0, 0.0, -0.5]])
    sdf, valid = projective_tsdf_evidence(pts, depth, K, invert_rigid(T_wc), 0.01, 3.0)
    np.testing.assert_allclose(sdf, [1.0, 0.0, -1.0, -1.0], atol=1e-5)
    assert valid.all()
    depth[:] = 0.0
    sdf, valid = projective_tsdf_evidence(pts, depth, K, invert_rigid(T_wc), 0.01, 3.0)
    assert not valid.any()


def test_fusion_puts_the_seen_surface_at_the_measured_depth_and_keeps_hidden_cells():
    cfg = get_config("tiny")
    g = cfg.grid
    ws = Workspace(center=[0.0, 0.0, 0.0], size=[0.64, 0.64, 0.64])
    K, T_wc, depth = _looking_down(1.0, 1.0, size=(128, 128))  # surface at world z = 0
    obs = SimpleNamespace(depth=depth, K=K, T_wc=T_wc, workspace=ws)
    # the whole column of coarse cells under the image centre is active; the sample says
    # "inside" everywhere (a wrong blob filling seen free space) except one hidden cell
    c = g.coarse // 2
    coords = np.array([[c, c, k] for k in range(g.coarse)])
    field = np.full((g.fine,) * 3, -1.0, np.float32)
    fused = fuse_observation(field, coords, obs, cfg)
    assert np.array_equal(field, np.full_like(field, -1.0))  # input untouched
    voxel = 0.64 / g.fine
    i = c * g.block  # a fine column in the active coarse column
    zs = (np.arange(g.fine) + 0.5) / g.fine * 0.64 - 0.32  # fine cell centres along z [m]
    col = fused[i, i]
    above = zs > 0.5 * voxel  # seen free space between the camera and the surface
    assert (col[above] > 0).all()
    band = (zs < -0.5 * voxel) & (zs > -g.truncation * voxel + 1e-6)
    assert (col[band] < 0).all()
    hidden = zs < -(g.truncation + 1) * voxel
    np.testing.assert_array_equal(col[hidden], -1.0)
    # the zero crossing lies within one fine voxel of the measured surface (z = 0)
    k = int(np.argmax(col > 0))
    assert abs((zs[k - 1] + zs[k]) / 2) <= voxel
    # cells outside the active coarse cells are never touched
    assert (fused[0, 0] == -1.0).all()


def test_a_model_that_misses_the_object_still_gets_the_seen_surface():
    cfg = get_config("tiny")
    g = cfg.grid
    ws = Workspace(center=[0.0, 0.0, 0.0], size=[0.64, 0.64, 0.64])
    K, T_wc, depth = _looking_down(1.0, 1.0, size=(128, 128))
    obs = SimpleNamespace(depth=depth, K=K, T_wc=T_wc, workspace=ws)
    c = g.coarse // 2
    coords = np.array([[c, c, k] for k in range(g.coarse)])
    field = np.ones((g.fine,) * 3, np.float32)  # the sample saw nothing
    col = fuse_observation(field, coords, obs, cfg)[c * g.block, c * g.block]
    assert (col < 0).any() and (col > 0).any()  # a surface where the camera measured one


def test_lifted_identity_separates_touching_objects_by_their_pixels():
    """Two boxes touching side by side at the same depth, one solid in the field: the pixel
    labels of the image split it at the seam; the environment label stays 0."""
    from coda_model.fusion import lifted_identity
    from real2sim.observation import Observation

    r = 64
    ws = Workspace(center=[0.0, 0.0, 0.0], size=[0.64, 0.64, 0.64])
    K, T_wc, depth = _looking_down(1.0, 1.0, size=(128, 128))  # the top surface at z = 0
    obs = Observation(np.zeros((128, 128, 3), np.uint8), depth, K, T_wc, "given", ws)
    labels = np.zeros((128, 128), np.int32)  # the table around them is environment
    labels[40:88, 24:64] = 1  # left box
    labels[40:88, 64:104] = 2  # right box, touching at the image centre column
    field = np.ones((r, r, r), np.float32)
    x = (np.arange(r) + 0.5) / r * 0.64 - 0.32  # fine cell centres [m]
    xs, ys, zs = np.meshgrid(x, x, x, indexing="ij")
    box = (np.abs(xs) < 0.12) & (np.abs(ys) < 0.07) & (zs < 0) & (zs > -0.1)
    field[box] = -1.0
    out = lifted_identity(field, obs, labels, min_cells=10)
    assert set(np.unique(out[box])) == {1, 2}
    assert (out[~box] == -1).all()
    # the camera's x runs along world +x: the left half is 1, the right half 2
    left = box & (xs < -0.02)
    right = box & (xs > 0.02)
    assert (out[left] == 1).all() and (out[right] == 2).all()


def _box_seen_on_top(r: int = 64):
    """A 24 x 14 x 10 cm solid under z = 0 in an (r, r, r) field over a 0.64 m workspace, seen
    from above only on its top, its pixels labelled 1 on the left and 2 on the right. Returns
    (workspace, observation, labels, field, (xs, ys, zs) cell centres [m], box mask)."""
    from real2sim.observation import Observation

    ws = Workspace(center=[0.0, 0.0, 0.0], size=[0.64, 0.64, 0.64])
    K, T_wc, depth = _looking_down(1.0, 1.0, size=(128, 128))
    obs = Observation(np.zeros((128, 128, 3), np.uint8), depth, K, T_wc, "given", ws)
    labels = np.zeros((128, 128), np.int32)
    labels[40:88, 24:64] = 1
    labels[40:88, 64:104] = 2
    field = np.ones((r, r, r), np.float32)
    x = (np.arange(r) + 0.5) / r * 0.64 - 0.32
    xs, ys, zs = np.meshgrid(x, x, x, indexing="ij")
    box = (np.abs(xs) < 0.12) & (np.abs(ys) < 0.07) & (zs < 0) & (zs > -0.1)
    field[box] = -1.0
    return ws, obs, labels, field, (xs, ys, zs), box


def test_hidden_cells_go_to_the_instance_whose_completion_holds_them():
    """A solid seen only on its top, labelled 1 on the left and 2 on the right: the hidden cells
    below follow the nearest seen label without a prior, and the owner grid of two completions
    (a box under the right label reaching under the left one) where it claims them."""
    import trimesh

    from coda_model.fusion import lifted_identity, owner_grid

    r = 64
    ws, obs, labels, field, (xs, _, zs), box = _box_seen_on_top(r)
    deep_left = box & (xs < -0.05) & (zs < -0.06)  # hidden, under the left label
    near = lifted_identity(field, obs, labels, min_cells=10)
    assert (near[deep_left] == 1).all()
    # instance 2's completion reaches under the left half below z = -0.05
    meshes = [None, trimesh.creation.box(bounds=[[-0.12, -0.07, -0.1], [0.12, 0.07, -0.05]])]
    owners = owner_grid(meshes, ws, r)
    assert (owners[deep_left] == 2).all() and (owners[zs > -0.04] == 0).all()
    out = lifted_identity(field, obs, labels, min_cells=10, owners=owners)
    assert (out[deep_left] == 2).all()
    top_left = box & (xs < -0.05) & (zs > -0.01)  # unclaimed: the nearest seen label
    assert (out[top_left] == 1).all()


def test_completions_bound_the_objects_in_hidden_space():
    """A solid seen on its top (labels 1 | 2) reaching 10 cm down, and completions that claim
    only its upper 4 cm: with ``reach`` the hidden cells below no completion go to no object
    (outside), the claimed ones keep their instance; ``reach`` None keeps the old rule (every
    hidden cell to the nearest seen instance), and a larger reach keeps the cells within it."""
    import trimesh

    from coda_model.fusion import lifted_identity, owner_grid

    r = 64
    ws, obs, labels, field, (xs, _, zs), box = _box_seen_on_top(r)
    meshes = [
        trimesh.creation.box(bounds=[[-0.12, -0.07, -0.04], [0.0, 0.07, 0.0]]),
        trimesh.creation.box(bounds=[[0.0, -0.07, -0.04], [0.12, 0.07, 0.0]]),
    ]
    owners = owner_grid(meshes, ws, r)
    claimed = box & (zs > -0.035)
    deep = box & (zs < -0.06)  # 2+ cm below every completion
    old = lifted_identity(field, obs, labels, min_cells=10, owners=owners)
    assert (old[deep] > 0).all()  # unbounded: the nearest seen instance
    out = lifted_identity(field, obs, labels, min_cells=10, owners=owners, reach=0.0)
    assert (out[deep] == -1).all()
    assert (out[claimed & (xs < -0.02)] == 1).all() and (out[claimed & (xs > 0.02)] == 2).all()
    assert (out[~box] == -1).all()
    # 3 cm of reach keeps the cells within 3 cm of the completions, not those beyond
    wide = lifted_identity(field, obs, labels, min_cells=10, owners=owners, reach=0.03)
    assert (wide[box & (zs > -0.06) & (zs < -0.045)] > 0).all()
    assert (wide[box & (zs < -0.085)] == -1).all()


def test_reach_zero_skips_the_distance_transform_and_gives_its_cells():
    """``reach`` 0 bounds the objects by the anchor cells themselves (no distance transform):
    the same labels as a reach just above 0, which goes through the transform."""
    import trimesh

    from coda_model.fusion import lifted_identity, owner_grid

    r = 64
    ws, obs, labels, field, _, _ = _box_seen_on_top(r)
    meshes = [
        trimesh.creation.box(bounds=[[-0.12, -0.07, -0.04], [0.0, 0.07, 0.0]]),
        trimesh.creation.box(bounds=[[0.03, -0.07, -0.02], [0.12, 0.07, 0.0]]),
    ]
    owners = owner_grid(meshes, ws, r)
    zero = lifted_identity(field, obs, labels, min_cells=10, owners=owners, reach=0.0)
    tiny = lifted_identity(field, obs, labels, min_cells=10, owners=owners, reach=1e-9)
    assert (zero == -1).any() and (zero > 0).any()
    np.testing.assert_array_equal(zero, tiny)


def _reference_split(field, labels, ws, min_cells):
    """The split over the whole grid, as decode.py computed it before it worked on each
    object's box: drop_small_pieces, then per code and piece the mesh of the modified field."""
    from scipy import ndimage

    from coda_model.decode import extract_mesh

    st = np.ones((3, 3, 3))
    lab = labels.copy()
    for j in np.unique(lab[lab > 0]):
        pieces, _ = ndimage.label(lab == j, structure=st)
        sizes = np.bincount(pieces.ravel())
        lab[np.isin(pieces, np.flatnonzero(sizes[1:] < min_cells) + 1)] = 0

    def solid(mine):
        others = (lab >= 0) & ~mine
        f = field.copy()
        f[others] = 1.0
        border = mine & ndimage.binary_dilation(others, structure=st)
        f[border] = np.maximum(f[border], -0.5)
        f[~mine & ~others] = np.maximum(f[~mine & ~others], 1e-3)
        f[mine] = np.minimum(f[mine], -1e-3)
        return extract_mesh(f, ws)

    meshes = [solid(lab == 0)]
    for j in np.unique(lab[lab > 0]):
        pieces, n = ndimage.label(lab == j, structure=st)
        meshes += [solid(pieces == k) for k in range(1, n + 1)]
    return lab, meshes


def test_the_split_over_each_objects_box_is_the_split_over_the_whole_grid():
    """drop_small_pieces and split_solids, which label and mesh each code over its bounding
    box, give the labels and the meshes (same vertices, same faces, same order) of the same
    steps over the whole grid, with objects at the grid's faces and corners too."""
    from scipy import ndimage

    from coda_model.decode import drop_small_pieces, split_solids

    ws = Workspace(np.zeros(3), np.ones(3))
    rng = np.random.default_rng(0)
    r = 24
    for trial in range(6):
        blobs = ndimage.gaussian_filter(rng.normal(size=(r, r, r)), 1.5)
        field = (0.02 - blobs).astype(np.float32)  # < 0 inside, irregular solids
        labels = np.where(field < 0, rng.integers(0, 4, size=(r, r, r)), -1).astype(np.int16)
        labels = ndimage.median_filter(labels, size=3)  # pieces of a few codes
        labels[field >= 0] = -1
        ref_lab, ref = _reference_split(field, labels, ws, min_cells=8)
        lab = drop_small_pieces(labels.copy(), 8)
        np.testing.assert_array_equal(lab, ref_lab, err_msg=str(trial))
        split = split_solids(field, lab, ws)
        got = split.environment + split.objects
        assert len(got) == len([m for m in ref if len(m.faces)]) and len(split.objects) >= 2
        for a, b in zip(got, [m for m in ref if len(m.faces)]):
            np.testing.assert_array_equal(a.vertices, b.vertices)
            np.testing.assert_array_equal(a.faces, b.faces)


def test_nearest_labels_over_the_box_are_those_of_the_whole_grid():
    """fusion._nearest_labels (the transform over the box of the known and used cells) gives
    every used cell the label the transform of the whole grid gives, ties included (sparse
    known cells on a grid tie often)."""
    from scipy import ndimage

    from coda_model.fusion import _nearest_labels

    rng = np.random.default_rng(1)
    r = 40
    for trial in range(10):
        grid = np.full((r, r, r), -1, np.int16)
        lo = rng.integers(0, 20, 3)
        hi = lo + rng.integers(4, 20, 3)
        pts = rng.integers(lo, hi, size=(30, 3))
        grid[pts[:, 0], pts[:, 1], pts[:, 2]] = rng.integers(0, 5, 30)
        known = grid >= 0
        used = np.zeros_like(known)
        a = rng.integers(0, 30, 3)
        used[a[0] : a[0] + 10, a[1] : a[1] + 10, a[2] : a[2] + 10] = True
        idx = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
        ref = grid[idx[0], idx[1], idx[2]]
        got = _nearest_labels(grid, known, used)
        np.testing.assert_array_equal(got[used], ref[used], err_msg=str(trial))
