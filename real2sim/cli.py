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
import sys
from pathlib import Path

from real2sim.errors import Real2SimError

log = logging.getLogger("real2sim")

# subcommands provided by other packages: name -> (module, help[, add_arguments, run])
PLUGINS = {
    "synth": (
        "real2sim.synth.cli",
        "generate settled synthetic scenes with RGB-D and ground truth",
    ),
    "eval": ("real2sim.eval.cli", "evaluate backends with the paper's metrics"),
    "plan": ("planners.cli", "plan a retrieval of a named object with a robot (OMPL, FCL)"),
    "train": ("coda_model.cli", "train a CODA stage"),
    "sample": (
        "coda_model.cli",
        "complete and decompose one view with a CODA run (raw meshes)",
        "add_sample_arguments",
        "run_sample",
    ),
    "export": (
        "coda_model.cli",
        "write a CODA run's EMA weights as a shippable checkpoint",
        "add_export_arguments",
        "run_export",
    ),
}
# optional extras (pyproject.toml): name -> (modules, distributions without a module) they install
EXTRAS = {
    "plan": (("pinocchio", "eigenpy", "fcl", "ompl"), ("example-robot-data",)),
    "coda": (("torch", "safetensors"), ()),
}
PLUGIN_EXTRAS = {
    "plan": "plan",
    "train": "coda",
    "sample": "coda",
    "export": "coda",
}  # subcommand -> the extra it needs


def missing_extra(extra: str) -> str | None:
    """The first module or distribution of ``extra`` (:data:`EXTRAS`) that is not installed, or
    None; looks, does not import."""
    import importlib.metadata
    import importlib.util

    modules, dists = EXTRAS[extra]
    for m in modules:
        try:
            if importlib.util.find_spec(m) is None:
                return m
        except (ImportError, ValueError):
            return m
    for d in dists:
        try:
            importlib.metadata.distribution(d)
        except importlib.metadata.PackageNotFoundError:
            return d
    return None


def needs_extra(what: str, extra: str, missing: str) -> str:
    """The message for ``what`` (a flag or subcommand) used without ``extra`` installed."""
    return f'{what} needs the {extra} extra: pip install -e ".[{extra}]" ({missing} not installed).'


def _extra_of(err: ImportError, extra: str) -> str | None:
    """The missing module of ``err`` when it belongs to ``extra``, else None."""
    name = (getattr(err, "name", None) or "").split(".")[0]
    return name if name in EXTRAS[extra][0] else None


def robot_files(stem: str, robot: str) -> dict:
    """``{"<stem>_<robot>.xml": writer}`` for :func:`real2sim.scene.write_bundle`: the scene
    with ``robot`` mounted (``planners.compose.compose_robot_scene``), composed from the staged
    main MJCF inside the output transaction, so it is listed in the manifest's files and
    published with the rest. Needs the plan extra."""
    from real2sim.errors import InputError

    def write(scene_xml: Path, dest: Path) -> None:
        try:
            from planners.compose import compose_robot_scene
        except ImportError as e:
            missing = _extra_of(e, "plan")
            if missing is None:
                raise InputError(f"--robot needs the planners package: {e}") from None
            raise InputError(needs_extra(f"--robot {robot}", "plan", missing)) from None
        compose_robot_scene(scene_xml, dest, robot=robot)

    return {f"{stem}_{robot}.xml": write}


def _add_scene(sub) -> None:
    from real2sim.scene import SceneConfig
    from real2sim.sim.config import PREPROCESS_MODES, ContactConfig, SimConfig

    p = sub.add_parser(
        "scene",
        help="reconstruct one RGB-D capture into an MJCF scene",
        description="RGB-D capture (folder, BOP scene + --frame, or loose files) "
        "-> scene.xml, scene.json, assets/.",
    )
    p.add_argument("input", nargs="?", help="RGB-D folder or BOP scene folder")
    p.add_argument("--out", required=True, type=Path, help="output MJCF path, e.g. out/scene.xml")
    p.add_argument("--frame", type=int, help="frame id in a BOP scene")
    p.add_argument("--color", help="loose colour image (with --depth and --intrinsics)")
    p.add_argument("--depth", help="loose depth image (16-bit PNG, .npy or .exr)")
    p.add_argument("--intrinsics", help="fx,fy,cx,cy in pixels (loose files)")
    p.add_argument(
        "--depth-scale", type=float, help="metres per depth.png unit (loose files; default 0.001)"
    )
    # the flags below map 1:1 onto SceneConfig / SimConfig / CoacdConfig / ContactConfig /
    # AnchorConfig (scene_config), whose __post_init__ validates them; defaults are theirs
    p.add_argument(
        "--backend",
        default=SceneConfig.backend,
        help=f"reconstruction backend (default: {SceneConfig.backend}, needs the coda extra; "
        "geometric: no learned weights, 3x faster)",
    )
    p.add_argument("--seed", type=int, default=SceneConfig.seed)
    p.add_argument(
        "--samples",
        type=int,
        default=SceneConfig.samples,
        help="K scene samples of the hidden geometry (geometric, coda); sample 0 is scene.xml",
    )
    p.add_argument("--preview", type=Path, help="write a PNG: input | render | overlay")
    p.add_argument(
        "--density",
        type=float,
        default=SimConfig.density,
        help=f"object density kg/m^3 (default {SimConfig.density:g})",
    )
    p.add_argument(
        "--density-override",
        action="append",
        default=[],
        metavar="NAME=KG_M3",
        help="per-object density, repeatable (e.g. object_02=1200)",
    )
    p.add_argument(
        "--friction",
        type=float,
        default=ContactConfig.friction[0],
        help=f"sliding friction (default {ContactConfig.friction[0]:g})",
    )
    p.add_argument("--coacd-threshold", type=float, help="CoACD concavity threshold (default 0.15)")
    p.add_argument(
        "--coacd-max-hulls", type=int, help="CoACD max convex hulls per object (default 8)"
    )
    p.add_argument("--coacd-preprocess-resolution", type=int, help="CoACD preprocess resolution")
    p.add_argument(
        "--coacd-preprocess", choices=list(PREPROCESS_MODES), help="CoACD preprocess mode"
    )
    p.add_argument(
        "--face-budget",
        type=int,
        default=SimConfig.face_budget,
        help=f"max faces per mesh (default {SimConfig.face_budget})",
    )
    p.add_argument("--masks", type=Path, help="instance masks PNG (object-first backends)")
    p.add_argument(
        "--no-anchor",
        action="store_true",
        help="do not hold objects that fall or slide off in a 2 s check by a weld "
        "(scene.json 'anchored'); write every object free",
    )
    p.add_argument(
        "--no-keep-observed",
        action="store_true",
        help="write the backend's surfaces as completed, without moving the surface the "
        "camera saw onto the measured depth (real2sim.observed)",
    )
    p.add_argument("--robot", help="also write <stem>_<robot>.xml with this robot (e.g. panda)")
    p.set_defaults(func=_cmd_scene)


# ``scene`` flag -> CoacdConfig field; a flag not given keeps the dataclass default
_COACD_FLAGS = {
    "coacd_threshold": "threshold",
    "coacd_max_hulls": "max_convex_hull",
    "coacd_preprocess_resolution": "preprocess_resolution",
    "coacd_preprocess": "preprocess_mode",
}


def _density_overrides(items: list[str]) -> dict[str, float]:
    """``--density-override NAME=KG_M3`` (repeatable) -> {name: kg/m^3} (values unchecked)."""
    from real2sim.errors import InputError

    dens = {}
    for item in items:
        name, _, val = item.partition("=")
        try:
            dens[name] = float(val)
        except ValueError:
            raise InputError(f"--density-override expects NAME=KG_M3, got {item!r}.") from None
    return dens


def scene_config(args):
    """The ``scene`` flags as a :class:`real2sim.scene.SceneConfig`: each flag sets one field
    and the dataclasses validate (InputError naming the flag). No heavy imports, so a bad flag
    is reported at once, before the input is loaded."""
    from real2sim.observed import ObservedSurfaceConfig
    from real2sim.scene import SceneConfig
    from real2sim.sim.config import AnchorConfig, CoacdConfig, ContactConfig, SimConfig

    dens = _density_overrides(args.density_override)
    coacd = CoacdConfig(
        **{f: getattr(args, a) for a, f in _COACD_FLAGS.items() if getattr(args, a) is not None}
    )
    contact = ContactConfig(friction=(args.friction, *ContactConfig.friction[1:]))
    sim = SimConfig(
        density=args.density,
        densities=dens,
        face_budget=args.face_budget,
        coacd=coacd,
        contact=contact,
        anchor=AnchorConfig(enabled=not args.no_anchor),
    )
    opts = {"masks_path": args.masks} if args.masks is not None else {}
    return SceneConfig(
        backend=args.backend,
        seed=args.seed,
        samples=args.samples,
        sim=sim,
        backend_options=opts,
        observed=ObservedSurfaceConfig(enabled=not args.no_keep_observed),
    )


def _check_extras(args) -> None:
    """``--robot`` needs the plan extra, a coda backend the coda extra: say so before any work."""
    from real2sim.errors import InputError

    if args.robot and (m := missing_extra("plan")):
        raise InputError(needs_extra(f"--robot {args.robot}", "plan", m))
    coda = args.backend == "coda" or args.backend.startswith("coda-")
    if coda and (m := missing_extra("coda")):
        alt = (
            " Or choose --backend geometric, which needs no extra."
            if args.backend == "coda"
            else ""
        )
        raise InputError(needs_extra(f"--backend {args.backend}", "coda", m) + alt)


def _register_eval_baselines() -> None:
    """Register the evaluation-only baselines (visible-only, oracle, object-first, ...), so
    ``--backend`` reaches them too; skipped where the package or an extra it needs is missing."""
    try:
        import real2sim.eval.baselines  # noqa: F401
    except ImportError as e:  # ModuleNotFoundError, or a package's own "needs the ... extra"
        extra_modules = {m for mods, _ in EXTRAS.values() for m in mods}
        if (
            e.name != "real2sim.eval.baselines"
            and (e.name or "").split(".")[0] not in extra_modules
        ):
            raise
        log.debug("evaluation baselines not registered: %s", e)


def _cmd_scene(args) -> int:
    cfg = scene_config(args)  # flags first: no loading before a flag error
    _check_extras(args)
    from real2sim.io import load_observation

    obs = load_observation(
        args.input,
        frame=args.frame,
        color=args.color,
        depth=args.depth,
        intrinsics=args.intrinsics,
        depth_scale=args.depth_scale,
        seed=cfg.seed,
    )
    from real2sim.scene import build_scene, check_destination, write_bundle

    extra = robot_files(args.out.stem, args.robot) if args.robot else {}
    check_destination(args.out, args.preview, list(extra))
    _register_eval_baselines()
    with build_scene(obs, cfg) as bundle:
        res = write_bundle(bundle, args.out, args.preview, extra)
    m = res.manifest
    print(
        f"wrote {res.xml}: {len(m['environment'])} environment bodies, {len(m['objects'])} "
        f"objects (T_wc {m['input']['T_wc_source']}, backend {cfg.backend})"
    )
    for s in res.samples:
        print(f"  sample {s}")
    held = [o["name"] for o in m["objects"] if o.get("anchored")]
    if held:
        print(
            f"  held in place by a weld (they fell or slid when free; scene.json 'anchored'): "
            f"{', '.join(held)}"
        )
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
        print(
            json.dumps(
                {
                    "retention": res.retention,
                    "finite": res.finite,
                    "objects": [
                        {
                            "name": o.name,
                            "translation_m": o.translation,
                            "rotation_deg": float(np.degrees(o.rotation)),
                            "retained": o.retained,
                            "anchored": o.anchored,
                        }
                        for o in res.objects
                    ],
                },
                indent=1,
            )
        )
    else:
        print(f"{'object':<14}{'moved [mm]':>12}{'rotated [deg]':>15}  retained")
        for o in res.objects:
            kept = "yes" if o.retained else "no (held by its anchor weld)" if o.anchored else "no"
            print(
                f"{o.name:<14}{o.translation * 1000:>12.1f}{np.degrees(o.rotation):>15.1f}  {kept}"
            )
        print(
            f"pose retention {res.retention:.3f} ({sum(o.retained for o in res.objects)}/"
            f"{len(res.objects)}) after {res.duration:g} s"
        )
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
    for name, (module, help_text, *entry) in PLUGINS.items():
        add_name, run_name = entry or ("add_arguments", "run")
        p = sub.add_parser(name, help=help_text)
        if name != wanted:
            continue
        extra = PLUGIN_EXTRAS.get(name)
        missing = missing_extra(extra) if extra else None
        if missing:  # say which extra to install, whatever flags were given
            p.set_defaults(
                func=lambda a, n=name, x=extra, m=missing: _needs(n, x, m), unavailable=True
            )
            continue
        try:
            mod = importlib.import_module(module)
        except ImportError as e:
            p.set_defaults(func=lambda a, e=e, n=name: _missing(n, e), unavailable=True)
            continue
        getattr(mod, add_name)(p)
        p.set_defaults(func=getattr(mod, run_name))
    return parser


def _needs(name: str, extra: str, missing: str) -> int:
    print(f"error: {needs_extra(f'real2sim {name}', extra, missing)}", file=sys.stderr)
    return 2


def _missing(name, err) -> int:
    """A subcommand whose module cannot be imported: name the extra to install, if that is it."""
    extra = PLUGIN_EXTRAS.get(name)
    missing = _extra_of(err, extra) if extra else None
    if missing is not None:
        return _needs(name, extra, missing)
    print(f"real2sim {name}: unavailable ({err}).", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    parser = build_parser(argv)
    args, unknown = parser.parse_known_args(argv)
    if unknown and not getattr(args, "unavailable", False):  # an unavailable plugin takes any
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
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
