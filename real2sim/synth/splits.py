"""Held-out splits: keep object families or shape-parameter ranges out of training.

Every procedural family draws a shape vector ``u`` in [0, 1]^4; ``u[0]`` is its main shape
parameter (documented per family in :mod:`real2sim.synth.families`, e.g. a bottle's neck
length, a torus's thickness). A :class:`Split` says which families may appear and which band of
``u[0]`` they may use:

* ``--split all`` (default): every family, ``u0`` in [0, 1].
* ``--split train``: families except ``holdout_families``; ``u0`` in [0, ``holdout_u0``).
* ``--split test``: the held-out families with any ``u0``, plus the other families with
  ``u0`` in [``holdout_u0``, 1] (shapes whose main parameter training never saw).

Defaults: ``holdout_families = ("torus", "t_block")`` and ``holdout_u0 = 0.8``; change them with
``--holdout-families`` and ``--holdout-u0``. Train and test scenes use disjoint seeds as long
as their ``--seed`` differs (use e.g. seed 0 for train and 1 for test). For ``--objects`` mesh
folders, hold out files by passing a different folder for the test run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from real2sim.errors import InputError
from real2sim.synth.families import FAMILIES

SPLITS = ("all", "train", "test")


@dataclass(frozen=True)
class Split:
    """Which procedural families and main-parameter band a split may draw.

    Attributes:
        name: "all" | "train" | "test".
        holdout_families: families reserved for the test split.
        holdout_u0: test band of the main shape parameter is [holdout_u0, 1].
    """

    name: str = "all"
    holdout_families: tuple = ("torus", "t_block")
    holdout_u0: float = 0.8

    def __post_init__(self):
        if self.name not in SPLITS:
            raise InputError(f"--split {self.name!r}: expected one of {list(SPLITS)}.")
        bad = [f for f in self.holdout_families if f not in FAMILIES]
        if bad:
            raise InputError(f"--holdout-families: unknown {bad}. Available: {sorted(FAMILIES)}.")
        if not 0.0 < self.holdout_u0 < 1.0:
            raise InputError(f"--holdout-u0 {self.holdout_u0}: expected a value in (0, 1).")

    def families(self, requested: tuple) -> tuple:
        """The requested families this split may use (test keeps all: they get the u0 band)."""
        if self.name == "train":
            return tuple(f for f in requested if f not in self.holdout_families)
        return tuple(requested)

    def u0_range(self, family: str) -> tuple:
        """(lo, hi) allowed for ``u[0]`` of ``family`` in this split."""
        if self.name == "train":
            return (0.0, self.holdout_u0)
        if self.name == "test" and family not in self.holdout_families:
            return (self.holdout_u0, 1.0)
        return (0.0, 1.0)

    def sample_u(self, family: str, rng: np.random.Generator) -> np.ndarray:
        """(4,) shape vector for ``family`` drawn inside this split."""
        u = rng.random(4)
        lo, hi = self.u0_range(family)
        u[0] = lo + (hi - lo) * u[0]
        return u
