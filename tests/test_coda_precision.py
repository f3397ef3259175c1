"""The flows' number format: fp32, or bf16 where the hardware has it (``coda_model.precision``)."""

import numpy as np
import pytest
import torch

from coda_model.configs import get_config
from coda_model.precision import cpu_has_bf16, resolve_precision
from coda_model.synthetic import primitive_scene, random_pipeline

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_resolve_precision():
    assert resolve_precision("fp32") == "fp32" and resolve_precision("bf16") == "bf16"
    assert resolve_precision("auto", "cuda:0") == "bf16"
    assert resolve_precision("auto", "cpu") == ("bf16" if cpu_has_bf16() else "fp32")
    with pytest.raises(ValueError, match="choose one of auto, fp32, bf16"):
        resolve_precision("fp16")


def test_bf16_flows_sample_what_fp32_samples():
    """The same seed in bf16 gives the fp32 sample up to bf16 rounding: the same occupancy
    (a few cells may flip at the decoder's threshold) and latents within a few percent of their
    spread; the seed still decides the sample."""
    cfg = get_config("tiny")
    obs = primitive_scene(0).observation
    pipe = random_pipeline(cfg, steps=3)
    a = pipe.run(obs, samples=1, seed=3)[0]
    pipe.precision = "bf16"
    b = pipe.run(obs, samples=1, seed=3)[0]
    c = pipe.run(obs, samples=1, seed=3)[0]
    np.testing.assert_array_equal(b.z, c.z)  # deterministic in bf16 too
    assert (a.omega != b.omega).mean() < 0.01
    if np.array_equal(a.omega, b.omega):
        assert np.abs(a.z - b.z).mean() < 0.05 * a.z.std()
    assert b.z.dtype == np.float32 and torch.get_default_dtype() == torch.float32


def test_backend_rejects_an_unknown_precision(monkeypatch):
    from real2sim.backends.coda import CodaBackend
    from real2sim.errors import InputError

    monkeypatch.setenv("REAL2SIM_CODA_PRECISION", "half")
    with pytest.raises(InputError, match="REAL2SIM_CODA_PRECISION"):
        CodaBackend()
    monkeypatch.setenv("REAL2SIM_CODA_PRECISION", "bf16")
    assert CodaBackend().pipeline.precision == "bf16"
