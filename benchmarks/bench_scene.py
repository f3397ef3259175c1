"""Time per stage of `real2sim scene` on the shipped examples (cold and warm CoACD cache).

    python benchmarks/bench_scene.py [--repeat 3] [examples/data/table_example ...]

Prints a table; the target is RGB-D to MJCF in under 10 s on a 2-core CPU (cold cache).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_once(example: Path, out_dir: Path) -> dict:
    from real2sim.io import load_observation
    from real2sim.scene import make_scene

    t0 = time.perf_counter()
    obs = load_observation(example)
    t_load = time.perf_counter() - t0
    res = make_scene(obs, out_dir / "scene.xml")
    t = {
        "load": t_load,
        **{k: res.timings[k] for k in ("reconstruct", "repair", "decompose", "write")},
    }
    t["total"] = time.perf_counter() - t0
    t["objects"] = len(res.manifest["objects"])
    return t


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "examples",
        nargs="*",
        type=Path,
        default=[ROOT / "examples/data/table_example", ROOT / "examples/data/shelf_example"],
    )
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"cores: {os.cpu_count()}")
    print(
        "| example | cache | load | reconstruct | repair | decompose | write | total [s] "
        "| objects |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for ex in args.examples:
        for cache in ("cold", "warm"):
            rows = []
            with tempfile.TemporaryDirectory() as cdir:
                os.environ["REAL2SIM_CACHE"] = cdir
                if cache == "warm":
                    run_once(ex, Path(tempfile.mkdtemp()))  # fill the cache
                for _ in range(args.repeat):
                    if cache == "cold":
                        for f in Path(cdir).rglob("*.npz"):
                            f.unlink()
                    rows.append(run_once(ex, Path(tempfile.mkdtemp())))
            med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
            print(
                f"| {ex.name} | {cache} | {med['load']:.2f} | {med['reconstruct']:.2f} | "
                f"{med['repair']:.2f} | {med['decompose']:.2f} | {med['write']:.2f} | "
                f"{med['total']:.2f} | {int(med['objects'])} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
