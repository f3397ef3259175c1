"""Physics checks: drop the scene under gravity and measure how far each object moves."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from real2sim.errors import InputError
from real2sim.sim.mjcf import anchor_name

RETAIN_TRANSLATION = 0.010  # [m]   (the paper's 10 mm)
RETAIN_ROTATION = np.deg2rad(10.0)  # [rad] (the paper's 10 degrees)


@dataclass(frozen=True)
class ObjectMotion:
    """Attributes:
    name: body name.  translation: centre-of-mass displacement [m].
    rotation: rotation angle [rad].  retained: within 10 mm and 10 degrees, and not held by
    an anchor.  anchored: held in place by an active anchor weld (``real2sim.sim.anchor``):
    it did not stay by itself, so it does not count as retained.
    """

    name: str
    translation: float
    rotation: float
    retained: bool
    anchored: bool = False


@dataclass(frozen=True)
class SettleResult:
    """Attributes: objects (per free body), duration [s], max_translation [m], finite (no NaN)."""

    objects: list[ObjectMotion]
    duration: float
    finite: bool

    @property
    def retention(self) -> float:
        """Fraction of objects retained (1.0 for a scene with no objects)."""
        return float(np.mean([o.retained for o in self.objects])) if self.objects else 1.0

    @property
    def max_translation(self) -> float:
        return max((o.translation for o in self.objects), default=0.0)


def _load(model_or_xml):
    import mujoco

    if isinstance(model_or_xml, (str, Path)):
        p = Path(model_or_xml)
        if not p.is_file():
            raise InputError(f"Scene file not found: {p}.")
        try:
            return mujoco.MjModel.from_xml_path(str(p))
        except Exception as e:  # noqa: BLE001 - MuJoCo's loader errors have no common type
            raise InputError(f"MuJoCo cannot load {p}: {e}") from None
    return model_or_xml


def free_bodies(model) -> list[int]:
    """Ids of bodies with a free joint."""
    import mujoco

    ids = []
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            ids.append(int(model.jnt_bodyid[j]))
    return ids


def settle(model_or_xml, duration: float = 2.0) -> SettleResult:
    """Simulate ``duration`` seconds of gravity from the initial state; per-object motion.

    Translation is of the body's centre of mass (``xipos``); rotation is the angle of the
    relative rotation between the initial and final body orientation. Objects held by an active
    anchor weld (``<body>_anchor``, see ``real2sim.sim.anchor``) are simulated held and reported
    ``anchored``, not retained.
    """
    import mujoco

    if not (np.isfinite(duration) and 0 < duration <= 3600):
        raise InputError(f"--duration must be positive seconds (at most 3600), got {duration}.")
    model = _load(model_or_xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    ids = free_bodies(model)
    held = {
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_EQUALITY, i)
        for i in range(model.neq)
        if model.eq_active0[i]
    }
    p0 = data.xipos[ids].copy()
    R0 = data.xmat[ids].reshape(-1, 3, 3).copy()
    steps = round(duration / model.opt.timestep)
    finite = True
    for _ in range(steps):
        mujoco.mj_step(model, data)
    if not np.isfinite(data.qpos).all():
        finite = False
    p1 = data.xipos[ids]
    R1 = data.xmat[ids].reshape(-1, 3, 3)
    out = []
    for k, b in enumerate(ids):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}"
        dt = float(np.linalg.norm(p1[k] - p0[k])) if finite else float("inf")
        Rrel = R0[k].T @ R1[k]
        ang = float(np.arccos(np.clip((np.trace(Rrel) - 1) / 2, -1, 1))) if finite else float("inf")
        anchored = anchor_name(name) in held
        out.append(
            ObjectMotion(
                name,
                dt,
                ang,
                bool(dt <= RETAIN_TRANSLATION and not anchored and ang <= RETAIN_ROTATION),
                anchored,
            )
        )
    return SettleResult(out, duration, finite)
