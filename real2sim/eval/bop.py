"""BOP-format datasets (HomebrewedDB, YCB-Video, ...) as evaluation views.

Layout read (https://github.com/thodan/bop_toolkit/blob/master/docs/bop_datasets_format.md)::

    ROOT/models/obj_000001.ply             reference meshes, millimetres, model frame
    ROOT/<split>/<scene>/scene_camera.json  cam_K, depth_scale [mm per unit], optional cam_R_w2c
    ROOT/<split>/<scene>/scene_gt.json      per frame: [{obj_id, cam_R_m2c, cam_t_m2c [mm]}]
    ROOT/<split>/<scene>/scene_gt_info.json optional: per instance visib_fract, px_count_visib
    ROOT/<split>/<scene>/{rgb,gray}/ depth/ mask_visib/ mask/   images and instance masks

Reference objects: the dataset's model meshes placed with the GT poses, converted to metres and to
the observation's world frame (``T_wc`` from ``cam_R_w2c`` or estimated from the support plane by
``real2sim.io.load_bop_frame``). Visible masks come from ``mask_visib/`` and the visible fraction
from ``scene_gt_info.json`` (``visib_fract``); where those files are missing both are computed by
rasterising the posed models into the camera (:mod:`.raster`). BOP has no environment meshes:
``ReferenceScene.environment`` is empty (the oracle then uses depth-derived supports).
"""

from __future__ import annotations

import json
import logging
from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh

from real2sim.errors import InputError
from real2sim.eval.raster import rasterize
from real2sim.eval.reference import EvalView, ReferenceScene, RefObject, ViewRef

log = logging.getLogger(__name__)


def _read_json(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InputError(
            f"{path} not found; a BOP scene folder needs scene_gt.json and scene_camera.json."
        ) from None
    except json.JSONDecodeError as e:
        raise InputError(f"Cannot parse {path}: {e}.") from None


def models_dir(root: Path, models: str = "models") -> Path:
    d = Path(root) / models
    if not d.is_dir():
        have = sorted(p.name for p in Path(root).glob("models*"))
        raise InputError(f"BOP models folder {d} not found. Found: {have}. Pass --bop-models NAME.")
    return d


@lru_cache(maxsize=256)
def load_model(model_dir: str, obj_id: int) -> trimesh.Trimesh:
    """Model ``obj_id`` in metres (BOP stores millimetres), model frame."""
    path = Path(model_dir) / f"obj_{int(obj_id):06d}.ply"
    if not path.is_file():
        raise InputError(f"BOP model {path} not found (obj_id {obj_id} in scene_gt.json).")
    mesh = trimesh.load(path, force="mesh", process=False)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"{path} holds no triangle mesh.")
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices) * 1e-3, np.asarray(mesh.faces), process=True)
    return mesh


def scene_dirs(root: Path, split: str | None = None) -> list[Path]:
    """Scene folders (containing scene_gt.json) of ``split`` (all splits if None)."""
    pat = f"{split}/*/scene_gt.json" if split else "*/*/scene_gt.json"
    return sorted(p.parent for p in Path(root).glob(pat))


def _mask(path: Path, shape) -> np.ndarray | None:
    if not path.is_file():
        return None
    import cv2

    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None or m.shape[:2] != tuple(shape):
        raise InputError(f"{path}: unreadable or not {shape[1]}x{shape[0]} pixels.")
    return m > 0


def load_bop_view(
    root: Path, scene_dir: Path, frame: int, view_id: str, models: str = "models"
) -> EvalView:
    """One BOP frame as an :class:`EvalView` (see module docstring)."""
    from real2sim.io import load_bop_frame

    obs = load_bop_frame(scene_dir, frame)
    gts = _read_json(scene_dir / "scene_gt.json").get(str(int(frame)), [])
    info_path = scene_dir / "scene_gt_info.json"
    infos = _read_json(info_path).get(str(int(frame)), []) if info_path.is_file() else []
    mdir = str(models_dir(root, models))
    meshes, names, fams = [], [], []
    for k, g in enumerate(gts):
        T_cm = np.eye(4)
        T_cm[:3, :3] = np.asarray(g["cam_R_m2c"], np.float64).reshape(3, 3)
        T_cm[:3, 3] = np.asarray(g["cam_t_m2c"], np.float64).reshape(3) * 1e-3
        m = load_model(mdir, int(g["obj_id"])).copy()
        m.apply_transform(obs.T_wc @ T_cm)
        meshes.append(m)
        names.append(f"obj_{int(g['obj_id']):06d}_{k:02d}")
        fams.append(f"obj_{int(g['obj_id']):06d}")
    shape = (obs.height, obs.width)
    stem = f"{int(frame):06d}"
    render = None
    objs = []
    for k, (m, n, f) in enumerate(zip(meshes, names, fams)):
        vis = _mask(scene_dir / "mask_visib" / f"{stem}_{k:06d}.png", shape)
        amodal = _mask(scene_dir / "mask" / f"{stem}_{k:06d}.png", shape)
        if vis is None:
            if render is None:
                render = rasterize(
                    meshes, list(range(len(meshes))), obs.K, obs.T_wc, obs.width, obs.height
                )
            vis = render.label == k
        if k < len(infos) and "visib_fract" in infos[k]:
            frac = float(infos[k]["visib_fract"])
        else:
            if amodal is None:
                amodal = rasterize([m], [0], obs.K, obs.T_wc, obs.width, obs.height).label == 0
            frac = float(vis.sum() / max(1, amodal.sum()))
        objs.append(
            RefObject(
                name=n,
                family=f,
                mesh=m,
                visible_mask=vis,
                visible_fraction=frac,
                amodal_mask=amodal,
            )
        )
    return EvalView(
        view_id=view_id,
        observation=obs,
        reference=ReferenceScene(objects=objs, environment=[], layout=Path(root).name),
    )


def list_bop_views(
    root: Path,
    split: str | None = None,
    models: str = "models",
    frame_step: int = 1,
    max_views: int | None = None,
) -> list[ViewRef]:
    """Every annotated frame of a BOP dataset as a :class:`ViewRef` (lazy loading).

    Args:
        root: dataset folder. split: e.g. "test" (None = every split folder).
        models: models folder name ("models" or "models_eval").
        frame_step: keep every n-th annotated frame of a scene.
        max_views: stop after this many views.
    """
    root = Path(root)
    models_dir(root, models)
    out = []
    for sd in scene_dirs(root, split):
        frames = sorted(int(k) for k in _read_json(sd / "scene_gt.json"))
        for fr in frames[:: max(1, int(frame_step))]:
            vid = f"{sd.parent.name}__{sd.name}__{fr:06d}"
            out.append(
                ViewRef(vid, lambda sd=sd, fr=fr, vid=vid: load_bop_view(root, sd, fr, vid, models))
            )
            if max_views and len(out) >= max_views:
                return out
    if not out:
        raise InputError(
            f"No annotated frames under {root} (split {split!r}); expected "
            "<split>/<scene>/scene_gt.json."
        )
    return out
