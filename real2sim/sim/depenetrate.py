"""Initial overlaps between bodies of a compiled scene, pushed apart before the scene is written.

The convex parts of two neighbouring reconstructions can overlap although their meshes do not
(a convex hull bulges over a concavity; the Voronoi gap between neighbours is 6 mm). MuJoCo
resolves an initial penetration of depth p within about one contact time constant (0.02 s), so a
3 cm overlap throws a light object at ~1.5 m/s out of the scene, and it hits its neighbours.
This module moves free bodies out of such overlaps with each other by translation only, as a
scene import would, and reports how far each moved; MuJoCo has no such step of its own.

Only overlaps between two free bodies are resolved. Objects overlapping the fixed environment are
left to MuJoCo: there the push would follow the contact normals of the environment's parts, and
for objects standing a voxel deep in a support made of boxes (CODA's environment) those point
sideways as often as up; pushing them moved them off their supports (measured on the fixed
evaluation set: CODA's pose retention fell from 0.67 to 0.49).

A push never drives a body into the environment: a body touching a fixed part (within
``touch``) is blocked along that part's contact normal, and its share of the push goes to the
other body; when both are blocked, each moves only along its free directions (the push's
component into the environment removed). Without this, a small object overlapping the floor of a
bin (a free body) was pushed 3-5 cm down into the table and fell through it (5 of the 8 container
scenes that failed the soak).

A body standing on a fixed part (touching it, the part's normal within 45 degrees of +z) is
never moved: where it overlaps a body that does not stand, that body takes the whole push; an
overlap between two standing bodies is left to MuJoCo. Pushing standing bodies apart made them
either hang or drift: measured on a coda reconstruction of a fixed-set table (table scene 2, view 0), the push
lifted 10 solid bodies by 0.4-1.3 cm out of their neighbours' convex parts, and they fell 4-7 mm
in the first 0.03 s (fixed-set retention 0.762, 0.803 without the step); pushed only along the
support instead, bodies on the real UCN frames slid up to 4.6 cm from where the camera saw them
(scene input-view F@5 0.875, against 0.932 with standing bodies left in place). MuJoCo's soft
contact resolves an overlap between two standing bodies without either leaving its place by
much (fixed-set retention 0.789 this way; docs/RESULTS.md, fifteenth session).

``separation(model)`` iterates: compute the contacts (``mj_forward``), and for every free-free
contact deeper than ``tolerance`` move both bodies apart along the contact normal by the
penetration depth, shared by inverse mass among the bodies free to move that way (a body takes,
per axis, the largest push any of its contacts asks for); stop when no contact is deeper than
``tolerance`` or after ``max_iter`` rounds.
"""

from __future__ import annotations

import copy
import logging

import numpy as np

log = logging.getLogger(__name__)


def separation(
    model,
    tolerance: float = 0.002,
    max_iter: int = 30,
    max_move: float = 0.05,
    touch: float = 0.005,
) -> dict[str, np.ndarray]:
    """Translations that push overlapping free bodies apart.

    Args:
        model: compiled ``mujoco.MjModel`` (not modified).
        tolerance: penetration depth left alone [m] (MuJoCo resolves it gently).
        max_iter: rounds at most.
        max_move: no body moves farther than this in total [m]; deeper overlaps are a
            reconstruction error that moving cannot repair (left as they are, and logged).
        touch: a body within this distance of a fixed part [m] is not pushed towards it, and
            not moved at all when the part supports it from below.

    Returns:
        {body name: (3,) float64 translation [m], world frame} for every body that moved.
        Overlaps with fixed bodies are ignored.
    """
    import mujoco

    from real2sim.sim.settle import free_bodies

    free = free_bodies(model)
    if not free:
        return {}
    model = copy.deepcopy(model)  # wider margins: report the environment within ``touch``
    model.geom_margin[:] = np.maximum(model.geom_margin, touch)
    data = mujoco.MjData(model)
    qadr = {b: model.jnt_qposadr[model.body_jntadr[b]] for b in free}
    inv_mass = {b: 1.0 / max(model.body_mass[b], 1e-9) for b in free}
    start = {b: data.qpos[qadr[b] : qadr[b] + 3].copy() for b in free}
    for _ in range(max_iter):
        mujoco.mj_forward(model, data)
        contacts = [
            (c, int(model.geom_bodyid[c.geom1]), int(model.geom_bodyid[c.geom2]))
            for c in data.contact[: data.ncon]
        ]
        # per free body, the normals (unit, pointing into the body) of fixed parts it touches
        walls: dict[int, list[np.ndarray]] = {}
        for c, b1, b2 in contacts:
            if c.dist < touch and (b1 in inv_mass) != (b2 in inv_mass):
                n = np.asarray(c.frame[:3], np.float64)  # from geom1 towards geom2
                walls.setdefault(b2 if b2 in inv_mass else b1, []).append(
                    n if b2 in inv_mass else -n
                )
        push: dict[int, np.ndarray] = {}
        for c, b1, b2 in contacts:
            depth = -float(c.dist)
            if depth <= tolerance or b1 not in inv_mass or b2 not in inv_mass:
                continue  # only free-free overlaps (see the module docstring)
            n = np.asarray(c.frame[:3], np.float64)
            dirs = {b1: -n, b2: n}
            stands = {b: _standing(walls.get(b, ())) for b in dirs}
            if all(stands.values()):
                continue  # two standing bodies: left to MuJoCo (see the module docstring)
            w = {
                b: 0.0 if stands[b] or _blocked(walls.get(b, ()), dirs[b]) else inv_mass[b]
                for b in dirs
            }
            project = sum(w.values()) == 0.0
            if project:  # both blocked: each moves along its free directions only
                w = {b: 0.0 if stands[b] else inv_mass[b] for b in dirs}
            total = sum(w.values())
            for b, d in dirs.items():
                if w[b] == 0.0:
                    continue
                step = d * depth * w[b] / total
                if project:
                    step = _free_part(step, walls.get(b, ()))
                cur = push.setdefault(b, np.zeros(3))
                # per axis the largest push asked for (several contacts on one face agree)
                bigger = np.abs(step) > np.abs(cur)
                cur[bigger] = step[bigger]
        if not any(np.any(dx != 0.0) for dx in push.values()):
            break  # nothing deeper than the tolerance, or nothing free to move
        for b, dx in push.items():
            p = data.qpos[qadr[b] : qadr[b] + 3]
            total = p + dx - start[b]
            if np.linalg.norm(total) > max_move:
                continue
            data.qpos[qadr[b] : qadr[b] + 3] = p + dx
    moved = {}
    for b in free:
        dx = data.qpos[qadr[b] : qadr[b] + 3] - start[b]
        if np.linalg.norm(dx) > 1e-6:
            moved[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)] = dx.copy()
    return moved


def _blocked(normals, direction: np.ndarray, cos: float = 0.2) -> bool:
    """Whether moving along ``direction`` (unit) goes into a touched fixed part (``normals``:
    unit, pointing out of the part)."""
    return any(float(direction @ m) < -cos for m in normals)


def _standing(normals, cos: float = np.cos(np.pi / 4)) -> bool:
    """Whether a body stands on a fixed part it touches (``normals``: unit, pointing out of the
    touched parts; a support's is within 45 degrees of +z)."""
    return any(m[2] >= cos for m in normals)


def _free_part(step: np.ndarray, normals) -> np.ndarray:
    """``step`` without its components into the touched fixed parts."""
    out = step.copy()
    for m in normals:
        into = float(out @ m)
        if into < 0:
            out -= into * m
    return out
