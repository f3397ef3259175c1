"""The main job: Observation -> backend -> SimScene(s) -> scene.xml, scene.json, assets/.

Two steps, so that the work and the file transaction can be used (and tested) apart::

    cfg = SceneConfig(backend="geometric", seed=0, samples=2)     # validated here
    check_destination("out/scene.xml")                           # refuse a bad --out early
    bundle = build_scene(obs, cfg)       # reconstruct + convert; writes nothing in out/
    try:
        result = write_bundle(bundle, "out/scene.xml", preview="out/preview.png")
    finally:
        bundle.cleanup()                 # the temporary compiled bundles

``make_scene(obs, out_xml, ...)`` does all of it in one call. Extra files of the output (the
CLI's ``--robot``: ``<stem>_<robot>.xml``) are written by callables handed to
:func:`write_bundle`, inside its transaction; this module does not know about robots.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import shutil
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from real2sim.errors import ConversionError, InputError, OutputError
from real2sim.observed import ObservedSurfaceConfig, keep_observed_surface
from real2sim.output import LABELS, check_output_dir, check_unlocked, publish
from real2sim.sim.config import SimConfig

if TYPE_CHECKING:  # the heavy modules load when used, so the CLI validates flags at once
    import numpy as np

    from real2sim.backends.registry import Backend
    from real2sim.manifest import SceneManifest
    from real2sim.observation import Observation
    from real2sim.reconstruction import Reconstruction
    from real2sim.sim.convert import SimScene

log = logging.getLogger(__name__)

ExtraFile = Callable[[Path, Path], None]
"""Writes one extra file of an output: called as ``write(scene_xml, dest)`` inside the staging
folder, ``scene_xml`` the staged main MJCF and ``dest`` the file to create beside it."""


@dataclass(frozen=True)
class SceneConfig:
    """What to reconstruct and how to convert it (the ``real2sim scene`` flags, validated).

    Attributes:
        backend: registered backend name (``--backend``; resolved by :func:`build_scene`); the
            default ``coda`` needs the coda extra, ``geometric`` needs none (README, backends).
        seed: backend seed (``--seed``); sample k of K uses the backend's own seed sequence.
        samples: K >= 1 scene samples of the hidden geometry (``--samples``).
        sim: conversion options (``real2sim.sim.config``).
        backend_options: keyword arguments of the backend's constructor (``--masks`` ->
            ``masks_path``).
        observed: the pass that puts every object's seen surface onto the measured depth
            (``real2sim.observed``; ``--no-keep-observed`` turns it off).
    """

    backend: str = "coda"
    seed: int = 0
    samples: int = 1
    sim: SimConfig = field(default_factory=SimConfig)
    backend_options: Mapping = field(default_factory=dict)
    observed: ObservedSurfaceConfig = field(default_factory=ObservedSurfaceConfig)

    def __post_init__(self):
        if self.samples < 1:
            raise InputError(f"--samples must be >= 1, got {self.samples}.")


@dataclass
class SceneBundle:
    """A reconstructed and converted scene, not yet written (:func:`write_bundle` writes it).

    Attributes:
        obs: the input.  config: what produced it.
        recons: one Reconstruction per sample (sample 0 first).
        sims: the compiled scenes, one per reconstruction, in private temporary folders
            (``SimScene.bundle_dir``) until :meth:`cleanup`.
        manifest: the manifest without output names, timings and files.
        timings: seconds per stage {"reconstruct", "repair", "decompose", "write", "anchor"},
            summed over the samples.
        labels: (H, W) uint16 object labels of the input pixels (0 = no object, k + 1 = the
            manifest's ``objects[k]``; :func:`real2sim.manifest.label_image`), or None when the
            backend gave no pixel masks.
    """

    obs: Observation
    config: SceneConfig
    recons: list[Reconstruction]
    sims: list[SimScene]
    manifest: SceneManifest
    timings: dict = field(default_factory=dict)
    labels: np.ndarray | None = None

    def cleanup(self) -> None:
        """Remove the temporary compiled bundles (after :func:`write_bundle`, or instead)."""
        for s in self.sims:
            s.cleanup()

    def __enter__(self):  # -> self
        return self

    def __exit__(self, *exc) -> None:
        self.cleanup()


@dataclass
class SceneResult:
    """Attributes:
    xml: the main MJCF path.  samples: per-sample MJCF paths (K > 1).
    manifest: the content of ``<stem>.json`` as written (``SceneManifest.to_dict()``).
    timings: seconds per stage (reconstruct, repair, decompose, write, anchor, preview).
    """

    xml: Path
    samples: list[Path]
    manifest: dict
    timings: dict = field(default_factory=dict)


def build_scene(
    obs: Observation, cfg: SceneConfig | None = None, backend: Backend | None = None
) -> SceneBundle:
    """Reconstruct ``obs`` and convert every sample to a compiled MuJoCo scene; writes no output.

    Args:
        cfg: what to do (default ``SceneConfig()``).
        backend: a backend instance to use instead of ``cfg.backend`` from the registry (its
            ``name`` goes into the manifest).

    Returns:
        A :class:`SceneBundle` whose compiled scenes live in temporary folders: pass it to
        :func:`write_bundle`, then call its :meth:`~SceneBundle.cleanup`.

    Raises:
        InputError (unknown backend, bad backend options), ReconstructionError, ConversionError.
    """
    from real2sim.manifest import label_image, scene_manifest
    from real2sim.sim.convert import build_sim_scene

    cfg = cfg or SceneConfig()
    timings: dict = {}
    t0 = time.perf_counter()
    if backend is None:
        from real2sim.backends.registry import get_backend

        backend, name = get_backend(cfg.backend, **cfg.backend_options), cfg.backend
    else:
        name = getattr(backend, "name", cfg.backend)
    recons = backend.reconstruct(obs, seed=cfg.seed, samples=cfg.samples)
    if getattr(backend, "keeps_observed_surface", True):
        recons = keep_observed_surface(recons, obs, cfg.observed)
    timings["reconstruct"] = time.perf_counter() - t0
    sims: list[SimScene] = []
    try:
        for r in recons:
            sims.append(build_sim_scene(r, cfg.sim))
        for k in ("repair", "decompose", "write", "anchor"):
            if any(k in s.timings for s in sims):
                timings[k] = sum(s.timings.get(k, 0.0) for s in sims)
        manifest = scene_manifest(obs, recons, sims, name, cfg.seed)
        labels = label_image(obs, recons[0], [o.name for o in manifest.objects])
    except BaseException:
        for s in sims:
            s.cleanup()
        raise
    return SceneBundle(obs, cfg, recons, sims, manifest, timings, labels)


def _in_out_dir(preview: Path | None, out_dir: Path) -> bool:
    """Whether the preview goes into the output folder (then it is one of the output's files)."""
    return preview is not None and Path(preview).resolve().parent == out_dir.resolve()


def check_destination(
    out_xml, preview: Path | None = None, extra_names: tuple[str, ...] | list[str] = ()
) -> None:
    """Refuse a bad output before any work: ``out_xml`` must be an ``.xml`` path, ``preview`` a
    ``.png`` one, and the names the output will take in ``out_xml``'s folder (``<stem>.xml``,
    ``<stem>.json``, ``assets``, ``labels.png``, the preview if it goes there, ``extra_names``)
    must be free or
    owned by a previous real2sim output there (:func:`real2sim.output.check_output_dir`), and
    no other live real2sim process may be writing it (:func:`real2sim.output.check_unlocked`).

    Raises:
        InputError (the flag's message), OutputError.
    """
    out_xml = Path(out_xml)
    if out_xml.suffix.lower() != ".xml":
        raise InputError(f"--out must name an .xml file (e.g. out/scene.xml), got {out_xml}.")
    if preview is not None and Path(preview).suffix.lower() != ".png":
        raise InputError(f"--preview must name a .png file, got {preview}.")
    out_dir, stem = out_xml.parent, out_xml.stem
    check_output_dir(
        out_dir,
        stem,
        [f"{stem}.xml", f"{stem}.json", "assets", LABELS]
        + ([Path(preview).name] if _in_out_dir(preview, out_dir) else [])
        + list(extra_names),
    )
    check_unlocked(out_dir, stem)


def write_bundle(
    bundle: SceneBundle,
    out_xml,
    preview: Path | None = None,
    extra_files: Mapping[str, ExtraFile] | None = None,
) -> SceneResult:
    """Write ``bundle`` at ``out_xml`` in one transaction (see ``real2sim.output``, CONTRACTS.md).

    The output is ``<stem>.xml``, with K > 1 samples ``<stem>_NN.xml`` (meshes under
    ``assets/sNN``, shared by identical samples), ``assets/``, the ``extra_files`` (name ->
    writer, called in order after the MJCFs are staged), the preview if it goes into the same
    folder, and the manifest ``<stem>.json`` listing them all. Everything is staged and compiled
    beside the output and renamed into place, the main MJCF last; on any error (an extra file's
    writer raising included) the previous output is left as it was and folders this call made
    are removed. A ``preview`` elsewhere is written after the output.

    Args:
        out_xml: path of the main MJCF.
        preview: optional PNG path: input RGB | render from the input camera | overlay.
        extra_files: {file name in the output folder: :data:`ExtraFile` writer}.

    Returns:
        SceneResult: paths, the manifest as written and the timings [s] (the bundle's plus
        ``preview``: staging time after the MJCFs, plus an outside preview's).
    """
    extra_files = dict(extra_files or {})
    out_xml = Path(out_xml)
    check_destination(out_xml, preview, list(extra_files))
    out_dir, stem = out_xml.parent, out_xml.stem
    created = [d for d in (out_dir, *out_dir.parents) if not d.exists()]  # to remove on failure
    timings = dict(bundle.timings)
    sims, obs = bundle.sims, bundle.obs
    sample_xmls: list[str] = []
    manifest: dict = {}
    if sims[0].objects and not sims[0].environment:
        log.warning(
            "%s: backend %s found no environment (support, walls); the %d objects "
            "of %s have nothing to rest on and fall under gravity. Check T_wc and the "
            "workspace B of the input.",
            obs.source,
            bundle.manifest.backend["name"],
            len(sims[0].objects),
            out_xml,
        )

    def stage(staging: Path) -> list[str]:
        entries, xmls = _stage(staging, stem, sims)
        sample_xmls.extend(xmls)
        if bundle.labels is not None:
            _write_labels(staging / LABELS, bundle.labels)
            entries.append(LABELS)
        t1 = time.perf_counter()
        for name, write in extra_files.items():
            write(staging / f"{stem}.xml", staging / name)
            entries.append(name)
        if _in_out_dir(preview, out_dir):
            from real2sim.preview import preview_image, write_png

            write_png(staging / Path(preview).name, preview_image(sims[0].model, obs))
            entries.append(Path(preview).name)
        timings["preview"] = time.perf_counter() - t1
        man = bundle.manifest.for_output(
            f"{stem}.xml",
            sample_xmls,
            [r.seed for r in bundle.recons],
            timings,
            entries + [f"{stem}.json"],
            labels=LABELS if bundle.labels is not None else None,
        )
        manifest.update(man.to_dict())
        (staging / f"{stem}.json").write_text(json.dumps(manifest, indent=1))
        entries.append(f"{stem}.json")
        return entries

    try:
        publish(out_dir, stem, stage, last=f"{stem}.xml")
        if preview is not None and not _in_out_dir(preview, out_dir):
            from real2sim.preview import preview_image, write_png

            t1 = time.perf_counter()
            try:
                write_png(Path(preview), preview_image(sims[0].model, obs))
            except OSError as e:
                raise OutputError(
                    f"Wrote {out_xml}, but cannot write the preview {preview}: "
                    f"{e}. Choose a --preview path in a writable folder."
                ) from None
            timings["preview"] = time.perf_counter() - t1
    except BaseException:
        for d in created:  # folders this call made and left empty
            with contextlib.suppress(OSError):
                d.rmdir()
        raise
    return SceneResult(out_xml, [out_dir / x for x in sample_xmls], manifest, timings)


def make_scene(
    obs: Observation,
    out_xml,
    backend: str = SceneConfig.backend,
    seed: int = 0,
    samples: int = 1,
    sim_config: SimConfig | None = None,
    preview: Path | None = None,
    backend_options: dict | None = None,
    extra_files: Mapping[str, ExtraFile] | None = None,
) -> SceneResult:
    """Reconstruct ``obs`` and write the scene bundle at ``out_xml`` (see docs/CONTRACTS.md):
    :func:`check_destination`, :func:`build_scene`, :func:`write_bundle`.

    Args:
        out_xml: path of the main MJCF; its directory receives ``<stem>.json``, ``assets/`` and,
            with ``samples > 1``, ``<stem>_NN.xml``.
        samples: K scene samples (stochastic backends); K >= 1.
        preview: optional PNG path: input RGB | render from the input camera | overlay.
        extra_files: {file name: writer} of further output files (:func:`write_bundle`), e.g.
            ``real2sim.cli.robot_files(stem, "panda")`` for ``<stem>_panda.xml`` (the scene with
            the robot; needs the plan extra).

    Returns:
        SceneResult with paths, manifest and per-stage timings [s].
    """
    cfg = SceneConfig(
        backend=backend,
        seed=seed,
        samples=samples,
        sim=sim_config or SimConfig(),
        backend_options=dict(backend_options or {}),
    )
    extra = dict(extra_files or {})
    check_destination(out_xml, preview, list(extra))
    with build_scene(obs, cfg) as bundle:
        return write_bundle(bundle, out_xml, preview, extra)


def _write_labels(path: Path, labels: np.ndarray) -> None:
    """The (H, W) uint16 label image as a 16-bit PNG (into the staging folder)."""
    import cv2
    import numpy as np

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(labels, np.uint16))
    if not ok:
        raise OSError(f"PNG encoding failed for {path}")
    path.write_bytes(buf.tobytes())


def _sample_digest(sim: SimScene) -> str:
    """sha256 over the names and bytes of a compiled scene's mesh files."""
    h = hashlib.sha256()
    for f in sorted((sim.bundle_dir / "assets").iterdir()):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _stage(staging: Path, stem: str, sims: list[SimScene]) -> tuple[list[str], list[str]]:
    """Copy compiled bundles into ``staging``, recompile the final files, return entry names
    (``assets`` and the MJCFs) and the per-sample MJCF names (none for one sample)."""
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
            except Exception as e:  # noqa: BLE001 - MuJoCo's compiler errors have no common type
                raise ConversionError(f"final MJCF {n} does not compile: {e}") from None
            entries.append(n)
    return entries, sample_xmls
