"""The target held in the hand, in each of K scene samples: its parts rigid with the tool frame.

``HeldTarget(samples, target, T_w_tcp, ...)`` is built at the grasp (the checker's ``attach``):
per sample, each of the target's parts as an FCL object padded by ``padding`` (each hull vertex
pushed out from the centre: margin for its unseen shape and for slip in the grasp) and as it is
(``exact``), with its part-to-tool transform, a bounding sphere, and the scene geoms that the
padded part touches at the grasp (``touch``: closer than ``touch_margin``). Against those the
grasp cannot give the target a margin it does not have, so they are checked with the exact
part (in "attached" mode; in "lift" mode not at all).

With ``hidden=(a, max_hidden, inset)`` each sample's target also carries its hidden extent
(``ghost``: ``planners.pull_out.hidden_extent``, itself swept from its believed back along the
pull axis ``a`` towards one far plane for all samples, ``max_hidden`` behind sample 0's back:
``planners.pull_out.hedged_depths``), checked in "attached" mode only, against
everything but the target, touched geoms included (it is built clear of them). A sample whose
extent already collides at the grasp (a ragged neighbour, a sample whose back wall leans in)
carries none.
"""

from __future__ import annotations

import numpy as np

from planners.fcl_util import inflated, manager, managers_collide, set_pose, transform
from planners.geometry import convex_from_vertices
from planners.obstacle_layers import ObstacleLayers
from planners.prefilter import Obstacles
from planners.pull_out import hedged_depths, hidden_extent
from planners.world import SceneSample


class HeldTarget:
    """The held target of every sample (world poses set by ``place``).

    Attributes (per sample k, lists of length K):
        parts: [(padded fcl.CollisionObject, T_tcp_part (4, 4), radius about the part origin
            [m], padding included), ...] of the target's parts.
        spheres: [(centre (3,) part frame, padded radius, exact radius [m]), ...] per part.
        boxes: [(padded, exact), ...] per part: (3,) half extents [m] of boxes about the
            sphere centre holding the padded / exact part, part frame.
        mgrs: broad-phase manager of the padded parts.
        exact: [(unpadded fcl.CollisionObject, T_tcp_part), ...]; exact_mgrs their manager.
        touch: names of the scene geoms the padded target touches at the grasp;
        touch_geoms: those geoms; touch_mgrs: their manager (None when nothing is touched).
        ghost: [(fcl.CollisionObject, T_tcp_part (4, 4), radius [m]), ...] the hidden extent
            (empty without ``hidden`` or where none fits); ghost_spheres: [(centre (3,) part
            frame, radius [m])]; ghost_boxes: [(3,) half extents [m] of a box about that
            centre holding it]; ghost_mgrs: their manager (None when empty).
    """

    def __init__(
        self,
        samples: list[SceneSample],
        target: str,
        T_w_tcp: np.ndarray,
        padding: float,
        touch_margin: float,
        layers: ObstacleLayers,
        hidden: tuple | None = None,
    ):
        """T_w_tcp: (4, 4) tool pose at the grasp, world; padding, touch_margin [m]; layers:
        the checker's obstacles (their FCL objects are shared); hidden: None, or (pull axis
        (3,) world unit vector, max_hidden [m], inset [m]) of the hidden extent (module
        docstring)."""
        import fcl

        inv = np.linalg.inv(T_w_tcp)
        self.K = len(samples)
        self.parts, self.spheres, self.mgrs, self.boxes = [], [], [], []
        self.exact, self.exact_mgrs = [], []
        self.touch, self.touch_geoms, self.touch_mgrs = [], [], []
        self._arrays: dict[str, dict] = {}
        for s in samples:
            items, exact, spheres, boxes = [], [], [], []
            for g in s.object_geoms(target):
                geom, pad = g.geometry, 0.0
                if padding > 0 and len(g.vertices) >= 4:
                    geom, pad = inflated(g.vertices, padding), padding
                o = fcl.CollisionObject(geom, transform(g.pose))
                rad = float(np.linalg.norm(g.vertices, axis=1).max()) + padding
                items.append((o, inv @ g.pose, rad))
                exact.append((fcl.CollisionObject(g.geometry, transform(g.pose)), inv @ g.pose))
                v = np.asarray(g.vertices, np.float64).reshape(-1, 3)
                c = (v.min(0) + v.max(0)) / 2 if len(v) else np.zeros(3)
                r = float(np.linalg.norm(v - c, axis=1).max()) + 1e-6 if len(v) else np.inf
                spheres.append((c, r + padding, r))
                half = np.abs(v - c).max(axis=0) + 1e-6 if len(v) else np.full(3, np.inf)
                boxes.append((half + pad, half))  # inflating moves a vertex <= pad
            self.parts.append(items)
            self.spheres.append(spheres)
            self.boxes.append(boxes)
            self.mgrs.append(manager(o for o, _, _ in items))
            self.exact.append(exact)
            self.exact_mgrs.append(manager(o for o, _ in exact))
            touch, touched, touched_geoms = set(), [], []
            for g in s.other_geoms(target):
                for o, _, _ in items:  # padded: what is within the padding counts as touching
                    d = fcl.distance(o, layers.obj(g), fcl.DistanceRequest(), fcl.DistanceResult())
                    if d < touch_margin:
                        touch.add(g.name)
                        touched.append(layers.obj(g))
                        touched_geoms.append(g)
                        break
            self.touch.append(touch)
            self.touch_geoms.append(touched_geoms)
            self.touch_mgrs.append(manager(touched) if touched else None)
        self.ghost, self.ghost_spheres, self.ghost_mgrs, self.ghost_boxes = [], [], [], []
        if hidden is not None:  # every sample's extent reaches one far plane
            a, max_hidden, inset = hidden
            tvs = [np.vstack([g.world_vertices() for g in s.object_geoms(target)]) for s in samples]
            depths = hedged_depths(tvs, np.asarray(a, np.float64), max_hidden)
        for k, s in enumerate(samples):
            g = None
            if hidden is not None:
                g = self._ghost(s, target, tvs[k], k, inv, layers, (a, depths[k], inset))
            self.ghost.append([g[:3]] if g is not None else [])
            self.ghost_spheres.append([g[3]] if g is not None else [])
            self.ghost_boxes.append([g[4]] if g is not None else [])
            self.ghost_mgrs.append(manager([g[0]]) if g is not None else None)

    @staticmethod
    def _ghost(
        s: SceneSample, target: str, tv: np.ndarray, k: int, inv: np.ndarray, layers, hidden
    ):
        """The hidden extent of sample ``s``'s target (world vertices ``tv`` (M, 3)) at the
        grasp: (fcl object, T_tcp_part, radius, (centre, radius), (3,) half extents of a box
        about the centre holding its hull), or None (none fits, or it collides already)."""
        import fcl

        a, max_hidden, inset = hidden
        others = [g.world_vertices() for g in s.other_geoms(target)]
        pts = hidden_extent(tv, others, np.asarray(a, np.float64), max_hidden, inset)
        if pts is None:
            return None
        T = np.eye(4)
        T[:3, 3] = (pts.min(0) + pts.max(0)) / 2  # the extent's own frame: at its centre
        geom, hv = convex_from_vertices(pts - T[:3, 3])
        o = fcl.CollisionObject(geom, transform(T))
        if any(managers_collide(manager([o]), m) for m in layers.layers("attached")[k]):
            return None
        r = float(np.linalg.norm(hv, axis=1).max()) + 1e-6
        return o, inv @ T, r, (np.zeros(3), r), np.abs(hv).max(axis=0) + 1e-6

    def arm_parts(self, mode: str) -> list[list]:
        """Per sample, the held parts checked against the arm's non-hand links in ``mode``:
        the padded parts, and in "attached" mode the hidden extent too."""
        if mode != "attached":
            return self.parts
        return [p + g for p, g in zip(self.parts, self.ghost)]

    def place(self, T_tcp: np.ndarray, exact: bool) -> None:
        """Move every sample's padded parts (and, with ``exact``, the unpadded parts of the
        samples where the target touched something at the grasp) to the tool pose ``T_tcp``
        (4, 4, world), updating their managers."""
        for items, mgr in zip(self.parts, self.mgrs):
            for o, T_rel, _ in items:
                set_pose(o, T_tcp @ T_rel)
            mgr.update()
        if not exact:
            return
        for items, mgr in zip(self.ghost, self.ghost_mgrs):
            for o, T_rel, _ in items:
                set_pose(o, T_tcp @ T_rel)
            if mgr is not None:
                mgr.update()
        for items, mgr, touch in zip(self.exact, self.exact_mgrs, self.touch_mgrs):
            if touch is None:
                continue
            for o, T_rel in items:
                set_pose(o, T_tcp @ T_rel)
            mgr.update()

    def collides(self, k: int, layers_k: list, mode: str) -> bool:
        """The held target of sample k (placed by ``place``) against that sample's obstacles:
        padded against the managers ``layers_k``, exact (in "attached" mode) against what it
        touched at the grasp, and the hidden extent (in "attached" mode) against both."""
        if any(managers_collide(self.mgrs[k], m) for m in layers_k):
            return True
        if mode != "attached":
            return False
        ghost, touch = self.ghost_mgrs[k], self.touch_mgrs[k]
        if ghost is not None:
            if any(managers_collide(ghost, m) for m in layers_k):
                return True
            if touch is not None and managers_collide(ghost, touch):
                return True
        return touch is not None and managers_collide(self.exact_mgrs[k], touch)

    def arrays(self, mode: str, layers: ObstacleLayers) -> dict:
        """The parts of all samples stacked for the pairwise prefilter (cached per mode):
        T_rel (S, 4, 4) part-to-tool transforms, centre (S, 3) sphere centres in the part
        frames, r_pad / r (S,) padded / exact radii [m], ``sample`` (S,) the sample of each
        part, ``box_pad`` / ``box`` ((S, 3) half extents [m], part frames, of boxes about the
        sphere centres holding the padded / exact parts), the FCL objects (``objs`` padded,
        ``exact``), and per part the obstacles it is checked against as masks over the union
        sets (``world``: what it did not touch at the grasp; ``touched``: what it touched). In
        "attached" mode the hidden extents follow the parts, each as its own padded and exact
        object."""
        if mode in self._arrays:
            return self._arrays[mode]
        parts = [
            (k, it, sp, ex)
            for k in range(self.K)
            for it, sp, ex in zip(self.parts[k], self.spheres[k], self.exact[k])
        ]
        boxes = [b for k in range(self.K) for b in self.boxes[k]]
        if mode == "attached":  # the hidden extent: padded and exact alike, against both sets
            parts += [
                (k, it, (c, r, r), (it[0], it[1]))
                for k in range(self.K)
                for it, (c, r) in zip(self.ghost[k], self.ghost_spheres[k])
            ]
            boxes += [(b, b) for k in range(self.K) for b in self.ghost_boxes[k]]
        target_mode = "lift" if mode == "attached" else mode
        world = layers.obstacle_set(target_mode, None)
        own = [set(map(id, layers.obstacle_set(target_mode, k).objs)) for k in range(self.K)]
        # each touched geom once (a support shared by the K samples is one FCL object; the
        # masks below say which samples' parts are checked against it)
        once = {id(layers.obj(g)): (g, layers.obj(g)) for gs in self.touch_geoms for g in gs}
        touched = Obstacles(list(once.values()))
        t_own = [{id(layers.obj(g)) for g in self.touch_geoms[k]} for k in range(self.K)]
        self._arrays[mode] = {
            "T_rel": np.array([it[1] for _, it, _, _ in parts]).reshape(-1, 4, 4),
            "centre": np.array([sp[0] for _, _, sp, _ in parts]).reshape(-1, 3),
            "r_pad": np.array([sp[1] for _, _, sp, _ in parts]),
            "r": np.array([sp[2] for _, _, sp, _ in parts]),
            "sample": np.array([k for k, _, _, _ in parts], dtype=int),
            "box_pad": np.array([b[0] for b in boxes]).reshape(-1, 3),
            "box": np.array([b[1] for b in boxes]).reshape(-1, 3),
            "objs": [it[0] for _, it, _, _ in parts],
            "exact": [ex[0] for _, _, _, ex in parts],
            "world": world,
            "world_mask": np.array(
                [[id(o) in own[k] for o in world.objs] for k, _, _, _ in parts], bool
            ).reshape(len(parts), -1),
            "touched": touched,
            "touched_mask": np.array(
                [[id(o) in t_own[k] for o in touched.objs] for k, _, _, _ in parts], bool
            ).reshape(len(parts), -1),
        }
        return self._arrays[mode]
