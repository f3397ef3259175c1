"""FCL collision worlds built from exactly the collision geoms of a compiled MuJoCo model.

A geom is a collision geom when ``contype | conaffinity != 0`` (docs/CONTRACTS.md). Mesh geoms
become ``fcl.Convex`` hulls of ``model.mesh_vert`` (MuJoCo collides meshes as their convex hulls,
so both sides see the same shape); primitives map to the FCL primitive of the same size.
Poses come from ``data.geom_xpos`` / ``geom_xmat`` after ``mj_forward`` at the model's qpos0
(world frame, metres). Geoms of robot bodies (names starting with a robot prefix) are skipped.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planners.errors import PlanningError, TargetError
from planners.geometry import convex_from_vertices, padded_vertices

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SceneGeom:
    """One static collision geometry of a scene, world frame.

    Attributes:
        name: MuJoCo geom name (``env_00_c00``, ``object_03_c01``, or ``geom<i>`` when unnamed).
        body: name of the top-level body it belongs to (``env_00``, ``object_03``).
        pose: (4, 4) geom-to-world transform.
        kind: MuJoCo geom type name ("box", "mesh", ...).
        geometry: the ``fcl.CollisionGeometry`` in the geom frame.
        vertices: (N, 3) hull vertices in the geom frame for meshes/boxes (for grasps, AABBs).
    """

    name: str
    body: str
    pose: np.ndarray
    kind: str
    geometry: object
    vertices: np.ndarray

    def world_vertices(self) -> np.ndarray:
        """(N, 3) vertices in the world frame."""
        return self.vertices @ self.pose[:3, :3].T + self.pose[:3, 3]


def _root_body_name(model, body_id: int) -> str:
    import mujoco

    while model.body_parentid[body_id] != 0:
        body_id = model.body_parentid[body_id]
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body_id) or f"body{body_id}"


def _box_vertices(half: np.ndarray) -> np.ndarray:
    s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
    return s * half


def scene_geoms(model, skip_prefixes: tuple[str, ...] = ("panda_", "robot_")) -> list[SceneGeom]:
    """Every collision geom of a compiled ``mujoco.MjModel`` as a ``SceneGeom`` (qpos0 poses)."""
    import fcl
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    T = mujoco.mjtGeom
    out = []
    for i in range(model.ngeom):
        if (model.geom_contype[i] | model.geom_conaffinity[i]) == 0:
            continue
        body = _root_body_name(model, model.geom_bodyid[i])
        if model.geom_bodyid[i] != 0 and body.startswith(skip_prefixes):
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) or f"geom{i}"
        if model.geom_bodyid[i] == 0:
            body = "world"
        pose = np.eye(4)
        pose[:3, :3] = data.geom_xmat[i].reshape(3, 3)
        pose[:3, 3] = data.geom_xpos[i]
        t, s = int(model.geom_type[i]), model.geom_size[i].astype(np.float64)
        if t == T.mjGEOM_BOX:
            geom, verts = fcl.Box(*(2 * s)), _box_vertices(s)
        elif t == T.mjGEOM_SPHERE:
            geom, verts = fcl.Sphere(s[0]), _box_vertices(np.full(3, s[0]))
        elif t == T.mjGEOM_CYLINDER:
            geom, verts = fcl.Cylinder(s[0], 2 * s[1]), _box_vertices(np.array([s[0], s[0], s[1]]))
        elif t == T.mjGEOM_CAPSULE:
            geom, verts = (
                fcl.Capsule(s[0], 2 * s[1]),
                _box_vertices(np.array([s[0], s[0], s[1] + s[0]])),
            )
        elif t == T.mjGEOM_ELLIPSOID:
            geom, verts = fcl.Ellipsoid(*s), _box_vertices(s)
        elif t == T.mjGEOM_PLANE:
            # an infinite plane through the geom origin with normal +z of the geom frame
            n = pose[:3, 2]
            geom = fcl.Halfspace(n, float(n @ pose[:3, 3]))
            pose = np.eye(4)
            verts = np.zeros((0, 3))
        elif t == T.mjGEOM_MESH:
            m = model.geom_dataid[i]
            adr, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
            geom, verts = convex_from_vertices(model.mesh_vert[adr : adr + nv].astype(np.float64))
        else:
            raise PlanningError(
                f"Geom {name!r} has type {mujoco.mjtGeom(t).name}, which the FCL world does not support "
                "(supported: box, sphere, cylinder, capsule, ellipsoid, plane, mesh)."
            )
        out.append(SceneGeom(name, body, pose, mujoco.mjtGeom(t).name[7:].lower(), geom, verts))
    return out


@dataclass(frozen=True)
class SceneSample:
    """One scene sample: its file, its collision geoms, the names of its free objects, and the
    compiled model they came from (``load_scene``: ``collision_model``, whose visual-only meshes
    are placeholders; the planners read no visual geometry from it)."""

    path: str
    geoms: tuple[SceneGeom, ...]
    objects: tuple[str, ...]
    model: object

    def object_geoms(self, name: str) -> list[SceneGeom]:
        return [g for g in self.geoms if g.body == name]

    def other_geoms(self, name: str) -> list[SceneGeom]:
        return [g for g in self.geoms if g.body != name]


def pad_objects(sample: SceneSample, pad: float, keep: str | None = None) -> SceneSample:
    """``sample`` with the collision geoms of its free objects, except ``keep``'s, replaced by
    their convex hulls grown by ``pad`` [m] (``geometry.padded_vertices``; a primitive by the
    hull of its box corners); the environment unchanged. ``pad`` <= 0: ``sample`` itself."""
    if pad <= 0:
        return sample
    movable = set(sample.objects) - {keep}
    geoms = []
    for g in sample.geoms:
        if g.body in movable and len(g.vertices) >= 4:
            geom, hull = convex_from_vertices(padded_vertices(g.vertices, pad))
            g = SceneGeom(g.name, g.body, g.pose, "mesh", geom, np.asarray(hull))
        geoms.append(g)
    return SceneSample(sample.path, tuple(geoms), sample.objects, sample.model)


#: a 1 cm tetrahedron [m]: the mesh a visual-only mesh is replaced by in ``collision_model``
_PLACEHOLDER_VERTS = [0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.01]

#: (file suffix, SHA-1 of a mesh file's bytes) -> (the first path seen with those bytes, its
#: (size, mtime_ns) then): byte-identical mesh files of several scene samples read from one path
_SAME_FILE: dict[tuple[str, bytes], tuple[str, tuple[int, int]]] = {}


def _stamp(path: str) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_size, st.st_mtime_ns


def _shared_mesh_path(path: str) -> str | None:
    """The path of the first mesh file seen with the bytes of the file at ``path`` (``path``
    itself when it is the first, or when that first file changed since); None when ``path``
    cannot be read."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError:
        return None
    key = (os.path.splitext(path)[1].lower(), hashlib.sha1(data).digest())
    hit = _SAME_FILE.get(key)
    if hit is not None and hit[0] != path and _stamp(hit[0]) == hit[1]:
        return hit[0]
    stamp = _stamp(path)
    if stamp is not None:
        _SAME_FILE[key] = (path, stamp)
    return path


def collision_model(path: str | Path):
    """Compile the scene MJCF at ``path`` for its collision world: a ``mujoco.MjModel`` whose
    collision geoms (``contype | conaffinity != 0``), bodies, joints and qpos0 are those of the
    file compiled as is, so ``scene_geoms`` gives the same geoms, poses and vertices, bit for bit.

    Two changes make it cheaper (MuJoCo's time goes into reading and processing mesh files,
    and it keeps processed meshes in its asset cache by path):

    * a mesh that only visual-only geoms use (``contype = conaffinity = 0``) is replaced by a
      1 cm tetrahedron (``_PLACEHOLDER_VERTS``): the geoms stay, so geom ids are unchanged;
      only those geoms' shapes and the masses they carry differ;
    * a mesh file byte-identical to one already loaded (the K samples of a scene share most of
      their parts, each in its own folder) is read from that first file's path, so MuJoCo
      processes it once (same bytes, same mesh attributes: the same compiled mesh).

    Raises whatever ``MjSpec`` raises; ``load_scene`` then compiles the file as is."""
    import mujoco

    path = Path(path)
    spec = mujoco.MjSpec.from_file(str(path))
    coll, used = set(), set()
    for g in spec.geoms:
        if g.type == mujoco.mjtGeom.mjGEOM_MESH:
            used.add(g.meshname)
            if g.contype | g.conaffinity:
                coll.add(g.meshname)
    strip = bool(spec.strippath)
    mesh_dir = os.path.join(os.path.dirname(os.path.abspath(path)), spec.meshdir)
    for m in spec.meshes:
        if m.name in used and m.name not in coll:
            m.file = ""
            m.uservert = _PLACEHOLDER_VERTS
        elif m.file and not strip and not m.content_type:
            m.file = _shared_mesh_path(os.path.join(mesh_dir, m.file)) or m.file
    return spec.compile()


def load_scene(path: str | Path, visual: bool = False) -> SceneSample:
    """Compile a scene MJCF and extract its collision world. Raises ``PlanningError`` on failure.

    The sample's ``model`` is ``collision_model(path)`` (visual-only meshes replaced; falling
    back to compiling the file as is when that fails), or with ``visual`` the file compiled as
    is. The geoms are the same either way."""
    import mujoco

    path = Path(path)
    if not path.is_file():
        raise PlanningError(f"Scene file not found: {path}")
    model = None
    if not visual:
        try:
            model = collision_model(path)
        except (ValueError, RuntimeError, OSError) as e:  # the file as is decides (and words it)
            log.debug("collision_model(%s) failed (%s); compiling it as is", path, e)
    if model is None:
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        except Exception as e:  # mujoco raises ValueError with the compiler message
            raise PlanningError(f"MuJoCo could not compile {path}: {e}") from e
    return scene_from_model(model, str(path))


def scene_from_model(model, path: str = "<model>") -> SceneSample:
    """``SceneSample`` from an already compiled model. Free objects: bodies with a free joint."""
    import mujoco

    objects = []
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            b = model.jnt_bodyid[j]
            objects.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b))
    geoms = tuple(scene_geoms(model))
    return SceneSample(path, geoms, tuple(objects), model)


def resolve_scene_files(scene_or_dir: str | Path, samples: list[str] | None = None) -> list[Path]:
    """The scene files to plan against.

    ``scene_or_dir`` is an MJCF file or a scene folder. A folder uses its manifest's sample list
    (``scene.json`` ``samples``), else ``scene_??.xml``, else ``scene.xml``. ``samples`` (paths or
    glob patterns, relative to the folder) overrides that.
    """
    p = Path(scene_or_dir)
    base = p if p.is_dir() else p.parent
    if samples:
        files: list[Path] = []
        for s in samples:
            sp = Path(s)
            hits = (
                sorted(base.glob(s))
                if any(c in s for c in "*?[")
                else [sp if sp.is_absolute() or sp.exists() else base / sp]
            )
            files.extend(hits)
        if not files:
            raise PlanningError(f"No scene files match --samples {samples} in {base}.")
        return files
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise PlanningError(f"{p} is neither a scene MJCF file nor a scene folder.")
    manifest = p / "scene.json"
    if manifest.is_file():
        try:
            listed = json.loads(manifest.read_text()).get("samples") or []
        except json.JSONDecodeError as e:
            raise PlanningError(f"Manifest {manifest} is not valid JSON: {e}") from e
        files = [
            p / ((s.get("xml") or s.get("file")) if isinstance(s, dict) else s) for s in listed
        ]
        if files and all(f.is_file() for f in files):
            return files
    files = sorted(p.glob("scene_[0-9][0-9]*.xml")) or (
        [p / "scene.xml"] if (p / "scene.xml").is_file() else []
    )
    if not files:
        raise PlanningError(f"No scene.xml or scene_NN.xml in {p}.")
    return files


def check_target(samples: list[SceneSample], target: str) -> None:
    """Raise ``TargetError`` listing the valid names unless every sample has the target object."""
    for s in samples:
        if target not in s.objects:
            raise TargetError(
                f"Unknown target {target!r}. Objects in this scene: {sorted(s.objects)} ({s.path})."
            )
