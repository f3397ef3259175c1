"""Calibration of the geometric backend's hidden-depth prior (the numbers in
``real2sim/backends/geometric/posterior.py``).

Completion rule (1) reflects an object's visible footprint through the midpoint of its two
grazing points. For every ground-truth object at least ``--min-visible`` visible in a view, this
takes its visible points (clean depth, ground-truth instance mask), finds that centre exactly as
the backend does (``completion.reflected_footprint``), and measures along the horizontal viewing
direction

    ratio = (true extent of the object behind the centre) / (visible extent in front of it),

the scale the reflected part would need to reach the object's true back. Prints the ratio's
quantiles over all objects and per shape family.

    python benchmarks/calibrate_hidden_depth.py --data fixed-small --cache /tmp/r2s_fixed_small

Last run (2026-12-14, fixed-small, 36 views, 203 objects): quantiles 5/10/25/50/75/90/95 % =
0.12 / 0.26 / 0.47 / 0.94 / 1.22 / 1.58 / 2.28.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

LEVELS = (5, 10, 25, 50, 75, 90, 95)


def ratios(data_root: Path, min_visible: float = 0.5, min_pixels: int = 100) -> list[tuple]:
    """(ratio, family) per ground-truth object and view under ``data_root``."""
    from real2sim.backends.geometric.completion import reflected_footprint
    from real2sim.camera import backproject_pixels, transform_points
    from real2sim.synth.ground_truth import load_ground_truth, view_dirs

    out = []
    for view in view_dirs(data_root):
        gt = load_ground_truth(view)
        obs = gt.observation
        cam = obs.T_wc[:2, 3]
        for o in gt.objects:
            m = o.visible_mask & (gt.depth_clean > 0)
            if m.sum() < min_pixels or o.visible_fraction < min_visible:
                continue
            v, u = np.nonzero(m)
            pw = transform_points(
                obs.T_wc, backproject_pixels(u, v, gt.depth_clean[v, u].astype(np.float64), obs.K)
            )
            xy = pw[:, :2]
            centre = (xy + reflected_footprint(xy, cam)).mean(axis=0) / 2
            d = (xy - cam).mean(axis=0)
            d /= np.linalg.norm(d)
            front = centre @ d - (xy @ d).min()
            if front < 0.005:  # nothing seen in front of the centre: no reflection to scale
                continue
            back = (np.asarray(o.mesh.vertices)[:, :2] @ d).max() - centre @ d
            out.append((back / front, getattr(o, "family", "")))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--data",
        default="fixed-small",
        help="a benchmark spec (fixed-small, ...) or a folder of generated views",
    )
    ap.add_argument("--cache", default="/tmp/r2s_calibration", help="where a spec is generated")
    ap.add_argument("--min-visible", type=float, default=0.5)
    args = ap.parse_args(argv)
    from real2sim.eval.specs import load_spec, materialize, resolve_spec

    spec_path = resolve_spec(args.data)
    root = Path(args.data)
    if spec_path is not None:
        root = Path(args.cache)
        materialize(load_spec(spec_path), root)
    rows = ratios(root, args.min_visible)
    if not rows:
        print(f"no objects at least {args.min_visible:.0%} visible under {root}", file=sys.stderr)
        return 1
    r = np.array([x[0] for x in rows])
    q = " / ".join(f"{x:.2f}" for x in np.percentile(r, LEVELS))
    print(f"{len(r)} objects; ratio quantiles {'/'.join(map(str, LEVELS))} %: {q}")
    fam: dict[str, list] = {}
    for x, f in rows:
        fam.setdefault(f, []).append(x)
    for f, v in sorted(fam.items()):
        print(
            f"  {f or '?':14s} n={len(v):3d}  10/50/90 %: "
            + " / ".join(f"{x:.2f}" for x in np.percentile(v, (10, 50, 90)))
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
