"""End to end on tiny configs: overfit one scene and sample it back, determinism per seed,
resumable training, the CLI."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from coda_model.configs import get_config
from coda_model.data import build_example
from coda_model.models import build_model
from coda_model.pipeline import CodaPipeline
from coda_model.synthetic import primitive_scene
from coda_model.synthetic import random_pipeline as _random_pipeline
from coda_model.train import Trainer

pytestmark = pytest.mark.usefixtures("one_torch_thread")

STEPS = {"vae-occ": 150, "vae-shape": 150, "vae-id": 100, "occ": 150, "shape": 100, "id": 100}


def iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


@pytest.fixture(scope="module")
def scene():
    cfg = get_config("tiny")
    gt = primitive_scene(0)
    return cfg, gt, build_example(gt, cfg)


def random_pipeline(cfg, steps=3) -> CodaPipeline:
    """All six networks randomly initialised (heads included, so velocities are non-zero)."""
    return _random_pipeline(cfg, steps=steps)


def test_overfit_stage1_and_sample_it_back(scene, tmp_path):
    """A real learning test: the occupancy VAE and flow fit one scene; sampling from noise (with
    the observed-surface init) gives back its coarse occupancy."""
    cfg, gt, ex = scene
    for stage in ("vae-occ", "occ"):
        res = Trainer(stage, cfg, [ex], tmp_path, steps=STEPS[stage], batch_size=2).fit()
        assert res.loss < 0.2 * res.history[0], (stage, res.history[0], res.loss)
    from coda_model.models import load_model

    pipe = random_pipeline(cfg)
    pipe.steps = None
    for stage in ("vae-occ", "occ"):
        pipe.models[stage] = load_model(tmp_path / stage, stage)
    from coda_model.observe import prepare_observation

    arrays = prepare_observation(gt.observation, cfg)
    omega = pipe.sample_occupancy(pipe.observation_batch(arrays).repeat(3), arrays, [0, 1, 2])
    for o in omega.numpy():
        assert iou(o, ex.omega) > 0.9


def test_same_seed_same_sample_and_batch_independence(scene):
    cfg, gt, _ex = scene
    pipe = random_pipeline(cfg)
    a = pipe.run(gt.observation, samples=1, seed=3)[0]
    b = pipe.run(gt.observation, samples=1, seed=3)[0]
    assert a.omega.sum() > 0 and np.abs(a.z).sum() > 0
    np.testing.assert_array_equal(a.omega, b.omega)
    np.testing.assert_array_equal(a.z, b.z)
    np.testing.assert_array_equal(a.a, b.a)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    c = pipe.run(gt.observation, samples=1, seed=4)[0]
    assert not np.array_equal(a.omega, c.omega) or not np.allclose(a.z, c.z)
    # sample k of a batch is the sample of seed + k alone
    batch = pipe.run(gt.observation, samples=2, seed=2)
    np.testing.assert_array_equal(batch[1].omega, a.omega)
    np.testing.assert_allclose(batch[1].z, a.z, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(batch[1].a, a.a, rtol=1e-4, atol=1e-4)


def test_ablation_switches_build_and_train(scene, tmp_path):
    """Table II: no matching / no observed init are config switches."""
    cfg, gt, ex = scene
    off = dataclasses.replace(cfg.shape_flow, feature_matching=False, observed_init=False)
    cfg2 = dataclasses.replace(cfg, shape_flow=off)
    vae = build_model("vae-shape", cfg2).eval()
    tr = Trainer("shape", cfg2, [ex], tmp_path, steps=2, batch_size=1, vaes={"vae-shape": vae})
    assert tr.model.injector is None
    assert np.isfinite(tr.fit().loss)
    pipe = random_pipeline(cfg2, steps=2)
    assert len(pipe.run(gt.observation)[0].coords) > 0
    pipe.solver = "heun"  # second-order sampler, same networks
    assert len(pipe.run(gt.observation)[0].coords) > 0


def test_training_resumes_exactly(scene, tmp_path):
    cfg, _, ex = scene
    Trainer("vae-shape", cfg, [ex], tmp_path / "a", steps=6, batch_size=1).fit()
    t = Trainer("vae-shape", cfg, [ex], tmp_path / "a", steps=10, batch_size=1)
    assert t.step == 6
    t.fit()
    ref = Trainer("vae-shape", cfg, [ex], tmp_path / "b", steps=10, batch_size=1)
    ref.fit()
    for (k, v), (_, w) in zip(t.model.state_dict().items(), ref.model.state_dict().items()):
        torch.testing.assert_close(v, w, rtol=1e-5, atol=1e-6, msg=k)


def test_init_fine_tunes_from_a_checkpoint(scene, tmp_path):
    """--init starts a new run (step 0, fresh optimiser) from another run's EMA weights; a
    checkpoint of another network is refused with a message; an existing run still resumes."""
    from coda_model.errors import CheckpointError

    cfg, _, ex = scene
    Trainer("vae-shape", cfg, [ex], tmp_path / "a", steps=5, batch_size=1).fit()
    from coda_model.checkpoint import load_checkpoint

    _, ema, _ = load_checkpoint(tmp_path / "a" / "vae-shape", "vae-shape", "ema")
    t = Trainer("vae-shape", cfg, [ex], tmp_path / "b", steps=8, init=tmp_path / "a" / "vae-shape")
    assert t.step == 0
    for k, v in t.model.state_dict().items():
        torch.testing.assert_close(v, ema[k].float(), msg=k)
    t.fit()
    again = Trainer(
        "vae-shape", cfg, [ex], tmp_path / "b", steps=9, init=tmp_path / "a" / "vae-shape"
    )
    assert again.step == 8  # resuming wins over --init
    wide = dataclasses.replace(cfg, shape_vae=dataclasses.replace(cfg.shape_vae, hidden=32))
    with pytest.raises(CheckpointError, match="differ"):
        Trainer("vae-shape", wide, [ex], tmp_path / "c", steps=1, init=tmp_path / "a" / "vae-shape")


def test_cli_train_smoke(tmp_path):
    """`real2sim train` as a user runs it, in its own process: trains, checkpoints, and refuses a
    flow stage without its autoencoders (exit code 2)."""
    import subprocess
    import sys

    data_dir = tmp_path / "data"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "real2sim.cli",
            "synth",
            "--layout",
            "table",
            "--n",
            "1",
            "--seed",
            "0",
            "--views",
            "1",
            "--resolution",
            "160x120",
            "--out",
            str(data_dir),
        ],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    cmd = [
        sys.executable,
        "-m",
        "real2sim.cli",
        "train",
        "--config",
        "tiny",
        "--data",
        str(data_dir),
        "--steps",
        "3",
    ]
    p = subprocess.run(
        cmd + ["--stage", "vae-occ", "--out", str(tmp_path / "run")], capture_output=True, text=True
    )
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["step"] == 3 and (tmp_path / "run" / "vae-occ" / "ema.safetensors").exists()
    p = subprocess.run(
        cmd + ["--stage", "occ", "--out", str(tmp_path / "run2")], capture_output=True, text=True
    )
    assert p.returncode == 2  # missing autoencoder checkpoints: a clear error, exit code 2
    assert "error:" in p.stderr


def test_overfit_all_six_stages_through_the_pipeline(scene, tmp_path):
    """All stages trained on one scene; the pipeline samples it back: coarse occupancy, a closed
    scene mesh, and triangle identities that agree with the ground-truth labels."""
    from coda_model.decode import vertex_codes
    from coda_model.representation import make_codebook, nearest_code

    cfg, gt, ex = scene
    for stage, steps in STEPS.items():
        res = Trainer(stage, cfg, [ex], tmp_path, steps=steps, batch_size=2).fit()
        assert res.loss < 0.5 * res.history[0], (stage, res.history[0], res.loss)
    pipe = CodaPipeline.from_run(tmp_path)
    cb = make_codebook(cfg.codebook.size)
    gt_codes = cb[ex.labels.astype(np.int64)].transpose(0, 4, 1, 2, 3)
    ws = gt.observation.workspace
    for s in pipe.run(gt.observation, samples=2, seed=0):
        assert iou(s.omega, ex.omega) > 0.9
        assert s.mesh.is_watertight and len(s.environment) == 1 and len(s.objects) >= 1
        # the split is of the volume: closed solids that together fill the scene's solid
        assert all(m.is_watertight for m in s.objects + s.environment)
        parts = sum(m.volume for m in s.objects + s.environment)
        assert 0.8 * s.mesh.volume < parts <= 1.01 * s.mesh.volume, (parts, s.mesh.volume)
        centres = ws.normalize(s.mesh.triangles_center)
        truth = nearest_code(
            vertex_codes(
                centres, ex.coords.astype(np.int64), gt_codes, cfg.grid.coarse, cfg.grid.fine, cb[0]
            ),
            cb,
        )
        assert (truth == s.face_codes).mean() > 0.9
        assert (s.face_codes[truth > 0] == truth[truth > 0]).mean() > 0.5  # objects, not just env


def test_object_first_mask_conditioning(scene, tmp_path):
    """Mask encoder on: training mixes masked single objects; the mask changes the context."""
    cfg, gt, ex = scene
    cond = dataclasses.replace(cfg.condition, mask_encoder=True, mask_probability=1.0)
    cfg2 = dataclasses.replace(cfg, condition=cond)
    vae = build_model("vae-occ", cfg2).eval()
    tr = Trainer("occ", cfg2, [ex], tmp_path, steps=2, batch_size=2, vaes={"vae-occ": vae})
    obs, x1, _, _ = tr.task.batch([0, 0], torch.Generator().manual_seed(0))
    assert obs.mask is not None and obs.mask.sum() > 0
    full = tr.task.x1[0]
    assert not torch.allclose(x1[0], full)  # the target is one object, not the scene
    assert np.isfinite(tr.fit().loss)
    pipe = random_pipeline(cfg2, steps=2)
    from coda_model.observe import prepare_observation

    arrays = prepare_observation(gt.observation, cfg2)
    flow = pipe.models["occ"]
    with_mask = flow.prepare(pipe.observation_batch(arrays, gt.instance_mask == 1)).cond.tokens
    without = flow.prepare(pipe.observation_batch(arrays)).cond.tokens
    assert not torch.allclose(with_mask, without)
    assert pipe.run(gt.observation, instance_mask=gt.instance_mask == 1)[0].omega.any()


def test_lora_training_on_a_base_checkpoint(scene, tmp_path):
    """LoRA run: base flow weights stay bit-identical, the checkpoint reloads with adapters."""
    from coda_model.models import load_model

    cfg, _gt, ex = scene
    cfg2 = dataclasses.replace(
        cfg, occ_flow=dataclasses.replace(cfg.occ_flow, lora_rank=4, lora_alpha=8.0)
    )
    vae = {"vae-occ": build_model("vae-occ", cfg2).eval()}
    Trainer("occ", cfg2, [ex], tmp_path / "base", steps=3, batch_size=1, vaes=vae).fit()
    base = load_model(tmp_path / "base" / "occ", "occ")  # the EMA weights LoRA starts from
    tr = Trainer(
        "occ",
        cfg2,
        [ex],
        tmp_path / "lora",
        steps=6,
        batch_size=1,
        vaes=vae,
        lora=True,
        base=tmp_path / "base" / "occ",
    )
    tr.fit()
    after = tr.model.backbone.state_dict()
    for k, v in base.backbone.state_dict().items():
        key = (
            k
            if k in after
            else (k.replace(".weight", ".base.weight").replace(".bias", ".base.bias"))
        )
        torch.testing.assert_close(after[key], v, rtol=0, atol=0)
    reloaded = load_model(tmp_path / "lora" / "occ", "occ", weights="model")
    assert any("lora_B" in k for k in reloaded.state_dict())
    from coda_model.errors import ConfigError

    with pytest.raises(ConfigError, match="lora_rank"):
        Trainer("occ", cfg, [ex], tmp_path / "x", steps=1, vaes=vae, lora=True)


def test_oracle_ladder_takes_stages_from_the_truth(scene):
    """The ladder's ground-truth stages: Omega is the true one, the field is the true TSDF (its
    surface within a fine voxel of the targets), and true codes give one solid per object."""
    from coda_model.data import truth_grids
    from coda_model.representation import object_order

    cfg, gt, ex = scene
    pipe = random_pipeline(cfg, steps=2)
    pipe.fuse = False
    obs = gt.observation
    order = object_order(np.array([o.mesh.centroid for o in gt.objects]), obs.T_wc[:3, 3])
    truth = truth_grids(gt.environment, [gt.objects[i].mesh for i in order], obs.workspace, cfg)
    np.testing.assert_array_equal(truth.omega, ex.omega)
    s = pipe.run(obs, truth=truth, from_truth=("occ", "shape", "id"))[0]
    np.testing.assert_array_equal(s.omega, ex.omega)
    assert len(s.objects) == len(gt.objects) and len(s.environment) == 1
    voxel = float(obs.workspace.size.max()) / cfg.grid.fine
    for i, o in zip(order, s.objects):  # code j is the j-th nearest object
        _, d, _ = gt.objects[i].mesh.nearest.on_surface(o.vertices)
        assert np.median(d) < voxel, (gt.objects[i].name, np.median(d), voxel)
    # stage 2 sampled on the true Omega: the same sites, another field
    s2 = pipe.run(obs, truth=truth, from_truth=("occ", "id"))[0]
    np.testing.assert_array_equal(s2.coords, s.coords)
    assert np.abs(s2.z).sum() > 0 and s2.a.shape[1] == 0
    # stage 3 sampled on true geometry: identity latents exist
    s3 = pipe.run(obs, truth=truth, from_truth=("occ", "shape"))[0]
    assert s3.a.shape == (len(s.coords), cfg.id_vae.latent_channels)
    with pytest.raises(ValueError, match="from_truth"):
        pipe.run(obs, from_truth=("occ",))
    with pytest.raises(ValueError, match="from_truth"):
        pipe.run(obs, truth=truth, from_truth=("identity",))


def test_observed_cells_stay_in_every_sample(scene):
    """Coarse cells holding observed points are in every sample's Omega (the camera saw surface
    there), even from untrained networks; switched off, Omega is stage 1's decoding alone."""
    from coda_model.observe import prepare_observation

    cfg, gt, _ex = scene
    pipe = random_pipeline(cfg, steps=2)
    seen = prepare_observation(gt.observation, cfg).omega_obs
    assert seen.sum() > 10
    for s in pipe.run(gt.observation, samples=2, seed=0):
        assert s.omega[seen].all()
    pipe.observed_cells = False
    raw = pipe.run(gt.observation, samples=1, seed=0)[0].omega
    assert not raw[seen].all()  # random weights do not decode the seen cells by themselves


def test_training_logs_sampled_held_out_figures(scene, tmp_path):
    """Every sample_every steps the shape stage samples held-out views and logs the decoded
    surface's F-score against the target (in [0, 1]); the F-score itself is exact on
    hand-made point sets."""
    from coda_model.validation import points_fscore

    a = np.array([[0.0, 0, 0], [10, 0, 0]])
    assert points_fscore(a, a, 0.5) == 1.0
    assert points_fscore(a, a + [0, 0, 3], 1.0) == 0.0
    assert points_fscore(a, a[:1], 1.0) == pytest.approx(2 * 0.5 * 1 / 1.5)

    cfg, _, ex = scene
    cfg = dataclasses.replace(
        cfg, train_sparse=dataclasses.replace(cfg.train_sparse, sample_every=2, sample_views=1)
    )
    vaes = {s: build_model(s, cfg).eval() for s in ("vae-shape",)}
    tr = Trainer("shape", cfg, [ex] * 10, tmp_path, steps=2, batch_size=1, vaes=vaes)
    tr.fit()
    recs = [json.loads(x) for x in (tmp_path / "shape" / "metrics.jsonl").read_text().splitlines()]
    got = [r["sampled"] for r in recs if "sampled" in r]
    assert len(got) == 1 and 0.0 <= got[0]["f1vox"] <= got[0]["f2vox"] <= 1.0
