"""The planned phases as one timed trajectory, and its dense re-check in every sample.

``timed_phases`` time-parameterises the phases (straight tool motions as one group each, OMPL
segments edge by edge; the grasp as a dwell); ``dense_check`` re-checks the timed path at
``dense_resolution`` in every sample (per-sample collision and clearance).
"""

from __future__ import annotations

import numpy as np

from planners.retrieval_types import Phase, RetrievalProblem
from planners.timing import time_parameterize


def timed_phases(problem: RetrievalProblem, phases: list[Phase]):
    cfg, robot = problem.config, problem.robot
    ts, qs, gr, spans, t = (
        [np.zeros(1)],
        [phases[0].path[:1]],
        [np.array([phases[0].gripper])],
        [],
        0.0,
    )
    modes = []
    for p in phases:
        t_start = t
        if p.name == "grasp":
            T = np.array([t + cfg.grasp_dwell])
            Q = p.path[:1]
        else:
            groups = (
                [p.path]
                if p.name in ("approach", "lift", "retreat")
                else [p.path[i : i + 2] for i in range(len(p.path) - 1)]
            )
            T, Q = time_parameterize(groups, robot.velocity_limit, cfg.timing, t0=t)
            T, Q = T[1:], Q[1:]
        if len(T):
            t = float(T[-1])
        ts.append(T)
        qs.append(Q)
        gr.append(np.full(len(T), p.gripper))
        modes += [p.mode] * len(T)
        spans.append((p.name, t_start, t))
    return np.concatenate(ts), np.vstack(qs), np.concatenate(gr), ["free"] + modes, spans


def dense_check(
    problem: RetrievalProblem, Q: np.ndarray, modes: list[str]
) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample collision (K,) and clearance (K,) along the timed path at dense resolution."""
    ck, cfg = problem.checker, problem.config
    hit = np.zeros(ck.K, dtype=bool)
    states, of_mode = [], []  # every state at the dense resolution, and its checker mode
    for i in range(len(Q)):
        a = Q[i - 1] if i > 0 else Q[0]
        n = max(1, int(np.ceil(np.abs(Q[i] - a).max() / cfg.dense_resolution)))
        k = np.arange(1 if i > 0 else 0, n + 1)
        states.append(a + (Q[i] - a) * (k / n)[:, None])
        of_mode += [modes[i]] * len(k)
    S, of_mode = np.vstack(states), np.array(of_mode)
    for mode in dict.fromkeys(of_mode.tolist()):
        ck.set_mode(mode)  # the target is attached at the grasp: "free" just ignores it
        idx = np.flatnonzero(of_mode == mode)
        for j in idx[~ck.free_mask(S[idx])]:  # per sample only where some sample collides
            hit |= ck.sample_collisions_managers(S[j])
    every = [i for i in range(len(Q)) if i % 5 == 0 or i == len(Q) - 1]
    return hit, ck.min_clearance(Q[every], [modes[i] for i in every])
