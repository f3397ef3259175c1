"""``python -m planners SCENE --target NAME --out plan.json`` (same as ``real2sim plan``)."""

import sys

from planners.cli import main

sys.exit(main())
