"""The main job: Observation -> backend -> SimScene(s) -> scene.xml, scene.json, assets/.

    obs = load_observation(...)
    result = make_scene(obs, "out/scene.xml", backend="geometric", seed=0, samples=1)
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from real2sim import __version__
from real2sim.reconstruction import Reconstruction
from real2sim.backends.registry import get_backend
from real2sim.errors import InputError, OutputError
from real2sim.observation import Observation
from real2sim.output import (MANIFEST_FORMAT, check_output_dir, commit, new_staging_dir,
                             output_lock)
from real2sim.sim.convert import SimConfig, SimScene, build_sim_scene
from real2sim.sim.mjcf import anchor_name

log = logging.getLogger(__name__)
FORMAT_VERSION = 1


@dataclass
class SceneResult:
    """Attributes:
        xml: the main MJCF path.  samples: per-sample MJCF paths (K > 1).  manifest: its content.
        timings: seconds per stage (reconstruct, repair, decompose, write, preview).
    """

    xml: Path
    samples: list[Path]
    manifest: dict
    timings: dict = field(default_factory=dict)


def _bbox(mesh) -> dict:
    lo, hi = mesh.bounds
    return {"min": np.round(lo, 5).tolist(), "max": np.round(hi, 5).tolist()}


def uncertainty_summary(recons: list[Reconstruction]) -> dict[str, dict]:
    """Per object name: how much its geometry varies across samples.

    ``volume_mean`` [m^3], ``volume_cv`` (std / mean), ``centroid_std`` [m], ``samples_present``.
    The visible surface is shared across samples, so the variation is that of the hidden parts.
    """
    by_name: dict[str, list] = {}
    for r in recons:
        for o in r.objects:
            by_name.setdefault(o.name, []).append(o.mesh)
    out = {}
    for name, meshes in by_name.items():
        vols = np.array([abs(m.volume) for m in meshes])
        cents = np.array([m.centroid for m in meshes])
        out[name] = {"samples_present": len(meshes), "volume_mean": float(vols.mean()),
                     "volume_cv": float(vols.std() / max(vols.mean(), 1e-12)),
                     "centroid_std": float(np.linalg.norm(cents.std(axis=0)))}
    return out


def _sample_digest(sim: SimScene) -> str:
    h = hashlib.sha256()
    for f in sorted((sim.bundle_dir / "assets").iterdir()):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def build_manifest(obs: Observation, recons: list[Reconstruction], sims: list[SimScene],
                   backend: str, seed: int, main_xml: str, sample_xmls: list[str],
                   timings: dict, files: list[str]) -> dict:
    sim0, rec0 = sims[0], recons[0]
    unc = uncertainty_summary(recons) if len(recons) > 1 else {}
    objects = []
    for so in sim0.objects:
        objects.append({
            "name": so.name, "bbox": _bbox(so.mesh), "volume": float(so.mass.volume),
            "mass": float(so.mass.mass), "com": np.round(so.mass.com, 5).tolist(),
            "convex_parts": len(so.parts), "pixels": int(so.pixels),
            "rgba": np.round(so.rgba, 4).tolist(), "uncertainty": unc.get(so.name, so.uncertainty),
            "separated_m": np.round(sim0.separated[so.name], 5).tolist()
            if so.name in sim0.separated else None,
            "anchored": {"weld": anchor_name(so.name),
                         "moved_unanchored_m": round(float(sim0.anchored[so.name]), 4)}
            if so.name in sim0.anchored else None,
        })
    return {
        "format": MANIFEST_FORMAT, "format_version": FORMAT_VERSION,
        "created_by": f"real2sim {__version__}",
        "input": {
            "source": obs.source, "K": obs.K.tolist(), "width": obs.width, "height": obs.height,
            "T_wc": np.asarray(obs.T_wc).tolist(), "T_wc_source": obs.T_wc_source,
            "depth_scale": obs.depth_scale, "workspace": obs.workspace.to_dict(),
        },
        "backend": {"name": backend, "seed": seed, "samples": len(recons), "info": rec0.info},
        "scene": main_xml,
        "samples": [{"xml": x, "seed": r.seed} for x, r in zip(sample_xmls, recons)],
        "object_matching": "objects keep their name across samples (same physical object)",
        "environment": [{"name": e.name, "kind": e.kind, "bbox": _bbox(e.mesh),
                         "convex_parts": len(e.parts)} for e in sim0.environment],
        "objects": objects,
        "timings_s": {k: round(v, 4) for k, v in timings.items()},
        "files": files,
    }


def make_scene(obs: Observation, out_xml, backend: str = "geometric", seed: int = 0,
               samples: int = 1, sim_config: SimConfig | None = None,
               preview: Path | None = None, backend_options: dict | None = None,
               robot: str | None = None) -> SceneResult:
    """Reconstruct ``obs`` and write the scene bundle at ``out_xml`` (see docs/CONTRACTS.md).

    Args:
        out_xml: path of the main MJCF; its directory receives ``<stem>.json``, ``assets/`` and,
            with ``samples > 1``, ``<stem>_NN.xml``.
        samples: K scene samples (stochastic backends); K >= 1.
        preview: optional PNG path: input RGB | render from the input camera | overlay.
        robot: optional robot name (e.g. "panda") to also write ``<stem>_<robot>.xml``.

    Returns:
        SceneResult with paths, manifest and per-stage timings [s].
    """
    out_xml = Path(out_xml)
    if out_xml.suffix.lower() != ".xml":
        raise InputError(f"--out must name an .xml file (e.g. out/scene.xml), got {out_xml}.")
    if samples < 1:
        raise InputError(f"--samples must be >= 1, got {samples}.")
    out_dir, stem = out_xml.parent, out_xml.stem
    created = [d for d in (out_dir, *out_dir.parents) if not d.exists()]  # to remove on failure
    if preview is not None and Path(preview).suffix.lower() != ".png":
        raise InputError(f"--preview must name a .png file, got {preview}.")
    check_output_dir(out_dir, stem, [f"{stem}.xml", f"{stem}.json", "assets"]
                     + ([Path(preview).name] if preview is not None
                        and Path(preview).resolve().parent == out_dir.resolve() else [])
                     + ([f"{stem}_{robot}.xml"] if robot else []))
    timings: dict = {}
    t0 = time.perf_counter()
    be = get_backend(backend, **(backend_options or {}))
    recons = be.reconstruct(obs, seed=seed, samples=samples)
    timings["reconstruct"] = time.perf_counter() - t0
    sims: list[SimScene] = []
    try:
        for r in recons:
            sims.append(build_sim_scene(r, sim_config))
        for k in ("repair", "decompose", "write", "anchor"):
            if any(k in s.timings for s in sims):
                timings[k] = sum(s.timings.get(k, 0.0) for s in sims)
        if sims[0].objects and not sims[0].environment:
            log.warning("%s: backend %s found no environment (support, walls); the %d objects "
                        "of %s have nothing to rest on and fall under gravity. Check T_wc and the "
                        "workspace B of the input.", obs.source, backend, len(sims[0].objects),
                        out_xml)
        with output_lock(out_dir, stem):
            staging = new_staging_dir(out_dir, stem)
            try:
                entries, sample_xmls = _stage(staging, stem, sims)
                t1 = time.perf_counter()
                if robot:
                    entries.append(_stage_robot(staging, stem, robot))
                if preview is not None and Path(preview).resolve().parent == out_dir.resolve():
                    from real2sim.preview import preview_image, write_png

                    write_png(staging / Path(preview).name, preview_image(sims[0].model, obs))
                    entries.append(Path(preview).name)
                timings["preview"] = time.perf_counter() - t1
                manifest = build_manifest(obs, recons, sims, backend, seed, f"{stem}.xml",
                                          sample_xmls, timings, entries + [f"{stem}.json"])
                (staging / f"{stem}.json").write_text(json.dumps(manifest, indent=1))
                entries.append(f"{stem}.json")
                commit(staging, out_dir, stem, entries, last=f"{stem}.xml")
            except OSError as e:  # disk full, permissions, ... while staging
                shutil.rmtree(staging, ignore_errors=True)
                raise OutputError(f"Cannot write the output in {out_dir}: {e}. Check free space "
                                  "and permissions, or choose another --out.") from None
            except BaseException:
                shutil.rmtree(staging, ignore_errors=True)
                raise
        if preview is not None and Path(preview).resolve().parent != out_dir.resolve():
            from real2sim.preview import preview_image, write_png

            t1 = time.perf_counter()
            try:
                write_png(Path(preview), preview_image(sims[0].model, obs))
            except OSError as e:
                raise OutputError(f"Wrote {out_xml}, but cannot write the preview {preview}: "
                                  f"{e}. Choose a --preview path in a writable folder.") from None
            timings["preview"] = time.perf_counter() - t1
    except BaseException:
        for d in created:  # folders this run made and left empty
            with contextlib.suppress(OSError):
                d.rmdir()
        raise
    finally:
        for s in sims:
            s.cleanup()
    return SceneResult(out_xml, [out_dir / x for x in sample_xmls], manifest, timings)


def _stage(staging: Path, stem: str, sims: list[SimScene]) -> tuple[list[str], list[str]]:
    """Copy compiled bundles into ``staging``, recompile the final files, return entry names."""
    import mujoco

    (staging / "assets").mkdir()
    entries = ["assets"]
    sample_xmls: list[str] = []
    digests: dict[str, str] = {}
    for k, sim in enumerate(sims):
        dig = _sample_digest(sim)
        if len(sims) == 1:
            meshdir = "assets"
        elif dig in digests:  # identical sample: share its meshes
            meshdir = digests[dig]
        else:
            meshdir = f"assets/s{k:02d}"
        if dig not in digests:
            digests[dig] = meshdir
            dst = staging / meshdir
            dst.mkdir(parents=True, exist_ok=True)
            for f in (sim.bundle_dir / "assets").iterdir():
                shutil.copy2(f, dst / f.name)
        xml = sim.xml_path.read_text().replace('meshdir="assets"', f'meshdir="{meshdir}"', 1)
        names = [f"{stem}.xml"] if k == 0 else []
        if len(sims) > 1:
            names.append(f"{stem}_{k:02d}.xml")
            sample_xmls.append(f"{stem}_{k:02d}.xml")
        for n in names:
            (staging / n).write_text(xml)
            try:
                mujoco.MjModel.from_xml_path(str(staging / n))
            except Exception as e:
                from real2sim.errors import ConversionError

                raise ConversionError(f"final MJCF {n} does not compile: {e}") from None
            entries.append(n)
    return entries, sample_xmls


def _stage_robot(staging: Path, stem: str, robot: str) -> str:
    """Write ``<stem>_<robot>.xml``: the scene with the robot added (planners.compose)."""
    try:
        from planners.compose import compose_robot_scene
    except ImportError as e:
        raise InputError(f"--robot needs the planners package: {e}") from None
    name = f"{stem}_{robot}.xml"
    compose_robot_scene(staging / f"{stem}.xml", staging / name, robot=robot)
    return name

