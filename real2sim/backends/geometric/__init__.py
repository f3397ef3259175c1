"""The geometric backend: scene-first and mask-free, with no learning.

    points in B -> environment planes -> slabs          (environment.py: planes.py,
                                                          edge_boards.py, slabs.py, visibility.py)
                -> remaining points -> instances         (segmentation.py; masks.py: user masks)
                -> free-space carving to the support     (completion.py)
                -> structure, support, fragments, clear  (structure.py, support.py,
                                                          fragments.py, clearance.py)
                -> hidden-depth samples, K > 1            (posterior.py)

``backend.py`` runs these steps in order; ``config.py`` holds every threshold, one nested config
per stage or rule. It is the baseline every learned backend must beat. Sample 0 is deterministic
(``seed`` only drives RANSAC); samples 1..K-1 redraw each object's hidden extent from the prior's
measured error (``posterior.py``), keeping names, environment and visible surfaces.

This module only re-exports the public names.
"""

from __future__ import annotations

from real2sim.backends.geometric.backend import (
    GeometricBackend,
    objects_from_masks,
    resample_objects,
)
from real2sim.backends.geometric.clearance import clear_of_environment
from real2sim.backends.geometric.completion import (
    ObjectEvidence,
    complete_objects,
    reflected_footprint,
)
from real2sim.backends.geometric.config import (
    ClearanceConfig,
    CompletionConfig,
    ContainerConfig,
    EnvironmentConfig,
    FilterConfig,
    FragmentConfig,
    GeometricConfig,
    SegmentationConfig,
    StructureConfig,
    SupportConfig,
)
from real2sim.backends.geometric.environment import EnvironmentModel, environment_model
from real2sim.backends.geometric.fragments import join_fragments
from real2sim.backends.geometric.masks import read_instance_masks
from real2sim.backends.geometric.planes import EnvPlane, detect_planes, surface_residual
from real2sim.backends.geometric.posterior import (
    FACEON_DEPTH_RANGE,
    HIDDEN_SCALE_QUANTILES,
    faceon_scales,
    hidden_scales,
    sample_levels,
)
from real2sim.backends.geometric.segmentation import segment_instances
from real2sim.backends.geometric.slabs import build_slabs, clip_to_workspace, grow_under, slab_mesh
from real2sim.backends.geometric.structure import (
    classify_segment,
    is_container,
    is_structure_piece,
    plan_width,
)
from real2sim.backends.geometric.support import (
    inferred_support,
    occupied_fraction,
    rests_on_other_object,
    support_below,
)
from real2sim.backends.geometric.visibility import flying_pixels, observed_depth

__all__ = [
    "FACEON_DEPTH_RANGE",
    "HIDDEN_SCALE_QUANTILES",
    "ClearanceConfig",
    "CompletionConfig",
    "ContainerConfig",
    "EnvPlane",
    "EnvironmentConfig",
    "EnvironmentModel",
    "FilterConfig",
    "FragmentConfig",
    "GeometricBackend",
    "GeometricConfig",
    "ObjectEvidence",
    "SegmentationConfig",
    "StructureConfig",
    "SupportConfig",
    "build_slabs",
    "classify_segment",
    "clear_of_environment",
    "clip_to_workspace",
    "complete_objects",
    "detect_planes",
    "environment_model",
    "faceon_scales",
    "flying_pixels",
    "grow_under",
    "hidden_scales",
    "inferred_support",
    "is_container",
    "is_structure_piece",
    "join_fragments",
    "objects_from_masks",
    "observed_depth",
    "occupied_fraction",
    "plan_width",
    "read_instance_masks",
    "reflected_footprint",
    "resample_objects",
    "rests_on_other_object",
    "sample_levels",
    "segment_instances",
    "slab_mesh",
    "support_below",
    "surface_residual",
]
