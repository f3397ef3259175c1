"""``python -m coda_model train|sample ...`` (``real2sim train`` wires in the same ``train``)."""

import os
import sys

# Two OpenMP threads that spin-wait run ~8x slower on a shared, loaded 2-core machine
# (measured); passive waiting costs nothing when the machine is idle. Must precede torch.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from coda_model.cli import main  # noqa: E402

sys.exit(main())
