"""The packages' data files (benchmark specs, the CODA checkpoint) are declared as package data,
so a non-editable install (``pip install .``, a wheel) ships them."""

import fnmatch
import subprocess
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

ROOT = Path(__file__).resolve().parents[1]


def test_every_data_file_of_the_packages_is_package_data():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    patterns = cfg["package-data"]
    tracked = subprocess.run(["git", "ls-files", "real2sim", "coda_model", "planners"], cwd=ROOT,
                             capture_output=True, text=True).stdout.split()
    if not tracked:  # not a git checkout (an unpacked sdist): nothing to compare against
        return
    needed = [f for f in tracked if not f.endswith((".py", ".md", ".sh", ".jsonl"))]
    missing = []
    for f in needed:
        pkg, rel = f.split("/", 1)
        if not any(fnmatch.fnmatch(rel, p.replace("**/", "*")) for p in patterns.get(pkg, [])):
            missing.append(f)
    assert not missing, f"not declared in [tool.setuptools.package-data]: {missing}"
    assert any(f.endswith("model.safetensors") for f in needed)  # the check sees the checkpoint
