"""Benchmark specs: checked-in JSON files that fix a synthetic test set exactly.

A spec names the generator settings and, per layout, the number of scenes and the seed, so the
same spec always produces the same views (``real2sim.synth`` is deterministic in
``(seed, index, config)``). ``--data`` accepts a spec path or a shipped spec name
(``fixed-small``, ``fixed-large``); the views are generated once into a cache folder
(default ``<out>/data/<spec name>``) and reused (generation itself resumes per scene).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

from real2sim.errors import InputError

log = logging.getLogger(__name__)

SPEC_DIR = Path(__file__).parent / "specs"
SHIPPED = {
    "fixed-small": SPEC_DIR / "fixed_small.json",
    "fixed-large": SPEC_DIR / "fixed_large.json",
}


@dataclass(frozen=True)
class SpecSet:
    """One generator run: ``n`` scenes of ``layout`` from ``seed``."""

    layout: str
    n: int
    seed: int


@dataclass(frozen=True)
class BenchmarkSpec:
    """A parsed spec file.

    Attributes:
        name: spec name (cache folder name). generator: SynthConfig keyword arguments
            (``split``, ``holdout_families`` and ``holdout_u0`` build the Split).
        sets: the generator runs. expected_views: views the spec should yield. path: source.
    """

    name: str
    generator: dict
    sets: tuple[SpecSet, ...]
    expected_views: int
    path: Path


def resolve_spec(data: str) -> Path | None:
    """Path of a spec given as a shipped name or a .json path; None if ``data`` is no spec."""
    if data in SHIPPED:
        return SHIPPED[data]
    p = Path(data)
    if p.suffix == ".json" and p.is_file():
        return p
    return None


def load_spec(path: Path) -> BenchmarkSpec:
    """Parse a spec file (InputError naming the file and the problem)."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
        sets = tuple(SpecSet(str(s["layout"]), int(s["n"]), int(s["seed"])) for s in d["sets"])
        return BenchmarkSpec(
            str(d["name"]),
            dict(d.get("generator", {})),
            sets,
            int(d.get("expected_views", 0)),
            path,
        )
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise InputError(
            f"Benchmark spec {path} is unreadable ({type(e).__name__}: {e}). It "
            "needs name, generator {...} and sets [{layout, n, seed}]."
        ) from None


def synth_config(spec: BenchmarkSpec, layout: str):
    """The ``SynthConfig`` of one layout of the spec."""
    from real2sim.synth.config import SynthConfig
    from real2sim.synth.splits import Split

    g = dict(spec.generator)
    split = Split(
        name=g.pop("split", "all"),
        holdout_families=tuple(g.pop("holdout_families", ("torus", "t_block"))),
        holdout_u0=float(g.pop("holdout_u0", 0.8)),
    )
    try:
        return SynthConfig(layout=layout, split=split, **g)
    except TypeError as e:
        raise InputError(
            f"{spec.path}: generator settings {sorted(g)} do not match "
            f"real2sim.synth.config.SynthConfig ({e})."
        ) from None


def materialize(spec: BenchmarkSpec, cache: Path, progress=None) -> Path:
    """Generate the spec's views under ``cache`` (skipping finished scenes); returns ``cache``.

    Layout: ``cache/<layout>/scene_NNNNNN/view_XX/``.
    """
    from real2sim.synth.dataset import run_synth

    cache = Path(cache)
    for s in spec.sets:
        cfg = synth_config(spec, s.layout)
        for r in run_synth(cfg, cache / s.layout, s.n, seed=s.seed, workers=1):
            if r.status == "rejected":
                log.warning(
                    "spec %s: %s scene %d rejected by the generator (%s)",
                    spec.name,
                    s.layout,
                    r.index,
                    r.message,
                )
            if progress:
                progress(s.layout, r.index, r.status)
    return cache
