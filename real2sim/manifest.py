"""``scene.json``: what a scene bundle holds, as a dataclass (docs/CONTRACTS.md).

:func:`scene_manifest` fills a :class:`SceneManifest` from the observation, the reconstructions
and the converted scenes; :meth:`SceneManifest.for_output` adds what only the writer knows (the
file names, the timings); :meth:`SceneManifest.to_dict` is the JSON object, its keys in the order
the fields are declared. Every value is JSON-ready (lists, not arrays): lengths in metres, world
frame (+z up), masses in kg, volumes in m^3.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from real2sim import __version__
from real2sim.output import MANIFEST_FORMAT
from real2sim.sim.mjcf import anchor_name

if TYPE_CHECKING:
    from real2sim.observation import Observation
    from real2sim.reconstruction import Reconstruction
    from real2sim.sim.convert import SimScene

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
OBJECT_MATCHING = "objects keep their name across samples (same physical object)"


@dataclass(frozen=True)
class EnvironmentEntry:
    """One fixed body ``env_NN``: ``kind`` ("support", "wall", ...), ``bbox`` {"min": (3,),
    "max": (3,)} [m] of its visual mesh, ``convex_parts`` (collision geoms)."""

    name: str
    kind: str
    bbox: dict
    convex_parts: int


@dataclass(frozen=True)
class ObjectEntry:
    """One free body ``object_NN`` of sample 0.

    Attributes:
        bbox: {"min": (3,), "max": (3,)} [m] of its visual mesh.  volume [m^3], mass [kg],
        com: (3,) centre of mass [m].  convex_parts: collision geoms.  pixels: input pixels it
        explains.  rgba: (4,) in [0, 1].  uncertainty: per-object variation across samples
        (:func:`uncertainty_summary`), else the backend's, else None.  separated_m: (3,)
        translation [m] that pushed it out of an initial overlap, or None.  anchored:
        {"weld": equality name, "moved_unanchored_m": [m]} when a weld holds it, or None.
    """

    name: str
    bbox: dict
    volume: float
    mass: float
    com: list
    convex_parts: int
    pixels: int
    rgba: list
    uncertainty: dict | None
    separated_m: list | None
    anchored: dict | None


@dataclass(frozen=True)
class SampleEntry:
    """One scene sample (K > 1): its MJCF ``xml`` (relative name) and backend ``seed``."""

    xml: str
    seed: int


@dataclass(frozen=True)
class SceneManifest:
    """The content of ``<stem>.json``; field order is the JSON key order.

    Attributes:
        input: the observation: source, K (3, 3) [px], width, height, T_wc (4, 4)
            camera-to-world, T_wc_source, depth_scale [m/unit], workspace (center, size [m]).
        backend: {"name", "seed", "samples": K, "info": the backend's own}.
        scene: the main MJCF (relative name).  samples: the per-sample MJCFs (K > 1, else []).
        environment, objects: the bodies of sample 0.
        labels: the per-pixel object label image (relative name ``labels.png``), or None when
            the backend gave no pixel masks: a uint16 PNG of the input's size, 0 = no object,
            k + 1 = ``objects[k]`` (:func:`label_image`).
        timings_s: seconds per stage, rounded to 0.1 ms.  files: every entry the output owns in
            its folder (what the next run may replace), this manifest included.
    """

    format: str = MANIFEST_FORMAT
    format_version: int = FORMAT_VERSION
    created_by: str = f"real2sim {__version__}"
    input: dict = field(default_factory=dict)
    backend: dict = field(default_factory=dict)
    scene: str = ""
    samples: list[SampleEntry] = field(default_factory=list)
    object_matching: str = OBJECT_MATCHING
    environment: list[EnvironmentEntry] = field(default_factory=list)
    objects: list[ObjectEntry] = field(default_factory=list)
    labels: str | None = None
    timings_s: dict = field(default_factory=dict)
    files: list[str] = field(default_factory=list)

    def for_output(
        self,
        scene: str,
        sample_xmls: list[str],
        seeds: list[int],
        timings: dict,
        files: list[str],
        labels: str | None = None,
    ) -> SceneManifest:
        """A copy naming the written files: main MJCF ``scene``, ``sample_xmls`` (one per seed
        in ``seeds``, or none for K = 1), ``timings`` [s], the output's ``files`` and the label
        image ``labels`` (None: not written)."""
        return replace(
            self,
            scene=scene,
            labels=labels,
            samples=[SampleEntry(x, s) for x, s in zip(sample_xmls, seeds)],
            timings_s={k: round(v, 4) for k, v in timings.items()},
            files=list(files),
        )

    def to_dict(self) -> dict:
        """The JSON object written to ``<stem>.json``."""
        return asdict(self)


def label_image(obs: Observation, recon: Reconstruction, names: list[str]) -> np.ndarray | None:
    """(H, W) uint16 object labels of the input's pixels: 0 = no object, k + 1 = the object
    ``names[k]`` (the manifest's order), from the pixel masks of ``recon`` (sample 0; the visible
    pixels are the same in every sample). A pixel two masks claim goes to the first; a mask of
    another size than the input is left out. None when no object has a mask."""
    masks = {o.name: o.pixel_mask for o in recon.objects if o.pixel_mask is not None}
    labels = np.zeros((obs.height, obs.width), np.uint16)
    used = False
    for k, name in enumerate(names):
        m = masks.get(name)
        if m is None:
            continue
        m = np.asarray(m, bool)
        if m.shape != labels.shape:
            log.warning(
                "%s: pixel mask of %s is %s, the input %s; left out of the labels",
                recon.backend,
                name,
                m.shape,
                labels.shape,
            )
            continue
        labels[m & (labels == 0)] = k + 1
        used = True
    return labels if used else None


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
        out[name] = {
            "samples_present": len(meshes),
            "volume_mean": float(vols.mean()),
            "volume_cv": float(vols.std() / max(vols.mean(), 1e-12)),
            "centroid_std": float(np.linalg.norm(cents.std(axis=0))),
        }
    return out


def scene_manifest(
    obs: Observation, recons: list[Reconstruction], sims: list[SimScene], backend: str, seed: int
) -> SceneManifest:
    """The manifest of ``sims`` (one converted scene per reconstruction of ``obs``, sample 0
    first) from backend ``backend`` at ``seed``, without output names, timings and files
    (:meth:`SceneManifest.for_output`)."""
    sim0, rec0 = sims[0], recons[0]
    unc = uncertainty_summary(recons) if len(recons) > 1 else {}
    objects = [
        ObjectEntry(
            name=so.name,
            bbox=_bbox(so.mesh),
            volume=float(so.mass.volume),
            mass=float(so.mass.mass),
            com=np.round(so.mass.com, 5).tolist(),
            convex_parts=len(so.parts),
            pixels=int(so.pixels),
            rgba=np.round(so.rgba, 4).tolist(),
            uncertainty=unc.get(so.name, so.uncertainty),
            separated_m=np.round(sim0.separated[so.name], 5).tolist()
            if so.name in sim0.separated
            else None,
            anchored={
                "weld": anchor_name(so.name),
                "moved_unanchored_m": round(float(sim0.anchored[so.name]), 4),
            }
            if so.name in sim0.anchored
            else None,
        )
        for so in sim0.objects
    ]
    return SceneManifest(
        input={
            "source": obs.source,
            "K": obs.K.tolist(),
            "width": obs.width,
            "height": obs.height,
            "T_wc": np.asarray(obs.T_wc).tolist(),
            "T_wc_source": obs.T_wc_source,
            "depth_scale": obs.depth_scale,
            "workspace": obs.workspace.to_dict(),
        },
        backend={"name": backend, "seed": seed, "samples": len(recons), "info": rec0.info},
        environment=[
            EnvironmentEntry(e.name, e.kind, _bbox(e.mesh), len(e.parts)) for e in sim0.environment
        ],
        objects=objects,
    )
