"""The CODA oracle ladder on the fixed set: each stage scored with the others at ground truth.

    python benchmarks/coda_ladder.py [--run RUN] [--data SPEC] [--rungs gt s2 ...] [--out DIR]

Runs ``real2sim eval`` on ``benchmarks/ladder_views.json`` (12 views of the fixed set: its first
2 scenes x 2 views per layout) for the rungs of
:mod:`real2sim.eval.baselines.coda_ladder` (``coda-rung-*``), its top rungs (``coda-stage3``,
``coda-solid-env``, ``coda``), and ``geometric`` for reference, with the coda weights of ``--run`` (default: the shipped checkpoint), and
prints one table: complete F@5, input-view F@5, matched targets, pose retention. Per-view results
resume from ``--out`` (delete it, or pass another, after changing the weights). A change to one
stage is judged by the rung that isolates it (see the module docstring of ``coda_ladder``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from real2sim.eval.baselines.coda_ladder import RUNGS

TOP = ["coda-stage3", "coda-solid-env", "coda"]
WHAT = {
    "geometric": "the hand-written backend (reference)",
    "coda-rung-gt": "all stages ground truth (the representation)",
    "coda-rung-gt-split": "ground truth through stage 3's split",
    "coda-rung-s1": "stage 1 sampled, the rest ground truth",
    "coda-rung-s2": "stage 2 sampled on true Omega, true codes",
    "coda-rung-s2-fused": "... with the observed surface fused",
    "coda-rung-s12-fused": "stages 1+2 sampled, true codes, fused",
    "coda-rung-s3": "stage 3 sampled on true Omega and shape, today's split",
    "coda-rung-lifted-gt": "stages 1+2 fused, identity lifted from the true visible masks",
    "coda-stage3": "stages 1+2 fused, identity from stage 3's codes",
    "coda-solid-env": "stages 1+2 fused, identity lifted from the image segmentation",
    "coda": "... on the geometric backend's planes (the backend)",
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, default=None, help="coda run or export (all six stages)")
    ap.add_argument(
        "--data",
        default=str(Path(__file__).with_name("ladder_views.json")),
        help="benchmark spec or view folder (default: 12 views of fixed-small)",
    )
    ap.add_argument("--rungs", nargs="+", default=list(RUNGS), choices=list(RUNGS))
    ap.add_argument("--no-top", action="store_true", help="skip the top rungs (whole pipelines)")
    ap.add_argument("--no-geometric", action="store_true")
    ap.add_argument("--retention", action="store_true", help="also simulate pose retention")
    ap.add_argument("--out", type=Path, default=Path("results/coda_ladder"))
    ap.add_argument("--cache", type=Path, default=None, help="where the fixed set is generated")
    args = ap.parse_args(argv)

    backends = ([] if args.no_geometric else ["geometric"]) + [f"coda-rung-{r}" for r in args.rungs]
    backends += [] if args.no_top else TOP
    env = dict(os.environ)
    if args.run is not None:
        env["REAL2SIM_CODA_RUN"] = str(args.run.resolve())
    cmd = [
        sys.executable, "-m", "real2sim.cli", "eval", "--data", args.data,
        "--out", str(args.out), "--backend", *backends,
    ]  # fmt: skip
    if args.cache is not None:
        cmd += ["--cache", str(args.cache)]
    if not args.retention:
        cmd.append("--no-retention")
    print(" ".join(cmd), file=sys.stderr)
    rc = subprocess.call(cmd, env=env)
    if rc != 0:
        return rc
    summary = json.loads((args.out / "summary.json").read_text())
    rows = {a["backend"]: a for a in summary["aggregates"]}
    print(f"\nCODA oracle ladder: {summary['views']} views of {args.data}, weights "
          f"{args.run or 'shipped'}\n")  # fmt: skip
    head = "| rung | what | complete F@5 | input-view F@5 | matched |"
    sep = "|---|---|---|---|---|"
    if args.retention:
        head, sep = head + " retention |", sep + "---|"
    print(head + "\n" + sep)
    for b in backends:
        a = rows.get(b)
        if a is None:
            continue
        line = (
            f"| {b} | {WHAT.get(b, '')} | {a['complete_f5']:.3f} | {a['input_f5']:.3f} "
            f"| {a['n_matched']}/{a['n_targets']} |"
        )
        if args.retention:
            line += f" {a['retention']:.3f} |"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
