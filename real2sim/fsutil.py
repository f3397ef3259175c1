"""File-system helpers at the bottom of the package (no real2sim imports): entries that killed
processes left behind.

Temporary entries are named ``<prefix>-PID-<suffix>`` after the process that made them (staging
folders ``.<stem>.tmp-PID-XXXX`` beside an output, commit journals ``.<stem>.old-PID-XXXX``,
conversion bundles ``real2sim-bundle-PID-XXXX`` in the temporary directory), so a later run can
tell those of a dead process, and only those, and remove them.
"""

from __future__ import annotations

import os
from pathlib import Path


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (one of another user, which cannot be signalled, does)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def dead_entries(folder: Path, pattern: str) -> list[Path]:
    """Entries of ``folder`` matching the glob ``pattern`` and named ``...-PID-<suffix>`` whose
    process ``PID`` is no longer alive (left by a killed run)."""
    out = []
    for p in Path(folder).glob(pattern):
        pid = p.name.split("-")[-2] if p.name.count("-") >= 2 else ""
        if pid.isdigit() and not pid_alive(int(pid)):
            out.append(p)
    return out
