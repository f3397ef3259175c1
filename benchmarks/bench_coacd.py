"""CoACD settings against each other: CPU time and fit on the completions that need CoACD.

    python benchmarks/bench_coacd.py [--inputs IN ...] [--variant name:field=value,... ...]

The meshes: every object of the geometric backend's point estimate of each input (RGB-D
folders or capture folders, default the shipped examples and the UCN frames 0, 3, 6, 8), repaired
as the conversion repairs it, kept where it is not convex enough to be one hull
(``CoacdConfig.convex_ratio``). Each variant (``real2sim.sim.config.CoacdConfig`` fields; the
default settings always run first) decomposes all of them in this process
(``real2sim.sim.decompose._decompose_one``, no cache). Printed per variant: CPU seconds in all,
hull volume / mesh volume (mean, max: how far the collision geometry bulges), the share of the
mesh volume outside every hull (manifold3d; mean, max: where objects would sink into each
other) and hulls per mesh.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
UCN = ROOT.parent / "shared" / "real_rgbd" / "ucn_demo" / "data" / "demo"
DEFAULT_INPUTS = [ROOT / "examples/data/table_example", ROOT / "examples/data/shelf_example"]


def meshes_needing_coacd(paths: list[Path], ucn_frames: tuple[int, ...]) -> list:
    """(input name, vertices, faces) of every completion that CoACD would decompose."""
    from real2sim.backends.geometric import GeometricBackend
    from real2sim.eval.captures import list_captures
    from real2sim.sim.config import SimConfig
    from real2sim.sim.repair import repair_mesh

    caps = [(p.name, c.load) for p in paths for c in list_captures(p)]
    if UCN.is_dir():
        caps += [
            (c.capture_id, c.load) for c in list_captures(UCN) if int(c.capture_id) in ucn_frames
        ]
    cfg = SimConfig()
    out = []
    for name, load in caps:
        for o in GeometricBackend().reconstruct(load())[0].objects:
            full = repair_mesh(o.mesh, cfg.hull_face_budget, o.name)
            if full.volume < cfg.coacd.convex_ratio * full.convex_hull.volume:
                out.append((name, np.asarray(full.vertices), np.asarray(full.faces)))
    return out


def outside_share(v: np.ndarray, f: np.ndarray, parts) -> float:
    """Share of the mesh's volume outside the union of the convex ``parts`` (manifold3d)."""
    import manifold3d as mf

    mesh = mf.Manifold(mf.Mesh(v.astype(np.float32), f.astype(np.uint32)))
    hulls = [mf.Manifold(mf.Mesh(pv.astype(np.float32), pf.astype(np.uint32))) for pv, pf in parts]
    union = mf.Manifold.batch_boolean(hulls, mf.OpType.Add) if len(hulls) > 1 else hulls[0]
    return 1.0 - (mesh ^ union).volume() / mesh.volume()


def parse_variant(text: str, base):
    """``name:field=value,...`` -> (name, CoacdConfig)."""
    name, _, rest = text.partition(":")
    types = {f.name: type(getattr(base, f.name)) for f in fields(base)}
    kw = {}
    for item in filter(None, rest.split(",")):
        k, _, v = item.partition("=")
        if k not in types:
            raise SystemExit(f"--variant {text}: CoacdConfig has no field {k!r}")
        kw[k] = types[k](v)
    return name, replace(base, **kw)


def main() -> int:
    import trimesh

    from real2sim.sim.config import CoacdConfig
    from real2sim.sim.decompose import _decompose_one

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", nargs="*", type=Path, default=DEFAULT_INPUTS)
    ap.add_argument("--ucn-frames", default="0,3,6,8", help="UCN frames to add ('' for none)")
    ap.add_argument("--variant", nargs="*", default=[], help="name:field=value,...")
    args = ap.parse_args()
    frames = tuple(int(x) for x in args.ucn_frames.split(",") if x)
    meshes = meshes_needing_coacd(args.inputs, frames)
    base = CoacdConfig()
    variants = [("default", base)] + [parse_variant(v, base) for v in args.variant]
    print(f"{len(meshes)} meshes need CoACD")
    print("| variant | CPU [s] | hull/mesh volume mean, max | outside hulls mean, max | hulls |")
    print("|---|---|---|---|---|")
    for name, cfg in variants:
        cpu, ratio, outside, count = 0.0, [], [], []
        for _, v, f in meshes:
            t = time.process_time()
            parts = _decompose_one((v, f, cfg))
            cpu += time.process_time() - t
            vol = trimesh.Trimesh(v, f, process=False).volume
            ratio.append(sum(trimesh.Trimesh(pv, pf).volume for pv, pf in parts) / vol)
            outside.append(outside_share(v, f, parts))
            count.append(len(parts))
        print(
            f"| {name} | {cpu:.1f} | {np.mean(ratio):.3f}, {np.max(ratio):.3f} | "
            f"{100 * np.mean(outside):.2f} %, {100 * np.max(outside):.2f} % | "
            f"{np.mean(count):.1f} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
