"""Loaders for the three input layouts: RGB-D folder, BOP frame, loose files.

All return an :class:`~real2sim.observation.Observation` or raise
:class:`~real2sim.errors.InputError` naming the file and the fix.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from real2sim.camera import backproject_depth, intrinsics_matrix, transform_points
from real2sim.errors import InputError
from real2sim.io.images import read_color, read_depth
from real2sim.io.validate import check_depth_values, check_intrinsics, check_rigid, check_sizes
from real2sim.io.world_frame import central_view_mask, default_workspace, estimate_T_wc
from real2sim.observation import Observation, Workspace

DEPTH_NAMES = ("depth.png", "depth.npy", "depth.exr")


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise InputError(
            f"Camera file not found: {path}. Write a camera.json with "
            "fx, fy, cx, cy, width, height (see the README's input format)."
        )
    try:
        data = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError, RecursionError) as e:
        # ValueError covers JSONDecodeError and integers beyond Python's digit limit
        raise InputError(
            f"Cannot parse {path}: {str(e)[:200]}. It must be valid JSON "
            "(UTF-8 text, numbers of ordinary size)."
        ) from None
    except OSError as e:
        raise InputError(f"Cannot read {path}: {e.strerror or e}. Check its permissions.") from None
    if not isinstance(data, dict):
        raise InputError(f"{path} must hold a JSON object, found {type(data).__name__}.")
    return data


def _number(data: dict, key: str, path: Path, default=None) -> float:
    if key not in data:
        if default is not None:
            return default
        raise InputError(f"{path} lacks '{key}'. Required keys: fx, fy, cx, cy, width, height.")
    try:
        v = float(data[key])
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{path}: '{key}' must be a number, got {_short(data[key])}.") from None
    return v


def _size(data: dict, key: str, path: Path) -> int:
    """A positive integer image dimension [px]."""
    v = _number(data, key, path)
    if not (np.isfinite(v) and 1 <= v <= 100_000 and v == int(v)):
        raise InputError(f"{path}: '{key}' must be a positive whole number of pixels, got {v!r}.")
    return int(v)


def _short(value, n: int = 80) -> str:
    """``repr(value)`` cut to ``n`` characters, for messages about arbitrary user JSON."""
    try:
        r = repr(value)
    except ValueError:  # an integer beyond Python's digit limit
        r = f"<{type(value).__name__}>"
    return r if len(r) <= n else r[:n] + "..."


def parse_workspace(spec, source: str) -> Workspace:
    """Workspace from ``{"center": [x, y, z], "size": s or [sx, sy, sz]}`` (metres, world)."""
    if not isinstance(spec, dict) or "center" not in spec or "size" not in spec:
        raise InputError(
            f'{source}: workspace B must be {{"center": [x, y, z], "size": '
            f"[sx, sy, sz]}} in metres, got {_short(spec)}."
        )
    try:
        c = np.asarray(spec["center"], np.float64).reshape(3)
        s = np.broadcast_to(np.asarray(spec["size"], np.float64), (3,)).copy()
    except (TypeError, ValueError, OverflowError):
        raise InputError(
            f"{source}: workspace B center must be 3 numbers and size 1 or 3 "
            f"numbers, got {_short(spec)}."
        ) from None
    if not np.isfinite(c).all():
        raise InputError(f"{source}: workspace B center must be finite metres, got {c}.")
    if not np.isfinite(s).all() or (s <= 0).any() or (s > 20).any():
        raise InputError(f"{source}: workspace B size must be positive metres (<= 20), got {s}.")
    return Workspace(c, s)


def build_observation(
    rgb, depth, K, T_wc, workspace, source, color_path, depth_path, depth_scale=None, seed: int = 0
) -> Observation:
    """Validate the parts of a capture and assemble an Observation.

    ``T_wc`` None -> estimated from the support plane; ``workspace`` None -> default 1 m cube.
    """
    check_sizes(rgb, depth, color_path, depth_path)
    h, w = depth.shape
    check_intrinsics(K, w, h, source)
    check_depth_values(depth, depth_path, depth_scale)
    pc = backproject_depth(depth, K)[depth > 0]
    if T_wc is None:
        T_wc, T_src = estimate_T_wc(pc, seed=seed, source=source), "estimated"
    else:
        T_wc, T_src = check_rigid(T_wc, source), "given"
    pw = transform_points(T_wc, pc)
    if workspace is None:
        workspace = default_workspace(pw, seed=seed, central=central_view_mask(pc))
    n_in = int(workspace.contains(pw).sum())
    if n_in < 100:
        raise InputError(
            f"{source}: only {n_in} observed points lie inside the workspace B "
            f"(center {workspace.center.round(3).tolist()}, size "
            f"{workspace.size.round(3).tolist()} m, world frame). Move B over the "
            "scene, or check T_wc and the depth unit."
        )
    return Observation(
        rgb=rgb,
        depth=depth.astype(np.float32),
        K=K,
        T_wc=T_wc,
        T_wc_source=T_src,
        workspace=workspace,
        source=source,
        depth_scale=depth_scale,
    )


def load_rgbd_folder(path, seed: int = 0) -> Observation:
    """Load ``color.png`` + ``depth.{png,npy,exr}`` + ``camera.json`` from a folder.

    camera.json: ``fx, fy, cx, cy, width, height`` [px]; optional ``depth_scale`` (metres per
    unit of depth.png, default 0.001), ``T_wc`` (4x4 camera-to-world, +z up, metres) and ``B``
    (``{"center": [x, y, z], "size": [sx, sy, sz]}``, metres, world frame).
    """
    folder = Path(path)
    if not folder.is_dir():
        raise InputError(f"Input folder not found: {folder}.")
    cam_path = folder / "camera.json"
    cam = _read_json(cam_path)
    color_path = folder / "color.png"
    if not color_path.exists() and (folder / "color.jpg").exists():
        color_path = folder / "color.jpg"
    depth_path = next((folder / n for n in DEPTH_NAMES if (folder / n).exists()), None)
    if depth_path is None:
        raise InputError(f"No depth image in {folder}: expected one of {list(DEPTH_NAMES)}.")
    rgb = read_color(color_path)
    scale = _number(cam, "depth_scale", cam_path, default=0.001)
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"{cam_path}: depth_scale must be positive metres per unit, got {scale}.")
    depth, used_scale = read_depth(depth_path, scale)
    K = intrinsics_matrix(*(_number(cam, k, cam_path) for k in ("fx", "fy", "cx", "cy")))
    w, h = _size(cam, "width", cam_path), _size(cam, "height", cam_path)
    if (w, h) != (depth.shape[1], depth.shape[0]):
        raise InputError(
            f"{cam_path} says {w}x{h} but {depth_path.name} is "
            f"{depth.shape[1]}x{depth.shape[0]}. Fix width/height in camera.json."
        )
    T_wc = cam.get("T_wc")
    B = parse_workspace(cam["B"], str(cam_path)) if cam.get("B") is not None else None
    return build_observation(
        rgb, depth, K, T_wc, B, str(folder), color_path, depth_path, used_scale, seed
    )


def load_bop_frame(scene_dir, frame: int, seed: int = 0) -> Observation:
    """Load frame ``frame`` of a BOP scene (``scene_camera.json``, ``rgb/``, ``depth/``).

    BOP stores ``cam_K`` (row-major 3x3), ``depth_scale`` (depth.png unit in mm), and optionally
    ``cam_R_w2c``/``cam_t_w2c`` (world-to-camera, translation in mm). With no world pose the
    frame is estimated from the support plane.
    """
    scene = Path(scene_dir)
    cam_path = scene / "scene_camera.json"
    cams = _read_json(cam_path)
    key = str(int(frame))
    if key not in cams:
        some = sorted(cams, key=lambda s: int(s) if s.isdigit() else 0)[:10]
        raise InputError(f"Frame {frame} not in {cam_path}. Available frames include {some}.")
    entry = cams[key]
    if not isinstance(entry, dict):
        raise InputError(
            f"{cam_path}: frame {frame} must be an object with cam_K and "
            f"depth_scale, found {type(entry).__name__}."
        )
    try:
        K = np.asarray(entry["cam_K"], np.float64).reshape(3, 3)
    except (KeyError, ValueError, TypeError, OverflowError):
        raise InputError(f"{cam_path}: frame {frame} lacks a 9-number cam_K.") from None
    stem = f"{int(frame):06d}"
    color_path = next(
        (
            p
            for ext in (".png", ".jpg", ".tif")
            for sub in ("rgb", "gray")
            if (p := scene / sub / (stem + ext)).exists()
        ),
        scene / "rgb" / (stem + ".png"),
    )
    depth_path = scene / "depth" / (stem + ".png")
    depth_scale_mm = _number(entry, "depth_scale", cam_path, default=1.0)
    if not (np.isfinite(depth_scale_mm) and depth_scale_mm > 0):
        raise InputError(
            f"{cam_path}: frame {frame} depth_scale must be positive millimetres "
            f"per depth.png unit (BOP convention, e.g. 1.0), got {depth_scale_mm}."
        )
    rgb = read_color(color_path)
    depth, scale = read_depth(depth_path, depth_scale_mm / 1000.0)
    T_wc = None
    if "cam_R_w2c" in entry and "cam_t_w2c" in entry:
        T_cw = np.eye(4)
        try:
            T_cw[:3, :3] = np.asarray(entry["cam_R_w2c"], np.float64).reshape(3, 3)
            T_cw[:3, 3] = np.asarray(entry["cam_t_w2c"], np.float64).reshape(3) / 1000.0
        except (ValueError, TypeError, OverflowError):
            raise InputError(
                f"{cam_path}: frame {frame} cam_R_w2c must be 9 numbers (row-major "
                "rotation) and cam_t_w2c 3 numbers [mm]; or omit both to estimate "
                "the world frame."
            ) from None
        T_cw = check_rigid(T_cw, f"{cam_path} frame {frame} (cam_R_w2c, cam_t_w2c)")
        T_wc = np.linalg.inv(T_cw)
    return build_observation(
        rgb, depth, K, T_wc, None, f"{scene} frame {frame}", color_path, depth_path, scale, seed
    )


def parse_intrinsics(text: str) -> np.ndarray:
    """``"fx,fy,cx,cy"`` -> K (3, 3)."""
    try:
        vals = [float(v) for v in str(text).split(",")]
    except ValueError:
        vals = []
    if len(vals) != 4:
        raise InputError(
            f"--intrinsics must be four comma-separated numbers fx,fy,cx,cy in "
            f"pixels, got {text!r}."
        )
    return intrinsics_matrix(*vals)


def load_loose(
    color, depth, intrinsics, depth_scale: float = 0.001, T_wc=None, workspace=None, seed: int = 0
) -> Observation:
    """Load loose files: colour image, depth image, ``"fx,fy,cx,cy"`` intrinsics."""
    K = parse_intrinsics(intrinsics) if isinstance(intrinsics, str) else np.asarray(intrinsics)
    if depth_scale is None or not (np.isfinite(depth_scale) and depth_scale > 0):
        raise InputError(f"--depth-scale must be positive metres per unit, got {depth_scale}.")
    rgb = read_color(Path(color))
    d, scale = read_depth(Path(depth), depth_scale)
    return build_observation(
        rgb, d, K, T_wc, workspace, f"{color} + {depth}", color, depth, scale, seed
    )


def load_observation(
    path=None,
    *,
    frame: int | None = None,
    color=None,
    depth=None,
    intrinsics=None,
    depth_scale: float | None = None,
    seed: int = 0,
) -> Observation:
    """Dispatch on the input layout: BOP scene (``scene_camera.json``), RGB-D folder, or loose files."""
    if path is None:
        if color is None or depth is None or intrinsics is None:
            raise InputError("Give an input folder, or all of --color, --depth and --intrinsics.")
        return load_loose(
            color, depth, intrinsics, 0.001 if depth_scale is None else depth_scale, seed=seed
        )
    p = Path(path)
    if not p.exists():
        raise InputError(f"Input not found: {p}.")
    if (p / "scene_camera.json").exists():
        if frame is None:
            raise InputError(f"{p} is a BOP scene: choose a frame with --frame N.")
        return load_bop_frame(p, frame, seed)
    if p.is_dir():
        obs = load_rgbd_folder(p, seed)
        return obs
    raise InputError(
        f"{p} is neither an RGB-D folder (color.png, depth.png, camera.json) nor a "
        "BOP scene (scene_camera.json, rgb/, depth/)."
    )
