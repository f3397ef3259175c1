"""What the harness evaluates: views with reference geometry, from synthetic or BOP data.

An :class:`EvalView` is one input view (an :class:`~real2sim.observation.Observation`) plus its
:class:`ReferenceScene`: the reference objects (world-frame meshes, visible instance masks,
visible fractions) and, for synthetic data, the environment meshes. The same reference scene is
what GT-using backends (``oracle``, ``object-first``) read from ``obs.extras["ground_truth"]``.
The types live in :mod:`.reference` (re-exported here); this module reads synthetic views and
hands BOP datasets to :mod:`.bop` (which imports only :mod:`.reference`, never this module).

Sources:
- a folder of synthetic views written by ``real2sim synth`` (each view folder readable by
  ``real2sim.synth.ground_truth.load_ground_truth``), found recursively;
- a BOP dataset (``models/`` plus scene folders with ``scene_gt.json``), see :mod:`.bop`.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

from real2sim.errors import InputError
from real2sim.eval.reference import (  # noqa: F401  (re-exported: the readers' view types)
    EvalView,
    ReferenceScene,
    RefObject,
    ViewRef,
    reference_from_ground_truth,
)

log = logging.getLogger(__name__)


def _is_synth_view(d: Path) -> bool:
    return (d / "camera.json").is_file() and (
        (d / "gt" / "view.json").is_file() or (d / "gt" / "scene.json").is_file()
    )


def find_synth_views(root: Path) -> list[Path]:
    """Sorted synthetic view folders below ``root`` (camera.json plus gt/view.json)."""
    root = Path(root)
    cands = sorted({p.parent for p in root.rglob("camera.json")})
    return [
        c
        for c in cands
        if _is_synth_view(c)
        and not c.name.startswith(".")
        and not any(part.startswith(".tmp") for part in c.parts)
    ]


def load_synth_view(view_dir: Path, view_id: str) -> EvalView:
    """Load one synthetic view folder as an :class:`EvalView` (ground truth kept out of the
    observation's extras)."""
    try:
        from real2sim.synth.ground_truth import load_ground_truth
    except ImportError as e:  # pragma: no cover - depends on the checkout
        raise InputError(
            f"Evaluating synthetic views needs real2sim.synth.ground_truth ({e})."
        ) from e
    gt = load_ground_truth(view_dir)
    obs = gt.observation
    if "ground_truth" in obs.extras:
        obs = replace(obs, extras={k: v for k, v in obs.extras.items() if k != "ground_truth"})
    return EvalView(view_id=view_id, observation=obs, reference=reference_from_ground_truth(gt))


def list_synth_views(root: Path) -> list[ViewRef]:
    """Every synthetic view under ``root`` (sorted by relative path)."""
    root = Path(root)
    views = find_synth_views(root)
    if not views:
        raise InputError(
            f"No synthetic views (folders with camera.json and gt/view.json) and no RGB-D "
            f"captures (folders with camera.json, color.png, depth.png, or loose "
            f"NNNNNN-color.png + NNNNNN-depth.png frames) under {root}. Generate views with "
            f"`real2sim synth --out {root}`, point --data at your captures, or pass a spec: "
            f"--data fixed-small."
        )
    out = []
    for d in views:
        rel = d.relative_to(root).as_posix() if d != root else d.name
        vid = rel.replace("/", "__")
        out.append(ViewRef(vid, lambda d=d, vid=vid: load_synth_view(d, vid)))
    return out


def is_bop_dataset(root: Path) -> bool:
    """True for a BOP dataset folder (``models*/`` and at least one ``scene_gt.json``)."""
    root = Path(root)
    return any(root.glob("models*")) and any(root.glob("*/*/scene_gt.json"))


def list_views(root: Path, **bop_kwargs) -> list[ViewRef]:
    """Views of a dataset folder: BOP if it looks like one, synthetic otherwise."""
    root = Path(root)
    if not root.exists():
        raise InputError(f"--data {root}: no such file or folder.")
    if is_bop_dataset(root):
        from real2sim.eval.bop import list_bop_views

        return list_bop_views(root, **bop_kwargs)
    return list_synth_views(root)
