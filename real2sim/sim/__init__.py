"""Simulation conversion: repair -> convex decomposition -> mass/inertia -> MJCF (compiled)."""
