"""MuJoCo scene assembly and settling: the settled poses are the ground truth.

Objects are free bodies with one visual mesh geom (``object_00_geom``, group 1, no contacts)
and convex collision geoms ``object_00_c00`` ... (group 3, hidden; MuJoCo collides with each
part's convex hull), mass and inertia of the true mesh (explicit inertial at the centre of
mass); environment parts are fixed boxes. The same spec is used for physics and rendering, so
lights and materials are added here too.

Body frame = object frame: ``pose`` (4, 4) maps object-frame points [m] to world points, and
``qpos`` of an object's free joint is ``(pose[:3, 3], quat(pose[:3, :3]))``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from real2sim.reconstruction import object_name
from real2sim.render import ensure_offscreen_size
from real2sim.synth.appearance import texture_image

TIMESTEP = 0.002
FRICTION = (0.9, 0.005, 0.001)  # sliding, torsional [m], rolling [m] (unused at condim 4)
CONDIM = 4  # sliding + torsional friction; condim 6 (rolling) made settling 30 % slower


@dataclass(frozen=True)
class Lighting:
    """Randomised scene lighting.

    Attributes:
        lights: tuple of (pos (3,), dir (3,), diffuse (3,), castshadow bool).
        ambient: (3,) headlight ambient; headlight: (3,) headlight diffuse.
    """

    lights: tuple
    ambient: tuple
    headlight: tuple


def sample_lighting(rng: np.random.Generator, target: np.ndarray) -> Lighting:
    """1-3 lights above the workspace, random intensities and warm/cold tints."""
    lights = []
    for k in range(int(rng.integers(1, 4))):
        az, el, d = rng.uniform(0, 2 * np.pi), rng.uniform(0.6, 1.4), rng.uniform(1.0, 2.5)
        pos = np.asarray(target) + d * np.array(
            [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
        )
        direction = np.asarray(target) - pos
        tint = np.clip(1 + rng.normal(0, 0.08, 3), 0.7, 1.2)
        lights.append(
            (
                tuple(pos),
                tuple(direction / np.linalg.norm(direction)),
                tuple(np.clip(rng.uniform(0.35, 0.85) * tint, 0, 1)),
                k == 0,
            )
        )
    amb = rng.uniform(0.15, 0.4)
    return Lighting(tuple(lights), (amb,) * 3, tuple([float(rng.uniform(0.1, 0.4))] * 3))


def pose_to_qpos(pose: np.ndarray) -> np.ndarray:
    """(4, 4) pose -> (7,) free-joint qpos (x, y, z, qw, qx, qy, qz)."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(pose[:3, :3], np.float64).reshape(-1))
    return np.concatenate([pose[:3, 3], q])


def qpos_to_pose(qpos: np.ndarray) -> np.ndarray:
    """(7,) free-joint qpos -> (4, 4) pose."""
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(qpos[3:7], np.float64))
    T = np.eye(4)
    T[:3, :3] = R.reshape(3, 3)
    T[:3, 3] = qpos[:3]
    return T


def build_spec(
    env_parts, objects, poses, lighting: Lighting | None = None, width: int = 640, height: int = 480
) -> mujoco.MjSpec:
    """Assemble the MuJoCo spec of a scene.

    Args:
        env_parts: sequence of :class:`~real2sim.synth.layouts.BoxPart`.
        objects: sequence of :class:`~real2sim.synth.objects.ObjectSpec` (or anything with
            ``mesh``, ``rgba``, ``specular``, ``shininess``, ``density``).
        poses: (n, 4, 4) initial object poses, world frame.
        lighting: lights; None = one default light.
        width, height: largest image to render [px].

    Bodies: ``object_00`` ... (free joint ``object_00_joint``, geom ``object_00_geom``), and
    environment geoms ``env_00`` ... on the world body.
    """
    spec = mujoco.MjSpec()
    spec.option.timestep = TIMESTEP
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.noslip_iterations = 5
    spec.option.impratio = 10.0  # stiffer friction: no slow creep of leaning objects
    ensure_offscreen_size(spec, width, height)
    spec.stat.extent = 2.0
    spec.stat.center = [0.0, 0.0, 0.0]
    spec.visual.map.znear = 0.005
    spec.visual.map.zfar = 5.0
    spec.visual.quality.shadowsize = 2048
    lighting = lighting or Lighting(
        (((0.0, 0.0, 2.0), (0.0, 0.0, -1.0), (0.6,) * 3, True),), (0.25,) * 3, (0.3,) * 3
    )
    spec.visual.headlight.ambient = list(lighting.ambient)
    spec.visual.headlight.diffuse = list(lighting.headlight)
    spec.visual.headlight.specular = [0.1, 0.1, 0.1]
    for pos, direction, diffuse, shadow in lighting.lights:
        spec.worldbody.add_light(
            pos=list(pos),
            dir=list(direction),
            diffuse=list(diffuse),
            specular=[0.3, 0.3, 0.3],
            castshadow=bool(shadow),
        )
    textures: dict = {}
    for p in env_parts:
        g = spec.worldbody.add_geom(
            name=p.name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=list(p.center),
            size=list(p.half),
            rgba=list(p.rgba),
            friction=list(FRICTION),
            condim=CONDIM,
        )
        tex = getattr(p, "texture", None)
        if tex is not None:
            key = tuple(tex[:1]) + tuple(
                tuple(x) if isinstance(x, (list, tuple)) else x for x in tex[1:]
            )
            if key not in textures:
                textures[key] = _add_texture(spec, f"envtex_{len(textures):02d}", key)
            g.material = textures[key]
            g.rgba = [1.0, 1.0, 1.0, 1.0]
    for i, (o, pose) in enumerate(zip(objects, poses)):
        name = object_name(i)
        spec.add_mesh(
            name=f"{name}_mesh",
            uservert=np.asarray(o.mesh.vertices, np.float32).reshape(-1).tolist(),
            userface=np.asarray(o.mesh.faces, np.int32).reshape(-1).tolist(),
        )
        spec.add_material(
            name=f"{name}_mat", rgba=list(o.rgba), specular=o.specular, shininess=o.shininess
        )
        qp = pose_to_qpos(np.asarray(pose))
        body = spec.worldbody.add_body(name=name, pos=qp[:3].tolist(), quat=qp[3:].tolist())
        body.add_freejoint(name=f"{name}_joint")
        mass, inertia = mass_properties(o.mesh, o.density)
        body.explicitinertial = True
        body.mass = mass
        body.ipos = o.mesh.center_mass.tolist()
        body.fullinertia = inertia
        body.add_geom(
            name=f"{name}_geom",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=f"{name}_mesh",
            material=f"{name}_mat",
            group=1,
            contype=0,
            conaffinity=0,
            density=0,
        )
        parts = getattr(o, "parts", None) or (np.asarray(o.mesh.vertices),)
        for j, pts in enumerate(parts):
            spec.add_mesh(
                name=f"{name}_c{j:02d}_mesh",
                uservert=np.asarray(pts, np.float32).reshape(-1).tolist(),
            )
            body.add_geom(
                name=f"{name}_c{j:02d}",
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=f"{name}_c{j:02d}_mesh",
                group=3,
                density=0,
                friction=list(FRICTION),
                condim=CONDIM,
                rgba=list(o.rgba),
            )
    return spec


def _add_texture(spec: mujoco.MjSpec, name: str, texture: tuple) -> str:
    """Add a procedural 2-D texture and its material; returns the material name."""
    img = texture_image(texture)
    t = spec.add_texture(
        name=name,
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        width=img.shape[1],
        height=img.shape[0],
        nchannel=3,
    )
    t.data = img.tobytes()
    rep = float(texture[3])
    m = spec.add_material(
        name=name, texrepeat=[rep, rep], texuniform=True, specular=0.2, shininess=0.2
    )
    tx = list(m.textures)
    tx[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = name
    m.textures = tx
    return name


def mass_properties(mesh, density: float) -> tuple[float, list]:
    """Mass [kg] and full inertia about the centre of mass [kg m^2] (ixx, iyy, izz, ixy, ixz, iyz)
    of a watertight mesh of uniform ``density`` [kg/m^3]."""
    mass = float(density * mesh.volume)
    inertia = np.asarray(mesh.moment_inertia) * density  # trimesh: unit density, about COM
    return mass, [
        float(inertia[0, 0]),
        float(inertia[1, 1]),
        float(inertia[2, 2]),
        float(inertia[0, 1]),
        float(inertia[0, 2]),
        float(inertia[1, 2]),
    ]


def object_poses(model: mujoco.MjModel, data: mujoco.MjData, n: int) -> np.ndarray:
    """(n, 4, 4) current poses of ``object_00`` ... ``object_{n-1}``."""
    out = np.zeros((n, 4, 4))
    for i in range(n):
        adr = model.jnt_qposadr[model.joint(f"{object_name(i)}_joint").id]
        out[i] = qpos_to_pose(data.qpos[adr : adr + 7])
    return out


def max_speeds(data: mujoco.MjData) -> tuple[float, float]:
    """(max linear [m/s], max angular [rad/s]) over all free bodies."""
    if data.qvel.size == 0:
        return 0.0, 0.0
    v = data.qvel.reshape(-1, 6)
    return (
        float(np.linalg.norm(v[:, :3], axis=1).max()),
        float(np.linalg.norm(v[:, 3:], axis=1).max()),
    )


def settle(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    max_time: float = 4.0,
    speed: float = 0.002,
    ang_speed: float = 0.03,
    min_time: float = 0.5,
) -> tuple[bool, float]:
    """Simulate until every body is slower than ``speed`` [m/s] and ``ang_speed`` [rad/s]
    at two consecutive checks 0.05 s apart.

    Returns:
        (settled, simulated time [s]).
    """
    chunk = max(1, round(0.05 / model.opt.timestep))
    t = 0.0
    calm = 0
    while t < max_time:
        mujoco.mj_step(model, data, nstep=chunk)
        t += chunk * model.opt.timestep
        lin, ang = max_speeds(data)
        calm = calm + 1 if (lin < speed and ang < ang_speed) else 0
        if t >= min_time and calm >= 2:
            return True, t
    return False, t


def max_penetration(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Deepest contact penetration [m] (>= 0) in the current state."""
    mujoco.mj_forward(model, data)
    if data.ncon == 0:
        return 0.0
    return float(max(0.0, -min(c.dist for c in data.contact[: data.ncon])))


def displacement_after(
    model: mujoco.MjModel, data: mujoco.MjData, n: int, duration: float = 1.0, meshes=None
) -> tuple[np.ndarray, np.ndarray]:
    """Simulate ``duration`` [s] more and measure how far each object moved.

    Args:
        meshes: optional object-frame meshes; then the first result is the largest
            displacement of any mesh vertex [m] (rotation included), else of the body origin.

    Returns:
        (n,) displacement [m], (n,) rotation angle [rad]. ``data`` is advanced in place.
    """
    before = object_poses(model, data, n)
    mujoco.mj_step(model, data, nstep=round(duration / model.opt.timestep))
    after = object_poses(model, data, n)
    trans = np.linalg.norm(after[:, :3, 3] - before[:, :3, 3], axis=1)
    if meshes is not None:
        for i, m in enumerate(meshes):
            v = np.asarray(m.vertices)
            pb = v @ before[i, :3, :3].T + before[i, :3, 3]
            pa = v @ after[i, :3, :3].T + after[i, :3, 3]
            trans[i] = np.linalg.norm(pa - pb, axis=1).max()
    rel = np.einsum("nji,njk->nik", before[:, :3, :3], after[:, :3, :3])
    ang = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    return trans, ang
