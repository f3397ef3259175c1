"""The object under a pixel of the capture a scene was built from (``real2sim plan --pixel``).

``real2sim scene`` writes, next to the scene, the per-pixel object label image ``labels.png``
(uint16, 0 = no object, k + 1 = the manifest's ``objects[k]``; scene.json ``labels``) and the
camera (``input``: K, T_wc, width, height). :func:`object_at_pixel` reads them; a pixel on no
object is answered with what the camera ray through it hits in the scene (the table, a wall,
nothing) and the objects nearest to it, each with a pixel on it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planners.errors import TargetError

MANIFEST_FORMAT = "real2sim-scene"


@dataclass(frozen=True)
class PixelObject:
    """An object of the label image: manifest index, name, its visible pixel count and a pixel
    (u, v) inside its mask (the one nearest to the mask's centroid)."""

    index: int
    name: str
    pixels: int
    pixel: tuple[int, int]


def parse_pixel(text: str) -> tuple[int, int]:
    """``"u,v"`` (u = column, v = row, whole pixels) -> (u, v); ValueError naming the form."""
    parts = str(text).split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        u, v = (int(p.strip()) for p in parts)
    except ValueError:
        raise ValueError(
            f"expected U,V in whole pixels (u = column, v = row), got {text!r}"
        ) from None
    return u, v


def find_manifest(scene: str | Path) -> tuple[Path, dict] | None:
    """The real2sim scene manifest of a scene folder or MJCF (``<stem>.json`` beside it, else
    ``scene.json``, else a manifest there that lists the MJCF as a sample), or None."""
    p = Path(scene)
    folder = p if p.is_dir() else p.parent
    cands = [p.with_suffix(".json")] if p.is_file() else []
    cands += [folder / "scene.json", *sorted(folder.glob("*.json"))]
    for c in dict.fromkeys(cands):
        try:
            m = json.loads(c.read_text())
        except (OSError, ValueError):
            continue
        if not isinstance(m, dict) or m.get("format") != MANIFEST_FORMAT:
            continue
        names = {m.get("scene")} | {
            s.get("xml") for s in m.get("samples") or [] if isinstance(s, dict)
        }
        if p.is_dir() or p.name in names:
            return c, m
    return None


def read_labels(path: Path) -> np.ndarray:
    """(H, W) uint16 label image."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 2:
        raise TargetError(f"{path} is not a single-channel label image; re-run real2sim scene.")
    return img


def label_objects(labels: np.ndarray, objects: list[dict]) -> list[PixelObject]:
    """The manifest's objects that have pixels in ``labels``, each with a pixel on it."""
    out = []
    for k, o in enumerate(objects):
        v, u = np.nonzero(labels == k + 1)
        if len(u) == 0:
            continue
        i = int(np.argmin((u - u.mean()) ** 2 + (v - v.mean()) ** 2))
        out.append(PixelObject(k, o.get("name", f"#{k}"), len(u), (int(u[i]), int(v[i]))))
    return out


def _listing(objs: list[PixelObject], limit: int = 12) -> str:
    s = "; ".join(f"{o.name} at --pixel {o.pixel[0]},{o.pixel[1]} ({o.pixels} px)" for o in objs)
    return s if len(objs) <= limit else "; ".join(s.split("; ")[:limit]) + "; ..."


def _ray_hit(xml: Path, manifest: dict, u: int, v: int) -> tuple[str, float] | None:
    """(top-level body, distance [m]) the camera ray through (u, v) hits first in the scene
    MJCF (its visual geoms, group 2, where every body has one; else any geom), or None
    (nothing, or the scene does not load)."""
    import mujoco

    try:
        model = mujoco.MjModel.from_xml_path(str(xml))
        K = np.asarray(manifest["input"]["K"], np.float64)
        T = np.asarray(manifest["input"]["T_wc"], np.float64)
    except Exception:  # noqa: BLE001 - only for the message
        return None
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    d = T[:3, :3] @ np.linalg.solve(K, [u, v, 1.0])
    d /= np.linalg.norm(d)

    # the visual geoms (group 2) where every body has them (real2sim scenes), else all geoms
    def root(b: int) -> int:
        while model.body_parentid[b]:
            b = int(model.body_parentid[b])
        return b

    bodies = {root(int(b)) for b in model.geom_bodyid if b}
    seen = {root(int(b)) for b, g in zip(model.geom_bodyid, model.geom_group) if b and g == 2}
    groups = np.array([0, 0, 1, 0, 0, 0], np.uint8) if bodies <= seen else None
    gid = np.zeros(1, np.int32)
    dist = mujoco.mj_ray(model, data, np.ascontiguousarray(T[:3, 3]), d, groups, 1, -1, gid)
    if dist < 0 or gid[0] < 0:
        return None
    b = root(int(model.geom_bodyid[gid[0]]))
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) if b else "world"
    return name or f"body {b}", float(dist)


def object_at_pixel(scene: str | Path, u: int, v: int) -> tuple[str, str]:
    """The object under pixel (u, v) (u = column, v = row) of the capture ``scene`` (a scene
    folder or MJCF written by ``real2sim scene``) was built from: (name, how it was found).

    Raises:
        TargetError: no manifest or label image, the pixel is outside the image, or it is on
            no object; the message says what is there, the objects nearest to it and a pixel
            on every object.
    """
    found = find_manifest(scene)
    if found is None:
        raise TargetError(
            f"--pixel needs the scene.json and labels.png that `real2sim scene` writes next to "
            f"the scene; there is no real2sim scene manifest for {scene}. Use --target NAME "
            "(an unknown name lists the scene's objects)."
        )
    man_path, man = found
    folder = man_path.parent
    W, H = int(man["input"]["width"]), int(man["input"]["height"])
    objects = man.get("objects") or []
    names = [o.get("name") for o in objects]
    if not man.get("labels") or not (folder / man["labels"]).is_file():
        raise TargetError(
            f"{man_path} names no per-pixel object labels (its 'labels' entry, written by "
            f"real2sim scene): re-run real2sim scene for this capture to use --pixel, or use "
            f"--target with one of {names}."
        )
    labels = read_labels(folder / man["labels"])
    if labels.shape != (H, W):
        raise TargetError(
            f"{folder / man['labels']} is {labels.shape[1]}x{labels.shape[0]}, the capture "
            f"{W}x{H} ({man_path}); re-run real2sim scene."
        )
    objs = label_objects(labels, objects)
    if not (0 <= u < W and 0 <= v < H):
        raise TargetError(
            f"Pixel ({u}, {v}) is outside the {W}x{H} image the scene was built from "
            f"(u = column 0..{W - 1}, v = row 0..{H - 1}). Objects: {_listing(objs)} "
            f"(or --target NAME; they are listed in {man_path} 'objects')."
        )
    lab = int(labels[v, u])
    if lab > len(objects):
        raise TargetError(
            f"{folder / man['labels']} labels pixel ({u}, {v}) {lab}, but {man_path} has "
            f"{len(objects)} objects; re-run real2sim scene."
        )
    if lab > 0:
        return names[lab - 1], f"pixel ({u}, {v}) of {folder / man['labels']}"
    xml = folder / man.get("scene", "scene.xml")
    hit = _ray_hit(xml, man, u, v)
    kinds = {e.get("name"): e.get("kind") for e in man.get("environment") or []}
    if hit is None:
        there = "the camera ray through it hits nothing in the scene (background)"
    else:
        body, dist = hit
        what = f"{body} ({kinds[body]})" if body in kinds else body
        there = f"the camera ray through it hits {what} at {dist:.2f} m"
        if body in names:
            there += (
                f", but the pixel is not one of {body}'s visible pixels in the capture (its "
                "reconstructed mesh covers more than it showed)"
            )
    near = []
    for o in objs:
        vv, uu = np.nonzero(labels == o.index + 1)
        i = int(np.argmin((uu - u) ** 2 + (vv - v) ** 2))
        near.append((float(np.hypot(uu[i] - u, vv[i] - v)), o, (int(uu[i]), int(vv[i]))))
    near.sort(key=lambda t: t[0])
    near_s = (
        ", ".join(f"{o.name} {d:.0f} px away (at {p[0]},{p[1]})" for d, o, p in near[:3])
        or "none: no object has labelled pixels"
    )
    raise TargetError(
        f"Pixel ({u}, {v}) shows no object: {there}. Nearest objects: {near_s}. "
        f"Objects: {_listing(objs)} (or --target NAME; they are listed in {man_path} 'objects')."
    )
