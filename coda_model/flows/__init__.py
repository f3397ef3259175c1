"""Flow-matching math (path, solver) and the three flow networks."""

from coda_model.flows.identity_flow import IdentityFlow
from coda_model.flows.occupancy_flow import OccupancyFlow
from coda_model.flows.path import FlowPath, PathSample, grounded_init, seeded_noise
from coda_model.flows.shape_flow import ShapeFlow
from coda_model.flows.solver import ODESolver

__all__ = [
    "FlowPath",
    "IdentityFlow",
    "ODESolver",
    "OccupancyFlow",
    "PathSample",
    "ShapeFlow",
    "grounded_init",
    "seeded_noise",
]
