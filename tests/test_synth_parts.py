"""Unit tests of the generator's pieces: families, splits, mesh folders, sensor, sharding, CLI."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import functools
import operator

import numpy as np
import pytest
import trimesh

from real2sim.camera import intrinsics_matrix
from real2sim.errors import InputError
from real2sim.synth import cli
from real2sim.synth.config import SensorConfig, SynthConfig
from real2sim.synth.dataset import parse_shard, shard_indices
from real2sim.synth.families import FAMILIES, make_object
from real2sim.synth.layouts import LAYOUTS, PANDA_BASE_POSE, make_environment
from real2sim.synth.mesh_library import MeshLibrary
from real2sim.synth.objects import sample_objects
from real2sim.synth.sensor import apply_sensor_model
from real2sim.synth.splits import Split


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_family_is_watertight_household_sized_and_covered_by_its_parts(family):
    rng = np.random.default_rng(1)
    for _ in range(4):
        mesh, parts = make_object(family, rng.random(4), rng)
        assert mesh.is_watertight and mesh.volume > 0
        assert 0.02 < mesh.extents.max() < 0.32
        np.testing.assert_allclose(mesh.center_mass, 0, atol=1e-6)
        hulls = [trimesh.convex.convex_hull(p) for p in parts]
        pts, _ = trimesh.sample.sample_surface(mesh, 300, seed=0)
        inside = np.zeros(len(pts), bool)
        for h in hulls:
            inside |= h.nearest.signed_distance(pts) > -1e-5
        assert inside.all()  # the collision parts contain the mesh


def test_families_are_deterministic_and_varied():
    a = make_object("bottle", np.full(4, 0.3), np.random.default_rng(0))[0]
    b = make_object("bottle", np.full(4, 0.3), np.random.default_rng(0))[0]
    c = make_object("bottle", np.full(4, 0.9), np.random.default_rng(0))[0]
    np.testing.assert_array_equal(a.vertices, b.vertices)
    assert abs(a.volume - c.volume) > 1e-6
    with pytest.raises(InputError, match="Available"):
        make_object("teapot", np.zeros(4), np.random.default_rng(0))


def test_held_out_split_keeps_families_and_parameter_band_out_of_training():
    train, test = Split("train"), Split("test")
    rng = np.random.default_rng(0)
    objs = sample_objects(60, tuple(FAMILIES), train, rng)
    assert not {o.family for o in objs} & set(train.holdout_families)
    assert all(o.params[0] < train.holdout_u0 for o in objs)
    tobjs = sample_objects(60, tuple(FAMILIES), test, rng)
    for o in tobjs:
        assert o.family in test.holdout_families or o.params[0] >= test.holdout_u0
    with pytest.raises(InputError, match="holdout"):
        Split("train", holdout_families=("unicorn",))
    with pytest.raises(InputError, match="split"):
        Split("validation")


def test_layouts_put_content_in_panda_reach():
    base = PANDA_BASE_POSE[:3, 3]
    np.testing.assert_allclose(base, [-0.55, 0, 0])
    shoulder = base + [0, 0, 0.333]
    for layout in LAYOUTS:
        for s in range(20):
            env = make_environment(layout, np.random.default_rng(s))
            for r in env.regions:
                corners = np.array(
                    [[x, y, r.z] for x in (r.lo[0], r.hi[0]) for y in (r.lo[1], r.hi[1])]
                )
                d = np.linalg.norm(corners - shoulder, axis=1)
                assert d.max() < 0.9, (layout, d)  # arm reach 0.855 m + part of the hand
                dx = corners[:, 0] - base[0]
                assert dx.min() > 0.2 and dx.max() < 0.8, (layout, dx)
            assert all(m.is_watertight for m in (p.mesh() for p in env.parts))
            if layout == "table":
                assert 0.0 <= env.info["top_z"] <= 0.25


def _write_meshes(folder):
    folder.mkdir()
    trimesh.creation.box(extents=[2.0, 1.0, 0.5]).export(folder / "brick.stl")
    open_cyl = trimesh.creation.cylinder(radius=0.5, height=2.0)
    open_cyl.update_faces(open_cyl.face_normals[:, 2] < 0.5)  # remove the top cap: not watertight
    open_cyl.remove_unreferenced_vertices()
    open_cyl.export(folder / "cup.obj")
    (folder / "broken.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\ngarbage")
    trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [[0, 1, 2], [1, 3, 2]]).export(
        folder / "flat.stl"
    )
    (folder / "notes.txt").write_text("not a mesh")


def test_mesh_folder_repairs_scales_and_skips_bad_files(tmp_path):
    _write_meshes(tmp_path / "m")
    lib = MeshLibrary.from_folder(tmp_path / "m")
    assert set(lib.meshes) == {"mesh:brick.stl", "mesh:cup.obj"}
    assert [s[0] for s in lib.skipped] == ["broken.ply", "flat.stl"]
    assert all(m.is_watertight for m in lib.meshes.values())
    objs = sample_objects(10, ("box",), Split(), np.random.default_rng(0), lib, mesh_fraction=1.0)
    for o in objs:
        assert o.family.startswith("mesh:")
        assert 0.06 - 1e-9 <= o.mesh.extents.max() <= 0.22 + 1e-9
        assert o.mesh.is_watertight


def test_mesh_folder_errors_are_clear(tmp_path):
    with pytest.raises(InputError, match="not a folder"):
        MeshLibrary.from_folder(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no mesh files"):
        MeshLibrary.from_folder(tmp_path / "empty")


def test_sensor_noise_grows_with_depth_and_drops_pixels():
    h, w = 120, 160
    K = intrinsics_matrix(150, 150, 79.5, 59.5)
    rgb = np.full((h, w, 3), 180, np.uint8)
    cfg = SensorConfig(hole_blobs=0)
    errs = []
    for z in (0.5, 1.5):
        depth = np.full((h, w), z, np.float32)
        noisy = apply_sensor_model(depth, rgb, K, cfg, np.random.default_rng(0))
        ok = noisy > 0
        assert ok.mean() > 0.95
        errs.append(np.std(noisy[ok] - z))
    assert errs[1] > 3 * errs[0]
    # dark surfaces and depth edges lose pixels
    depth = np.full((h, w), 1.0, np.float32)
    depth[:, w // 2 :] = 1.5
    dark = rgb.copy()
    dark[: h // 2] = 5
    noisy = apply_sensor_model(depth, dark, K, cfg, np.random.default_rng(0))
    assert (noisy[: h // 2] == 0).mean() > 0.2 > (noisy[h // 2 :, : w // 3] == 0).mean()
    assert (noisy[h // 2 :, w // 2 - 1 : w // 2 + 1] == 0).mean() > 0.3
    again = apply_sensor_model(depth, dark, K, cfg, np.random.default_rng(0))
    np.testing.assert_array_equal(noisy, again)


def test_incidence_of_a_tilted_plane_is_analytic():
    from real2sim.synth.sensor import normals_incidence

    K = intrinsics_matrix(300, 310, 80.2, 60.7)
    v, u = np.mgrid[0:120, 0:160].astype(np.float64)
    r = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    n = np.array([0.3, -0.5, 1.0])
    z = 1.0 / (r @ n)  # plane n . P = 1
    expect = np.abs(r @ n) / np.linalg.norm(n) / np.linalg.norm(r, axis=-1)
    got = normals_incidence(z.astype(np.float32), K)
    np.testing.assert_allclose(got[2:-2, 2:-2], expect[2:-2, 2:-2], atol=1e-3)


def test_shards_partition_the_indices():
    parts = [shard_indices(10, (i, 3)) for i in range(3)]
    assert sorted(functools.reduce(operator.iadd, parts, [])) == list(range(10))
    assert parse_shard("2/4") == (2, 4) and parse_shard(None) == (0, 1)
    for bad in ("4/4", "a/b", "1", "-1/2"):
        with pytest.raises(InputError, match="--shard"):
            parse_shard(bad)


def test_config_rejects_bad_values_with_the_flag_name():
    with pytest.raises(InputError, match="--layout"):
        SynthConfig(layout="kitchen")
    with pytest.raises(InputError, match="--views"):
        SynthConfig(views=0)
    with pytest.raises(InputError, match="objects per scene"):
        SynthConfig(min_objects=8, max_objects=5)
    with pytest.raises(InputError, match="held out"):
        SynthConfig(families=("torus",), split=Split("train"))


def _args(*argv):
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    return p.parse_args(list(argv))


def test_cli_returns_nonzero_on_bad_arguments(tmp_path, capsys):
    from real2sim.cli import main

    def synth(*argv):  # `real2sim synth --n 1 --out DIR ARGV`
        return main(["synth", "--n", "1", "--out", str(tmp_path / "o"), *argv])

    assert synth("--layout", "kitchen") == 2
    assert "--layout" in capsys.readouterr().err
    assert synth("--shard", "3/2") == 2
    assert synth("--objects", str(tmp_path / "nothing")) == 2
    assert "--objects" in capsys.readouterr().err


def test_cli_runs_end_to_end_and_resumes(tmp_path):
    out = tmp_path / "o"
    _write_meshes(tmp_path / "meshes")
    argv = [
        "--layout",
        "container",
        "--n",
        "2",
        "--seed",
        "5",
        "--out",
        str(out),
        "--views",
        "1",
        "--resolution",
        "96x72",
        "--occupancy-resolution",
        "16",
        "--workers",
        "1",
        "--no-progress",
        "--max-objects",
        "6",
        "--objects",
        str(tmp_path / "meshes"),
    ]
    assert cli.run(_args(*argv)) == 0
    scenes = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert scenes == ["scene_000000", "scene_000001"]
    stamp = (out / "scene_000001" / "gt" / "scene.json").stat().st_mtime_ns
    assert cli.run(_args(*argv)) == 0
    assert (out / "scene_000001" / "gt" / "scene.json").stat().st_mtime_ns == stamp
    import json

    manifest = json.loads((out / "synth_shard_0of1.json").read_text())
    assert manifest["counts"]["skipped"] == 2
    assert [s[0] for s in manifest["skipped_meshes"]] == ["broken.ply", "flat.stl"]
    fams = [
        o["family"]
        for d in ("scene_000000", "scene_000001")
        for o in json.loads((out / d / "gt" / "scene.json").read_text())["objects"]
    ]
    assert any(f.startswith("mesh:") for f in fams) and not all(f.startswith("mesh:") for f in fams)


def test_an_unexpected_error_in_one_scene_does_not_end_the_run(tmp_path, monkeypatch):
    from real2sim.synth import dataset

    real = dataset.render_views

    def flaky(scene, config, rng):
        if scene.index == 0:
            raise RuntimeError("driver hiccup")
        return real(scene, config, rng)

    monkeypatch.setattr(dataset, "render_views", flaky)
    cfg = SynthConfig(
        layout="table",
        width=64,
        height=48,
        views=1,
        min_objects=5,
        max_objects=5,
        occupancy_resolution=8,
    )
    res = sorted(dataset.run_synth(cfg, tmp_path, 2, seed=0, workers=1), key=lambda r: r.index)
    assert [r.status for r in res] == ["failed", "written"]
    assert "driver hiccup" in res[0].message
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene_000001"]


def test_textures_are_deterministic_and_tile_seamlessly():
    from real2sim.synth.appearance import KINDS, sample_texture, texture_image

    for kind in KINDS:
        tex = sample_texture(np.random.default_rng(3), (0.6, 0.4, 0.3, 1.0), (kind,))
        a, b = texture_image(tex), texture_image(tex)
        np.testing.assert_array_equal(a, b)
        assert a.dtype == np.uint8 and a.shape[2] == 3 and a.std() > 2
        if kind != "checker":
            f = a.astype(float)
            seam = np.abs(f[:, 0] - f[:, -1]).mean()  # wrap-around neighbours
            inner = np.abs(f[:, 1:] - f[:, :-1]).mean()
            assert seam < 2.5 * inner + 1
