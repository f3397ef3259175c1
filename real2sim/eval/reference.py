"""The evaluation's data types: views and their reference geometry (shared by the readers).

:class:`EvalView` (one input view plus its :class:`ReferenceScene`), :class:`RefObject`,
:class:`ViewRef` (a view loaded on demand), and the conversions from a synthetic
``real2sim.synth.ground_truth.GroundTruth`` (:func:`reference_from_ground_truth`) and from an
observation's ``extras["ground_truth"]`` (:func:`reference_from_extras`, what the ground-truth
baselines in :mod:`real2sim.eval.baselines` read). The readers, :mod:`.dataset` (synthetic
views, and the dispatch to BOP) and :mod:`.bop`, both build on this module; it imports neither.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import trimesh

from real2sim.errors import InputError
from real2sim.observation import Observation


@dataclass
class RefObject:
    """One reference object of a view.

    Attributes:
        name: reference name (unique in the view).
        family: object family / dataset object id (free-form label).
        mesh: complete reference surface, metres, world frame.
        visible_mask: (H, W) bool, the pixels where this object is seen (modal mask).
        visible_fraction: visible silhouette / unoccluded silhouette from the same camera, [0, 1].
        amodal_mask: (H, W) bool unoccluded silhouette, or None if unknown.
    """

    name: str
    family: str
    mesh: trimesh.Trimesh
    visible_mask: np.ndarray
    visible_fraction: float
    amodal_mask: np.ndarray | None = None

    @property
    def visible_pixels(self) -> int:
        return int(np.count_nonzero(self.visible_mask))


@dataclass
class ReferenceScene:
    """Reference geometry of one view (world frame, metres).

    Attributes:
        objects: the reference objects.
        environment: fixed environment meshes (empty where the dataset has none, e.g. BOP).
        layout: "table" | "shelf" | "container" | dataset name.
    """

    objects: list[RefObject]
    environment: list[trimesh.Trimesh] = field(default_factory=list)
    layout: str = ""


@dataclass
class EvalView:
    """One evaluated view: the backend input and its reference.

    Attributes:
        view_id: stable id, unique in the dataset (used for resumable per-view results).
        observation: the backend's input (without ground truth in ``extras``).
        reference: the reference scene.
    """

    view_id: str
    observation: Observation
    reference: ReferenceScene

    def observation_with_ground_truth(self) -> Observation:
        """The observation with ``extras["ground_truth"] = self.reference`` (for GT backends)."""
        return replace(
            self.observation, extras={**self.observation.extras, "ground_truth": self.reference}
        )


def reference_from_ground_truth(gt) -> ReferenceScene:
    """Convert a synthetic ``real2sim.synth.ground_truth.GroundTruth`` to a ReferenceScene."""
    inst = np.asarray(gt.instance_mask)
    objs = []
    for o in gt.objects:
        amodal = getattr(o, "amodal_mask", None)
        objs.append(
            RefObject(
                name=str(o.name),
                family=str(getattr(o, "family", "")),
                mesh=o.mesh,
                visible_mask=inst == int(o.instance_id),
                visible_fraction=float(o.visible_fraction),
                amodal_mask=None if amodal is None else np.asarray(amodal, bool),
            )
        )
    env = [e for e in getattr(gt, "environment", []) or []]
    return ReferenceScene(objects=objs, environment=env, layout=str(getattr(gt, "layout", "")))


def reference_from_extras(obs: Observation, backend: str) -> ReferenceScene:
    """The :class:`ReferenceScene` in ``obs.extras["ground_truth"]`` (a ReferenceScene, or a
    synthetic ``GroundTruth`` converted by :func:`reference_from_ground_truth`), or InputError
    naming ``backend``: what the ground-truth baselines read."""
    gt = obs.extras.get("ground_truth") if isinstance(obs.extras, dict) else None
    if gt is None:
        raise InputError(
            f"Backend {backend!r} needs ground truth in obs.extras['ground_truth'] and "
            f"{obs.source or 'this observation'} has none. Run it through the evaluation "
            "harness (`real2sim eval --data DIR --backend " + backend + "`) on synthetic views "
            "or a BOP dataset, or use a backend that needs no ground truth (e.g. geometric)."
        )
    return gt if isinstance(gt, ReferenceScene) else reference_from_ground_truth(gt)


@dataclass(frozen=True)
class ViewRef:
    """A view that can be loaded on demand (so resumed runs skip loading finished views).

    Attributes:
        view_id: stable id (relative path with "/" replaced by "__").
        loader: zero-argument callable returning the :class:`EvalView`.
    """

    view_id: str
    loader: Callable[[], EvalView]

    def load(self) -> EvalView:
        return self.loader()
