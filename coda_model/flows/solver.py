"""ODE solvers for the probability-flow ODE dx/dt = v(x, t) of a :class:`FlowPath`.

The network is any callable ``velocity(x, t) -> v`` with x (B, ...) and t (B,); conditioning is
bound by the caller (``functools.partial`` or a closure).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import torch

from coda_model.errors import ConfigError
from coda_model.flows.path import FlowPath

Velocity = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


class ODESolver:
    """Integrate a velocity field from t = 0 to t = 1 on the path's time grid.

    Args:
        velocity: callable (x (B, ...), t (B,)) -> (B, ...).
        path: the FlowPath whose ``time_grid`` and ``step`` define the integration.
    """

    def __init__(self, velocity: Velocity, path: FlowPath | None = None):
        self.velocity = velocity
        self.path = path or FlowPath()

    @torch.no_grad()
    def sample(
        self,
        x_init: torch.Tensor,
        steps: int,
        method: str = "euler",
        shift: float = 1.0,
        return_intermediates: bool = False,
    ):
        """Integrate from x_init at t=0 to t=1.

        Args:
            x_init: (B, ...) initial latent x_0.
            steps: number of time intervals (Euler: steps velocity evaluations, Heun: 2 * steps).
            method: "euler" (first order) or "heun" (second order, trapezoidal corrector).
            shift: time-grid shift, see :meth:`FlowPath.time_grid`.

        Returns:
            (B, ...) x at t=1, or a list of the steps + 1 states if return_intermediates.
        """
        if method not in ("euler", "heun"):
            raise ConfigError(f"Unknown ODE method {method!r}; choose 'euler' or 'heun'.")
        if steps < 1:
            raise ConfigError(f"ODE steps must be >= 1, got {steps}.")
        grid = self.path.time_grid(steps, shift).tolist()
        x = x_init
        states = [x]
        b = x.shape[0]
        for t, t_next in itertools.pairwise(grid):
            tt = torch.full((b,), t, dtype=x.dtype, device=x.device)
            v = self.velocity(x, tt)
            if method == "euler":
                x = self.path.step(x, v, t, t_next)
            else:
                x_pred = self.path.step(x, v, t, t_next)
                tn = torch.full((b,), t_next, dtype=x.dtype, device=x.device)
                v_next = self.velocity(x_pred, tn)
                x = self.path.step(x, 0.5 * (v + v_next), t, t_next)
            if return_intermediates:
                states.append(x)
        return states if return_intermediates else x
