"""A foot part under bodies whose convex parts do not carry their centre of mass
(real2sim.geometry.stability, SimConfig.base_feet)."""

import mujoco
import numpy as np
import trimesh

from real2sim.geometry.stability import foot_part, parts_supported, section_points
from real2sim.reconstruction import EnvironmentPart, ReconstructedObject, Reconstruction
from real2sim.sim.anchor import AnchorConfig
from real2sim.sim.convert import SimConfig, build_sim_scene
from real2sim.sim.settle import settle


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(
        extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2)
    )


def _tipped_base() -> trimesh.Trimesh:
    """A 4 x 4 x 18 cm block whose bottom tapers in 2 cm to one corner (0, 0, 0): it meets a
    flat support at a point 2.8 cm from under its centre of mass (like a completion whose front
    was carved away)."""
    block = _box([0, 0, 0.02], [0.04, 0.04, 0.2])
    return trimesh.Trimesh(np.vstack([block.vertices, [[0.0, 0.0, 0.0]]])).convex_hull


def _rotation_after_drop(parts: list[trimesh.Trimesh], seconds: float = 1.0) -> float:
    """Angle [deg] a body of these convex parts turns in ``seconds`` on a floor at its base."""
    z0 = min(p.bounds[0, 2] for p in parts)
    assets, geoms = [], []
    for i, p in enumerate(parts):
        verts = " ".join(f"{x:.6f}" for x in (p.vertices - [0, 0, z0]).ravel())
        assets.append(f'<mesh name="m{i}" vertex="{verts}"/>')
        geoms.append(f'<geom type="mesh" mesh="m{i}" density="500"/>')
    m = mujoco.MjModel.from_xml_string(f"""<mujoco><asset>{"".join(assets)}</asset>
      <worldbody><geom type="plane" size="1 1 0.1"/>
      <body><freejoint/>{"".join(geoms)}</body></worldbody></mujoco>""")
    d = mujoco.MjData(m)
    q0 = d.qpos[3:7].copy()
    for _ in range(int(seconds / m.opt.timestep)):
        mujoco.mj_step(m, d)
    return float(np.degrees(2 * np.arccos(min(1.0, abs(float(q0 @ d.qpos[3:7]))))))


def test_a_body_on_a_flat_base_needs_no_foot():
    box = _box([0, 0, 0], [0.05, 0.08, 0.2])
    assert parts_supported([box], box.center_mass)
    _foot, h = foot_part(box, box.center_mass)
    assert h == 0.0  # its own base carries it


def test_a_base_away_from_the_centre_of_mass_gets_a_foot_and_then_stands():
    tipped = _tipped_base()
    com = tipped.center_mass
    assert not parts_supported([tipped], com)
    assert _rotation_after_drop([tipped]) > 10.0  # it tips over as it is
    foot, h = foot_part(tipped, com)
    assert 0 < h <= 0.015  # the section at 1.2 cm is the first to carry it with 4 mm to spare
    assert parts_supported([tipped, foot], com)
    np.testing.assert_allclose(foot.bounds[0, 2], 0.0, atol=1e-9)  # from the lowest point
    assert foot.bounds[1, 2] <= h + 1e-9 and foot.volume <= 0.04 * 0.04 * h + 1e-9
    assert _rotation_after_drop([tipped, foot]) < 2.0


def test_slivers_of_a_decomposition_get_the_mesh_base_back():
    # the mesh stands on its 8 x 4 cm base; of its two convex parts only a 5 mm slice along
    # the front reaches the floor (the other ends 3 mm above it), 1.5 cm off the centre of mass
    box = _box([0, 0, 0], [0.08, 0.04, 0.1])
    slices = [_box([0, 0, 0], [0.08, 0.005, 0.1]), _box([0, 0.005, 0.003], [0.08, 0.04, 0.1])]
    com = box.center_mass
    assert not parts_supported(slices, com)
    foot, h = foot_part(box, com)
    assert h == 0.0 and parts_supported([*slices, foot], com)
    assert np.isclose(foot.bounds[1, 2], 0.005)  # a 5 mm slab over the mesh's base


def test_no_foot_can_carry_a_centre_of_mass_beyond_the_footprint():
    # an L: a 3 cm foot carrying a 25 cm long overhanging arm
    foot = _box([0, 0, 0], [0.03, 0.03, 0.1])
    arm = _box([0.0, 0.0, 0.1], [0.25, 0.03, 0.13])
    ell = trimesh.boolean.union([foot, arm], engine="manifold")
    assert foot_part(ell, ell.center_mass) is None


def test_section_points_lie_on_the_cut():
    box = _box([0, 0, 0], [0.1, 0.2, 0.3])
    xy = section_points(box, 0.15)
    assert len(xy) >= 4
    assert xy[:, 0].min() >= -1e-9 and xy[:, 0].max() <= 0.1 + 1e-9
    assert section_points(box, 0.5).shape == (0, 2)


def test_conversion_gives_a_tipping_object_a_foot_and_it_stays_put():
    table = _box([-0.3, -0.3, -0.04], [0.3, 0.3, 0.0])
    rec = Reconstruction(
        [EnvironmentPart("env_00", table, "support")],
        [ReconstructedObject("object_00", _tipped_base())],
        "test",
        0,
    )
    for feet, stays in ((True, True), (False, False)):
        sim = build_sim_scene(
            rec, SimConfig(workers=1, base_feet=feet, anchor=AnchorConfig(enabled=False))
        )
        try:
            res = settle(sim.model, 1.0)
            assert res.retention == (1.0 if stays else 0.0), feet
        finally:
            sim.cleanup()


def test_a_foot_that_would_reach_into_a_neighbour_is_refused():
    from real2sim.sim.convert import clear_of

    foot = _box([0, 0, 0], [0.04, 0.04, 0.01])
    table = _box([-0.3, -0.3, -0.04], [0.3, 0.3, 0.0005])  # the support it rests 0.5 mm into
    beside = _box([0.04, 0.0, 0.0], [0.08, 0.04, 0.05])  # a neighbour touching its side
    inside = _box([0.03, 0.0, 0.0], [0.07, 0.04, 0.05])  # a neighbour 1 cm into it
    assert clear_of(foot, [table, beside])
    assert not clear_of(foot, [table, inside])
    # against free neighbours (pushed apart later) only a foot mostly inside one is refused
    assert clear_of(foot, [inside], fraction=0.5)
    mostly = _box([0.01, 0.0, 0.0], [0.07, 0.04, 0.05])  # 3 of its 4 cm
    assert not clear_of(foot, [mostly], fraction=0.5)
