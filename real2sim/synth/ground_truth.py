"""Ground truth of a synthetic view: ``load_ground_truth(view_dir) -> GroundTruth``.

On-disk layout written by ``real2sim synth`` (``--out OUT``)::

    OUT/synth.json                      run manifest (config, seed, counts)
    OUT/scene_000042/                   one settled scene (index 42), complete or absent
      gt/scene.json                     layout, scene_seed [seed, index, attempt], workspace B,
                                        panda_base_pose, objects [{name, instance_id, family,
                                        params, pose (4x4 object->world), rgba, mesh}],
                                        environment [{name, kind, center, half_extents, rgba,
                                        texture, mesh}], occupancy {file, resolution}
      gt/meshes/object_00.ply ...       watertight meshes, world frame, metres
      gt/meshes/env_00.ply ...          environment boxes (floor, table top, legs, boards, walls)
      gt/collision.npz                  convex collision parts of the physics: "object_00_c00" ...
                                        (V, 3) float32 points in the object frame (pose^-1)
      gt/occupancy.npz                  "labels" (R, R, R) uint8 over B: 0 free, 1 environment,
                                        1 + instance_id object; voxel (i, j, k) spans
                                        B.lower + [i, j, k] * B.size / R (x, y, z)
      view_00/                          an RGB-D folder (``real2sim scene`` reads it)
        color.png depth.png camera.json   (depth.png: sensor model applied, uint16 mm;
                                           camera.json has T_wc and B)
        gt/view.json                    scene_gt (path of the scene gt/ relative to the view),
                                        objects, visible_fraction, visible/amodal pixels
        gt/instance.png                 uint16 (H, W): 0 = environment/background, k+1 = object_k
        gt/amodal.npz                   "masks" (n, H, W) bool, each object rendered alone
        gt/depth_clean.png              uint16, 0.1 mm units: exact rendered depth, 0 = no hit
      view_01/ ...

A single-view scene may be written *flat* (the shipped examples): the view's files and the scene
``gt/`` share one folder (``scene_gt`` = "gt").

Object order: ``object_00``, ``object_01``, ... by scene index (the order they were drawn);
instance id = index + 1.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import trimesh

from real2sim.camera import intrinsics_matrix
from real2sim.errors import InputError
from real2sim.observation import Observation, Workspace


@dataclass(frozen=True)
class GroundTruthObject:
    """One object of a synthetic view.

    Attributes:
        name: ``object_00`` ...; instance_id: index + 1 (its value in ``instance_mask``).
        family: procedural family or ``mesh:<relpath>``.
        mesh: watertight trimesh, world frame, metres.
        pose: (4, 4) object frame -> world.
        visible_fraction: visible / unoccluded silhouette pixels in this view, [0, 1].
        amodal_mask: (H, W) bool, the object's silhouette rendered alone.
        visible_mask: (H, W) bool, ``instance_mask == instance_id``.
        params: shape parameters (see :mod:`real2sim.synth.families`).
    """

    name: str
    family: str
    mesh: trimesh.Trimesh
    pose: np.ndarray
    visible_fraction: float
    amodal_mask: np.ndarray
    instance_id: int
    visible_mask: np.ndarray
    params: tuple = ()


@dataclass(frozen=True)
class GroundTruth:
    """Everything known about one synthetic view.

    Attributes:
        observation: the RGB-D input (noisy depth as written), world frame.
        objects: per object, ``object_00`` first.
        environment: list of watertight trimesh, world frame.
        environment_names: their names (``env_00`` ...) and kinds as (name, kind).
        instance_mask: (H, W) int32, 0 = environment/background, k = instance id.
        occupancy: (R, R, R) bool complete occupancy over ``observation.workspace``.
        occupancy_labels: (R, R, R) uint8, 0 free, 1 environment, 1 + instance id.
        depth_clean: (H, W) float32 exact depth [m], 0 = no hit.
        scene_seed: (seed, index, attempt) that regenerates the scene.
        layout: "table" | "shelf" | "container".
        panda_base_pose: (4, 4).
    """

    observation: Observation
    objects: tuple
    environment: tuple
    environment_names: tuple
    instance_mask: np.ndarray
    occupancy: np.ndarray
    occupancy_labels: np.ndarray
    depth_clean: np.ndarray
    scene_seed: tuple
    layout: str
    panda_base_pose: np.ndarray


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path} not found: is this a view folder written by `real2sim synth`?")
    except json.JSONDecodeError as e:
        raise InputError(f"{path}: invalid JSON ({e}).") from e


def _read_png(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path}: missing or unreadable image.")
    return img


def _load_observation(view_dir: Path) -> Observation:
    try:
        from real2sim.io import load_rgbd_folder
    except ImportError:  # the io package is optional for the generator itself
        load_rgbd_folder = None
    if load_rgbd_folder is not None:
        return load_rgbd_folder(view_dir)
    cam = _read_json(view_dir / "camera.json")
    rgb = _read_png(view_dir / "color.png")[:, :, ::-1].copy()
    depth = _read_png(view_dir / "depth.png").astype(np.float32) * float(cam["depth_scale"])
    return Observation(
        rgb,
        depth,
        intrinsics_matrix(cam["fx"], cam["fy"], cam["cx"], cam["cy"]),
        np.asarray(cam["T_wc"], np.float64),
        "given",
        Workspace(cam["B"]["center"], cam["B"]["size"]),
        str(view_dir),
        0.001,
    )


def load_ground_truth(view_dir: str | Path) -> GroundTruth:
    """Load a synthetic view and its ground truth (layout in the module docstring).

    Raises:
        InputError: the folder is not a view written by ``real2sim synth``.
    """
    view_dir = Path(view_dir)
    vj = _read_json(view_dir / "gt" / "view.json")
    scene_gt = (view_dir / vj.get("scene_gt", "../gt")).resolve()
    sj = _read_json(scene_gt / "scene.json")
    obs = _load_observation(view_dir)
    inst = _read_png(view_dir / "gt" / "instance.png").astype(np.int32)
    with np.load(view_dir / "gt" / "amodal.npz") as z:
        amodal = z["masks"].astype(bool)
    depth_clean = _read_png(view_dir / "gt" / "depth_clean.png").astype(np.float32) * float(
        vj["clean_depth_scale"]
    )
    objects = []
    for k, o in enumerate(sj["objects"]):
        mesh = trimesh.load(str(scene_gt / o["mesh"]), force="mesh", process=False)
        objects.append(
            GroundTruthObject(
                name=o["name"],
                family=o["family"],
                mesh=mesh,
                pose=np.asarray(o["pose"]),
                visible_fraction=float(vj["visible_fraction"][k]),
                amodal_mask=amodal[k],
                instance_id=int(o["instance_id"]),
                visible_mask=inst == int(o["instance_id"]),
                params=tuple(o.get("params", ())),
            )
        )
    env = tuple(
        trimesh.load(str(scene_gt / e["mesh"]), force="mesh", process=False)
        for e in sj["environment"]
    )
    with np.load(scene_gt / sj["occupancy"]["file"]) as z:
        labels = z["labels"]
    return GroundTruth(
        observation=obs,
        objects=tuple(objects),
        environment=env,
        environment_names=tuple((e["name"], e["kind"]) for e in sj["environment"]),
        instance_mask=inst,
        occupancy=labels > 0,
        occupancy_labels=labels,
        depth_clean=depth_clean,
        scene_seed=tuple(sj["scene_seed"]),
        layout=sj["layout"],
        panda_base_pose=np.asarray(sj["panda_base_pose"]),
    )


def view_dirs(out_dir: str | Path) -> list[Path]:
    """All view folders under a ``real2sim synth`` output (sorted; flat scenes included)."""
    out_dir = Path(out_dir)
    return sorted(
        p.parent.parent
        for p in out_dir.rglob("gt/view.json")
        if not any(part.startswith(".tmp_") for part in p.relative_to(out_dir).parts)
    )


def _texture_tuple(t):
    if t is None:
        return None
    return (str(t[0]), tuple(t[1]), tuple(t[2]), float(t[3]), int(t[4]))


def scene_spec(view_dir: str | Path, width: int = 640, height: int = 480):
    """Rebuild the settled MuJoCo scene from the stored ground truth of a view.

    Objects ``object_00`` ... are free bodies at their GT poses (mesh in the object frame =
    ``pose^-1`` applied to the stored world mesh), the environment fixed boxes, as generated.

    Returns:
        ``mujoco.MjSpec`` (call ``.compile()``).
    """
    from types import SimpleNamespace

    from real2sim.camera import invert_rigid
    from real2sim.synth.layouts import BoxPart
    from real2sim.synth.physics import build_spec

    view_dir = Path(view_dir)
    vj = _read_json(view_dir / "gt" / "view.json")
    scene_gt = (view_dir / vj.get("scene_gt", "../gt")).resolve()
    sj = _read_json(scene_gt / "scene.json")
    env_parts = [
        BoxPart(
            e["name"],
            e["kind"],
            tuple(e["center"]),
            tuple(e["half_extents"]),
            tuple(e["rgba"]),
            _texture_tuple(e.get("texture")),
        )
        for e in sj["environment"]
    ]
    objs, poses = [], []
    with np.load(scene_gt / sj["collision"]["file"]) as z:
        coll = {k: z[k].astype(np.float64) for k in z.files}
    for o in sj["objects"]:
        pose = np.asarray(o["pose"], np.float64)
        mesh = trimesh.load(str(scene_gt / o["mesh"]), force="mesh", process=False)
        mesh.apply_transform(invert_rigid(pose))
        parts = tuple(coll[k] for k in sorted(coll) if k.startswith(o["name"] + "_c"))
        objs.append(
            SimpleNamespace(
                mesh=mesh,
                parts=parts,
                rgba=tuple(o["rgba"]),
                density=o["density"],
                specular=o["specular"],
                shininess=o["shininess"],
            )
        )
        poses.append(pose)
    return build_spec(env_parts, objs, np.array(poses), None, width, height)
