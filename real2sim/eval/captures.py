"""Captures without ground truth: find the RGB-D frames under a folder, load each as
``real2sim scene`` would.

Layouts found below ``root`` (recursively; hidden and ``.tmp*`` folders skipped):

- RGB-D folders: ``camera.json`` + ``color.png`` (or ``.jpg``) + ``depth.{png,npy,exr}``, read by
  :func:`real2sim.io.load_rgbd_folder` (``real2sim scene FOLDER``). A folder of synthetic views
  is one of these per view; its ``gt/`` is never read, so synthetic views can be evaluated as
  captures beside their ground-truth evaluation.
- Loose frames: ``<id>-color.png`` + ``<id>-depth.png`` (also ``_color`` / ``_depth``, colour
  ``.jpg``, depth ``.npy`` / ``.exr``), read by :func:`real2sim.io.load_loose` (``real2sim scene
  --color --depth --intrinsics``). The intrinsics come from ``--intrinsics fx,fy,cx,cy``, else
  from the first camera file (:data:`CAMERA_FILES`) in the frames' folder or a folder above it
  up to ``root``: JSON with ``fx, fy`` and ``cx, cy`` (or RealSense/UCN ``x_offset, y_offset``,
  ``ppx, ppy``), or 9 numbers ``K``/``cam_K``; optional ``width``/``img_width``,
  ``height``/``img_height`` (checked), ``depth_scale`` [m per unit], ``T_wc`` (4x4) and ``B``;
  or a text file with 4 numbers ``fx fy cx cy`` or the 9 numbers of K (row-major).

Every problem the user can fix (nothing found, frames without intrinsics, a bad camera file)
raises :class:`~real2sim.errors.InputError` saying how to fix it, before any reconstruction.
"""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from real2sim.camera import intrinsics_matrix
from real2sim.errors import InputError
from real2sim.io.loaders import DEPTH_NAMES

log = logging.getLogger(__name__)

CAMERA_FILES = ("camera_params.json", "camera.json", "intrinsics.json", "intrinsics.txt")
"""Camera files of loose frames, in the order they are looked for in a folder."""
COLOR_EXTS = (".png", ".jpg", ".jpeg")
DEPTH_EXTS = (".png", ".npy", ".exr")
_LOOSE = re.compile(r"^(?P<id>.+)[-_](?P<kind>color|depth)(?P<ext>\.[A-Za-z]+)$")


@dataclass(frozen=True)
class LooseCamera:
    """Intrinsics and optional pose of loose frames.

    Attributes:
        K: (3, 3) float64 intrinsics [px].
        source: where they came from (the flag or the camera file), for messages.
        size: (width, height) [px] the file states, or None.
        depth_scale: metres per depth-file unit, or None (the loader's default, 0.001).
        T_wc: (4, 4) camera-to-world as given, or None (estimated from the support plane).
        workspace: the file's ``B`` dict, or None (the default workspace).
    """

    K: np.ndarray
    source: str
    size: tuple[int, int] | None = None
    depth_scale: float | None = None
    T_wc: list | None = None
    workspace: dict | None = None


@dataclass(frozen=True)
class CaptureRef:
    """One capture, loaded on demand.

    Attributes:
        capture_id: stable id (path relative to the root, "/" -> "__").
        files: the input files (colour, depth, camera file), for fingerprints and messages.
        loader: zero-argument callable returning the :class:`~real2sim.observation.Observation`.
    """

    capture_id: str
    files: tuple[Path, ...]
    loader: Callable

    def load(self):
        """The capture as an :class:`~real2sim.observation.Observation` (InputError if bad)."""
        return self.loader()


def _numbers(text: str) -> list[float]:
    try:
        return [float(x) for x in re.split(r"[\s,;]+", text.strip()) if x]
    except ValueError:
        return []


def _get(data: dict, keys: tuple[str, ...]):
    return next((data[k] for k in keys if k in data), None)


def camera_from_json(data: dict, source: str) -> LooseCamera:
    """Read a camera JSON object (see the module docstring) into a :class:`LooseCamera`."""
    fix = (
        f"{source} must give fx, fy, cx, cy in pixels (or x_offset/y_offset for cx/cy, or a "
        "9-number K); or pass --intrinsics fx,fy,cx,cy."
    )
    K_raw = _get(data, ("K", "cam_K", "camera_matrix"))
    try:
        if K_raw is not None:
            K = np.asarray(K_raw, np.float64).reshape(3, 3)
        else:
            vals = [
                _get(data, keys)
                for keys in (("fx",), ("fy",), ("cx", "x_offset", "ppx"), ("cy", "y_offset", "ppy"))
            ]
            if any(v is None for v in vals):
                raise InputError(f"{source} lacks intrinsics. {fix}")
            K = intrinsics_matrix(*(float(v) for v in vals))
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{source}: the intrinsics are not numbers. {fix}") from None
    w, h = _get(data, ("width", "img_width")), _get(data, ("height", "img_height"))
    size = None
    if w is not None and h is not None:
        try:
            size = (int(w), int(h))
        except (TypeError, ValueError, OverflowError):
            raise InputError(
                f"{source}: width/height must be whole pixels, got {w}, {h}."
            ) from None
    scale = data.get("depth_scale")
    if scale is not None:
        try:
            scale = float(scale)
        except (TypeError, ValueError, OverflowError):
            raise InputError(f"{source}: depth_scale must be metres per unit.") from None
    return LooseCamera(K, source, size, scale, data.get("T_wc"), data.get("B"))


def read_camera_file(path: Path) -> LooseCamera:
    """A camera file (JSON object, or text with 4 or 9 numbers) -> :class:`LooseCamera`."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"Cannot read the camera file {path}: {e}.") from None
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except (ValueError, RecursionError) as e:
            raise InputError(f"Cannot parse {path}: {str(e)[:200]}. It must be JSON.") from None
        if not isinstance(data, dict):
            raise InputError(f"{path} must hold a JSON object with fx, fy, cx, cy.")
        return camera_from_json(data, str(path))
    v = _numbers(text)
    if len(v) == 4:
        return LooseCamera(intrinsics_matrix(*v), str(path))
    if len(v) == 9:
        return LooseCamera(np.asarray(v, np.float64).reshape(3, 3), str(path))
    raise InputError(
        f"{path} must hold 4 numbers fx fy cx cy or the 9 numbers of K (row-major), found "
        f"{len(v)}. Or pass --intrinsics fx,fy,cx,cy."
    )


def _skip(d: Path, root: Path) -> bool:
    rel = d.relative_to(root).parts if d != root else ()
    return any(p.startswith(".") or p == "gt" for p in rel)


def _rgbd_folder(d: Path) -> bool:
    return (
        (d / "camera.json").is_file()
        and any((d / n).is_file() for n in ("color.png", "color.jpg"))
        and any((d / n).is_file() for n in DEPTH_NAMES)
    )


def _loose_pairs(d: Path) -> tuple[list[tuple[str, Path, Path]], list[Path]]:
    """(frame id, colour, depth) of the loose frames in ``d``, and depth files without colour."""
    color, depth = {}, {}
    for f in sorted(d.iterdir()):
        m = _LOOSE.match(f.name)
        if not m or not f.is_file():
            continue
        ext = m["ext"].lower()
        if m["kind"] == "color" and ext in COLOR_EXTS:
            color.setdefault(m["id"], f)
        elif m["kind"] == "depth" and ext in DEPTH_EXTS:
            depth.setdefault(m["id"], f)
    pairs = [(i, color[i], depth[i]) for i in sorted(depth) if i in color]
    return pairs, [depth[i] for i in sorted(depth) if i not in color]


def find_camera_file(d: Path, root: Path) -> Path | None:
    """The first :data:`CAMERA_FILES` entry in ``d`` or a folder above it up to ``root``."""
    for folder in (d, *d.parents):
        for n in CAMERA_FILES:
            if (folder / n).is_file():
                return folder / n
        if folder == root:
            break
    return None


def _load_rgbd(d: Path, seed: int):
    from real2sim.io import load_rgbd_folder

    return load_rgbd_folder(d, seed)


def _load_loose(color: Path, depth: Path, cam: LooseCamera, depth_scale, seed: int):
    from real2sim.io.images import read_color, read_depth
    from real2sim.io.loaders import build_observation, parse_workspace

    scale = depth_scale if depth_scale is not None else cam.depth_scale
    scale = 0.001 if scale is None else scale
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"--depth-scale must be positive metres per unit, got {scale}.")
    rgb = read_color(color)
    d, used = read_depth(depth, scale)
    if cam.size is not None and cam.size != (d.shape[1], d.shape[0]):
        raise InputError(
            f"{cam.source} says {cam.size[0]}x{cam.size[1]} but {depth} is "
            f"{d.shape[1]}x{d.shape[0]}. Fix the camera file or pass --intrinsics for these "
            "frames."
        )
    B = parse_workspace(cam.workspace, cam.source) if cam.workspace is not None else None
    return build_observation(
        rgb, d, cam.K, cam.T_wc, B, f"{color} + {depth}", color, depth, used, seed
    )


def _rel_id(path: Path, root: Path) -> str:
    return path.relative_to(root).as_posix().replace("/", "__") if path != root else path.name


def list_captures(
    root,
    intrinsics: np.ndarray | None = None,
    depth_scale: float | None = None,
    seed: int = 0,
) -> list[CaptureRef]:
    """Every capture under ``root``, sorted by id (see the module docstring for the layouts).

    Args:
        root: a folder (or one RGB-D folder).
        intrinsics: (3, 3) K [px] for loose frames (``--intrinsics``); overrides camera files.
        depth_scale: metres per unit of loose 16-bit depth files (``--depth-scale``); default
            the camera file's ``depth_scale``, else 0.001.
        seed: seed of the loaders' world-frame estimate (``real2sim scene --seed``).

    Raises:
        InputError: no such folder; no capture in it; loose depth frames without intrinsics
            (nor ``--intrinsics``); an unreadable camera file.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"--data {root}: no such folder of captures.")
    folders = [root, *sorted(p for p in root.rglob("*") if p.is_dir())]
    out: list[CaptureRef] = []
    no_color: list[Path] = []
    for d in folders:
        if _skip(d, root):
            continue
        if _rgbd_folder(d):
            files = tuple(
                d / n
                for n in ("camera.json", "color.png", "color.jpg", *DEPTH_NAMES)
                if (d / n).is_file()
            )
            out.append(CaptureRef(_rel_id(d, root), files, lambda d=d: _load_rgbd(d, seed)))
            continue
        pairs, lonely = _loose_pairs(d)
        no_color += lonely
        if not pairs:
            continue
        if intrinsics is not None:
            cam = LooseCamera(np.asarray(intrinsics, np.float64), "--intrinsics")
            cam_file = None
        else:
            cam_file = find_camera_file(d, root)
            if cam_file is None:
                raise InputError(
                    f"{len(pairs)} depth frame(s) in {d} (e.g. {pairs[0][2].name}) have no "
                    f"intrinsics. Pass --intrinsics fx,fy,cx,cy (pixels), or put a "
                    f"camera_params.json with fx, fy, cx, cy beside them."
                )
            cam = read_camera_file(cam_file)
        for fid, c, dep in pairs:
            cid = _rel_id(d / fid, root)
            files = (c, dep) + ((cam_file,) if cam_file else ())
            out.append(
                CaptureRef(
                    cid,
                    files,
                    lambda c=c, dep=dep, cam=cam: _load_loose(c, dep, cam, depth_scale, seed),
                )
            )
    if no_color:
        log.warning(
            "skipped %d depth frame(s) without a colour frame of the same id (e.g. %s)",
            len(no_color),
            no_color[0],
        )
    if not out:
        raise InputError(
            f"No captures under {root}: expected RGB-D folders (camera.json, color.png, "
            f"depth.png) or loose frames NNNNNN-color.png + NNNNNN-depth.png with "
            f"--intrinsics fx,fy,cx,cy or a camera_params.json."
            + (f" Found {len(no_color)} depth frame(s) without colour." if no_color else "")
        )
    return sorted(out, key=lambda c: c.capture_id)


def has_captures(root) -> bool:
    """Whether ``root`` holds an RGB-D folder or a loose colour + depth pair (reads no image,
    raises nothing; :func:`list_captures` then says what is wrong with them, if anything)."""
    root = Path(root)
    if not root.is_dir():
        return False
    for d in (root, *root.rglob("*")):
        if d.is_dir() and not _skip(d, root) and (_rgbd_folder(d) or _loose_pairs(d)[0]):
            return True
    return False
