"""``python -m real2sim.eval ...`` = ``real2sim eval ...``."""

import sys

from real2sim.eval.cli import main

sys.exit(main())
