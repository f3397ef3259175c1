"""Writing a rendered scene to disk, atomically (temp sibling directory, then rename).

The on-disk layout is documented in :mod:`real2sim.synth.ground_truth`. Every file is written
deterministically (PNG via OpenCV, JSON with sorted keys, PLY, and ``.npz`` archives with a
fixed timestamp), so the same scene gives the same bytes.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import zipfile
from pathlib import Path

import cv2
import numpy as np

from real2sim.errors import OutputError
from real2sim.observation import Workspace
from real2sim.reconstruction import object_name
from real2sim.synth.layouts import PANDA_BASE_POSE
from real2sim.synth.occupancy import scene_occupancy
from real2sim.synth.scene import SettledScene
from real2sim.synth.views import RenderedView

FORMAT_VERSION = 1
DEPTH_SCALE = 0.001  # depth.png: metres per unit (the sensor's millimetres)
CLEAN_DEPTH_SCALE = 1e-4  # gt/depth_clean.png: 0.1 mm per unit (max 6.55 m)


def save_npz(path: Path, **arrays: np.ndarray) -> None:
    """``np.savez_compressed`` with fixed zip timestamps (byte-for-byte reproducible)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asanyarray(arr), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, buf.getvalue())


def _json(path: Path, obj) -> None:
    path.write_text(json.dumps(obj, indent=1, sort_keys=True))


def _png(path: Path, img: np.ndarray) -> None:
    if not cv2.imwrite(str(path), img):
        raise OutputError(f"could not write {path}: check the folder is writable.")


def workspace_of(scene: SettledScene) -> Workspace:
    return Workspace(scene.env.workspace_center, scene.env.workspace_size)


def write_scene_gt(scene: SettledScene, gt_dir: Path, occupancy_resolution: int) -> None:
    """Scene-level ground truth: ``scene.json``, ``meshes/``, ``occupancy.npz``."""
    (gt_dir / "meshes").mkdir(parents=True, exist_ok=True)
    obj_meshes = scene.world_meshes()
    env_meshes = [p.mesh() for p in scene.env.parts]
    objects = []
    for k, (o, T, m) in enumerate(zip(scene.objects, scene.poses, obj_meshes)):
        name = object_name(k)
        m.export(str(gt_dir / "meshes" / f"{name}.ply"), encoding="binary")
        objects.append(
            {
                "name": name,
                "instance_id": k + 1,
                "family": o.family,
                "params": list(o.params),
                "pose": T.tolist(),
                "rgba": list(o.rgba),
                "mesh": f"meshes/{name}.ply",
                "volume": float(m.volume),
                "density": o.density,
                "specular": o.specular,
                "shininess": o.shininess,
            }
        )
    environment = []
    for p, m in zip(scene.env.parts, env_meshes):
        m.export(str(gt_dir / "meshes" / f"{p.name}.ply"), encoding="binary")
        environment.append(
            {
                "name": p.name,
                "kind": p.kind,
                "center": list(p.center),
                "half_extents": list(p.half),
                "rgba": list(p.rgba),
                "texture": None if p.texture is None else list(p.texture),
                "mesh": f"meshes/{p.name}.ply",
            }
        )
    save_npz(
        gt_dir / "collision.npz",
        **{
            f"{object_name(k)}_c{j:02d}": np.asarray(pts, np.float32)
            for k, o in enumerate(scene.objects)
            for j, pts in enumerate(o.parts)
        },
    )
    ws = workspace_of(scene)
    _occ, labels = scene_occupancy(obj_meshes, env_meshes, ws, occupancy_resolution)
    save_npz(gt_dir / "occupancy.npz", labels=labels)
    _json(
        gt_dir / "scene.json",
        {
            "format_version": FORMAT_VERSION,
            "generator": "real2sim synth",
            "layout": scene.layout,
            "scene_index": scene.index,
            "scene_seed": [scene.seed, scene.index, scene.attempt],
            "workspace": ws.to_dict(),
            "panda_base_pose": PANDA_BASE_POSE.tolist(),
            "objects": objects,
            "environment": environment,
            "collision": {
                "file": "collision.npz",
                "frame": "object",
                "keys": "object_XX_cYY: (V, 3) float32 points, convex hull = one part",
            },
            "occupancy": {
                "file": "occupancy.npz",
                "resolution": occupancy_resolution,
                "labels": "0 free, 1 environment, 1 + instance_id object",
            },
            "layout_info": {k: float(v) for k, v in scene.env.info.items()},
            "settle": {k: v for k, v in scene.info.items()},
        },
    )


def write_view(
    view: RenderedView, scene: SettledScene, view_dir: Path, scene_gt_rel: str, view_index: int
) -> None:
    """One view in the RGB-D folder format plus ``gt/`` (instance, amodal, clean depth)."""
    gt = view_dir / "gt"
    gt.mkdir(parents=True, exist_ok=True)
    _png(view_dir / "color.png", view.rgb[:, :, ::-1])
    _png(
        view_dir / "depth.png",
        np.clip(np.round(view.depth / DEPTH_SCALE), 0, 65535).astype(np.uint16),
    )
    K, T = view.view.K, view.view.T_wc
    _json(
        view_dir / "camera.json",
        {
            "fx": float(K[0, 0]),
            "fy": float(K[1, 1]),
            "cx": float(K[0, 2]),
            "cy": float(K[1, 2]),
            "width": view.view.width,
            "height": view.view.height,
            "depth_scale": DEPTH_SCALE,
            "T_wc": T.tolist(),
            "B": workspace_of(scene).to_dict(),
        },
    )
    _png(gt / "instance.png", view.instance.astype(np.uint16))
    _png(
        gt / "depth_clean.png",
        np.clip(np.round(view.depth_clean / CLEAN_DEPTH_SCALE), 0, 65535).astype(np.uint16),
    )
    save_npz(gt / "amodal.npz", masks=view.amodal)
    n = len(scene.objects)
    _json(
        gt / "view.json",
        {
            "format_version": FORMAT_VERSION,
            "scene_gt": scene_gt_rel,
            "view_index": view_index,
            "objects": [object_name(k) for k in range(n)],
            "visible_fraction": [float(x) for x in view.visible_fraction],
            "visible_pixels": [int((view.instance == k + 1).sum()) for k in range(n)],
            "amodal_pixels": [int(a.sum()) for a in view.amodal],
            "clean_depth_scale": CLEAN_DEPTH_SCALE,
            "camera": {
                "distance": view.view.distance,
                "elevation": view.view.elevation,
                "azimuth": view.view.azimuth,
                "roll": view.view.roll,
            },
        },
    )


def write_scene(
    scene: SettledScene,
    views: list[RenderedView],
    final_dir: Path,
    occupancy_resolution: int = 64,
    flat: bool = False,
) -> Path:
    """Write a scene atomically to ``final_dir``.

    Args:
        flat: single-view layout: the view's RGB-D files and all ground truth share one folder
            (``final_dir/color.png``, ``final_dir/gt/scene.json``); else ``final_dir/gt/`` and
            ``final_dir/view_XX/``.

    Returns:
        ``final_dir``. Raises OutputError if it already exists or cannot be written.
    """
    final_dir = Path(final_dir)
    if final_dir.exists():
        raise OutputError(f"{final_dir} already exists; delete it or choose another --out.")
    if flat and len(views) != 1:
        raise OutputError(f"flat layout needs exactly one view, got {len(views)}.")
    tmp = final_dir.parent / f".tmp_{final_dir.name}_{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        tmp.mkdir(parents=True)
        write_scene_gt(scene, tmp / "gt", occupancy_resolution)
        if flat:
            write_view(views[0], scene, tmp, "gt", 0)
        else:
            for j, v in enumerate(views):
                write_view(v, scene, tmp / f"view_{j:02d}", "../gt", j)
        os.replace(tmp, final_dir)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"could not write scene to {final_dir}: {e}") from e
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final_dir
