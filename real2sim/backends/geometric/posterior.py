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
without ``--samples``. Each further sample takes one scale per object from these quantiles
(inverse CDF, linear between the tabulated levels, levels 5 %-95 %) and completes the object
again with its reflected part scaled by it about the centre.

The levels are stratified, not drawn independently (``sample_levels``): sample k's level for an
object is the k-th point of the van der Corput sequence (1/2, 1/4, 3/4, 1/8, ...) shifted by a
random offset of the object's own, modulo 1 (a Cranley-Patterson rotation). Each sample's level
is still uniform, so every sample is a sample of the posterior, but K - 1 samples spread over the
levels instead of clustering: with K = 8 an object's 7 levels are 1/8 apart, so its deepest
sample is above the 3/4 level always and above 7/8 for 7 objects in 8, where 7 independent
draws all stay below 7/8 for 39 % of the objects. A robust planner, which must clear every
sample, then sees the deep tail of every object. Names, the split into objects and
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


def van_der_corput(k: int) -> float:
    """The k-th point (k >= 1) of the base-2 van der Corput sequence: 1/2, 1/4, 3/4, 1/8, ...
    (the bits of k mirrored about the binary point); its first 2^m - 1 points are the multiples
    of 2^-m."""
    out, scale = 0.0, 0.5
    while k:
        out += scale * (k & 1)
        k >>= 1
        scale /= 2
    return out


def sample_levels(seed: int, k: int, n: int, stream: int = 0) -> np.ndarray:
    """(n,) float64 levels in [0, 1) of posterior sample ``k`` >= 1 for n objects: the van der
    Corput point of k shifted by each object's random offset (drawn from ``seed`` and
    ``stream``, the same for every k), modulo 1. Each level alone is uniform on [0, 1); an
    object's levels over k = 1..2^m - 1 are 2^-m apart."""
    shift = np.random.default_rng([seed, 0, stream]).uniform(size=n)
    return (van_der_corput(k) + shift) % 1.0


def faceon_scales(levels: np.ndarray) -> np.ndarray:
    """Factors on the prior depth of faces seen head-on at ``levels`` (each in [0, 1)):
    log-uniform in ``FACEON_DEPTH_RANGE``."""
    lo, hi = np.log(FACEON_DEPTH_RANGE)
    return np.exp(lo + (hi - lo) * np.asarray(levels, np.float64))


def hidden_scales(levels: np.ndarray) -> np.ndarray:
    """Scales of the reflected hidden part at ``levels`` (each in [0, 1), spread over the
    measured quantiles' levels 5 %-95 %, linear between them)."""
    q, values = (np.array(v) for v in zip(*HIDDEN_SCALE_QUANTILES))
    return np.interp(q[0] + (q[-1] - q[0]) * np.asarray(levels, np.float64), q, values)
