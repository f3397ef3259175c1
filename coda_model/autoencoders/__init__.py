"""Autoencoders, trained first and then frozen (as TRELLIS's): occupancy, shape, identity."""

from coda_model.autoencoders.cell_vae import CellVAE, IdentityVAE, ShapeVAE
from coda_model.autoencoders.occupancy_vae import OccupancyVAE

__all__ = ["CellVAE", "IdentityVAE", "OccupancyVAE", "ShapeVAE"]
