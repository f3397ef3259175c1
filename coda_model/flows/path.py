"""The flow-matching path: the one place where the interpolation formula lives.

Convention (facebookresearch/flow_matching): time t runs from 0 (the initial latent x_0) to 1
(data x_1). The conditional optimal-transport path is

    x_t = (1 - t) * x_0 + t * x_1,        dx_t/dt = x_1 - x_0.

Training asks :meth:`FlowPath.sample` for (x_t, dx_t) and regresses the network's velocity on
dx_t; the sampler asks :meth:`FlowPath.time_grid` for its times and :meth:`FlowPath.step` for its
update, so the two can never disagree. In CODA x_0 is the grounded initial latent
``x_init = m_obs * x_obs + (1 - m_obs) * eps`` (:func:`grounded_init`), not always pure noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class PathSample:
    """One training sample of the path.

    Attributes:
        x_t: (B, ...) point on the path at time t.
        dx_t: (B, ...) target velocity d x_t / dt.
        t: (B,) times in [0, 1].
    """

    x_t: torch.Tensor
    dx_t: torch.Tensor
    t: torch.Tensor


def _expand(t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """(B,) -> (B, 1, ..., 1) broadcastable against ``like``."""
    return t.reshape(t.shape[0], *([1] * (like.dim() - 1))).to(like.dtype)


class FlowPath:
    """Conditional OT (rectified-flow) path with a logit-normal training-time density.

    Args:
        t_mean, t_std: parameters of the logit-normal density of training times
            (t = sigmoid(N(t_mean, t_std))), as in SD3 / TRELLIS.
    """

    def __init__(self, t_mean: float = 0.0, t_std: float = 1.0):
        self.t_mean = t_mean
        self.t_std = t_std

    # -- the formula -------------------------------------------------------------------------
    def sample(self, x_0: torch.Tensor, x_1: torch.Tensor, t: torch.Tensor) -> PathSample:
        """x_t and dx_t for x_0, x_1 of shape (B, ...) and t of shape (B,)."""
        tt = _expand(t, x_0)
        return PathSample(x_t=(1 - tt) * x_0 + tt * x_1, dx_t=x_1 - x_0, t=t)

    def x1_from_velocity(self, x_t: torch.Tensor, v: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Data estimate x_1 = x_t + (1 - t) v (exact for the OT path)."""
        return x_t + (1 - _expand(t, x_t)) * v

    def x0_from_velocity(self, x_t: torch.Tensor, v: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Initial-latent estimate x_0 = x_t - t v."""
        return x_t - _expand(t, x_t) * v

    def step(self, x_t: torch.Tensor, v: torch.Tensor, t: float, t_next: float) -> torch.Tensor:
        """One explicit update of the probability-flow ODE dx/dt = v from t to t_next."""
        return x_t + (t_next - t) * v

    # -- times --------------------------------------------------------------------------------
    def sample_t(
        self,
        batch: int,
        generator: torch.Generator | None = None,
        device: torch.device | str = "cpu",
    ) -> torch.Tensor:
        """(batch,) training times from the logit-normal density."""
        z = torch.randn(batch, generator=generator, device=device)
        return torch.sigmoid(self.t_mean + self.t_std * z)

    @staticmethod
    def time_grid(steps: int, shift: float = 1.0) -> torch.Tensor:
        """(steps + 1,) float64 times from 0 to 1 for the sampler.

        ``shift`` > 1 spends more steps near t = 0 (the noisy end), as TRELLIS's rescale_t:
        t' = t / (t + shift (1 - t)) applied to a uniform grid.
        """
        u = torch.linspace(0.0, 1.0, steps + 1, dtype=torch.float64)
        return u / (u + shift * (1 - u))


def grounded_init(x_obs: torch.Tensor, m_obs: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
    """Observed-surface initialisation: x_init = m_obs * x_obs + (1 - m_obs) * eps.

    Args:
        x_obs: (B, N, C) encoded partial geometry (any value where m_obs = 0).
        m_obs: (B, N) or (B, N, 1) {0, 1} mask of latent sites that hold observed points,
            broadcast across the C channels.
        eps: (B, N, C) standard-normal noise.

    Returns:
        (B, N, C) initial latent x_0 of the flow.
    """
    m = m_obs.to(eps.dtype)
    if m.dim() == eps.dim() - 1:
        m = m.unsqueeze(-1)
    return m * x_obs + (1 - m) * eps


def seeded_noise(
    shape: tuple[int, ...], seeds: list[int], device="cpu", dtype=torch.float32
) -> torch.Tensor:
    """(len(seeds), *shape) standard normal noise, sample k drawn from its own generator
    seeded with seeds[k]: a sample does not depend on what else is in the batch."""
    out = []
    for s in seeds:
        g = torch.Generator(device="cpu").manual_seed(int(s))
        out.append(torch.randn(shape, generator=g, dtype=dtype))
    return torch.stack(out).to(device)
