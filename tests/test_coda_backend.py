"""The `coda` backend: checkpoint errors, and a tiny overfit run through conversion to MJCF."""

import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

import real2sim.eval.baselines  # noqa: F401  (registers the coda-* variants)
from coda_model.configs import STAGES, get_config
from coda_model.data import build_example
from coda_model.synthetic import primitive_scene
from coda_model.train import Trainer
from real2sim.backends import get_backend
from real2sim.backends.coda import keep_lost_instances, match_names
from real2sim.errors import InputError
from real2sim.sim.convert import SimConfig, build_sim_scene
from real2sim.sim.settle import settle

STEPS = {"vae-occ": 150, "vae-shape": 150, "vae-id": 100, "occ": 150, "shape": 100, "id": 100}


def test_missing_checkpoint_names_file_and_rebuild_command(tmp_path):
    with pytest.raises(InputError, match="train_cpu.sh"):
        get_backend("coda", run_dir=tmp_path / "nothing")


def test_missing_torch_names_the_coda_extra(monkeypatch):
    from real2sim.backends import coda

    monkeypatch.setattr(coda, "find_spec", lambda name: None)  # as if torch were not installed
    with pytest.raises(InputError, match=r'coda extra: pip install -e "\.\[coda\]"'):
        get_backend("coda")


def test_cli_missing_checkpoint_exits_2(tmp_path):
    from synthetic_capture import write_capture

    cap = write_capture(tmp_path / "rgbd")
    exe = shutil.which("real2sim") or sys.executable
    p = subprocess.run(
        [exe, "scene", str(cap), "--backend", "coda", "--out", str(tmp_path / "o" / "scene.xml")],
        capture_output=True,
        text=True,
        env={**__import__("os").environ, "REAL2SIM_CODA_RUN": str(tmp_path / "x")},
    )
    assert p.returncode == 2 and "CODA checkpoint incomplete" in p.stderr
    assert not (tmp_path / "o").exists()


def test_match_names_hungarian():
    ref = [[0, 0, 0], [0.2, 0, 0], [0.4, 0, 0]]
    other = [[0.41, 0, 0], [0.005, 0, 0], [1.0, 1.0, 0]]
    assert match_names(ref, other) == [2, 0, None]


def test_an_instance_the_decomposition_lost_comes_back_under_one_name_in_every_sample():
    import trimesh

    from real2sim.reconstruction import ReconstructedObject, Reconstruction

    def mask(c0, c1):
        m = np.zeros((20, 20), bool)
        m[5:10, c0:c1] = True
        return m

    box = trimesh.creation.box((0.1, 0.1, 0.1))
    # the segmentation found two instances; sample 0 explains both, sample 1 only the first
    pen, mug = (
        ReconstructedObject(f"object_{k:02d}", box, pixel_mask=mask(*c))
        for k, c in enumerate([(0, 5), (10, 20)])
    )
    recs = [
        Reconstruction(
            [], [ReconstructedObject("object_00", box, pixel_mask=mask(0, 20))], "coda", 0
        ),
        Reconstruction(
            [], [ReconstructedObject("object_03", box, pixel_mask=mask(9, 20))], "coda", 1
        ),
    ]
    keep_lost_instances(recs, [[pen, mug], [pen, mug]])
    assert [o.name for o in recs[0].objects] == ["object_00"]
    # the pen's pixels are unexplained in sample 1: it comes back, named past every sample's
    assert [o.name for o in recs[1].objects] == ["object_03", "object_04"]
    assert recs[1].objects[1].pixel_mask is pen.pixel_mask


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    torch.set_num_threads(1)
    cfg = get_config("tiny")
    gt = primitive_scene(0)
    ex = build_example(gt, cfg)
    run = tmp_path_factory.mktemp("coda_run")
    for stage, steps in STEPS.items():
        Trainer(stage, cfg, [ex], run, steps=steps, batch_size=2).fit()
    return run, gt


def test_coda_backend_samples_convert_to_mjcf(tiny_run):
    """Stage 3's identity (the tiny scene is too small for the image segmentation)."""
    run, gt = tiny_run
    coda = get_backend("coda", run_dir=run, identity="stage3")
    recs = coda.reconstruct(gt.observation, seed=0, samples=2)
    assert len(recs) == 2 and all(r.objects for r in recs)
    names0 = {o.name for o in recs[0].objects}
    assert len(names0 & {o.name for o in recs[1].objects}) >= 1  # same objects, same names
    sim = build_sim_scene(recs[0], SimConfig(workers=1))
    try:
        res = settle(sim.model, 1.0)
        assert res.finite and len(res.objects) == len(recs[0].objects)
    finally:
        sim.cleanup()


def test_coda_lifts_the_image_segmentation_into_every_sample(tiny_run, tmp_path):
    """The default identity: the instances of the mask-free image segmentation (the geometric
    backend's) lifted into every sample: each coda object lies in one instance's pixels, and
    the instances give separate objects (an instance whose solid the tiny model, trained on
    another scene, breaks into pieces gives several bodies)."""
    from synthetic_capture import write_capture

    from real2sim.backends.geometric import GeometricBackend
    from real2sim.io import load_observation

    run, _ = tiny_run
    obs = load_observation(write_capture(tmp_path / "rgbd"))
    seg = GeometricBackend().reconstruct(obs)[0]
    assert len(seg.objects) == 3
    recs = get_backend("coda", run_dir=run).reconstruct(obs, seed=0, samples=2)
    for r in recs:
        assert r.objects
        for o in (o for o in r.objects if o.pixel_mask.any()):  # none spans two instances
            share = [(o.pixel_mask & s.pixel_mask).sum() / o.pixel_mask.sum() for s in seg.objects]
            second, first = sorted(share)[-2:]
            assert first > 0.5 and second < 0.05, share
        seen = {
            int(np.argmax([(o.pixel_mask & s.pixel_mask).sum() for s in seg.objects]))
            for o in r.objects
            if o.pixel_mask.any()
        }
        assert len(seen) >= 2  # touching or not, the instances stay apart
    with pytest.raises(InputError, match="identity"):
        get_backend("coda", run_dir=run, identity="codes")


def test_each_sample_is_bounded_by_its_own_geometric_posterior_sample(tiny_run, tmp_path):
    """With ``hidden="completion"`` sample k's hidden cells are owned (and bounded) by the
    geometric backend's posterior sample k, its hidden extents drawn from the call's seed:
    sample 0's bound is the point estimate whatever the seed, the others differ, so K samples
    do not all share one hidden back."""
    from synthetic_capture import write_capture

    from coda_model.fusion import owner_grid
    from real2sim.backends.geometric import GeometricBackend
    from real2sim.io import load_observation

    run, _ = tiny_run
    obs = load_observation(write_capture(tmp_path / "rgbd"))
    coda = get_backend("coda", run_dir=run)
    seen = []
    run_pipeline = coda.pipeline.run
    coda.pipeline.run = lambda *a, **k: seen.append(k["owners"]) or run_pipeline(*a, **k)
    coda.reconstruct(obs, seed=0, samples=3)
    coda.reconstruct(obs, seed=5, samples=3)
    r = coda.pipeline.cfg.grid.fine
    for seed, owners in zip((0, 5), seen, strict=True):
        geo = GeometricBackend().reconstruct(obs, samples=3, hidden_seed=seed)
        assert owners.shape == (3, r, r, r)
        for k in range(3):
            want = owner_grid([o.mesh for o in geo[k].objects], obs.workspace, r)
            np.testing.assert_array_equal(owners[k], want)
        assert (owners[1:] != owners[0]).any()  # not one bound for all samples
    np.testing.assert_array_equal(seen[0][0], seen[1][0])
    assert (seen[0][1:] != seen[1][1:]).any()  # the seed draws the hidden extents


def test_export_ships_ema_weights_that_the_backend_loads_and_checks(tiny_run, tmp_path):
    from real2sim.cli import main  # `real2sim export` (coda_model.cli.run_export)

    run, gt = tiny_run
    out = tmp_path / "weights" / "cpu"
    assert main(["export", "--run", str(run), "--out", str(out), "--dtype", "float32"]) == 0
    for stage in STAGES:
        files = sorted(p.name for p in (out / stage).iterdir())
        assert files == ["config.json", "model.safetensors"]  # no optimiser state, no raw weights
    a = get_backend("coda", run_dir=run, identity="stage3").reconstruct(gt.observation, seed=3)[0]
    b = get_backend("coda", run_dir=out, identity="stage3").reconstruct(gt.observation, seed=3)[0]
    assert [len(o.mesh.faces) for o in a.objects] == [len(o.mesh.faces) for o in b.objects]
    # the default float16 export is half the size and still samples a scene
    half = tmp_path / "half"
    assert main(["export", "--run", str(run), "--out", str(half)]) == 0
    size = lambda d: sum(f.stat().st_size for f in d.rglob("*.safetensors"))
    assert size(half) < 0.6 * size(out)
    half_coda = get_backend("coda", run_dir=half, identity="stage3")
    assert half_coda.reconstruct(gt.observation, seed=3)[0].objects
    # a corrupt shipped file fails loudly, naming the file
    with open(out / "shape" / "model.safetensors", "r+b") as f:
        f.seek(200)
        f.write(b"\x00" * 16)
    with pytest.raises(Exception, match=r"shape.model\.safetensors.*sha256"):
        get_backend("coda", run_dir=out)
    # exporting again replaces the folder whole (no leftovers, no temp folders beside it)
    assert main(["export", "--run", str(run), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.parent.iterdir()) == ["cpu"]


def test_inference_ablations_change_samples_and_leave_the_full_model_alone(tiny_run):
    run, gt = tiny_run
    full = get_backend("coda", run_dir=run)
    ref = full.reconstruct(gt.observation, seed=1)[0]
    for variant in ("neither", "no-matching"):
        b = get_backend(f"coda-{variant}", run_dir=run)
        assert b.pipeline.models["shape"].injector is None
        assert full.pipeline.models["shape"].injector is not None
        assert b.pipeline.cfg.occ_flow.observed_init == (variant == "no-matching")
        b.reconstruct(gt.observation, seed=1)
    again = full.reconstruct(gt.observation, seed=1)[0]
    assert [len(o.mesh.faces) for o in again.objects] == [len(o.mesh.faces) for o in ref.objects]


def test_object_first_keeps_one_object_per_mask_named_by_mask(tiny_run):
    run, gt = tiny_run
    obs = gt.observation
    ids = [o.instance_id for o in gt.objects]
    masks = [np.asarray(gt.instance_mask) == i for i in ids]
    b = get_backend("coda", run_dir=run)
    recs = b.reconstruct_object_first(obs, masks, seed=0, samples=2)
    assert len(recs) == 2 and recs[0].backend == "coda-object-first"
    names = [o.name for o in recs[0].objects]
    assert len(names) == len(set(names)) and 1 <= len(names) <= len(masks)
    for o in recs[0].objects:  # each kept object explains pixels of its own mask
        j = int(o.name.split("_")[1])
        assert o.pixel_mask is not None and (o.pixel_mask & masks[j]).any()
    assert recs[0].environment


def test_scene_backend_objects_get_colour_and_pixels(tiny_run):
    run, gt = tiny_run
    rec = get_backend("coda", run_dir=run, identity="stage3").reconstruct(gt.observation)[0]
    assert any(o.pixels > 0 for o in rec.objects)
    for o in rec.objects:
        assert o.rgba.shape == (4,) and 0 <= o.rgba.min() and o.rgba.max() <= 1
