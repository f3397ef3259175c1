import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    """CoACD cache per test session, so tests never read a user's cache."""
    monkeypatch.setenv("REAL2SIM_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))

