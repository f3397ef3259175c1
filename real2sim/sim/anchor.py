"""Objects a converted scene cannot keep at rest, and the welds that hold them where they were seen.

Every object in the photo was at rest. A reconstruction can still give one no stable footing: a
support that was never seen (a shelf board's hidden edge, a bin's rim under a leaning box), a
completed bottom that rolls, a thin visible-surface shell that topples, a convex part bulging into
an inferred support. Such an object slides off its board or falls to the floor in the first second
of simulation and is, for a policy or a planner, gone. The conversion therefore simulates the
written scene (:func:`lost_objects`) and holds each object that leaves its place by a weld
equality from the world (``<weld name="object_NN_anchor" body1="world" body2="object_NN"/>``,
see ``real2sim.sim.mjcf.add_anchor``), satisfied at the pose it was written in. The object keeps
its free joint, mass and collision geometry; a policy releases it with
``data.eq_active[model.equality("object_NN_anchor").id] = 0`` (e.g. once the gripper holds it).
``scene.json`` lists the anchored objects and how far each moved unanchored.

Anchors are chosen in rounds: a body set in motion by a falling neighbour is not itself at fault,
so each round anchors only the objects that left first (within ``AnchorConfig.window`` of the
first) and simulates again.
"""

from __future__ import annotations

import numpy as np

from real2sim.sim.config import AnchorConfig  # noqa: F401  (re-exported)


def lost_objects(
    model, duration: float = 2.0, threshold: float = 0.10, skip: frozenset = frozenset()
) -> dict[str, tuple[float, float]]:
    """Simulate ``model`` from its initial state for ``duration`` [s] under gravity.

    Returns:
        {body name: (time [s] its centre of mass first moved more than ``threshold`` [m] from
        where it started, largest displacement [m])} for the free bodies not in ``skip`` that did;
        every free body not in ``skip`` when the state becomes non-finite (at that time, with
        displacement ``inf``).
    """
    import mujoco

    from real2sim.sim.settle import free_bodies

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    ids = [
        b
        for b in free_bodies(model)
        if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) not in skip
    ]
    if not ids:
        return {}
    name = {b: mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in ids}
    p0 = data.xipos[ids].copy()
    first: dict[int, float] = {}
    peak = np.zeros(len(ids))
    steps = round(duration / model.opt.timestep)
    for k in range(steps):
        mujoco.mj_step(model, data)
        if k % 5 and k != steps - 1:
            continue
        t = (k + 1) * model.opt.timestep
        if not (np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()):
            return {name[b]: (first.get(b, t), float("inf")) for b in ids}
        disp = np.linalg.norm(data.xipos[ids] - p0, axis=1)
        peak = np.maximum(peak, disp)
        for i in np.flatnonzero(disp > threshold):
            first.setdefault(ids[i], t)
    return {name[b]: (first[b], float(peak[ids.index(b)])) for b in ids if b in first}


def next_anchors(
    lost: dict[str, tuple[float, float]], window: float, last_round: bool
) -> dict[str, float]:
    """The objects of ``lost`` (as from :func:`lost_objects`) to anchor this round: those lost
    within ``window`` [s] of the first, or all of them in the last round; {name: displacement}."""
    if not lost:
        return {}
    t0 = min(t for t, _ in lost.values())
    return {n: d for n, (t, d) in lost.items() if last_round or t <= t0 + window}
