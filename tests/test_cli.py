"""The installed ``real2sim`` command end to end, and the no-partial-output guarantees."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from synthetic_capture import write_capture

# the fast backend for tests of the command itself; test_example.py runs the default (coda)
GEO = ("--backend", "geometric")


def run(*args, check=True, env=None):
    exe = shutil.which("real2sim")
    cmd = [exe, *map(str, args)] if exe else [sys.executable, "-m", "real2sim.cli", *map(str, args)]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if check and p.returncode != 0:
        raise AssertionError(f"{cmd} failed ({p.returncode}):\n{p.stdout}\n{p.stderr}")
    return p


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    return write_capture(tmp_path_factory.mktemp("cli") / "rgbd")


def test_installed_command_exists():
    assert shutil.which("real2sim"), (
        "real2sim is not installed as a console script (pip install -e .)"
    )


def test_scene_then_settle(capture, tmp_path):
    out = tmp_path / "out" / "scene.xml"
    p = run("scene", capture, "--out", out, *GEO, "--preview", tmp_path / "out" / "preview.png")
    assert "3 objects" in p.stdout
    man = json.loads((tmp_path / "out" / "scene.json").read_text())
    assert man["format"] == "real2sim-scene" and man["input"]["T_wc_source"] == "given"
    assert [o["name"] for o in man["objects"]] == ["object_00", "object_01", "object_02"]
    assert all(o["mass"] > 0 and o["convex_parts"] >= 1 for o in man["objects"])
    assert (tmp_path / "out" / "preview.png").stat().st_size > 1000
    assert not [f for f in os.listdir(tmp_path / "out") if f.startswith(".")]  # no temp/lock left
    p = run("settle", out, "--json")
    res = json.loads(p.stdout)
    assert res["retention"] == 1.0


def test_samples_write_one_mjcf_each(capture, tmp_path):
    out = tmp_path / "s" / "scene.xml"
    run("scene", capture, "--out", out, *GEO, "--samples", "2")
    man = json.loads((tmp_path / "s" / "scene.json").read_text())
    assert [s["xml"] for s in man["samples"]] == ["scene_00.xml", "scene_01.xml"]
    for s in man["samples"]:
        assert (tmp_path / "s" / s["xml"]).exists()
    run("settle", tmp_path / "s" / "scene_01.xml")


def test_bad_input_exits_2_and_writes_nothing(capture, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(capture, bad)
    (bad / "depth.png").unlink()
    out = tmp_path / "never" / "scene.xml"
    p = run("scene", bad, "--out", out, check=False)
    assert p.returncode == 2
    assert "No depth image" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "never").exists()


def test_failed_run_keeps_previous_output(capture, tmp_path):
    out = tmp_path / "keep" / "scene.xml"
    run("scene", capture, "--out", out, *GEO)
    before = out.read_text()
    p = run("scene", capture, "--out", out, "--backend", "nope", check=False)
    assert p.returncode == 2 and "Available backends" in p.stderr
    assert out.read_text() == before


def test_rerun_replaces_samples_with_single_scene(capture, tmp_path):
    out = tmp_path / "re" / "scene.xml"
    run("scene", capture, "--out", out, *GEO, "--samples", "2")
    run("scene", capture, "--out", out, *GEO)
    names = sorted(os.listdir(tmp_path / "re"))
    # stale samples removed with the old output
    assert names == ["assets", "labels.png", "scene.json", "scene.xml"]


def test_concurrent_writer_refused(capture, tmp_path):
    out_dir = tmp_path / "lock"
    out_dir.mkdir()
    (out_dir / ".scene.lock").write_text(str(os.getpid()))  # a live writer holds the lock
    p = run("scene", capture, "--out", out_dir / "scene.xml", check=False)
    assert p.returncode == 2 and "Another real2sim process" in p.stderr
    assert not (out_dir / "scene.xml").exists()


def test_out_must_be_xml(capture, tmp_path):
    p = run("scene", capture, "--out", tmp_path / "x.txt", check=False)
    assert p.returncode == 2 and ".xml" in p.stderr


def test_settle_missing_file(tmp_path):
    p = run("settle", tmp_path / "none.xml", check=False)
    assert p.returncode == 2 and "not found" in p.stderr


def test_user_masks_drive_the_instances(capture, tmp_path):
    import cv2
    import numpy as np
    from synthetic_capture import render_boxes

    inst = render_boxes()[4].astype(np.uint16)
    inst[inst == 3] = 0  # the user masked only two of the three boxes
    cv2.imwrite(str(tmp_path / "masks.png"), inst * 7)  # arbitrary ids
    out = tmp_path / "m" / "scene.xml"
    p = run("scene", capture, "--out", out, *GEO, "--masks", tmp_path / "masks.png")
    assert "2 objects" in p.stdout
    cv2.imwrite(str(tmp_path / "small.png"), inst[:50, :50])
    p = run(
        "scene",
        capture,
        "--out",
        tmp_path / "m2" / "scene.xml",
        "--masks",
        tmp_path / "small.png",
        *GEO,
        check=False,
    )
    assert p.returncode == 2 and "image's size" in p.stderr
    assert not (tmp_path / "m2").exists()


def test_robot_composed_scene_loads_with_actuators(capture, tmp_path):
    import mujoco

    out = tmp_path / "r" / "scene.xml"
    run("scene", capture, "--out", out, *GEO, "--robot", "panda")
    man = json.loads((tmp_path / "r" / "scene.json").read_text())
    assert "scene_panda.xml" in man["files"]
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "r" / "scene_panda.xml"))
    assert m.nu >= 8  # 7 arm joints + gripper, position actuators
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object_00") >= 0


# ---- the pipeline API: build_scene (no output) and write_bundle (the transaction) -----------

MANIFEST_KEYS = [
    "format",
    "format_version",
    "created_by",
    "input",
    "backend",
    "scene",
    "samples",
    "object_matching",
    "environment",
    "objects",
    "labels",
    "timings_s",
    "files",
]


def _tree(d):
    """{relative path: bytes or None (folder)} of everything under ``d``."""
    return (
        {
            str(p.relative_to(d)): (p.read_bytes() if p.is_file() else None)
            for p in sorted(d.rglob("*"))
        }
        if d.exists()
        else None
    )


@pytest.fixture(scope="module")
def bundle(capture):
    from real2sim.io import load_observation
    from real2sim.scene import SceneConfig, build_scene
    from real2sim.sim.config import SimConfig

    with build_scene(
        load_observation(capture), SceneConfig(backend="geometric", sim=SimConfig(workers=1))
    ) as b:
        yield b


def test_build_scene_writes_nothing(capture, tmp_path, monkeypatch):
    from real2sim.io import load_observation
    from real2sim.scene import SceneConfig, build_scene, write_bundle
    from real2sim.sim.config import SimConfig

    monkeypatch.chdir(tmp_path)
    obs = load_observation(capture)
    before = _tree(capture)
    b = build_scene(obs, SceneConfig(backend="geometric", samples=2, sim=SimConfig(workers=1)))
    try:
        assert list(tmp_path.iterdir()) == [] and _tree(capture) == before
        assert len(b.sims) == 2 and all(s.bundle_dir.is_dir() for s in b.sims)
        assert b.manifest.scene == "" and b.manifest.files == []  # names come with the output
        assert set(b.timings) >= {"reconstruct", "repair", "decompose", "write"}
        res = write_bundle(b, tmp_path / "o" / "scene.xml")
    finally:
        b.cleanup()
    assert not any(s.bundle_dir.exists() for s in b.sims)
    assert sorted(os.listdir(tmp_path / "o")) == [
        "assets",
        "labels.png",
        "scene.json",
        "scene.xml",
        "scene_00.xml",
        "scene_01.xml",
    ]
    written = json.loads((tmp_path / "o" / "scene.json").read_text())
    assert list(written) == MANIFEST_KEYS and written == res.manifest
    assert written["files"] == [
        "assets",
        "scene.xml",
        "scene_00.xml",
        "scene_01.xml",
        "labels.png",
        "scene.json",
    ]
    assert [s.name for s in res.samples] == ["scene_00.xml", "scene_01.xml"]


def test_write_bundle_leaves_no_half_output_when_an_extra_file_fails(bundle, tmp_path):
    """The robot file is written by a hook inside the transaction: when it raises, a new output
    folder is not left behind, and a previous output stays byte for byte."""
    from real2sim.scene import write_bundle

    calls = []

    def robot(scene_xml, dest):
        calls.append(scene_xml)
        assert scene_xml.is_file() and dest.parent == scene_xml.parent
        dest.write_text("<mujoco/>")  # half written, then it fails
        raise RuntimeError("composition failed")

    out = tmp_path / "new" / "deeper" / "scene.xml"
    with pytest.raises(RuntimeError, match="composition failed"):
        write_bundle(
            bundle,
            out,
            tmp_path / "new" / "deeper" / "p.png",
            extra_files={"scene_panda.xml": robot},
        )
    assert calls and not (tmp_path / "new").exists()

    prev = tmp_path / "prev" / "scene.xml"
    write_bundle(bundle, prev)
    before = _tree(prev.parent)
    with pytest.raises(RuntimeError):
        write_bundle(bundle, prev, extra_files={"scene_panda.xml": robot})
    assert _tree(prev.parent) == before  # no hidden staging, lock or journal left either

    def ok(scene_xml, dest):
        dest.write_text(scene_xml.read_text())

    res = write_bundle(bundle, prev, extra_files={"scene_copy.xml": ok})
    assert res.manifest["files"] == [
        "assets",
        "scene.xml",
        "labels.png",
        "scene_copy.xml",
        "scene.json",
    ]
    assert (prev.parent / "scene_copy.xml").read_text() == prev.read_text()


def test_labels_png_holds_the_object_of_every_pixel(bundle, tmp_path):
    """labels.png: uint16 of the input's size, 0 = no object, k + 1 = objects[k] of the
    manifest, exactly the pixel masks of the reconstruction; named in the manifest."""
    import cv2
    import numpy as np

    from real2sim.scene import write_bundle

    res = write_bundle(bundle, tmp_path / "scene.xml")
    assert res.manifest["labels"] == "labels.png" and "labels.png" in res.manifest["files"]
    labels = cv2.imread(str(tmp_path / "labels.png"), cv2.IMREAD_UNCHANGED)
    obs = bundle.obs
    assert labels.dtype == np.uint16 and labels.shape == (obs.height, obs.width)
    masks = {o.name: o.pixel_mask for o in bundle.recons[0].objects}
    objects = res.manifest["objects"]
    assert int(labels.max()) == len(objects) >= 1
    for k, o in enumerate(objects):
        np.testing.assert_array_equal(labels == k + 1, masks[o["name"]])
        assert o["pixels"] == int((labels == k + 1).sum())


def test_write_bundle_refuses_a_foreign_extra_file(bundle, tmp_path):
    from real2sim.errors import OutputError
    from real2sim.scene import write_bundle

    (tmp_path / "scene_panda.xml").write_text("the user's")
    with pytest.raises(OutputError, match="scene_panda.xml"):
        write_bundle(
            bundle, tmp_path / "scene.xml", extra_files={"scene_panda.xml": lambda s, d: None}
        )
    assert sorted(os.listdir(tmp_path)) == ["scene_panda.xml"]


def _bad_configs():
    from real2sim.scene import SceneConfig
    from real2sim.sim.config import AnchorConfig, CoacdConfig, ContactConfig, SimConfig

    nan, inf = float("nan"), float("inf")
    return [
        (lambda: SceneConfig(samples=0), ["--samples", "0"], r"^--samples must be >= 1, got 0\.$"),
        (
            lambda: SimConfig(density=nan),
            ["--density", "nan"],
            r"^Densities must be positive finite kg/m\^3, got --density nan and overrides \{\}\.$",
        ),
        (
            lambda: SimConfig(densities={"object_02": -1.0}),
            ["--density-override", "object_02=-1"],
            r"overrides \{'object_02': -1\.0\}\.$",
        ),
        (
            lambda: ContactConfig(friction=(inf, 0.005, 0.0001)),
            ["--friction", "inf"],
            r"^--friction must be a positive finite number, got inf\.$",
        ),
        (
            lambda: SimConfig(face_budget=0),
            ["--face-budget", "0"],
            r"^--face-budget must be at least 4 faces per mesh, got 0 \(the default is 2000\)\.$",
        ),
        (
            lambda: CoacdConfig(threshold=0.0),
            ["--coacd-threshold", "0"],
            r"^--coacd-threshold must lie in \[0\.01, 1\] \(CoACD's range\), got 0\.0\.$",
        ),
        (
            lambda: CoacdConfig(max_convex_hull=0),
            ["--coacd-max-hulls", "0"],
            r"^--coacd-max-hulls must be >= 1, or -1 for no limit, got 0\.$",
        ),
        (
            lambda: CoacdConfig(preprocess_resolution=0),
            ["--coacd-preprocess-resolution", "0"],
            r"^--coacd-preprocess-resolution must be >= 1, got 0\.$",
        ),
        (lambda: AnchorConfig(duration=0.0), None, r"^AnchorConfig\.duration"),
    ]


@pytest.mark.parametrize("case", range(9))
def test_config_dataclasses_reject_bad_values_with_the_flags_message(case):
    """The dataclasses validate; the CLI maps its flags onto them and gives the same message."""
    from real2sim.cli import build_parser, scene_config
    from real2sim.errors import InputError

    make, argv, pattern = _bad_configs()[case]
    with pytest.raises(InputError, match=pattern) as got:
        make()
    if argv is not None:
        args = build_parser(["scene"]).parse_args(["scene", "in", "--out", "o/scene.xml", *argv])
        with pytest.raises(InputError) as via_cli:
            scene_config(args)
        assert str(via_cli.value) == str(got.value)


def test_scene_flags_map_onto_the_config():
    from real2sim.cli import build_parser, scene_config
    from real2sim.scene import SceneConfig

    args = build_parser(["scene"]).parse_args(["scene", "in", "--out", "o/scene.xml"])
    assert scene_config(args) == SceneConfig()  # flag defaults are the dataclasses' defaults
    args = build_parser(["scene"]).parse_args(
        [
            "scene",
            "in",
            "--out",
            "o/scene.xml",
            "--backend",
            "b",
            "--seed",
            "3",
            "--samples",
            "2",
            "--density",
            "800",
            "--density-override",
            "object_01=1200",
            "--friction",
            "0.5",
            "--face-budget",
            "900",
            "--coacd-threshold",
            "0.1",
            "--coacd-max-hulls",
            "-1",
            "--coacd-preprocess-resolution",
            "40",
            "--coacd-preprocess",
            "on",
            "--no-anchor",
            "--no-keep-observed",
            "--masks",
            "m.png",
        ]
    )
    cfg = scene_config(args)
    assert (cfg.backend, cfg.seed, cfg.samples) == ("b", 3, 2)
    assert not cfg.observed.enabled
    assert cfg.backend_options == {"masks_path": Path("m.png")}
    s = cfg.sim
    assert (s.density, s.densities, s.face_budget) == (800.0, {"object_01": 1200.0}, 900)
    assert s.contact.friction == (0.5, 0.005, 0.0001) and not s.anchor.enabled
    assert (
        s.coacd.threshold,
        s.coacd.max_convex_hull,
        s.coacd.preprocess_resolution,
        s.coacd.preprocess_mode,
    ) == (0.1, -1, 40, "on")


# ---- optional extras: a clear message naming the extra, exit 2, before any work ------------


def _without(modules, *argv):
    """Run the CLI in a child process in which ``modules`` cannot be imported."""
    code = (
        "import sys\nfor m in sys.argv[1].split(','):\n    sys.modules[m] = None\n"
        "from real2sim.cli import main\nsys.exit(main(sys.argv[2:]))"
    )
    return subprocess.run(
        [sys.executable, "-c", code, ",".join(modules), *map(str, argv)],
        check=False,
        capture_output=True,
        text=True,
    )


def test_robot_without_the_plan_extra(tmp_path):
    out = tmp_path / "o" / "scene.xml"
    p = _without(["ompl"], "scene", tmp_path / "no_such_input", "--out", out, "--robot", "panda")
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip() == (
        'error: --robot panda needs the plan extra: pip install -e ".[plan]" (ompl not installed).'
    )  # before the input check
    assert not (tmp_path / "o").exists()


def test_plan_and_train_without_their_extras(tmp_path):
    p = _without(
        ["fcl"],
        "plan",
        tmp_path / "scene.xml",
        "--target",
        "object_00",
        "--out",
        tmp_path / "plan.json",
    )
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert 'real2sim plan needs the plan extra: pip install -e ".[plan]"' in p.stderr
    p = _without(["torch"], "train", "--stage", "vae-occ", "--data", tmp_path, "--out", tmp_path)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert 'real2sim train needs the coda extra: pip install -e ".[coda]"' in p.stderr
    p = _without(
        ["torch"],
        "scene",
        tmp_path / "none",
        "--out",
        tmp_path / "o" / "scene.xml",
        "--backend",
        "coda",
    )
    assert p.returncode == 2, p.stderr
    assert '--backend coda needs the coda extra: pip install -e ".[coda]"' in p.stderr


def test_default_backend_without_the_coda_extra_names_both_ways_out(tmp_path):
    """The default backend is coda: without torch, ``scene`` says which extra it needs and that
    ``--backend geometric`` needs none, before reading the input; an explicit ``--backend
    geometric`` goes on to the input check."""
    out = tmp_path / "o" / "scene.xml"
    p = _without(["torch"], "scene", tmp_path / "none", "--out", out)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert p.stderr.strip() == (
        'error: --backend coda needs the coda extra: pip install -e ".[coda]" (torch not '
        "installed). Or choose --backend geometric, which needs no extra."
    )
    p = _without(["torch"], "scene", tmp_path / "none", "--out", out, *GEO)
    assert p.returncode == 2 and "Input not found" in p.stderr, p.stderr
    assert not (tmp_path / "o").exists()


def test_a_live_writer_is_refused_before_any_work(tmp_path):
    """check_destination (before loading and reconstructing) refuses an output whose lock file
    names another live process, and lets a dead one's lock be taken over."""
    from real2sim.errors import OutputError
    from real2sim.scene import check_destination

    (tmp_path / ".scene.lock").write_text(str(os.getppid()))  # alive, and not this process
    with pytest.raises(OutputError, match=rf"Another real2sim process \(pid {os.getppid()}\)"):
        check_destination(tmp_path / "scene.xml")
    (tmp_path / ".scene.lock").write_text("999999999")  # no such process
    check_destination(tmp_path / "scene.xml")
    (tmp_path / ".scene.lock").write_text(str(os.getpid()))  # this process's own
    check_destination(tmp_path / "scene.xml")
