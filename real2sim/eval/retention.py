"""Pose retention under gravity (paper, Table I "Pose ret.").

Protocol: the reconstructed scene (environment fixed, objects free, convex collision geometry) is
simulated for 2 s under gravity in MuJoCo; an object is retained when its centre of mass moves at
most 10 mm and it rotates at most 10 degrees. Retention is the fraction of evaluated objects that
are retained.

The scene is built by the same conversion every user gets (``real2sim.sim.build_sim_scene``) and
simulated by ``real2sim.sim.settle.settle``; this module only selects the evaluated objects. Where
the conversion package is not importable (a partial checkout), :func:`settle_model` measures the
same quantities on any compiled model whose movable objects have free joints.

Which objects are "evaluated" (the paper does not say; see :func:`retention_fraction`): the
predicted objects matched to a reference target. Retention over all predicted objects is reported
beside it in the JSON.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from real2sim.errors import ConversionError

log = logging.getLogger(__name__)

MAX_TRANSLATION = 0.010
"""Retention limit on centre-of-mass translation [m]."""
MAX_ROTATION = np.deg2rad(10.0)
"""Retention limit on rotation [rad]."""


@dataclass(frozen=True)
class ObjectSettle:
    """How one free object moved during settling.

    Attributes:
        name: body name (``object_00``...). translation: COM displacement [m].
        rotation: rotation angle [rad]. retained: within both limits.
    """

    name: str
    translation: float
    rotation: float
    retained: bool


def is_retained(translation: float, rotation: float) -> bool:
    """The paper's criterion: translation <= 10 mm and rotation <= 10 degrees (inclusive)."""
    return bool(translation <= MAX_TRANSLATION + 1e-12 and rotation <= MAX_ROTATION + 1e-12)


def _quat_angle(q0: np.ndarray, q1: np.ndarray) -> float:
    """Rotation angle [rad] between two unit quaternions (w, x, y, z)."""
    d = abs(float(np.dot(q0 / np.linalg.norm(q0), q1 / np.linalg.norm(q1))))
    return float(2.0 * np.arccos(min(1.0, d)))


def settle_model(model, duration: float = 2.0) -> list[ObjectSettle]:
    """Simulate a compiled ``mujoco.MjModel`` for ``duration`` [s]; measure each free body.

    The COM is the body's ``xipos`` (world frame), the orientation its ``xquat``; bodies without
    a free joint (the environment) are fixed and not reported.
    """
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    bodies = [
        int(model.jnt_bodyid[j])
        for j in range(model.njnt)
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
    ]
    p0 = {b: data.xipos[b].copy() for b in bodies}
    q0 = {b: data.xquat[b].copy() for b in bodies}
    n = round(duration / model.opt.timestep)
    for _ in range(n):
        mujoco.mj_step(model, data)
    out = []
    for b in bodies:
        t = float(np.linalg.norm(data.xipos[b] - p0[b]))
        r = _quat_angle(q0[b], data.xquat[b])
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}"
        out.append(ObjectSettle(name, t, r, is_retained(t, r)))
    return out


def settle_reconstruction(
    recon, duration: float = 2.0, sim_config=None, timings: dict | None = None
) -> list[ObjectSettle]:
    """Convert a :class:`~real2sim.reconstruction.Reconstruction` and settle it.

    Uses ``real2sim.sim.convert.build_sim_scene`` (repair, convex decomposition, environment
    fixed, objects free; body names are the reconstruction's object names; default
    ``SimConfig(workers=1, anchor=AnchorConfig(enabled=False))``, decomposition in this process,
    no object held by an anchor weld) and
    ``real2sim.sim.settle.settle``. The conversion's temporary bundle is removed afterwards.

    Args:
        timings: if given, receives the conversion's stage timings as ``sim.<stage>`` [s].

    Raises:
        ConversionError: the conversion package is missing or the scene does not compile.
    """
    try:
        from real2sim.sim.convert import build_sim_scene
    except ImportError as e:  # pragma: no cover - depends on the checkout
        raise ConversionError(
            f"Pose retention needs real2sim.sim.convert.build_sim_scene, which could not be "
            f"imported ({e}); install the full package."
        ) from e
    if sim_config is None:
        from real2sim.sim.anchor import AnchorConfig
        from real2sim.sim.convert import SimConfig

        # One process: forking a decomposition pool from a process that already runs threads
        # (progress bar, BLAS, GL) deadlocked in our runs; CoACD's output does not depend on it.
        # No anchors: they hold in place exactly the objects this metric finds not retained.
        sim_config = SimConfig(workers=1, anchor=AnchorConfig(enabled=False))
    scene = build_sim_scene(recon, sim_config)
    try:
        if timings is not None:
            timings.update({f"sim.{k}": float(v) for k, v in scene.timings.items()})
        return settle_compiled(scene.model, duration)
    finally:
        scene.cleanup()


def settle_compiled(model, duration: float = 2.0) -> list[ObjectSettle]:
    """Settle a compiled model with ``real2sim.sim.settle.settle``.

    Falls back to :func:`settle_model` where the conversion package is missing.
    """
    try:
        from real2sim.sim.settle import settle
    except ImportError:
        log.warning("real2sim.sim.settle is not importable; using the evaluation's own settling.")
        return settle_model(model, duration)
    res = settle(model, duration=duration)
    return [
        ObjectSettle(
            o.name,
            float(o.translation),
            float(o.rotation),
            is_retained(float(o.translation), float(o.rotation)),
        )
        for o in res.objects
    ]


def retention_fraction(settled: list[ObjectSettle], names: list[str] | None = None) -> float:
    """Fraction of retained objects among ``names`` (all settled objects if None).

    Names that did not settle (absent from ``settled``) count as not retained. Returns NaN for
    an empty selection.
    """
    by = {o.name: o for o in settled}
    sel = list(by) if names is None else list(names)
    if not sel:
        return float("nan")
    return float(np.mean([bool(by[n].retained) if n in by else False for n in sel]))
