"""``python -m real2sim.synth ...`` (same flags as ``real2sim synth``)."""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

from real2sim.synth.cli import main  # noqa: E402

sys.exit(main())
