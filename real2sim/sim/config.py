"""The options of the conversion Reconstruction -> SimScene, each validated where it is defined.

Light on purpose (no trimesh, no MuJoCo): the CLI builds these from its flags before it loads the
input, so a bad flag is reported at once. A bad value raises
:class:`~real2sim.errors.InputError` whose message names the ``real2sim scene`` flag that sets it
(docs/BAD_INPUTS.md); the classes are re-exported where they are used (``sim.convert``,
``sim.decompose``, ``sim.mjcf``, ``sim.anchor``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from real2sim.errors import InputError

PREPROCESS_MODES = ("off", "on", "auto")  # CoACD's preprocess modes (``--coacd-preprocess``)


def _positive(x) -> bool:
    """Whether ``x`` is a positive finite number."""
    return math.isfinite(x) and x > 0


@dataclass(frozen=True)
class CoacdConfig:
    """CoACD options (passed straight through) plus when to skip it.

    Defaults are chosen for speed on watertight input. Measured on the geometric backend's
    completions of a real capture (ucn_demo frame 0): threshold 0.08 / 16 hulls / resolution 1000
    / 50 MCTS iterations took 1.2-3.1 s per object with hull volume 1.06-1.15x the mesh; these
    defaults (0.15 / 8 / 500 / 30) take ~0.4-1.2 s at 1.13-1.3x. Decimating to 1000 input faces
    (not 2000) and a metric resolution of 300 (not 500) took 0.67x the CPU time on the 49
    completions of 7 inputs that need CoACD (the examples, a 1280x720 synthetic view, 4 UCN
    frames), with hulls 1.167x the mesh volume (1.175x before) and 0.25 % of the mesh volume
    outside them (0.09 % before; 2000 -> 400 faces: 0.48x the time, 0.9 % outside).
    Lower ``threshold`` and raise ``max_convex_hull`` for tighter cavities (bowls, mugs).

    Attributes:
        threshold: concavity threshold, in [0.01, 1] (lower = more hulls, tighter fit)
            (``--coacd-threshold``).
        max_convex_hull: cap on hulls per mesh, >= 1 or -1 = none (``--coacd-max-hulls``).
        preprocess_mode: "auto" | "on" | "off" (off: input is already manifold)
            (``--coacd-preprocess``).
        preprocess_resolution: voxel resolution of the preprocessing remesh, >= 1
            (``--coacd-preprocess-resolution``).
        resolution: sampling resolution of the concavity metric.
        mcts_iterations, mcts_max_depth, mcts_nodes: search effort.
        seed: CoACD's RNG seed.
        convex_ratio: meshes with volume / hull volume above this get one hull and no CoACD
            (the hull of the full-resolution mesh, so round objects keep their curvature).
        input_faces: other meshes are decimated to this many faces before CoACD.

    The fields are hashed into the decomposition cache key (``sim.decompose.mesh_hash``):
    adding one invalidates every cached decomposition.
    """

    threshold: float = 0.15
    max_convex_hull: int = 8
    preprocess_mode: str = "off"
    preprocess_resolution: int = 50
    resolution: int = 300
    mcts_iterations: int = 30
    mcts_max_depth: int = 2
    mcts_nodes: int = 20
    seed: int = 0
    convex_ratio: float = 0.92
    input_faces: int = 1000

    def __post_init__(self):
        if not (0.01 <= self.threshold <= 1.0):
            raise InputError(
                f"--coacd-threshold must lie in [0.01, 1] (CoACD's range), got {self.threshold}."
            )
        if not (self.max_convex_hull == -1 or self.max_convex_hull >= 1):
            raise InputError(
                f"--coacd-max-hulls must be >= 1, or -1 for no limit, got {self.max_convex_hull}."
            )
        if self.preprocess_resolution < 1:
            raise InputError(
                f"--coacd-preprocess-resolution must be >= 1, got {self.preprocess_resolution}."
            )
        if self.preprocess_mode not in PREPROCESS_MODES:
            raise InputError(
                f"--coacd-preprocess must be one of {', '.join(PREPROCESS_MODES)}, "
                f"got {self.preprocess_mode!r}."
            )

    def coacd_kwargs(self) -> dict:
        """Keyword arguments of ``coacd.run_coacd`` (every field but the two skip rules)."""
        d = asdict(self)
        d.pop("convex_ratio")
        d.pop("input_faces")
        return d


@dataclass(frozen=True)
class ContactConfig:
    """Attributes:
    friction: (sliding, torsional, rolling) coefficients; sliding positive (``--friction``),
        the others >= 0.
    timestep: simulation step [s], positive.
    """

    friction: tuple[float, float, float] = (0.9, 0.005, 0.0001)
    timestep: float = 0.002

    def __post_init__(self):
        if len(self.friction) != 3:
            raise InputError(
                f"ContactConfig.friction must be (sliding, torsional, rolling), "
                f"got {self.friction}."
            )
        if not _positive(self.friction[0]):
            raise InputError(
                f"--friction must be a positive finite number, got {self.friction[0]}."
            )
        if not all(math.isfinite(f) and f >= 0 for f in self.friction[1:]):
            raise InputError(
                f"ContactConfig.friction: the torsional and rolling coefficients "
                f"must be finite and >= 0, got {self.friction}."
            )
        if not _positive(self.timestep):
            raise InputError(
                f"ContactConfig.timestep must be positive seconds, got {self.timestep}."
            )


@dataclass(frozen=True)
class AnchorConfig:
    """Attributes:
    enabled: check the scene and anchor objects that do not stay (``--no-anchor`` turns it
        off).
    duration: simulated time per check [s].
    threshold: centre-of-mass displacement at which an object counts as lost [m]: more than
        an object dropping onto its support over a gap the reconstruction left (up to a few
        cm; it settles and is not anchored), less than a fall from a board to the next.
    window: objects lost within this time of the first loss of a round are anchored
        together [s].
    max_rounds: checks at most; the last anchors every object still lost.
    """

    enabled: bool = True
    duration: float = 2.0
    threshold: float = 0.10
    window: float = 0.25
    max_rounds: int = 5

    def __post_init__(self):
        if not (_positive(self.duration) and _positive(self.threshold)):
            raise InputError(
                f"AnchorConfig.duration [s] and .threshold [m] must be positive, "
                f"got {self.duration} and {self.threshold}."
            )
        if not (math.isfinite(self.window) and self.window >= 0):
            raise InputError(f"AnchorConfig.window must be >= 0 seconds, got {self.window}.")
        if self.max_rounds < 1:
            raise InputError(f"AnchorConfig.max_rounds must be >= 1, got {self.max_rounds}.")


@dataclass(frozen=True)
class SimConfig:
    """Attributes:
    density: default object density [kg/m^3], positive (``--density``).
    densities: per-object overrides {name: kg/m^3}, positive (``--density-override``).
    face_budget: max faces of the visual mesh, >= 4 (``--face-budget``).
    hull_face_budget: max faces of the mesh that mass properties and convex hulls are
        computed from (decimating round objects to a few hundred faces shifts where they
        rest: a capsule rolled 10 degrees); CoACD's own input is decimated separately
        (``CoacdConfig.input_faces``).
    coacd: convex decomposition options.
    contact: friction and timestep.
    workers: processes for decomposition (None = all cores).
    separate_overlaps: push free bodies out of initial overlaps with each other deeper than
        2 mm (convex parts bulging into a neighbour's) by translation before the scene is
        written; a body standing on a support is never moved (overlaps between two standing
        bodies are left to MuJoCo); see ``real2sim.sim.depenetrate``.
    split_parts: split each object's convex parts that reach into a neighbouring object or
        the environment (a concave piece's hull spanning the air a neighbour stands in) into
        the hulls of its own surface there, before the separation step; see
        ``real2sim.sim.trim``.
    base_feet: an object whose convex parts, on a flat support, do not carry its centre of
        mass (a rounded completed bottom, CoACD's slices ending in slivers) gets one more
        convex part, the smallest flat foot that does
        (``real2sim.geometry.stability.foot_part``).
    anchor: simulate the written scene and hold every object that leaves its place (falls
        off its support, is thrown out) by a weld to the world (``real2sim.sim.anchor``).
    """

    density: float = 500.0
    densities: dict = field(default_factory=dict)
    face_budget: int = 2000
    hull_face_budget: int = 20000
    coacd: CoacdConfig = field(default_factory=CoacdConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    workers: int | None = None
    separate_overlaps: bool = True
    split_parts: bool = True
    base_feet: bool = True
    anchor: AnchorConfig = field(default_factory=AnchorConfig)

    def __post_init__(self):
        if not all(_positive(v) for v in [self.density, *self.densities.values()]):
            raise InputError(
                f"Densities must be positive finite kg/m^3, got --density "
                f"{self.density} and overrides {self.densities}."
            )
        if self.face_budget < 4:
            raise InputError(
                f"--face-budget must be at least 4 faces per mesh, got "
                f"{self.face_budget} (the default is 2000)."
            )
        if self.hull_face_budget < 4:
            raise InputError(
                f"SimConfig.hull_face_budget must be at least 4 faces, got {self.hull_face_budget}."
            )
        if self.workers is not None and self.workers < 1:
            raise InputError(
                f"SimConfig.workers must be >= 1 or None (all cores), got {self.workers}."
            )
