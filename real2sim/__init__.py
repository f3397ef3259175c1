"""real2sim: one RGB-D photo of a cluttered table, shelf or bin in, a physics scene out.

Pipeline (each arrow one module)::

    io.load_*          -> Observation            (real2sim.observation)
    backends.get(...)  -> Reconstruction         (real2sim.reconstruction)
    sim.build_sim_scene-> SimScene (compiled MJCF) (real2sim.sim)
    scene.write_scene  -> scene.xml, scene.json, assets/
"""

import os as _os

# Headless rendering: MuJoCo picks its GL backend when first imported, so choose EGL before any
# submodule imports mujoco (a user's own MUJOCO_GL wins).
_os.environ.setdefault("MUJOCO_GL", "egl")
# torch on a shared CPU: spinning OpenMP threads were measured up to 8x slower (coda_model/README)
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from real2sim.errors import InputError, Real2SimError

__version__ = "0.1.0"
__all__ = ["InputError", "Real2SimError", "__version__"]
