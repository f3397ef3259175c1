"""Flow-matching math: path formula, solvers on a known velocity field, grounded init."""

import numpy as np
import pytest
import torch

from coda_model.errors import ConfigError
from coda_model.flows.path import FlowPath, grounded_init, seeded_noise
from coda_model.flows.solver import ODESolver

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_path_endpoints_and_velocity_is_time_derivative():
    path = FlowPath()
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(4, 3, 5, generator=g, dtype=torch.float64)
    x1 = torch.randn(4, 3, 5, generator=g, dtype=torch.float64)
    s0 = path.sample(x0, x1, torch.zeros(4, dtype=torch.float64))
    s1 = path.sample(x0, x1, torch.ones(4, dtype=torch.float64))
    torch.testing.assert_close(s0.x_t, x0)
    torch.testing.assert_close(s1.x_t, x1)
    t = torch.rand(4, generator=g, dtype=torch.float64)
    h = 1e-6
    fd = (path.sample(x0, x1, t + h).x_t - path.sample(x0, x1, t - h).x_t) / (2 * h)
    torch.testing.assert_close(path.sample(x0, x1, t).dx_t, fd, rtol=1e-6, atol=1e-6)


def test_path_conversions_round_trip():
    path = FlowPath()
    g = torch.Generator().manual_seed(1)
    x0, x1 = (
        torch.randn(2, 7, generator=g, dtype=torch.float64),
        torch.randn(2, 7, generator=g, dtype=torch.float64),
    )
    t = torch.tensor([0.2, 0.7], dtype=torch.float64)
    s = path.sample(x0, x1, t)
    torch.testing.assert_close(path.x1_from_velocity(s.x_t, s.dx_t, t), x1)
    torch.testing.assert_close(path.x0_from_velocity(s.x_t, s.dx_t, t), x0)


def test_training_target_integrates_back_to_data():
    """The exact conditional velocity (x1 - x_t) / (1 - t), the field the network learns for a
    single target, carries any start to x1 with the sampler's update."""
    x1 = torch.tensor([[1.5, -2.0, 0.25]], dtype=torch.float64)
    v = lambda x, t: (x1 - x) / (1 - t[:, None]).clamp(min=1e-9)
    x0 = torch.tensor([[0.3, 0.1, -1.0]], dtype=torch.float64)
    out = ODESolver(v).sample(x0, steps=10, method="euler")
    torch.testing.assert_close(out, x1)


@pytest.mark.parametrize("method,order", [("euler", 1), ("heun", 2)])
def test_solver_convergence_order_on_linear_field(method, order):
    """dx/dt = a x has x(1) = x0 exp(a); the error falls as steps^-order."""
    a = 1.3
    v = lambda x, t: a * x
    x0 = torch.tensor([[1.0, -0.5]], dtype=torch.float64)
    exact = x0 * np.exp(a)
    errs = [float((ODESolver(v).sample(x0, n, method) - exact).abs().max()) for n in (10, 20, 40)]
    rates = [np.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(abs(r - order) < 0.15 for r in rates), (errs, rates)


def test_time_grid_shift_and_bad_inputs():
    g = FlowPath.time_grid(8, shift=3.0)
    assert g[0] == 0 and g[-1] == 1 and torch.all(g[1:] > g[:-1])
    assert g[4] < 0.5  # more steps near the noisy end
    torch.testing.assert_close(FlowPath.time_grid(4), torch.linspace(0, 1, 5, dtype=torch.float64))
    with pytest.raises(ConfigError):
        ODESolver(lambda x, t: x).sample(torch.zeros(1, 1), 4, "rk45")


def test_grounded_init_formula_and_mask():
    g = torch.Generator().manual_seed(2)
    x_obs = torch.randn(2, 5, 3, generator=g)
    eps = torch.randn(2, 5, 3, generator=g)
    m = torch.tensor([[1, 0, 1, 0, 0], [0, 0, 0, 0, 1]], dtype=torch.bool)
    x = grounded_init(x_obs, m, eps)
    torch.testing.assert_close(x[m], x_obs[m])
    torch.testing.assert_close(x[~m], eps[~m])
    # dense layout: mask (B, 1, r, r, r) broadcast over channels
    xo, ep = torch.randn(1, 4, 2, 2, 2, generator=g), torch.randn(1, 4, 2, 2, 2, generator=g)
    md = torch.zeros(1, 1, 2, 2, 2)
    md[0, 0, 1, 0, 1] = 1
    y = grounded_init(xo, md, ep)
    torch.testing.assert_close(y[0, :, 1, 0, 1], xo[0, :, 1, 0, 1])
    torch.testing.assert_close(y[0, :, 0, 0, 0], ep[0, :, 0, 0, 0])


def test_seeded_noise_is_per_sample():
    a = seeded_noise((3, 4), [5, 6])
    b = seeded_noise((3, 4), [6])
    torch.testing.assert_close(a[1], b[0])
    assert not torch.allclose(a[0], a[1])
