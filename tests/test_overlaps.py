"""Initial overlaps pushed apart (real2sim.sim.depenetrate) and box collision geometry for fixed
concave parts (real2sim.geometry.boxes)."""

import mujoco
import numpy as np
import trimesh

from real2sim.geometry.boxes import grid_boxes, mesh_boxes
from real2sim.sim.depenetrate import separation


def _model(box_z: float, second: str = "") -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(f"""<mujoco><worldbody>
      <body name="env_00"><geom name="env_00_c00" type="box" size="0.2 0.2 0.02" pos="0 0 -0.02"/></body>
      <body name="object_00" pos="0 0 {box_z}"><freejoint/>
        <geom name="object_00_c00" type="box" size="0.03 0.03 0.03" mass="0.2"/></body>
      {second}
    </worldbody></mujoco>""")


def test_overlaps_with_the_fixed_environment_are_left_to_mujoco():
    assert separation(_model(0.03 - 0.012)) == {}  # 12 mm into the table: not pushed


def test_resting_and_slightly_overlapping_bodies_are_left_alone():
    other = (
        '<body name="object_01" pos="0.059 0 0.03"><freejoint/>'
        '<geom name="object_01_c00" type="box" size="0.03 0.03 0.03" mass="0.2"/></body>'
    )
    assert separation(_model(0.03)) == {}
    assert separation(_model(0.03, other)) == {}  # 1 mm: MuJoCo resolves it gently
    lifted = other.replace('pos="0.059 0 0.03"', 'pos="0.059 0 0.05"')
    assert separation(_model(0.05, lifted)) == {}  # also clear of the table


def test_two_overlapping_free_bodies_share_the_push_by_mass_and_stop_overlapping():
    # 1 cm overlap along x, both 2 cm above the table (on nothing fixed: free to move)
    other = (
        '<body name="object_01" pos="0.05 0 0.05"><freejoint/>'
        '<geom name="object_01_c00" type="box" size="0.03 0.03 0.03" mass="0.6"/></body>'
    )
    m = _model(0.05, other)
    moved = separation(m)
    a, b = moved["object_00"][0], moved["object_01"][0]
    assert a < 0 < b and abs(a) > 2 * abs(b)  # the lighter body moves more
    for n, dx in moved.items():
        j = m.jnt_qposadr[m.body_jntadr[m.body(n).id]]
        m.qpos0[j : j + 3] += dx
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert min((c.dist for c in d.contact[: d.ncon]), default=0.0) > -0.0025


def test_a_push_never_drives_a_body_into_the_environment():
    # a bin's floor (free, heavy) overlaps the top of a small object standing on the table:
    # the small one is pushed neither down into the table (its shortest way out) nor at all;
    # the bin's floor takes the whole push, up
    floor = (
        '<body name="object_01" pos="0 0 0.06"><freejoint/>'
        '<geom name="object_01_c00" type="box" size="0.1 0.1 0.01" mass="2.0"/></body>'
    )
    m = _model(0.0305, floor)  # small box z 0.0005..0.0605, floor z 0.05..0.07
    moved = separation(m)
    assert "object_00" not in moved or moved["object_00"][2] > -1e-6
    assert moved["object_01"][2] > 0.008
    m_free = _model(0.0305 + 0.01, floor)  # 1 cm clear of the table: free to go either way
    assert separation(m_free)  # still resolved


def test_two_bodies_standing_on_the_table_are_left_to_mujoco():
    # the same 1 cm overlap between two boxes standing on the table: pushing them apart slid
    # real scenes' objects centimetres from where the camera saw them
    other = (
        '<body name="object_01" pos="0.05 0 0.03"><freejoint/>'
        '<geom name="object_01_c00" type="box" size="0.03 0.03 0.03" mass="0.6"/></body>'
    )
    assert separation(_model(0.03, other)) == {}


def test_a_body_standing_on_the_table_is_never_lifted_off_it():
    # a tall box standing beside a low one, both on the table, reaches 6 mm over the low one's
    # top with a ledge: the shortest way out lifts the tall box (the low one cannot go down),
    # and it would drop as soon as the scene runs; the overlap is left to MuJoCo instead.
    m = mujoco.MjModel.from_xml_string("""<mujoco><worldbody>
      <body name="env_00"><geom type="box" size="0.2 0.2 0.02" pos="0 0 -0.02"/></body>
      <body name="object_00" pos="0 0 0.03"><freejoint/>
        <geom type="box" size="0.03 0.03 0.03" mass="0.2"/></body>
      <body name="object_01" pos="0.061 0 0.075"><freejoint/>
        <geom type="box" size="0.03 0.03 0.075" mass="0.2"/>
        <geom type="box" size="0.03 0.02 0.006" pos="-0.03 0 -0.015" mass="0.01"/></body>
    </worldbody></mujoco>""")
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert min(c.dist for c in d.contact[: d.ncon]) < -0.005  # the ledge sits in the low box
    moved = separation(m)
    assert all(abs(dx[2]) < 1e-9 for dx in moved.values())  # nobody lifted, nobody pushed down
    assert all(np.linalg.norm(dx) < 1e-3 for dx in moved.values())  # nor slid away sideways


def test_overlaps_deeper_than_max_move_are_not_moved():
    other = (
        '<body name="object_01" pos="0.05 0 0.05"><freejoint/>'
        '<geom name="object_01_c00" type="box" size="0.03 0.03 0.03" mass="0.6"/></body>'
    )
    assert separation(_model(0.05, other))  # clear of the table: pushed apart
    assert separation(_model(0.05, other), max_move=0.002) == {}


def test_grid_boxes_cover_exactly_the_cells():
    rng = np.random.default_rng(0)
    g = rng.uniform(size=(6, 7, 5)) > 0.4
    boxes = grid_boxes(g)
    cover = np.zeros_like(g, int)
    for lo, hi in boxes:
        cover[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] += 1
    np.testing.assert_array_equal(cover, g.astype(int))  # disjoint and complete


def test_mesh_boxes_follow_a_concave_part_without_bulging():
    """A U-shaped bin wall: boxes stay inside the solid (to half a cell) and fill its inside,
    unlike its convex hull, which fills the U."""
    parts = [
        trimesh.creation.box(
            (0.3, 0.02, 0.15), transform=trimesh.transformations.translation_matrix(t)
        )
        for t in ((0, -0.14, 0.075), (0, 0.14, 0.075), (-0.14, 0, 0.075))
    ]
    side = trimesh.creation.box(
        (0.02, 0.3, 0.15), transform=trimesh.transformations.translation_matrix((-0.14, 0, 0.075))
    )
    u = trimesh.boolean.union(parts[:2] + [side], engine="manifold")
    boxes = mesh_boxes(u, pitch=0.005)
    pts = np.concatenate([b.sample(200, seed=1) for b in boxes])
    d = trimesh.proximity.signed_distance(u, pts)  # > 0 inside
    assert d.min() > -0.0026
    vol = sum(b.volume for b in boxes)
    assert 0.6 * u.volume < vol <= u.volume * 1.01
    centre = np.array([[0.0, 0.0, 0.075]])  # inside the U, where the objects stand
    assert u.convex_hull.contains(centre)[0]
    assert not any(b.contains(centre)[0] for b in boxes)
