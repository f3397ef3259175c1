"""Anchors: objects a converted scene cannot keep at rest are held by a weld, and only those."""

import mujoco
import numpy as np
import pytest
import trimesh

from real2sim.backends.registry import register_backend
from real2sim.reconstruction import EnvironmentPart, ReconstructedObject, Reconstruction
from real2sim.sim.anchor import AnchorConfig, lost_objects, next_anchors
from real2sim.sim.convert import SimConfig, build_sim_scene
from real2sim.sim.mjcf import anchor_name


def _box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(
        hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2)
    )


def _scene(overhang: bool) -> Reconstruction:
    """A 40 cm table (top at z = 0, edge at x = 0.2) and two boxes on it: one well inside, one
    that stands 3 cm onto the table and 7 cm past its edge (``overhang``) or 8 cm inside it."""
    table = _box([-0.2, -0.2, -0.04], [0.2, 0.2, 0.0])
    inside = _box([-0.1, -0.05, 0.0], [-0.05, 0.0, 0.06])
    x0 = 0.17 if overhang else 0.02
    edge = _box([x0, 0.05, 0.0], [x0 + 0.10, 0.10, 0.04])
    return Reconstruction(
        [EnvironmentPart("env_00", table, "support")],
        [ReconstructedObject("object_00", inside), ReconstructedObject("object_01", edge)],
        "test",
        0,
    )


def _displacement(model, data, seconds: float) -> dict[str, float]:
    ids = {model.body(n).id: n for n in ("object_00", "object_01")}
    p0 = {b: data.xipos[b].copy() for b in ids}
    for _ in range(int(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
    return {n: float(np.linalg.norm(data.xipos[b] - p0[b])) for b, n in ids.items()}


def test_next_anchors_takes_the_first_lost_then_all_in_the_last_round():
    lost = {"a": (0.2, 3.0), "b": (0.3, 0.1), "c": (1.4, 0.2)}
    assert next_anchors(lost, 0.25, last_round=False) == {"a": 3.0, "b": 0.1}
    assert next_anchors(lost, 0.25, last_round=True) == {"a": 3.0, "b": 0.1, "c": 0.2}
    assert next_anchors({}, 0.25, last_round=True) == {}


def test_an_object_over_the_edge_is_lost_and_one_on_the_table_is_not():
    sim = build_sim_scene(
        _scene(overhang=True), SimConfig(workers=1, anchor=AnchorConfig(enabled=False))
    )
    try:
        lost = lost_objects(sim.model, 1.0, 0.10)
        assert set(lost) == {"object_01"}
        t, moved = lost["object_01"]
        assert 0 < t < 1.0 and moved > 0.10
        assert lost_objects(sim.model, 1.0, 0.10, skip=frozenset({"object_01"})) == {}
        assert sim.anchored == {} and sim.model.neq == 0
    finally:
        sim.cleanup()


def test_the_object_that_falls_is_anchored_and_a_policy_can_release_it():
    sim = build_sim_scene(_scene(overhang=True), SimConfig(workers=1))
    try:
        assert set(sim.anchored) == {"object_01"} and sim.anchored["object_01"] > 0.10
        model = mujoco.MjModel.from_xml_path(str(sim.xml_path))  # the file written, not memory
        assert model.neq == 1 and model.equality(anchor_name("object_01")).id == 0
        assert model.body("object_01").jntnum == 1  # still a free body
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        held = _displacement(model, data, 2.0)
        assert held["object_01"] < 0.005 and held["object_00"] < 0.005
        data.eq_active[model.equality(anchor_name("object_01")).id] = 0
        assert _displacement(model, data, 1.0)["object_01"] > 0.10  # released, it falls
    finally:
        sim.cleanup()


def test_a_stable_scene_gets_no_anchor():
    sim = build_sim_scene(_scene(overhang=False), SimConfig(workers=1))
    try:
        assert sim.anchored == {} and sim.model.neq == 0
        assert "equality" not in sim.xml_path.read_text()
        assert "anchor" in sim.timings
    finally:
        sim.cleanup()


@register_backend("test-overhang")
class _Overhang:
    """The reconstruction of ``_scene``, whatever the capture: for the CLI end to end."""

    name = "test-overhang"

    def reconstruct(self, obs, seed=0, samples=1):
        return [_scene(overhang=True) for _ in range(samples)]


@pytest.mark.parametrize("flag", [[], ["--no-anchor"]])
def test_the_cli_reports_the_anchor_in_scene_json(tmp_path, capsys, flag):
    """``real2sim scene`` end to end: scene.json names the anchor and the stdout says so;
    ``--no-anchor`` writes every object free."""
    import json

    from synthetic_capture import write_capture

    from real2sim.cli import main

    cap = write_capture(tmp_path / "in")
    out = tmp_path / "out" / "scene.xml"
    assert main(["scene", str(cap), "--out", str(out), "--backend", "test-overhang"] + flag) == 0
    m = json.loads(out.with_suffix(".json").read_text())
    by = {o["name"]: o["anchored"] for o in m["objects"]}
    model = mujoco.MjModel.from_xml_path(str(out))
    if flag:
        assert by == {"object_00": None, "object_01": None} and model.neq == 0
        assert "held in place" not in capsys.readouterr().out
    else:
        assert by["object_00"] is None and by["object_01"]["weld"] == anchor_name("object_01")
        assert by["object_01"]["moved_unanchored_m"] > 0.10 and model.neq == 1
        assert "held in place by a weld" in capsys.readouterr().out


def test_an_object_dropping_onto_its_support_is_not_anchored():
    """A completed object left 5 cm above its table (a gap of the reconstruction) drops onto it
    and rests: it is not held in mid-air."""
    rec = _scene(overhang=False)
    rec.objects[0].mesh.apply_translation([0, 0, 0.05])
    sim = build_sim_scene(rec, SimConfig(workers=1))
    try:
        assert sim.anchored == {}
    finally:
        sim.cleanup()


def test_settle_counts_an_anchored_object_as_not_retained():
    from real2sim.sim.settle import settle

    sim = build_sim_scene(_scene(overhang=True), SimConfig(workers=1))
    try:
        res = {o.name: o for o in settle(sim.xml_path, 1.0).objects}
        assert res["object_01"].anchored and not res["object_01"].retained
        assert res["object_01"].translation < 0.005  # held
        assert res["object_00"].retained and not res["object_00"].anchored
    finally:
        sim.cleanup()


@pytest.mark.parametrize(
    "mass, inertia", [(1.0, "1e-2 1e-2 1e-2"), (0.004, "1.7e-5 1.7e-5 6.4e-8")]
)
def test_an_anchor_holds_a_light_body_far_from_the_origin(mass, inertia):
    """A 4 g visible-surface shell 0.65 m from the world origin, no contact: the weld holds it
    within 2 mm for 2 s (with the world as body2 it swung 0.3 m away on that lever)."""
    import xml.etree.ElementTree as ET

    from real2sim.sim.mjcf import add_anchor

    root = ET.fromstring(
        f'<mujoco><option timestep="0.002" integrator="implicitfast" cone="elliptic" '
        f'impratio="10"/><worldbody><body name="object_00" pos="0.1 0.2 0.6"><freejoint/>'
        f'<inertial pos="0 0 0" mass="{mass}" diaginertia="{inertia}"/><geom type="box" '
        f'size=".01 .01 .1" contype="0" conaffinity="0"/></body></worldbody></mujoco>'
    )
    add_anchor(root, "object_00")
    model = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    p0, worst = data.xipos[1].copy(), 0.0
    for _ in range(1000):
        mujoco.mj_step(model, data)
        worst = max(worst, float(np.linalg.norm(data.xipos[1] - p0)))
    assert worst < 0.002
