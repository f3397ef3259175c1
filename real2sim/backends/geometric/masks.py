"""User-given instance masks (``real2sim scene --masks``): read and checked."""

from __future__ import annotations

import cv2
import numpy as np

from real2sim.errors import InputError

__all__ = ["read_instance_masks"]


def read_instance_masks(path, shape: tuple[int, int]) -> np.ndarray:
    """Instance-label image -> (H, W) int32 labels (0 = none), renumbered 1..M in order of
    first appearance of the ids. Raises InputError if unusable.

    Args:
        path: a single-channel PNG (8 or 16 bit): 0 = background, k = instance k.
        shape: (H, W) of the capture the masks belong to.
    """
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH)
    if img is None:
        raise InputError(
            f"Cannot read instance masks {path}: expected a single-channel PNG "
            "with 0 for background and 1..N for instances."
        )
    if img.ndim != 2:
        raise InputError(
            f"Instance masks {path} have {img.shape[2]} channels; expected one "
            "channel of instance ids (0 = background)."
        )
    if img.shape != tuple(shape):
        raise InputError(
            f"Instance masks {path} are {img.shape[1]}x{img.shape[0]} but the "
            f"capture is {shape[1]}x{shape[0]}; give masks of the image's size."
        )
    labels = img.astype(np.int32)
    if labels.max() == 0:
        raise InputError(f"Instance masks {path} hold no instance (all 0).")
    # renumber to 1..M in order of first appearance of the ids
    ids = np.unique(labels[labels > 0])
    lut = np.zeros(labels.max() + 1, np.int32)
    lut[ids] = np.arange(1, len(ids) + 1)
    return lut[labels]
