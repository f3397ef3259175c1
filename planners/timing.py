"""Time parameterisation of joint-space polylines within velocity and acceleration limits.

Each segment (or each "smooth" group of segments, e.g. a dense Cartesian approach) is followed
with a trapezoidal speed profile along its own path parameter, stopping at the corners between
groups, so the timed motion stays exactly on the validated polyline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TimingConfig:
    """velocity_scale, acceleration [rad/s^2] per joint (scalar), output step dt [s]."""

    velocity_scale: float = 0.5
    acceleration: float = 2.0
    dt: float = 0.02


def _trapezoid(L: float, v: float, a: float) -> tuple[float, callable]:
    """Duration [s] and s(t) for distance L with peak speed v and acceleration a (rest to rest)."""
    if L <= 0:
        return 0.0, lambda t: 0.0
    ta = v / a
    if a * ta * ta >= L:  # triangular profile
        ta = np.sqrt(L / a)
        T = 2 * ta

        def s(t):
            t = np.clip(t, 0, T)
            return 0.5 * a * t * t if t <= ta else L - 0.5 * a * (T - t) ** 2

        return T, s
    tc = (L - a * ta * ta) / v
    T = 2 * ta + tc

    def s(t):
        t = np.clip(t, 0, T)
        if t <= ta:
            return 0.5 * a * t * t
        if t <= ta + tc:
            return 0.5 * a * ta * ta + v * (t - ta)
        return L - 0.5 * a * (T - t) ** 2

    return T, s


def time_parameterize(
    groups: list[np.ndarray],
    vmax: np.ndarray,
    config: TimingConfig = TimingConfig(),
    t0: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Times and positions sampled every ``dt`` along consecutive polylines.

    Args:
        groups: list of (M_i, n) polylines; each one is timed with one trapezoid along its
            arc length (rest to rest), consecutive groups share their end/start point.
        vmax: (n,) joint velocity limits [rad/s]; scaled by ``velocity_scale``.
        config: timing settings.
        t0: start time [s].

    Returns:
        times (T,) [s] and positions (T, n), including every group's end point; joint speeds stay
        within ``velocity_scale * vmax`` and accelerations along the path within ``acceleration``.
    """
    vmax = np.asarray(vmax, np.float64) * config.velocity_scale
    ts, qs = [t0], [np.asarray(groups[0][0], np.float64)]
    t = t0
    for P in groups:
        P = np.asarray(P, np.float64)
        if len(P) < 2:
            continue
        d = np.diff(P, axis=0)
        seg = np.linalg.norm(d, axis=1)
        keep = seg > 1e-12
        if not keep.any():
            continue
        d, seg = d[keep], seg[keep]
        P = np.vstack([P[:1], P[1:][keep]])
        u = np.abs(d) / seg[:, None]  # |dq/ds| per segment
        v = float(np.min(vmax[None] / np.maximum(u, 1e-12)))
        a = float(config.acceleration / np.max(u))
        cum = np.r_[0, np.cumsum(seg)]
        T, s_of_t = _trapezoid(cum[-1], v, a)
        n = max(1, int(np.ceil(T / config.dt)))
        for k in range(1, n + 1):
            tk = T * k / n
            s = s_of_t(tk)
            i = min(np.searchsorted(cum, s, side="right") - 1, len(seg) - 1)
            q = P[i] + d[i] * ((s - cum[i]) / seg[i])
            ts.append(t + tk)
            qs.append(q)
        qs[-1] = P[-1]
        t += T
    return np.array(ts), np.array(qs)
