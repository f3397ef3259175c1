"""Input: RGB-D folder, BOP frame and loose files -> Observation."""

from real2sim.io.loaders import (
    load_bop_frame,
    load_loose,
    load_observation,
    load_rgbd_folder,
    parse_workspace,
)

__all__ = [
    "load_bop_frame",
    "load_loose",
    "load_observation",
    "load_rgbd_folder",
    "parse_workspace",
]
