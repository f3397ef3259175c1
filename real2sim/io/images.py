"""Reading colour and depth images with clear errors. Pure file -> array functions."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from real2sim.errors import InputError

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
import cv2


def read_color(path: Path) -> np.ndarray:
    """Read an 8-bit colour image.

    Returns:
        (H, W, 3) uint8 RGB. Grey images are broadcast to 3 channels; alpha is dropped.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"Colour image not found: {path}. Provide an 8-bit RGB PNG/JPG there.")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(
            f"Cannot read colour image {path}: not a valid image file. "
            "Re-export it as an 8-bit RGB PNG."
        )
    if img.dtype != np.uint8:
        raise InputError(
            f"Colour image {path} is {img.dtype}, expected 8-bit. "
            "Convert it to 8-bit RGB (e.g. scale 16-bit values by 1/257)."
        )
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    elif img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    else:
        raise InputError(f"Colour image {path} has {img.shape[2]} channels; expected 1, 3 or 4.")
    return np.ascontiguousarray(img)


def read_depth(path: Path, depth_scale: float | None = None) -> tuple[np.ndarray, float | None]:
    """Read a depth image as metres.

    ``.png`` (16-bit unsigned; metres = value * depth_scale, default 0.001), ``.npy`` or
    ``.exr`` (float metres). 0 and NaN mean invalid; negative or infinite values are errors.

    Returns:
        depth: (H, W) float32 metres, 0 = invalid.  scale: the depth_scale used (None for float).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(
            f"Depth image not found: {path}. Provide depth.png (16-bit), "
            "depth.npy or depth.exr (float metres)."
        )
    suffix = path.suffix.lower()
    scale = None
    if suffix == ".npy":
        try:
            raw = np.load(path, allow_pickle=False)
        except Exception as e:  # noqa: BLE001 - numpy raises several types on bad files
            raise InputError(
                f"Cannot read depth {path}: {e}. Save it with numpy.save as a "
                "(H, W) float32 array in metres."
            ) from None
        if raw.ndim == 3 and raw.shape[2] == 1:
            raw = raw[:, :, 0]
        if raw.ndim != 2 or not (
            np.issubdtype(raw.dtype, np.integer) or np.issubdtype(raw.dtype, np.floating)
        ):
            raise InputError(
                f"Depth {path} has shape {raw.shape} and dtype {raw.dtype}; "
                "expected a 2-D numeric (H, W) array in metres."
            )
        depth = raw.astype(np.float32)
    elif suffix in (".png", ".exr", ".tif", ".tiff"):
        raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH)
        if raw is None and suffix == ".exr" and not _opencv_has_openexr():
            raise InputError(
                f"Cannot read depth image {path}: this OpenCV build has no OpenEXR "
                "support. Save depth as depth.npy (float32 metres, numpy.save) or a "
                "16-bit depth.png instead."
            )
        if raw is None:
            raise InputError(
                f"Cannot read depth image {path}: not a valid image file. "
                "Re-export it as a 16-bit single-channel PNG (or depth.npy)."
            )
        if raw.ndim == 3:
            raise InputError(
                f"Depth image {path} has {raw.shape[2]} channels; expected a "
                "single-channel 16-bit PNG or float image."
            )
        if raw.dtype == np.uint8:
            raise InputError(
                f"Depth image {path} is 8-bit; 8 bits cannot hold metric depth. "
                "Save depth as a 16-bit PNG (e.g. millimetres, depth_scale 0.001)."
            )
        if np.issubdtype(raw.dtype, np.integer):
            scale = 0.001 if depth_scale is None else float(depth_scale)
            if not (np.isfinite(scale) and 0 < scale <= 1.0):
                raise InputError(
                    f"depth_scale {scale} for {path} is not a plausible number of "
                    "metres per depth unit (0 < depth_scale <= 1; 0.001 for "
                    "millimetres)."
                )
            depth = raw.astype(np.float32) * np.float32(scale)
        else:
            depth = raw.astype(np.float32)
    else:
        raise InputError(f"Unsupported depth file {path}: use .png (16-bit), .npy or .exr.")
    if np.isinf(depth).any():
        raise InputError(
            f"Depth {path} contains infinite values. Mark invalid pixels with 0 or NaN instead."
        )
    depth = np.nan_to_num(depth, nan=0.0)
    if (depth < 0).any():
        raise InputError(
            f"Depth {path} contains negative values (min {depth.min():.4g}). "
            "Depth must be >= 0 metres along the optical axis (0 = invalid)."
        )
    return depth, scale


def _opencv_has_openexr() -> bool:
    """Whether this OpenCV build was compiled with the OpenEXR codec."""
    for line in cv2.getBuildInformation().splitlines():
        if "OpenEXR:" in line:
            return "NO" not in line.split("OpenEXR:", 1)[1]
    return False
