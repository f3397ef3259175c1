"""One physically settled scene: environment, objects, settled poses (the ground truth).

``generate_scene(config, index, seed)`` is deterministic in ``(seed, index)``: attempt ``k``
draws everything from ``np.random.default_rng(SeedSequence([seed, index, k]))``. A draw is
rejected and redrawn (next ``k``) when

* it does not settle within ``config.settle_time_max`` (speeds above ``config.settle_speed``),
* an object is ejected (left the support regions / fell off the table or shelf),
* contacts interpenetrate by more than ``MAX_PENETRATION``,
* or the model rebuilt from the settled poses (as the ground truth is stored) still moves an
  object, after ``REPLAY_ROUNDS`` rounds of adopting the replayed poses, by more than
  ``REST_TRANSLATION`` (any mesh vertex) or ``REST_ROTATION`` in a further 1 s.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from real2sim.errors import Real2SimError
from real2sim.synth.config import SynthConfig
from real2sim.synth.layouts import LAYOUTS, Environment, make_environment
from real2sim.synth.mesh_library import MeshLibrary
from real2sim.synth.objects import sample_objects
from real2sim.synth.physics import (
    Lighting,
    build_spec,
    displacement_after,
    max_penetration,
    object_poses,
    sample_lighting,
    settle,
)
from real2sim.synth.placement import place_objects

log = logging.getLogger(__name__)

MAX_PENETRATION = 0.003  # [m]
REST_TRANSLATION = 0.001  # [m] largest vertex displacement in 1 s after rebuilding (tests: 2 mm)
REST_ROTATION = 0.02  # [rad]
EJECT_MARGIN = 0.06  # [m] beyond a placement rectangle (Region.keep_bounds)
REPLAY_ROUNDS = 3


class SceneRejected(Real2SimError):
    """Every attempt for one scene index was rejected."""


@dataclass(frozen=True)
class SettledScene:
    """A settled scene, world frame, metres.

    Attributes:
        index: scene index in the run; seed: run seed; attempt: accepted attempt k.
        layout: "table" | "shelf" | "container".
        env: the environment.
        objects: object specs, ``object_00`` = objects[0], ...
        poses: (n, 4, 4) settled poses (object frame -> world).
        lighting: scene lights.
        info: settling time, rejections by reason.
    """

    index: int
    seed: int
    attempt: int
    layout: str
    env: Environment
    objects: tuple
    poses: np.ndarray
    lighting: Lighting
    info: dict = field(default_factory=dict)

    def spec(self, width: int, height: int) -> mujoco.MjSpec:
        """MuJoCo spec of the settled scene (objects at their settled poses)."""
        return build_spec(self.env.parts, self.objects, self.poses, self.lighting, width, height)

    def world_meshes(self) -> list:
        """World-frame trimesh of each object (``object_00`` first)."""
        out = []
        for o, T in zip(self.objects, self.poses):
            m = o.mesh.copy()
            m.apply_transform(T)
            out.append(m)
        return out


def _as_stored(mesh, pose: np.ndarray):
    """Object-frame mesh as read back from the float32 world-frame PLY of the ground truth."""
    m = mesh.copy()
    m.apply_transform(pose)
    m.vertices = np.asarray(m.vertices, np.float32).astype(np.float64)
    m.apply_transform(np.linalg.inv(pose))
    return m


def _ejected(env: Environment, objects, poses, region_of) -> list[int]:
    bad = []
    zmin_all = min(r.z for r in env.regions)
    for i, (o, T) in enumerate(zip(objects, poses)):
        v = np.asarray(o.mesh.vertices) @ T[:3, :3].T + T[:3, 3]
        c = v.mean(0)
        inside = any(
            (c[:2] >= r.keep_bounds(EJECT_MARGIN)[0]).all()
            and (c[:2] <= r.keep_bounds(EJECT_MARGIN)[1]).all()
            and v[:, 2].min() >= r.z - 0.01
            for r in env.regions
        )
        if not inside or v[:, 2].min() < zmin_all - 0.01:
            bad.append(i)
    return bad


def _try_once(
    config: SynthConfig, rng: np.random.Generator, library: MeshLibrary | None, reasons: dict
):
    layout = config.layout if config.layout != "mixed" else LAYOUTS[int(rng.integers(3))]
    env = make_environment(layout, rng, config.workspace_size)
    n = int(rng.integers(config.min_objects, config.max_objects + 1))
    max_ext = min(r.max_height for r in env.regions) * 0.95
    objs = sample_objects(
        n + 3, config.families, config.split, rng, library, config.mesh_fraction, max_ext
    )
    poses, kept, region_of = place_objects([o.mesh for o in objs], env.regions, rng)
    if len(kept) < config.min_objects:
        reasons["no_room"] = reasons.get("no_room", 0) + 1
        return None
    kept, poses, region_of = kept[:n], poses[:n], region_of[:n]
    objs = [objs[i] for i in kept]
    lighting = sample_lighting(rng, np.asarray(env.view_target))
    spec = build_spec(env.parts, objs, poses, lighting, 64, 64)
    model = spec.compile()
    data = mujoco.MjData(model)
    ok, t = settle(model, data, config.settle_time_max, config.settle_speed)
    if not ok:
        reasons["not_settled"] = reasons.get("not_settled", 0) + 1
        return None
    settled = object_poses(model, data, len(objs))
    if _ejected(env, objs, settled, region_of):
        reasons["ejected"] = reasons.get("ejected", 0) + 1
        return None
    # Rebuild from the stored poses (zero velocity) and float32 world meshes, exactly as the
    # ground truth is replayed (ground_truth.scene_spec); if objects still creep, adopt the
    # poses after that second and replay again (a few rounds).
    for _ in range(REPLAY_ROUNDS):
        replay = [
            replace(
                o,
                mesh=_as_stored(o.mesh, T),
                parts=tuple(np.asarray(p, np.float32).astype(np.float64) for p in o.parts),
            )
            for o, T in zip(objs, settled)
        ]
        model2 = build_spec(env.parts, replay, settled, lighting, 64, 64).compile()
        data2 = mujoco.MjData(model2)
        if max_penetration(model2, data2) > MAX_PENETRATION:
            reasons["penetration"] = reasons.get("penetration", 0) + 1
            return None
        trans, ang = displacement_after(model2, data2, len(objs), 1.0, [o.mesh for o in replay])
        if trans.max() <= REST_TRANSLATION and ang.max() <= REST_ROTATION:
            break
        settled = object_poses(model2, data2, len(objs))
        t += 1.0
        if _ejected(env, objs, settled, region_of):
            reasons["ejected"] = reasons.get("ejected", 0) + 1
            return None
    else:
        reasons["unstable"] = reasons.get("unstable", 0) + 1
        return None
    return layout, env, objs, settled, lighting, t


def generate_scene(
    config: SynthConfig, index: int, seed: int, library: MeshLibrary | None = None
) -> SettledScene:
    """Draw, settle and validate scene ``index`` of a run with ``seed``.

    Raises:
        SceneRejected: all ``config.max_attempts`` draws were rejected (reasons in the message).
    """
    reasons: dict = {}
    for k in range(config.max_attempts):
        rng = np.random.default_rng(np.random.SeedSequence([seed, index, k]))
        res = _try_once(config, rng, library, reasons)
        if res is None:
            continue
        layout, env, objs, poses, lighting, t = res
        log.debug("scene %d (seed %d): attempt %d accepted, rejections %s", index, seed, k, reasons)
        return SettledScene(
            index,
            seed,
            k,
            layout,
            env,
            tuple(objs),
            poses,
            lighting,
            {"settle_time": t, "rejections": dict(reasons)},
        )
    raise SceneRejected(
        f"scene {index} (seed {seed}): all {config.max_attempts} attempts rejected: {reasons}"
    )
