"""Pure geometry functions on numpy arrays (planes, point clouds, voxels)."""
