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
    tracked = subprocess.run(
        ["git", "ls-files", "real2sim", "coda_model", "planners"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    ).stdout.split()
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


def _deps():
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _names(reqs):
    import re

    return {re.split(r"[\s<>=!~\[;]", r, maxsplit=1)[0].lower() for r in reqs}


def test_heavy_dependencies_are_extras():
    """A user of ``real2sim scene --backend geometric`` installs no torch, pinocchio, FCL or OMPL:
    they are the ``coda`` and ``plan`` extras, and ``test`` pulls in both (CI installs ``.[test]``)."""
    project = _deps()
    core, extras = _names(project["dependencies"]), project["optional-dependencies"]
    heavy = {"torch", "safetensors", "pin", "eigenpy", "example-robot-data", "python-fcl", "ompl"}
    assert not core & heavy, core & heavy
    assert _names(extras["coda"]) == {"torch", "safetensors"}
    assert _names(extras["plan"]) == {"pin", "eigenpy", "example-robot-data", "python-fcl", "ompl"}
    assert "real2sim[coda,plan]" in extras["test"]
    assert {"pytest", "hypothesis", "ruff"} <= _names(extras["test"])


def _run(code: str) -> subprocess.CompletedProcess:
    import sys

    return subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300
    )


def test_core_modules_do_not_import_the_extras():
    """The generator and the conversion import no torch, pinocchio or OMPL (fcl is left out of the
    check: trimesh imports it whenever it is installed)."""
    p = _run(
        "import sys, real2sim.synth, real2sim.synth.cli, real2sim.sim.convert; "
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'torch', 'pinocchio', 'ompl', "
        "'safetensors', 'coda_model', 'planners'}))"
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]", p.stdout


@pytest.mark.parametrize(
    "package,module,extra",
    [
        ("planners", "pinocchio", "plan"),
        ("planners", "fcl", "plan"),
        ("planners", "ompl", "plan"),
    ],
)
def test_a_missing_extra_is_named(package, module, extra):
    """Without one of its extra's modules, importing the package says which extra to install."""
    p = _run(
        f"import sys; sys.modules[{module!r}] = None\n"  # as if it were not installed
        f"try:\n    import {package}\nexcept ImportError as e:\n"
        f"    print(e.name); print(e)\nelse:\n    print('imported')"
    )
    assert p.returncode == 0, p.stderr
    name, msg = p.stdout.strip().splitlines()
    assert name == module and f'pip install -e ".[{extra}]"' in msg and module in msg, p.stdout


def test_the_product_imports_without_the_coda_extra():
    """Without torch and safetensors, the backends (coda registers, torch-free), the evaluation
    baselines and coda_model's configs import; the coda backend itself names the extra."""
    p = _run(
        "import sys; sys.modules['torch'] = None; sys.modules['safetensors'] = None\n"
        "import real2sim.backends, real2sim.eval.harness, coda_model.configs\n"
        "from real2sim.backends import get_backend\n"
        "from real2sim.errors import InputError\n"
        "try:\n    get_backend('coda')\nexcept InputError as e:\n    print(e)\n"
    )
    assert p.returncode == 0, p.stderr
    assert 'pip install -e ".[coda]"' in p.stdout, p.stdout
