"""``real2sim``: one CLI, subcommands over the library API.

    real2sim scene IN --out OUT/scene.xml [--preview p.png]   RGB-D -> MJCF
    real2sim settle OUT/scene.xml                             2 s of gravity, pose retention
    real2sim synth ...   real2sim eval ...   real2sim plan ...   real2sim train ...

Errors the user can fix print one message and exit 2; nothing is left half-written.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import math
import sys
from pathlib import Path

from real2sim.errors import Real2SimError

log = logging.getLogger("real2sim")

# subcommands provided by other packages: name -> (module, help)
PLUGINS = {
    "synth": ("real2sim.synth.cli", "generate settled synthetic scenes with RGB-D and ground truth"),
    "eval": ("real2sim.eval.cli", "evaluate backends with the paper's metrics"),
    "plan": ("planners.cli", "plan a retrieval of a named object with a robot (OMPL, FCL)"),
    "train": ("coda_model.cli", "train a CODA stage"),
}


def _add_scene(sub) -> None:
    p = sub.add_parser("scene", help="reconstruct one RGB-D capture into an MJCF scene",
                       description="RGB-D capture (folder, BOP scene + --frame, or loose files) "
                                   "-> scene.xml, scene.json, assets/.")
    p.add_argument("input", nargs="?", help="RGB-D folder or BOP scene folder")
    p.add_argument("--out", required=True, type=Path, help="output MJCF path, e.g. out/scene.xml")
    p.add_argument("--frame", type=int, help="frame id in a BOP scene")
    p.add_argument("--color", help="loose colour image (with --depth and --intrinsics)")
    p.add_argument("--depth", help="loose depth image (16-bit PNG, .npy or .exr)")
    p.add_argument("--intrinsics", help="fx,fy,cx,cy in pixels (loose files)")
    p.add_argument("--depth-scale", type=float, help="metres per depth.png unit (loose files; default 0.001)")
    p.add_argument("--backend", default="geometric", help="reconstruction backend (default: geometric)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--samples", type=int, default=1,
                   help="K scene samples of the hidden geometry (geometric, coda); sample 0 is scene.xml")
    p.add_argument("--preview", type=Path, help="write a PNG: input | render | overlay")
    p.add_argument("--density", type=float, default=500.0, help="object density kg/m^3 (default 500)")
    p.add_argument("--density-override", action="append", default=[], metavar="NAME=KG_M3",
                   help="per-object density, repeatable (e.g. object_02=1200)")
    p.add_argument("--friction", type=float, default=0.9, help="sliding friction (default 0.9)")
    p.add_argument("--coacd-threshold", type=float, help="CoACD concavity threshold (default 0.15)")
    p.add_argument("--coacd-max-hulls", type=int, help="CoACD max convex hulls per object (default 8)")
    p.add_argument("--coacd-preprocess-resolution", type=int, help="CoACD preprocess resolution")
    p.add_argument("--coacd-preprocess", choices=["off", "on", "auto"], help="CoACD preprocess mode")
    p.add_argument("--face-budget", type=int, default=2000, help="max faces per mesh (default 2000)")
    p.add_argument("--masks", type=Path, help="instance masks PNG (object-first backends)")
    p.add_argument("--no-anchor", action="store_true",
                   help="do not hold objects that fall or slide off in a 2 s check by a weld "
                        "(scene.json 'anchored'); write every object free")
    p.add_argument("--robot", help="also write <stem>_<robot>.xml with this robot (e.g. panda)")
    p.set_defaults(func=_cmd_scene)


def _check_scene_flags(args) -> dict:
    """Validate the physics/decomposition flags of ``scene`` (no heavy imports, so a bad flag is
    reported at once); returns the per-object densities {name: kg/m^3}."""
    from real2sim.errors import InputError

    dens = {}
    for item in args.density_override:
        name, _, val = item.partition("=")
        try:
            dens[name] = float(val)
        except ValueError:
            raise InputError(f"--density-override expects NAME=KG_M3, got {item!r}.") from None
    if not all(math.isfinite(v) and v > 0 for v in [args.density, *dens.values()]):
        raise InputError(f"Densities must be positive finite kg/m^3, got --density "
                         f"{args.density} and overrides {dens}.")
    if not (math.isfinite(args.friction) and args.friction > 0):
        raise InputError(f"--friction must be a positive finite number, got {args.friction}.")
    if args.face_budget < 4:
        raise InputError(f"--face-budget must be at least 4 faces per mesh, got {args.face_budget} "
                         "(the default is 2000).")
    if args.coacd_threshold is not None and not (0.01 <= args.coacd_threshold <= 1.0):
        raise InputError(f"--coacd-threshold must lie in [0.01, 1] (CoACD's range), got "
                         f"{args.coacd_threshold}.")
    if args.coacd_max_hulls is not None and not (args.coacd_max_hulls == -1
                                                 or args.coacd_max_hulls >= 1):
        raise InputError(f"--coacd-max-hulls must be >= 1, or -1 for no limit, got "
                         f"{args.coacd_max_hulls}.")
    if args.coacd_preprocess_resolution is not None and args.coacd_preprocess_resolution < 1:
        raise InputError(f"--coacd-preprocess-resolution must be >= 1, got "
                         f"{args.coacd_preprocess_resolution}.")
    return dens


def _sim_config(args):
    from dataclasses import replace

    from real2sim.sim.anchor import AnchorConfig
    from real2sim.sim.convert import SimConfig
    from real2sim.sim.decompose import CoacdConfig
    from real2sim.sim.mjcf import ContactConfig

    dens = _check_scene_flags(args)
    co = CoacdConfig()
    kw = {k: v for k, v in {"threshold": args.coacd_threshold, "max_convex_hull": args.coacd_max_hulls,
                            "preprocess_resolution": args.coacd_preprocess_resolution,
                            "preprocess_mode": args.coacd_preprocess}.items() if v is not None}
    co = replace(co, **kw)
    return SimConfig(density=args.density, densities=dens, face_budget=args.face_budget, coacd=co,
                     contact=ContactConfig(friction=(args.friction, 0.005, 0.0001)),
                     anchor=AnchorConfig(enabled=not args.no_anchor))


def _cmd_scene(args) -> int:
    from real2sim.io import load_observation

    _check_scene_flags(args)  # flags first: no loading before a flag error
    obs = load_observation(args.input, frame=args.frame, color=args.color, depth=args.depth,
                           intrinsics=args.intrinsics, depth_scale=args.depth_scale, seed=args.seed)
    from real2sim.scene import make_scene  # after the input checks: it imports the backends

    sim_config = _sim_config(args)
    opts = {}
    if args.masks is not None:
        opts["masks_path"] = args.masks
    res = make_scene(obs, args.out, backend=args.backend, seed=args.seed, samples=args.samples,
                     sim_config=sim_config, preview=args.preview, backend_options=opts,
                     robot=args.robot)
    m = res.manifest
    print(f"wrote {res.xml}: {len(m['environment'])} environment bodies, {len(m['objects'])} "
          f"objects (T_wc {m['input']['T_wc_source']}, backend {args.backend})")
    for s in res.samples:
        print(f"  sample {s}")
    held = [o["name"] for o in m["objects"] if o.get("anchored")]
    if held:
        print(f"  held in place by a weld (they fell or slid when free; scene.json 'anchored'): "
              f"{', '.join(held)}")
    print("timings [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in res.timings.items()))
    return 0


def _add_settle(sub) -> None:
    p = sub.add_parser("settle", help="simulate gravity on a scene and report pose retention")
    p.add_argument("scene", type=Path)
    p.add_argument("--duration", type=float, default=2.0, help="seconds of gravity (default 2)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_settle)


def _cmd_settle(args) -> int:
    import numpy as np

    from real2sim.sim.settle import settle

    res = settle(args.scene, args.duration)
    if args.json:
        print(json.dumps({"retention": res.retention, "finite": res.finite, "objects": [
            {"name": o.name, "translation_m": o.translation, "rotation_deg": float(np.degrees(o.rotation)),
             "retained": o.retained, "anchored": o.anchored} for o in res.objects]}, indent=1))
    else:
        print(f"{'object':<14}{'moved [mm]':>12}{'rotated [deg]':>15}  retained")
        for o in res.objects:
            print(f"{o.name:<14}{o.translation * 1000:>12.1f}{np.degrees(o.rotation):>15.1f}  "
                  f"{'yes' if o.retained else 'no (held by its anchor weld)' if o.anchored else 'no'}")
        print(f"pose retention {res.retention:.3f} ({sum(o.retained for o in res.objects)}/"
              f"{len(res.objects)}) after {res.duration:g} s")
    return 0 if res.finite else 1


def build_parser(argv=None) -> argparse.ArgumentParser:
    """The ``real2sim`` parser. Only the plugin named in ``argv`` (if any) is imported, so a
    subcommand starts without loading the others (each pulls in heavy dependencies)."""
    parser = argparse.ArgumentParser(prog="real2sim", description=__doc__.split("\n")[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_scene(sub)
    _add_settle(sub)
    words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
    wanted = words[0] if words else None
    for name, (module, help_text) in PLUGINS.items():
        p = sub.add_parser(name, help=help_text)
        if name != wanted:
            continue
        try:
            mod = importlib.import_module(module)
        except ImportError as e:
            p.set_defaults(func=lambda a, e=e, n=name: _missing(n, e))
            continue
        mod.add_arguments(p)
        p.set_defaults(func=mod.run)
    return parser


def _missing(name, err) -> int:
    print(f"real2sim {name}: unavailable ({err}).", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except Real2SimError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; no partial output was left behind", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
