"""The ``coda`` backend: CODA's three flows (coda_model) behind the common backend interface.

    coda_model.CodaPipeline.run(obs, K, seed) -> K samples, each a scene mesh split into
    environment and object meshes -> K Reconstructions with objects named consistently.

``coda`` is scene-first (complete once, decompose afterward): stages 1 and 2 complete the
scene, the observed surface is fused into every sample, and the completed solid is decomposed
by lifting the image's mask-free instance segmentation into it (``identity="lifted"``, the
default; a hidden cell goes to the instance whose geometric completion holds it) or by stage
3's identity codes (``identity="stage3"``); each object is then solid between its seen surface
and its completed back (``coda_model/solidity.py``), its hidden underside reaches what it
rests on (``coda_model/support.py``), and a segmented instance the lift lost (thinner than the
grid's cells) comes back as its geometric completion (:func:`keep_lost_instances`).
``--masks FILE`` switches it to the object-first variant
(:meth:`CodaBackend.reconstruct_object_first`) with the user's instance masks: one unmasked run
gives the environment; then every mask gets its own run with stage 1 grounded in that mask's
pixels only, and the sampled object that best explains the mask's observed points is kept.
``ablation=`` applies a Table II variant at inference (see :meth:`CodaPipeline.ablate`). The
evaluation-only names built on this class (``coda-object-first`` with ground-truth masks,
``coda-<variant>`` for the Table II variants) register in
:mod:`real2sim.eval.baselines.coda_variants`.

Importing this module needs neither torch nor coda_model's networks: they load when the
backend is instantiated (an InputError naming the ``coda`` extra where torch is missing).

Objects are matched across samples to sample 0 by Hungarian assignment on the distance of their
centroids (samples share the observed surfaces, so the same physical object lands near the same
place); unmatched objects get fresh names after the matched ones. The object meshes of the
split are open where identities meet (geometry is unchanged, as in the paper); conversion
(`real2sim.sim.repair`) closes them.
"""

from __future__ import annotations

import os
from importlib.resources import files
from importlib.util import find_spec
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from coda_model.configs import STAGES  # torch-free (the networks load in _load_pipeline)
from real2sim.backends.registry import register_backend
from real2sim.errors import InputError
from real2sim.observation import Observation
from real2sim.reconstruction import (
    EnvironmentPart,
    ReconstructedObject,
    Reconstruction,
    env_name,
    median_rgba,
    object_name,
)

DEFAULT_RUN = files("coda_model") / "weights" / "cpu"
REBUILD = "bash coda_model/weights/train_cpu.sh data/synth_train runs/cpu"
CODA_EXTRA = 'The coda backend needs the coda extra: pip install -e ".[coda]"'
DEFAULT_STEPS = 8
"""ODE steps per flow when sampling (the checkpoint configs say 16, what training validates
with). On the ladder's 12 fixed-set views 8 steps scored as 16 (complete F@5 0.464 vs 0.463,
input-view F@5 0.866 vs 0.863, 62 targets matched both) at 0.75x the CPU time per view."""
DEFAULT_PRECISION = "auto"
"""The flows' number format (``coda_model.precision``; ``$REAL2SIM_CODA_PRECISION``
overrides it): bf16 where the CPU has bf16 instructions, else fp32. On the fixed set (36
views, one sample) bf16 scored as fp32 (complete F@5 0.6087 vs 0.6084, input-view F@5 0.9239
vs 0.9243, 224 of 229 matched both; pose retention 0.875 vs 0.844, flips at the threshold)
with the shape flow 0.75x the time (1.45 vs 1.93 s a view, one thread; docs/RESULTS.md)."""


def match_names(
    reference: list[np.ndarray], other: list[np.ndarray], max_distance: float = 0.05
) -> list[int | None]:
    """For each centroid in ``other`` (M, 3) the index of its match in ``reference`` or None.

    Hungarian assignment on centroid distance [m]; pairs farther than ``max_distance`` stay
    unmatched.
    """
    if not reference or not other:
        return [None] * len(other)
    d = np.linalg.norm(np.asarray(other)[:, None] - np.asarray(reference)[None], axis=-1)
    rows, cols = linear_sum_assignment(d)
    out: list[int | None] = [None] * len(other)
    for r, c in zip(rows, cols):
        if d[r, c] <= max_distance:
            out[r] = int(c)
    return out


def pixel_owners(
    obs: Observation,
    meshes: list,
    tolerance: float = 0.01,
    surface_points: int = 4000,
    seed: int = 0,
    points: np.ndarray | None = None,
) -> np.ndarray:
    """(H, W) int32: index of the mesh whose surface lies within ``tolerance`` [m] of each valid
    pixel's back-projected point (nearest one), -1 where none does.

    ``points``: the (V, 3) world points of ``obs.valid`` if already computed (callers that
    assign several samples or masks pass them once)."""
    import trimesh
    from scipy.spatial import cKDTree

    owner = np.full(obs.depth.shape, -1, np.int32)
    if not meshes:
        return owner
    pts, ids = [], []
    for i, m in enumerate(meshes):
        p, _ = trimesh.sample.sample_surface(m, surface_points, seed=seed)
        pts.append(p)
        ids.append(np.full(len(p), i))
    tree = cKDTree(np.concatenate(pts))
    ids = np.concatenate(ids)
    if points is None:
        points = obs.points_world()[obs.valid]
    d, j = tree.query(points, distance_upper_bound=tolerance)
    hit = np.isfinite(d)
    vals = np.full(len(d), -1, np.int32)
    vals[hit] = ids[j[hit]]
    owner[obs.valid] = vals
    return owner


def labels_from_masks(depth: np.ndarray, masks: list) -> np.ndarray:
    """(H, W) int instance labelling for :meth:`CodaPipeline.run`'s ``pixel_labels``: k + 1 on
    the pixels of ``masks[k]`` ((H, W) bool or None), 0 on every other pixel with depth (the
    environment), -1 without depth; a later mask wins a pixel two masks claim."""
    labels = np.where(depth > 0, 0, -1).astype(np.int32)
    for k, m in enumerate(masks):
        if m is not None:
            labels[np.asarray(m, bool)] = k + 1
    return labels


def keep_lost_instances(
    recs: list[Reconstruction], instances: list[ReconstructedObject], min_share: float = 0.5
) -> None:
    """Give back the segmented instances a sample's decomposition lost (in place).

    The lift drops object pieces under ``min_cells`` fine cells (pens lying flat, thin lids:
    thinner than the grid's cells), and a small instance can end up inside a neighbour's
    solid. ``instances[j]`` are sample j's segmented instances (the same instances in every
    sample, each with the completion that bounds that sample: ``CodaBackend.completions``).
    An instance whose pixels sample j's objects explain less than ``min_share`` of is added
    to that sample as its own completion (``instances[j][k].mesh``, the geometric backend's),
    named ``object_<n + k>`` in every sample, n past the largest name any sample uses, so
    that names still match across samples."""
    used = [int(o.name.split("_")[-1]) for r in recs for o in r.objects]
    base = max(used, default=-1) + 1
    for r, inst_j in zip(recs, instances, strict=True):
        masks = [o.pixel_mask for o in r.objects if o.pixel_mask is not None]
        claimed = np.logical_or.reduce(masks) if masks else False
        for k, inst in enumerate(inst_j):
            if inst.pixel_mask is None or not inst.pixels or inst.mesh is None:
                continue
            if (inst.pixel_mask & claimed).sum() >= min_share * inst.pixels:
                continue
            r.objects.append(
                ReconstructedObject(
                    object_name(base + k), inst.mesh.copy(), inst.rgba, inst.pixel_mask
                )
            )


def _environment_parts(sample) -> list[EnvironmentPart]:
    """The sample's environment solid; its collision geometry is the boxes that fill it (a
    shelf's CoACD hulls would bridge the gaps between boards and swallow the objects)."""
    import trimesh

    boxes = getattr(sample, "environment_boxes", None)
    out = []
    for i, m in enumerate(sample.environment):
        if not len(m.faces):
            continue
        coll = None
        if i == 0 and boxes is not None and len(boxes):
            coll = [trimesh.creation.box(bounds=b) for b in np.asarray(boxes)]
        out.append(EnvironmentPart(env_name(i), m, "mesh", collision=coll))
    return out


def _named_reconstructions(
    obs: Observation, samples, backend: str, run_dir, environment: bool = True
) -> list[Reconstruction]:
    """CodaSamples -> Reconstructions, objects named across samples (matched to sample 0),
    coloured and given pixel masks from the input view; ``environment=False`` leaves the
    environment empty (the caller puts the fitted planes there)."""
    ref_centroids: list[np.ndarray] = []
    recs = []
    points = obs.points_world()[obs.valid]
    for k, s in enumerate(samples):
        meshes = [m for m in s.objects if len(m.faces)]
        cents = [np.asarray(m.bounds.mean(axis=0)) for m in meshes]
        if k == 0:
            names = [object_name(i) for i in range(len(meshes))]
            ref_centroids = cents
        else:
            match = match_names(ref_centroids, cents)
            used = {m for m in match if m is not None}
            extra = iter(i for i in range(len(ref_centroids), 10_000) if i not in used)
            names = [object_name(m) if m is not None else object_name(next(extra)) for m in match]
        owner = pixel_owners(obs, meshes, seed=s.seed, points=points)
        objs = [
            ReconstructedObject(n, m, median_rgba(obs.rgb, owner == i), owner == i)
            for i, (n, m) in enumerate(zip(names, meshes))
        ]
        objs.sort(key=lambda o: o.name)
        env = _environment_parts(s) if environment else []
        recs.append(
            Reconstruction(env, objs, backend, s.seed, {"timings": s.timings, "run": str(run_dir)})
        )
    return recs


def _load_pipeline(
    run_dir, steps: int | None, ablation: str | None, fuse: bool = True, precision: str = "fp32"
):
    if find_spec("torch") is None:  # the coda extra (looked up, not imported, here)
        raise InputError(f"{CODA_EXTRA} (torch is not installed).")
    run = Path(run_dir or os.environ.get("REAL2SIM_CODA_RUN", DEFAULT_RUN))
    missing = [s for s in STAGES if not (run / s / "config.json").exists()]
    if missing:
        raise InputError(
            f"CODA checkpoint incomplete in {run}: missing stages {missing} "
            f"({run / missing[0] / 'config.json'} not found). Rebuild it with "
            f"`{REBUILD}`, or point REAL2SIM_CODA_RUN at a trained run."
        )
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    from coda_model.errors import CodaError
    from coda_model.pipeline import CodaPipeline

    try:
        pipe = CodaPipeline.from_run(run, steps=steps, fuse=fuse, precision=precision)
        if ablation:
            pipe = pipe.ablate(ablation)
    except CodaError as e:
        raise InputError(f"{e} (default rebuild: `{REBUILD}`)") from e
    return pipe, run


@register_backend("coda")
class CodaBackend:
    """CODA scene-first completion and decomposition (see module docstring).

    Args:
        run_dir: a training run or export with all six stages (``<run>/<stage>/``); default the
            shipped checkpoint ``coda_model/weights/cpu`` (or ``$REAL2SIM_CODA_RUN``).
        steps: ODE steps per stage (default :data:`DEFAULT_STEPS`).
        masks_path: optional instance-label PNG (0 = none, k = instance k): the object-first
            variant, one grounded run per mask (``real2sim scene --masks``).
        ablation: optional Table II variant applied at inference (see module docstring).
        fuse: keep the observed surface in every sample (``coda_model/fusion.py``); False gives
            the samples as decoded (the ``coda-no-fusion`` evaluation variant).
        identity: how the completed solid is decomposed. ``"lifted"`` (default): the
            mask-free instance segmentation of the image (the geometric backend's rules: depth,
            planes, structure) is lifted into each sample's solid, every hidden cell going to
            the instance ``hidden`` says (``fusion.lifted_identity``); stage 3 is not sampled.
            ``"stage3"``: the identity flow's codes (the ``coda-stage3`` evaluation variant).
            On the fixed set's ladder views the lift scores complete F@5 0.46 against stage
            3's 0.20 with the shipped weights (coda_model/weights/README.md).
        environment: ``"planes"`` (default): the fixed environment is the geometric backend's
            (support slabs, walls, container boxes fitted to the observation) and the objects
            are cut clear of it; ``"solid"``: the environment solid of the decomposition
            (the ``coda-solid-env`` evaluation variant). Same F-scores; on the ladder views
            the planes keep 0.75 of the objects in place against the solid's 0.48, on the 9
            real UCN frames 0.84 against 0.28.
        hidden: with ``identity="lifted"``, who owns a hidden cell of the solid.
            ``"completion"`` (default): the instance whose geometric completion (the
            segmentation's per-object prism down to the support, reflected through its
            footprint's centre, Voronoi-split between neighbours) contains the cell, else the
            nearest seen instance (``fusion.owner_grid``), and a cell no completion claims and
            no seen cell of an object touches belongs to no object (the completions bound the
            objects: ``fusion.lifted_identity``'s ``reach`` 0). Sample k is bounded by the
            geometric backend's posterior sample k (its hidden extents redrawn from this
            call's seed, ``real2sim.backends.geometric.posterior``; sample 0 the point
            estimate): the samples' solids differ little behind the seen surface (an object's
            back 5 mm apart over 8 samples, median, on the planning benchmark's shelves), and
            one bound for all made every sample's hidden back the same. ``"unbounded"``: the
            same without the bound (the ``coda-unbounded`` evaluation variant); ``"nearest"``:
            always the nearest seen instance (the ``coda-nearest`` evaluation variant).
        rest: fill the hidden gap under each object down to what it rests on
            (``coda_model/support.py``); False: the ``coda-no-rest`` evaluation variant.
        solid: fill each object's hidden interior between its seen surface and its completed
            back (``coda_model/solidity.py``); False: the ``coda-hollow`` evaluation variant.
        precision: the flows' number format, ``"auto"`` (bf16 on a CPU with bf16 instructions
            and on CUDA, else fp32), ``"fp32"`` or ``"bf16"``; None: ``$REAL2SIM_CODA_PRECISION``
            or :data:`DEFAULT_PRECISION`.
    """

    name = "coda"

    def __init__(
        self,
        run_dir=None,
        steps: int | None = None,
        masks_path=None,
        ablation: str | None = None,
        fuse: bool = True,
        identity: str = "lifted",
        environment: str = "planes",
        hidden: str = "completion",
        rest: bool = True,
        solid: bool = True,
        precision: str | None = None,
    ):
        if identity not in ("lifted", "stage3"):
            raise InputError(f"identity={identity!r}: choose 'lifted' or 'stage3'.")
        if environment not in ("planes", "solid"):
            raise InputError(f"environment={environment!r}: choose 'planes' or 'solid'.")
        if hidden not in ("completion", "unbounded", "nearest"):
            raise InputError(f"hidden={hidden!r}: choose 'completion', 'unbounded' or 'nearest'.")
        steps = DEFAULT_STEPS if steps is None else steps
        if precision is None:
            precision = os.environ.get("REAL2SIM_CODA_PRECISION", DEFAULT_PRECISION)
        from coda_model.precision import resolve_precision

        try:
            resolve_precision(precision)
        except ValueError as e:
            raise InputError(f"coda {e} (REAL2SIM_CODA_PRECISION or precision=)") from e
        self.pipeline, self.run_dir = _load_pipeline(run_dir, steps, ablation, fuse, precision)
        self.pipeline.rest, self.pipeline.solid = rest, solid
        self.pipeline.hidden_reach = 0.0 if hidden == "completion" else None
        self.identity, self.environment, self.hidden = identity, environment, hidden
        self._segmented: tuple | None = None  # (observation, its completions): one per call
        self.masks_path = masks_path
        if ablation:
            self.name = f"coda-{ablation}"

    def reconstruct(
        self, obs: Observation, seed: int = 0, samples: int = 1
    ) -> list[Reconstruction]:
        if self.masks_path is not None:
            from real2sim.backends.geometric import read_instance_masks

            labels = read_instance_masks(self.masks_path, obs.depth.shape)
            masks = [labels == i for i in range(1, int(labels.max()) + 1)]
            return self.reconstruct_object_first(obs, masks, seed, samples)
        try:
            bounds = self.completions(obs, samples, seed)  # segmentation and the K bounds, once
            options = self.run_options(obs, samples=samples, seed=seed)
            out = self.pipeline.run(obs, samples=samples, seed=seed, **options)
            planes = self.environment == "planes"
            recs = _named_reconstructions(obs, out, self.name, self.run_dir, not planes)
            if self.identity == "lifted":
                keep_lost_instances(recs, [c.objects for c in bounds])
            if planes:
                from real2sim.backends.geometric import clear_of_environment

                env = self.segmentation(obs).environment
                for r in recs:
                    r.environment = env
                    clear_of_environment(r.objects, env)
        finally:
            self._segmented = None
        return recs

    def run_options(self, obs: Observation, samples: int = 1, seed: int = 0) -> dict:
        """Keyword arguments of :meth:`CodaPipeline.run` for ``obs`` beyond samples and seed
        (evaluation variants add theirs: an image labelling, the ladder's ground truth):
        the image's labels and, with ``hidden="completion"`` or ``"unbounded"``, one owner grid
        per sample ((K, R_f, R_f, R_f), from :meth:`completions`)."""
        labels = self.pixel_labels(obs)
        if labels is None or self.hidden == "nearest":
            return {"pixel_labels": labels}
        from coda_model.fusion import owner_grid

        r = self.pipeline.cfg.grid.fine
        owners = np.stack(
            [
                owner_grid([o.mesh for o in c.objects], obs.workspace, r)
                for c in self.completions(obs, samples, seed)
            ]
        )
        return {"pixel_labels": labels, "owners": owners}

    def pixel_labels(self, obs: Observation) -> np.ndarray | None:
        """The instance labelling of the image the identity is lifted from ((H, W) int: k + 1
        on the pixels of the geometric backend's k-th free object, 0 on every other valid pixel
        (the environment and what it keeps fixed), -1 without depth), or None with
        ``identity="stage3"``."""
        if self.identity == "stage3":
            return None
        return labels_from_masks(obs.depth, [o.pixel_mask for o in self.segmentation(obs).objects])

    def segmentation(self, obs: Observation) -> Reconstruction:
        """The mask-free instance segmentation the lift uses and the environment the planes
        come from: the geometric backend's point estimate of ``obs`` (seed 0), computed once
        per :meth:`reconstruct` call."""
        return self.completions(obs)[0]

    def completions(self, obs: Observation, samples: int = 1, seed: int = 0) -> list:
        """The geometric backend's ``samples`` Reconstructions of ``obs`` that bound coda's
        samples' objects: segmentation and environment of seed 0, hidden extents redrawn
        from ``seed`` for samples 1.. (sample 0 is the point estimate whatever the seed);
        computed once per :meth:`reconstruct` call (a later call with no more samples and
        any seed returns them)."""
        from real2sim.backends.geometric import GeometricBackend

        got = self._segmented
        if got is None or got[0] is not obs or len(got[1]) < samples:
            recs = GeometricBackend().reconstruct(obs, seed=0, samples=samples, hidden_seed=seed)
            self._segmented = got = (obs, recs)
        return got[1][:samples]

    def reconstruct_object_first(
        self,
        obs: Observation,
        masks: list[np.ndarray],
        seed: int = 0,
        samples: int = 1,
        min_points: int = 10,
    ) -> list[Reconstruction]:
        """Object-first: environment from one unmasked run, each mask's object from its own run.

        Args:
            masks: (H, W) bool each, one per object; objects are named ``object_NN`` in mask
                order (the same name in every sample). Masks with fewer than ``min_points``
                valid depth pixels are skipped.

        Returns:
            ``samples`` Reconstructions; sample k uses seed + k in every run.
        """
        scene = self.pipeline.run(obs, samples=samples, seed=seed)
        envs = [_environment_parts(s) for s in scene]
        objects: list[list[ReconstructedObject]] = [[] for _ in range(samples)]
        valid = obs.valid
        points = obs.points_world()[valid]
        for j, mask in enumerate(masks):
            mask = np.asarray(mask, bool) & valid
            if mask.sum() < min_points:
                continue
            runs = self.pipeline.run(obs, samples=samples, seed=seed, instance_mask=mask)
            for k, s in enumerate(runs):
                cand = [m for m in s.objects if len(m.faces)]
                owner = pixel_owners(obs, cand, seed=s.seed, points=points)
                votes = np.bincount(owner[mask] + 1, minlength=len(cand) + 1)[1:]
                if not len(votes) or votes.max() == 0:
                    continue
                best = int(np.argmax(votes))
                objects[k].append(
                    ReconstructedObject(
                        object_name(j), cand[best], median_rgba(obs.rgb, mask), mask
                    )
                )
        name = self.name if self.name.endswith("object-first") else f"{self.name}-object-first"
        info = {"timings": scene[0].timings, "run": str(self.run_dir)}
        return [
            Reconstruction(envs[k], objects[k], name, scene[k].seed, info) for k in range(samples)
        ]
