"""The `coda` backend: checkpoint errors, and a tiny overfit run through conversion to MJCF."""

import shutil
import subprocess
import sys

import pytest
import torch

from coda_model.configs import get_config
from coda_model.data import build_example
from coda_model.synthetic import primitive_scene
from coda_model.train import Trainer
from real2sim.backends import get_backend
from real2sim.backends.coda import match_names
from real2sim.errors import InputError
from real2sim.sim.convert import SimConfig, build_sim_scene
from real2sim.sim.settle import settle

STEPS = {"vae-occ": 150, "vae-shape": 150, "vae-id": 100, "occ": 150, "shape": 100, "id": 100}


def test_missing_checkpoint_names_file_and_rebuild_command(tmp_path):
    with pytest.raises(InputError, match="train_cpu.sh"):
        get_backend("coda", run_dir=tmp_path / "nothing")


def test_cli_missing_checkpoint_exits_2(tmp_path):
    from synthetic_capture import write_capture

    cap = write_capture(tmp_path / "rgbd")
    exe = shutil.which("real2sim") or sys.executable
    p = subprocess.run([exe, "scene", str(cap), "--backend", "coda", "--out",
                        str(tmp_path / "o" / "scene.xml")], capture_output=True, text=True,
                       env={**__import__("os").environ, "REAL2SIM_CODA_RUN": str(tmp_path / "x")})
    assert p.returncode == 2 and "CODA checkpoint incomplete" in p.stderr
    assert not (tmp_path / "o").exists()


def test_match_names_hungarian():
    ref = [[0, 0, 0], [0.2, 0, 0], [0.4, 0, 0]]
    other = [[0.41, 0, 0], [0.005, 0, 0], [1.0, 1.0, 0]]
    assert match_names(ref, other) == [2, 0, None]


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
    run, gt = tiny_run
    recs = get_backend("coda", run_dir=run).reconstruct(gt.observation, seed=0, samples=2)
    assert len(recs) == 2 and all(r.objects for r in recs)
    names0 = {o.name for o in recs[0].objects}
    assert len(names0 & {o.name for o in recs[1].objects}) >= 1  # same objects, same names
    sim = build_sim_scene(recs[0], SimConfig(workers=1))
    try:
        res = settle(sim.model, 1.0)
        assert res.finite and len(res.objects) == len(recs[0].objects)
    finally:
        sim.cleanup()
