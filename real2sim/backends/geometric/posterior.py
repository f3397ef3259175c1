"""Posterior samples of the hidden geometry for the geometric backend.

Completion rule (1) reflects an object's visible footprint through the midpoint of its two
grazing points: a point estimate of how far the object reaches behind what the camera saw. How
far it really reaches varies with the object. Measured on the fixed evaluation set
(``python benchmarks/calibrate_hidden_depth.py --data fixed-small``: 203 objects at least half
visible, clean depth and ground-truth masks), the ratio of an object's true extent behind the
centre to the reflected extent, along the viewing direction, has the quantiles in
``HIDDEN_SCALE_QUANTILES`` (median 0.94: the prior is nearly unbiased; interquartile range
0.47-1.22: it is not precise).

Sample 0 of the backend is the point estimate (scale 1), so ``scene.xml`` is the same with or
without ``--samples``. Each further sample draws one scale per object from these quantiles
(inverse CDF, linear between the tabulated levels, levels 5 %-95 %) and completes the object
again with its reflected part scaled by it about the centre. Names, the split into objects and
environment, and the environment itself are those of sample 0: only hidden geometry varies, so
the planner can match objects across samples by name.

A face seen head-on (``completion.faceon_extension``) has no reflection to scale: its hidden
depth is a prior, the smaller of its visible width and height. Nothing in the view says how deep
such a box is, from a flat one to one several times deeper than wide (a product seen from its
narrow end), so its samples draw the depth factor log-uniformly in ``FACEON_DEPTH_RANGE``, from
their own random stream (the reflection scales of the same seed are unchanged); the environment
cuts a sample that reaches past the back wall (``clearance.clear_of_environment``).
"""

from __future__ import annotations

import numpy as np

# (level, ratio of true to reflected hidden extent), fixed-small, see the module docstring
HIDDEN_SCALE_QUANTILES = (
    (0.05, 0.12),
    (0.10, 0.26),
    (0.25, 0.47),
    (0.50, 0.94),
    (0.75, 1.22),
    (0.90, 1.58),
    (0.95, 2.28),
)


#: (low, high) factor on a face-on object's prior depth, drawn log-uniformly per sample
FACEON_DEPTH_RANGE = (0.5, 3.0)


def draw_faceon_scales(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n,) float64 factors on the prior depth of faces seen head-on (log-uniform in
    ``FACEON_DEPTH_RANGE``)."""
    lo, hi = np.log(FACEON_DEPTH_RANGE)
    return np.exp(rng.uniform(lo, hi, n))


def draw_hidden_scales(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n,) float64 scales of the reflected hidden part, drawn from the measured quantiles."""
    levels, values = (np.array(v) for v in zip(*HIDDEN_SCALE_QUANTILES))
    return np.interp(rng.uniform(levels[0], levels[-1], n), levels, values)
