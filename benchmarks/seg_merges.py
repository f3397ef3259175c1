"""Merges and splits of the geometric backend's mask-free segmentation against ground truth.

    python benchmarks/seg_merges.py --generate table,shelf,container --n 4 --seed 5 \
        --out /tmp/seg_views --json /tmp/seg_after.json
    PYTHONPATH=/path/to/old/checkout python benchmarks/seg_merges.py --data /tmp/seg_views \
        --json /tmp/seg_before.json          # the same views, the old code
    python benchmarks/seg_merges.py --data /tmp/fixed-small --bodies   # the final free bodies

``--generate`` writes settled scenes with ``real2sim synth`` (one run per layout, into
``--out``; an existing run is reused) and measures them; ``--data`` measures a folder of
synthetic views (e.g. the ``fixed-small`` cache). Per view it runs the backend's environment
model and ``segment_instances`` (with ``--bodies``: the whole backend, and measures the free
bodies' pixel masks instead) and compares the labels with ``gt/instance.png``:

- a GT object counts when it has at least ``--min-pixels`` visible pixels;
- a segment *holds* a GT object when it covers at least ``--hold`` of the object's visible
  pixels; a **merge** is each object beyond the first that one segment holds;
- a segment is a **piece** of a GT object when at least half of the segment lies on it and it
  covers at least ``--piece`` of the object; a **split** is each piece beyond the first;
- a GT object is **missed** when no segment holds it (environment, dropped, or all pieces
  small);
- a **contact pair** is two GT objects whose visible masks share an image edge where their
  exact depths differ by less than ``--contact-depth`` (touching side by side at equal
  depth); it is **merged** when one segment holds both.

Prints one row per view and the totals; ``--json`` writes them. Not a test: it prints figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np


def _views(data: Path) -> list[Path]:
    return sorted(p.parent for p in data.rglob("camera.json") if (p.parent / "gt").is_dir())


def generate(layouts: list[str], n: int, seed: int, out: Path) -> None:
    """``real2sim synth`` once per layout into ``out/<layout>`` (resumes what exists)."""
    for k, layout in enumerate(layouts):
        cmd = [
            sys.executable,
            "-c",
            "import sys; from real2sim.cli import main; sys.exit(main())",
            "synth",
            "--layout",
            layout,
            "--n",
            str(n),
            "--seed",
            str(seed + 1000 * k),
            "--out",
            str(out / layout),
            "--views",
            "2",
            "--min-objects",
            "6",
            "--max-objects",
            "10",
            "--workers",
            "1",
            "--no-progress",
        ]
        subprocess.run(cmd, check=True, env={**os.environ, "MUJOCO_GL": "egl"})


def contact_pairs(gt: np.ndarray, depth: np.ndarray, max_dz: float) -> set[tuple[int, int]]:
    """Pairs (a, b), a < b, of GT instance ids whose masks share an image edge (4-neighbours)
    where the exact depths [m] differ by less than ``max_dz`` [m]."""
    pairs = set()
    for dy, dx in ((0, 1), (1, 0)):
        a = gt[: gt.shape[0] - dy, : gt.shape[1] - dx]
        b = gt[dy:, dx:]
        za = depth[: gt.shape[0] - dy, : gt.shape[1] - dx]
        zb = depth[dy:, dx:]
        m = (a > 0) & (b > 0) & (a != b) & (za > 0) & (zb > 0) & (np.abs(za - zb) < max_dz)
        for u, v in zip(a[m], b[m]):
            pairs.add((int(min(u, v)), int(max(u, v))))
    return pairs


def score_view(labels: np.ndarray, gt: np.ndarray, depth: np.ndarray, args) -> dict:
    """Merge, split, missed and contact figures of one view (see the module docstring).

    Args:
        labels: (H, W) int predicted segments (0 = none); gt: (H, W) int GT ids (0 = none);
        depth: (H, W) float exact depth [m] (0 = no hit).
    """
    ids, sizes = np.unique(gt[gt > 0], return_counts=True)
    ids = [int(i) for i, s in zip(ids, sizes) if s >= args.min_pixels]
    size = {int(i): int(s) for i, s in zip(*np.unique(gt[gt > 0], return_counts=True))}
    segs = [int(s) for s in np.unique(labels[labels > 0])]
    seg_size = {s: int((labels == s).sum()) for s in segs}
    # overlap table
    both = (labels > 0) & (gt > 0)
    ov: dict[tuple[int, int], int] = {}
    for s, g in zip(labels[both], gt[both]):
        ov[(int(s), int(g))] = ov.get((int(s), int(g)), 0) + 1
    holds = {s: [g for g in ids if ov.get((s, g), 0) >= args.hold * size[g]] for s in segs}
    pieces = {
        g: [
            s
            for s in segs
            if ov.get((s, g), 0) >= 0.5 * seg_size[s] and ov.get((s, g), 0) >= args.piece * size[g]
        ]
        for g in ids
    }
    held = {g for s in segs for g in holds[s]}
    contacts = [
        p for p in contact_pairs(gt, depth, args.contact_depth) if p[0] in ids and p[1] in ids
    ]
    merged_contacts = [p for p in contacts if any(p[0] in h and p[1] in h for h in holds.values())]
    return {
        "objects": len(ids),
        "segments": len(segs),
        "merges": sum(max(0, len(h) - 1) for h in holds.values()),
        "splits": sum(max(0, len(p) - 1) for p in pieces.values()),
        "missed": sum(g not in held for g in ids),
        "contacts": len(contacts),
        "contacts_merged": len(merged_contacts),
    }


def config_from(sets: list[str]):
    """GeometricConfig with ``stage.field=value`` overrides (e.g. ``segmentation.crease=0``)."""
    from dataclasses import replace

    from real2sim.backends.geometric.config import GeometricConfig

    cfg = GeometricConfig()
    for item in sets:
        key, value = item.split("=", 1)
        stage, name = key.split(".")
        sub = getattr(cfg, stage)
        old = getattr(sub, name)
        cfg = replace(cfg, **{stage: replace(sub, **{name: type(old)(float(value))})})
    return cfg


def predict(view: Path, bodies: bool, cfg) -> np.ndarray:
    """(H, W) int32 labels of the geometric backend with ``cfg`` on ``view``: its segments, or
    (``bodies``) its free bodies' pixel masks."""
    from real2sim.backends.geometric import GeometricBackend
    from real2sim.backends.geometric.environment import environment_model
    from real2sim.backends.geometric.segmentation import segment_instances
    from real2sim.io import load_observation

    obs = load_observation(view)
    if bodies:
        rec = GeometricBackend(cfg).reconstruct(obs)[0]
        labels = np.zeros(obs.depth.shape, np.int32)
        for k, o in enumerate(rec.objects):
            if o.pixel_mask is not None:
                labels[o.pixel_mask & (labels == 0)] = k + 1
        return labels
    env = environment_model(obs, cfg)
    return segment_instances(
        env.usable & ~env.env_pixels,
        obs.depth,
        obs.rgb,
        env.points_world,
        cfg.segmentation,
        camera=obs.T_wc[:3, 3],
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--data", type=Path, help="folder of synthetic views")
    p.add_argument("--generate", help="comma list of layouts to generate with real2sim synth")
    p.add_argument("--n", type=int, default=4, help="--generate: scenes per layout")
    p.add_argument("--seed", type=int, default=5, help="--generate: run seed")
    p.add_argument("--out", type=Path, default=Path("/tmp/seg_views"), help="--generate: folder")
    p.add_argument("--limit", type=int, default=None, help="only the first N views")
    p.add_argument("--bodies", action="store_true", help="score the free bodies, not segments")
    p.add_argument("--min-pixels", type=int, default=150)
    p.add_argument("--hold", type=float, default=0.25)
    p.add_argument("--piece", type=float, default=0.15)
    p.add_argument("--contact-depth", type=float, default=0.01, help="[m]")
    p.add_argument("--set", action="append", default=[], help="stage.field=value override")
    p.add_argument("--json", type=Path, default=None, help="write per-view rows and totals")
    args = p.parse_args()
    if args.generate:
        generate(
            [s.strip() for s in args.generate.split(",") if s.strip()], args.n, args.seed, args.out
        )
        args.data = args.out
    if args.data is None:
        p.error("give --data or --generate")
    views = _views(args.data)[: args.limit]
    cfg = config_from(args.set)
    rows = []
    keys = ("objects", "segments", "merges", "splits", "missed", "contacts", "contacts_merged")
    print("view".ljust(44) + "".join(k[:9].rjust(10) for k in keys) + "       s")
    for v in views:
        t0 = time.perf_counter()
        labels = predict(v, args.bodies, cfg)
        gt = cv2.imread(str(v / "gt/instance.png"), cv2.IMREAD_UNCHANGED).astype(np.int32)
        depth = cv2.imread(str(v / "gt/depth_clean.png"), cv2.IMREAD_UNCHANGED) * 1e-4
        row = {"view": str(v.relative_to(args.data)), **score_view(labels, gt, depth, args)}
        row["seconds"] = round(time.perf_counter() - t0, 2)
        rows.append(row)
        print(
            row["view"][-44:].ljust(44) + "".join(str(row[k]).rjust(10) for k in keys),
            row["seconds"],
        )
    total = {k: sum(r[k] for r in rows) for k in keys}
    print("TOTAL".ljust(44) + "".join(str(total[k]).rjust(10) for k in keys))
    if args.json:
        args.json.write_text(
            json.dumps({"views": rows, "total": total, "args": vars(args)}, default=str, indent=1)
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
