"""The import layers of docs/CONTRACTS.md: no module imports a layer above its own.

Every module under ``real2sim/``, ``coda_model/`` and ``planners/`` is parsed with ``ast``
(top-level and function-local imports, ``import x`` and ``from x import y``, relative imports
resolved) and mapped to its layer by :data:`LAYERS`, the same table as CONTRACTS.md. A module
may import its own layer or a lower one, never a higher one; within a layer the top-level
subpackages import each other without cycles, and the rules in :data:`FORBIDDEN` hold inside a
layer too. Nothing is imported to run these checks (except the subprocess checks at the end).
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("real2sim", "coda_model", "planners")

# layer -> module prefixes (a prefix covers its submodules; the most specific entry wins).
# "*.cli" / "*.__main__": every subcommand module, whatever its package.
LAYERS: dict[int, tuple[str, ...]] = {
    0: ("real2sim.errors", "real2sim.camera", "real2sim.fsutil"),
    1: ("real2sim.observation", "real2sim.reconstruction", "real2sim.geometry"),
    2: ("real2sim.io", "real2sim.render", "real2sim.observed", "real2sim.backends.registry"),
    3: ("real2sim.backends", "real2sim.sim", "real2sim.synth", "coda_model"),
    4: (
        "real2sim.output",
        "real2sim.manifest",
        "real2sim.preview",
        "real2sim.scene",
        "real2sim.eval",
        "planners",
    ),
    5: ("real2sim.cli", "*.cli", "*.__main__"),
}
# the root package only (it re-exports real2sim.errors); real2sim.<new> must be classified
EXACT = {"real2sim": 0}

# (importer prefix, imported prefix): not allowed even where the layers would allow it
FORBIDDEN = (
    ("real2sim.backends", "real2sim.sim"),
    ("real2sim.backends", "real2sim.eval"),
    ("real2sim.backends", "real2sim.scene"),
    ("real2sim.sim", "real2sim.backends"),
    ("real2sim.scene", "planners"),
)


def _under(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def layer_of(module: str) -> int | None:
    """The layer of ``module`` (None: not in the table)."""
    if module in EXACT:
        return EXACT[module]
    last = module.rsplit(".", 1)[-1]
    if f"*.{last}" in LAYERS[5] and module.count("."):
        return 5
    best = None
    for layer, prefixes in LAYERS.items():
        for p in prefixes:
            if (
                not p.startswith("*")
                and _under(module, p)
                and (best is None or len(p) > len(best[1]))
            ):
                best = (layer, p)
    return None if best is None else best[0]


def unit_of(module: str) -> str:
    """The top-level subpackage a module belongs to (``real2sim.eval``, ``coda_model``)."""
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "real2sim" and len(parts) > 1 else parts[0]


def _module_files() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            rel = f.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if "__pycache__" in parts:
                continue
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


MODULES = _module_files()


def imports_of(module: str, path: Path) -> list[tuple[str, int]]:
    """(imported module, line) for every import of PACKAGES' modules in ``path``."""
    is_pkg = path.name == "__init__.py"
    package = module if is_pkg else module.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                base = ".".join(base + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            # ``from pkg import sub`` imports the submodule where one exists
            targets = [
                f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names
            ]
        else:
            continue
        out += [(t, node.lineno) for t in dict.fromkeys(targets) if t.split(".")[0] in PACKAGES]
    return out


GRAPH = {m: imports_of(m, f) for m, f in MODULES.items()}


def test_every_module_has_a_layer():
    missing = sorted(m for m in MODULES if layer_of(m) is None)
    assert not missing, (
        "modules missing from the layer table (tests/test_layers.py LAYERS and "
        "docs/CONTRACTS.md): " + ", ".join(missing)
    )


def _packages_run(importer: str, target: str) -> list[str]:
    """The packages Python runs to import ``target`` from ``importer``: ``target`` and its
    parent packages (``import real2sim.backends.registry`` runs ``real2sim/backends/__init__``),
    less those ``importer`` already sits in."""
    parts = target.split(".")
    chain = [".".join(parts[:i]) for i in range(len(parts), 0, -1)]
    return [c for c in chain if c in MODULES and not _under(importer, c)] or [target]


def test_no_module_imports_a_higher_layer():
    bad = []
    for m, imps in GRAPH.items():
        lm = layer_of(m)
        for t, line in imps:
            for run in _packages_run(m, t):
                lt = layer_of(run)
                if lm is not None and lt is not None and lt > lm:
                    via = "" if run == t else f" (via its package {run})"
                    bad.append(
                        f"{m} (layer {lm}) imports {t}{via} (layer {lt}) "
                        f"[{MODULES[m].relative_to(ROOT)}:{line}]"
                    )
                    break
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_forbidden_imports():
    bad = [
        f"{m} imports {t} [{MODULES[m].relative_to(ROOT)}:{line}]"
        for m, imps in GRAPH.items()
        for t, line in imps
        for a, b in FORBIDDEN
        if _under(m, a) and _under(t, b)
    ]
    assert not bad, "forbidden imports:\n" + "\n".join(bad)


def test_imports_name_existing_modules():
    """No import of a module that is gone (e.g. one moved by a refactor)."""
    bad = [
        f"{m} imports {t} [{MODULES[m].relative_to(ROOT)}:{line}]"
        for m, imps in GRAPH.items()
        for t, line in imps
        if t not in MODULES
    ]
    assert not bad, "imports of missing modules:\n" + "\n".join(bad)


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_no_cycles_between_subpackages_of_a_layer():
    edges: dict[str, set[str]] = {}
    for m, imps in GRAPH.items():
        for t, _ in imps:
            um, ut = unit_of(m), unit_of(t)
            if um != ut and layer_of(m) == layer_of(t):
                edges.setdefault(um, set()).add(ut)
    cycles = _cycles(edges)
    assert not cycles, "import cycles between subpackages of one layer: " + "; ".join(
        " <-> ".join(c) for c in cycles
    )


def test_no_module_cycles_in_eval():
    """real2sim.eval's modules import each other without cycles (bop/dataset once did)."""
    edges = {
        m: {t for t, _ in imps if _under(t, "real2sim.eval") and t != m}
        for m, imps in GRAPH.items()
        if _under(m, "real2sim.eval")
    }
    # a package __init__ importing its own submodules is not a cycle of the design
    edges = {m: {t for t in ts if not _under(m, t)} for m, ts in edges.items()}
    assert not _cycles(edges)


def test_layer_table_matches_contracts():
    text = (ROOT / "docs" / "CONTRACTS.md").read_text()
    missing = [p for ps in LAYERS.values() for p in ps if f"`{p}" not in text]
    assert not missing, f"docs/CONTRACTS.md does not name {missing}"


def _loaded_after(statement: str) -> set[str]:
    code = f"import sys; {statement}; print('\\n'.join(sys.modules))"
    p = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=False,
        cwd=ROOT,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert p.returncode == 0, p.stderr
    return set(p.stdout.split())


def _heavy(mods: set[str], prefixes) -> list[str]:
    return sorted(m for m in mods if any(_under(m, p) for p in prefixes))


@pytest.mark.parametrize(
    "statement, not_loaded",
    [
        ("import real2sim.sim.convert", ("real2sim.backends", "real2sim.eval", "torch")),
        (
            "import real2sim.backends",
            ("torch", "coda_model.pipeline", "coda_model.models", "real2sim.eval", "real2sim.sim"),
        ),
        ("import real2sim.eval.baselines", ("torch", "coda_model.pipeline")),
    ],
)
def test_import_loads_no_higher_or_heavy_module(statement, not_loaded):
    loaded = _heavy(_loaded_after(statement), not_loaded)
    assert not loaded, f"`{statement}` loads {loaded}"
