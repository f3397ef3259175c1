"""Frozen configuration of the synthetic scene generator (one field per CLI flag)."""

from __future__ import annotations

from dataclasses import dataclass, field

from real2sim.errors import InputError
from real2sim.synth.families import FAMILIES
from real2sim.synth.layouts import LAYOUTS
from real2sim.synth.splits import Split


@dataclass(frozen=True)
class SensorConfig:
    """Depth sensor model (RealSense-D435-like); see :mod:`real2sim.synth.sensor`.

    Attributes:
        enabled: apply the model to the written depth (the clean depth is kept in gt/).
        sigma_base: noise std at 0 m [m]; sigma_quad: extra std per m^2 of depth [m/m^2].
        baseline: stereo baseline [m]; subpixel: disparity quantisation step [px].
        edge_dropout: probability of losing a pixel next to a depth discontinuity.
        edge_jump: depth jump that counts as a discontinuity [m].
        dark_threshold: luminance (0-255) below which surfaces start to drop out.
        dark_dropout: dropout probability on the darkest surfaces.
        grazing_deg: incidence angle above which pixels start to drop out [deg].
        hole_blobs: mean number of random dropout blobs per image.
    """

    enabled: bool = True
    sigma_base: float = 0.0008
    sigma_quad: float = 0.0018
    baseline: float = 0.05
    subpixel: float = 0.08
    edge_dropout: float = 0.5
    edge_jump: float = 0.02
    dark_threshold: float = 35.0
    dark_dropout: float = 0.6
    grazing_deg: float = 72.0
    hole_blobs: float = 2.0


@dataclass(frozen=True)
class SynthConfig:
    """What one run of ``real2sim synth`` makes.

    Attributes:
        layout: "table" | "shelf" | "container" | "mixed" (a layout drawn per scene).
        width, height: image size [px]; intrinsics are a D435-like camera scaled to it.
        views: RGB-D views per scene.
        min_objects, max_objects: objects per scene (inclusive).
        families: procedural families to draw from.
        mesh_fraction: with an object library, the fraction of objects taken from it.
        split: held-out split (families / parameter band).
        workspace_size: edge of the cubic workspace B [m].
        occupancy_resolution: R of the coarse (R, R, R) occupancy over B.
        settle_time_max: settling simulation limit [s]; settle_speed: rest threshold [m/s].
        max_attempts: redraws of a rejected scene before giving up on that index.
        sensor: depth sensor model.
    """

    layout: str = "table"
    width: int = 640
    height: int = 480
    views: int = 8
    min_objects: int = 5
    max_objects: int = 12
    families: tuple = tuple(FAMILIES)
    mesh_fraction: float = 0.5
    split: Split = field(default_factory=Split)
    workspace_size: float = 1.0
    occupancy_resolution: int = 64
    settle_time_max: float = 4.0
    settle_speed: float = 0.002
    max_attempts: int = 20
    sensor: SensorConfig = field(default_factory=SensorConfig)

    def __post_init__(self):
        if self.layout not in LAYOUTS + ("mixed",):
            raise InputError(
                f"--layout {self.layout!r}: expected one of {list(LAYOUTS) + ['mixed']}."
            )
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise InputError(f"--width/--height {self.width}x{self.height}: expected 16..4096 px.")
        if self.views < 1:
            raise InputError(f"--views {self.views}: expected at least 1.")
        if not 1 <= self.min_objects <= self.max_objects <= 30:
            raise InputError(
                f"objects per scene {self.min_objects}..{self.max_objects}: expected "
                "1 <= min <= max <= 30."
            )
        bad = [f for f in self.families if f not in FAMILIES]
        if bad or not self.families:
            raise InputError(f"--families: unknown or empty {bad}. Available: {sorted(FAMILIES)}.")
        if not self.split.families(self.families):
            raise InputError(
                f"--split {self.split.name}: every requested family "
                f"{list(self.families)} is held out; request other families."
            )
        if not 0.1 <= self.workspace_size <= 3.0:
            raise InputError(f"--workspace-size {self.workspace_size}: expected 0.1..3 m.")
        if not 8 <= self.occupancy_resolution <= 256:
            raise InputError(
                f"--occupancy-resolution {self.occupancy_resolution}: expected 8..256."
            )
