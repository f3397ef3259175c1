"""Reconstruction -> SimScene: repaired, convex-decomposed, massed, MJCF compiled by MuJoCo.

``build_sim_scene`` writes the bundle (MJCF + assets) into a private temporary directory and
compiles exactly those files, so what ``real2sim.scene.write_bundle`` copies into an output is
what MuJoCo loaded. A compile failure raises :class:`~real2sim.errors.ConversionError`. The
options are :class:`~real2sim.sim.config.SimConfig` (re-exported here). Geometry is in metres,
world frame (+z up), as in the reconstruction.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import trimesh

from real2sim.errors import ConversionError
from real2sim.fsutil import dead_entries
from real2sim.geometry.boxes import box_bounds
from real2sim.geometry.stability import foot_part, parts_supported
from real2sim.reconstruction import Reconstruction
from real2sim.sim import mjcf
from real2sim.sim.anchor import lost_objects, next_anchors
from real2sim.sim.config import AnchorConfig, CoacdConfig, SimConfig  # noqa: F401 (re-exported)
from real2sim.sim.decompose import decompose_all
from real2sim.sim.depenetrate import separation
from real2sim.sim.mass import MassProperties, mass_properties
from real2sim.sim.repair import repair_mesh
from real2sim.sim.trim import split_parts

log = logging.getLogger(__name__)


@dataclass
class SimObject:
    """Attributes:
    name: body name. mesh: repaired visual mesh, world frame. parts: convex parts, world
    frame. full: the repaired mesh at hull_face_budget (mass, hulls).
    mass: MassProperties (world-frame COM). rgba: colour. pixels: input pixels explained.
    """

    name: str
    mesh: trimesh.Trimesh
    parts: list[trimesh.Trimesh]
    mass: MassProperties | None
    rgba: np.ndarray
    pixels: int = 0
    uncertainty: dict | None = None
    kind: str = "object"
    full: trimesh.Trimesh | None = None


@dataclass
class SimScene:
    """A compiled scene bundle in a temporary directory.

    Attributes:
        objects, environment: converted bodies.
        model: the compiled ``mujoco.MjModel`` of ``xml_path``.
        xml_path: the MJCF inside ``bundle_dir``; assets under ``bundle_dir/assets``.
        timings: seconds per stage {"repair", "decompose", "write", "anchor" (with anchors on)}.
        separated: {object name: (3,) translation [m]} applied to push it out of an initial
            overlap (``SimConfig.separate_overlaps``); empty when nothing overlapped.
        anchored: {object name: largest centre-of-mass displacement [m] it had in the check
            before it was anchored} (``SimConfig.anchor``); empty when every object stayed.
    """

    objects: list[SimObject]
    environment: list[SimObject]
    model: object
    bundle_dir: Path
    xml_path: Path
    timings: dict
    separated: dict = field(default_factory=dict)
    anchored: dict = field(default_factory=dict)

    def cleanup(self) -> None:
        shutil.rmtree(self.bundle_dir, ignore_errors=True)


def _convert_bodies(recon: Reconstruction, cfg: SimConfig, timings: dict):
    t0 = time.perf_counter()
    env, objs = [], []

    def repaired(mesh, name):
        full = repair_mesh(mesh, cfg.hull_face_budget, name)
        if full.metadata.get("repair") == "convex_hull":
            log.warning("%s: mesh could not be made manifold; using its convex hull", name)
        vis = (
            full if len(full.faces) <= cfg.face_budget else repair_mesh(full, cfg.face_budget, name)
        )
        return full, vis

    given = {}  # environment parts whose backend supplied convex collision parts
    for p in recon.environment:
        full, vis = repaired(p.mesh, p.name)
        env.append(
            SimObject(p.name, vis, [], None, np.asarray(p.rgba, float), kind=p.kind, full=full)
        )
        if p.collision:
            given[p.name] = list(p.collision)
    for o in recon.objects:
        full, vis = repaired(o.mesh, o.name)
        dens = float(cfg.densities.get(o.name, cfg.density))
        objs.append(
            SimObject(
                o.name,
                vis,
                [],
                mass_properties(full, dens, o.name),
                np.asarray(o.rgba, float),
                o.pixels,
                o.uncertainty,
                full=full,
            )
        )
    timings["repair"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    bodies = [b for b in env if b.name not in given] + objs
    parts = decompose_all([b.full for b in bodies], cfg.coacd, cfg.workers)
    for b, p in zip(bodies, parts):
        b.parts = p
    for b in env:
        if b.name in given:
            b.parts = given[b.name]
    if cfg.base_feet:
        supports = [b.full.bounds for b in env if b.kind == "support"]
        fixed = [p for o in env for p in o.parts]
        for b in objs:
            free = [p for o in objs if o is not b for p in o.parts]
            _add_foot(b, supports, fixed, free)
    if cfg.split_parts and objs:  # after the feet: a foot can reach into a neighbour too
        fixed = [p for b in env for p in b.parts]
        split, n_split = split_parts([o.parts for o in objs], [o.full for o in objs], fixed)
        for o, p in zip(objs, split):
            o.parts = p
        if n_split:
            log.info("split %d convex parts that reached into a neighbour", n_split)
    timings["decompose"] = time.perf_counter() - t0
    return env, objs


def _add_foot(
    b: SimObject,
    supports: list[np.ndarray],
    fixed: list[trimesh.Trimesh],
    free: list[trimesh.Trimesh],
    gap: float = 0.01,
) -> None:
    """Give ``b`` a foot part where it stands on a flat support (one of ``supports``, (2, 3)
    bounds [m]: its top within ``gap`` under ``b``'s lowest point, its extent under ``b``'s
    centre of mass) but its convex parts do not carry its centre of mass
    (``real2sim.geometry.stability``). Objects resting on other objects (in a bin, on a stack)
    get none: what they stand on is not flat, and a foot would reach into it. Nor does an object
    whose foot would reach into the ``fixed`` environment's convex parts (MuJoCo would throw it
    out), or lie mostly (over half its volume) inside a ``free`` neighbour's (then it stands on
    that neighbour, not on the support). A foot reaching a little into a free neighbour is
    kept: the separation step (``real2sim.sim.depenetrate``) pushes the two apart."""
    if b.mass is None:
        return
    z0, xy = float(b.full.bounds[0, 2]), np.asarray(b.mass.com)[:2]
    # a tall body tips over a smaller tilt: keep its centre of mass 5 % of its height inside
    margin = max(0.004, 0.05 * (float(b.mass.com[2]) - z0))
    if parts_supported(b.parts, b.mass.com, margin, band=0.0005):
        return
    if not any(
        abs(hi[2] - z0) < gap and (lo[:2] <= xy).all() and (xy <= hi[:2]).all()
        for lo, hi in supports
    ):
        return
    found = foot_part(b.full, b.mass.com, margin)
    if found is None:
        log.info("%s: no flat base under 5 cm carries its centre of mass", b.name)
        return
    if not clear_of(found[0], fixed):
        log.info("%s: a foot would reach into the environment; none added", b.name)
        return
    if not clear_of(found[0], free, fraction=0.5):
        log.info("%s: a foot would lie inside a neighbour; none added", b.name)
        return
    b.parts = [*b.parts, found[0]]
    log.info(
        "%s: convex parts touch the support off its centre of mass; added a foot (%.1f cm)",
        b.name,
        100 * found[1],
    )


def clear_of(
    part: trimesh.Trimesh,
    others: list[trimesh.Trimesh],
    inset: float = 0.002,
    tolerance: float = 5e-7,
    fraction: float | None = None,
) -> bool:
    """Whether the convex ``part``, shrunk by ``inset`` [m] (so that resting on or touching a
    neighbour does not count), overlaps each of ``others`` by at most ``tolerance`` [m^3], or,
    with ``fraction``, by at most that share of the shrunk part's volume."""
    lo, hi = part.bounds + [[inset] * 3, [-inset] * 3]
    if (hi <= lo).any():
        return True
    core = trimesh.Trimesh(np.clip(part.vertices, lo, hi)).convex_hull  # the part, inset
    limit = tolerance if fraction is None else fraction * core.volume
    for o in others:
        olo, ohi = o.bounds
        if (olo >= hi).any() or (ohi <= lo).any():
            continue
        try:
            inter = trimesh.boolean.intersection([core, o], engine="manifold")
        except Exception:  # noqa: BLE001 - an undecidable overlap counts as one
            return False
        if len(inter.faces) and inter.volume > limit:
            return False
    return True


def _new_bundle_dir() -> Path:
    """A private temporary folder ``real2sim-bundle-PID-XXXX`` for one scene bundle.

    Bundles of processes that were killed before they could clean up (``PID`` no longer alive)
    are removed first, so killed runs do not pile up folders in the temporary directory.
    """
    for stale in dead_entries(Path(tempfile.gettempdir()), "real2sim-bundle-*-*"):
        shutil.rmtree(stale, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=f"real2sim-bundle-{os.getpid()}-"))


def build_sim_scene(
    recon: Reconstruction, config: SimConfig | None = None, xml_name: str = "scene.xml"
) -> SimScene:
    """Convert a reconstruction into a compiled MuJoCo scene bundle (temporary directory).

    Args:
        recon: meshes in metres, world frame.
        config: conversion options (default ``SimConfig()``).
        xml_name: file name of the MJCF inside the bundle folder.

    Returns:
        A :class:`SimScene` whose files live in ``bundle_dir`` until its ``cleanup()``.
    """
    cfg = config or SimConfig()
    timings: dict = {}
    env, objs = _convert_bodies(recon, cfg, timings)
    t0 = time.perf_counter()
    bundle = _new_bundle_dir()
    try:
        assets = bundle / "assets"
        assets.mkdir()
        root = write_bodies(
            mjcf.new_mjcf("real2sim_scene", "assets", cfg.contact), env, objs, assets
        )
        xml_path = bundle / xml_name
        model = _write_and_compile(root, xml_path)
        moved = separation(model) if cfg.separate_overlaps else {}
        if moved:
            for o in objs:
                if o.name in moved:
                    _translate(o, moved[o.name])
            log.info(
                "pushed overlapping bodies apart: %s",
                ", ".join(
                    f"{n} {1000 * np.linalg.norm(d):.0f} mm" for n, d in sorted(moved.items())
                ),
            )
            shutil.rmtree(assets)
            assets.mkdir()
            root = write_bodies(
                mjcf.new_mjcf("real2sim_scene", "assets", cfg.contact), env, objs, assets
            )
            model = _write_and_compile(root, xml_path)
        timings["write"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        anchored = {}
        if cfg.anchor.enabled and objs:
            model, anchored = _anchor_lost(root, xml_path, model, cfg.anchor)
            timings["anchor"] = time.perf_counter() - t0
    except BaseException:
        shutil.rmtree(bundle, ignore_errors=True)
        raise
    return SimScene(
        objs,
        env,
        model,
        bundle,
        xml_path,
        timings,
        {n: np.asarray(d) for n, d in moved.items()},
        anchored,
    )


def _anchor_lost(root, xml_path: Path, model, cfg: AnchorConfig):
    """Simulate ``model`` and anchor the objects that leave their place, in rounds
    (``real2sim.sim.anchor``); rewrites ``xml_path`` from ``root`` (not modified) with the
    anchors. Returns the compiled model and {name: displacement [m] before anchoring}."""
    import copy

    anchored: dict[str, float] = {}
    for r in range(cfg.max_rounds):
        lost = lost_objects(model, cfg.duration, cfg.threshold)
        slipped = sorted(n for n in lost if n in anchored)
        if slipped:  # not expected (tests/test_anchor.py); say so rather than hide it
            log.warning(
                "anchored objects still moved more than %.0f cm: %s",
                100 * cfg.threshold,
                ", ".join(slipped),
            )
        pick = next_anchors(
            {n: v for n, v in lost.items() if n not in anchored},
            cfg.window,
            last_round=r == cfg.max_rounds - 1,
        )
        if not pick:
            break
        anchored.update(pick)
        tree = copy.deepcopy(root)
        for name in sorted(anchored):
            mjcf.add_anchor(tree, name)
        model = _write_and_compile(tree, xml_path)
    if anchored:
        log.warning(
            "held in place by a weld (they do not stay where they were seen; release "
            "with data.eq_active): %s",
            ", ".join(f"{n} (moved {100 * d:.0f} cm)" for n, d in sorted(anchored.items())),
        )
    return model, anchored


def _write_and_compile(root, xml_path: Path):
    import mujoco

    xml_path.write_text(mjcf.to_string(root))
    try:
        return mujoco.MjModel.from_xml_path(str(xml_path))
    except Exception as e:  # noqa: BLE001 - mujoco raises ValueError with the compiler's message
        raise ConversionError(f"MuJoCo could not compile the generated MJCF: {e}") from None


def _translate(o: SimObject, d: np.ndarray) -> None:
    """Move a converted object by (3,) ``d`` [m], world frame, in place."""
    T = np.eye(4)
    T[:3, 3] = d
    o.mesh = o.mesh.copy().apply_transform(T)
    o.parts = [p.copy().apply_transform(T) for p in o.parts]
    if o.full is not None:
        o.full = o.full.copy().apply_transform(T)
    o.mass = replace(o.mass, com=np.asarray(o.mass.com) + d)


def write_bodies(root, env: list[SimObject], objs: list[SimObject], assets: Path):
    """Add environment and object bodies to an MJCF: a mesh file under ``assets`` per convex
    part, a box primitive geom (no file) per part that is an axis-aligned box (the voxel boxes
    of concave fixed parts, ``real2sim.geometry.boxes``), and the visual mesh."""
    for b in env:
        meshes, boxes = _write_parts(b.name, b.parts, np.zeros(3), assets)
        for n in meshes:
            mjcf.add_mesh_asset(root, n, f"{n}.obj")
        vis = f"{b.name}_visual"
        b.mesh.export(assets / f"{vis}.obj")
        mjcf.add_mesh_asset(root, vis, f"{vis}.obj")
        mjcf.add_body(
            root, b.name, np.zeros(3), meshes, vis, b.rgba, free=False, collision_boxes=boxes
        )
    for b in objs:
        com = np.asarray(b.mass.com, np.float64)
        meshes, boxes = _write_parts(b.name, b.parts, com, assets)
        vis = f"{b.name}_visual"
        _shifted(b.mesh, -com).export(assets / f"{vis}.obj")
        for n in meshes:
            mjcf.add_mesh_asset(root, n, f"{n}.obj")
        mjcf.add_mesh_asset(root, vis, f"{vis}.obj")
        mjcf.add_body(
            root,
            b.name,
            com,
            meshes,
            vis,
            b.rgba,
            free=True,
            mass=b.mass.mass,
            inertia=b.mass.inertia,
            collision_boxes=boxes,
        )
    return root


def _write_parts(
    name: str, parts: list[trimesh.Trimesh], origin: np.ndarray, assets: Path
) -> tuple[list[str], list[tuple[str, np.ndarray]]]:
    """Geom names ``{name}_cNN`` of a body's convex ``parts`` (world frame [m]) in the frame of
    a body at (3,) ``origin``: the mesh parts (their files exported under ``assets``) and the
    axis-aligned boxes as (name, (2, 3) bounds) for box primitives."""
    meshes, boxes = [], []
    for k, part in enumerate(parts):
        n = f"{name}_c{k:02d}"
        bounds = box_bounds(part)
        if bounds is not None:
            boxes.append((n, bounds - origin))
            continue
        _shifted(part, -origin).export(assets / f"{n}.obj")
        meshes.append(n)
    return meshes, boxes


def _shifted(mesh: trimesh.Trimesh, offset: np.ndarray) -> trimesh.Trimesh:
    """``mesh`` translated by (3,) ``offset`` [m] (a copy; faces unchanged, not processed)."""
    return trimesh.Trimesh(
        np.asarray(mesh.vertices) + offset, np.asarray(mesh.faces), process=False
    )
