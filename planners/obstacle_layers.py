"""What the robot is checked against in K scene samples, per checker mode, built once and cached.

A mode's obstacles in sample k (``obstacles``): every geom in "free" mode (the target is an
obstacle), every geom but the target's in "attached" mode, and in "lift" mode also not the geoms
the target touched at the grasp (``touch``, set by the checker's ``attach``). Geometry shared by
every sample (same name, kind, pose and vertices) goes to one common broad-phase manager, what
differs to one manager per distinct set (``layers``); ``union_layers`` are the managers of the
union of all samples (the robust check); ``obstacle_set`` the same geoms as prefilter arrays
(``planners.prefilter.Obstacles``). One FCL object per distinct geom (``obj``), shared by all.
"""

from __future__ import annotations

import numpy as np

from planners.fcl_util import geom_key, manager, transform
from planners.prefilter import Obstacles
from planners.world import SceneGeom, SceneSample


class ObstacleLayers:
    """The obstacles of ``samples`` around one named ``target`` (None: no target), per mode.

    Attributes:
        samples: the K scene samples.  target: the target body's name, or None.
        touch: per sample, the names of the geoms the held target touched at the grasp.
    """

    def __init__(self, samples: list[SceneSample], target: str | None):
        self.samples, self.target, self.K = samples, target, len(samples)
        self.touch: list[set] = [set() for _ in samples]
        self._touch_key = None  # ``touch`` as a cache key, built on first use
        self._objs: dict[tuple, object] = {}
        self._layer_cache: dict[tuple, list] = {}
        self._union_cache: dict[tuple, list] = {}
        self._obstacle_sets: dict[tuple, Obstacles] = {}
        self._aabbs: dict[tuple, tuple] = {}
        self._keys: dict[int, tuple] = {}  # id(geom) -> (geom, its geom_key)

    def key_of(self, g: SceneGeom) -> tuple:
        """``fcl_util.geom_key`` of a geom, computed once per geom object (it rounds the
        geom's vertices: tens of microseconds, and layers and held targets ask for it
        thousands of times per plan). The geom is kept with its key, so its id is not reused."""
        hit = self._keys.get(id(g))
        if hit is None:
            hit = self._keys[id(g)] = (g, geom_key(g))
        return hit[1]

    def set_touch(self, touch: list[set]) -> None:
        """Per sample, the geom names the held target touched at the grasp (``attach``)."""
        self.touch, self._touch_key = touch, None

    def obj(self, g: SceneGeom):
        """The (cached) ``fcl.CollisionObject`` of scene geom ``g`` at its pose."""
        import fcl

        k = self.key_of(g)
        if k not in self._objs:
            self._objs[k] = fcl.CollisionObject(g.geometry, transform(g.pose))
        return self._objs[k]

    def obstacles(self, k: int, mode: str) -> list[SceneGeom]:
        """The geoms of sample ``k`` the robot is checked against in ``mode``."""
        s = self.samples[k]
        if mode == "free" or self.target is None:
            return list(s.geoms)
        gs = [g for g in s.geoms if g.body != self.target]
        if mode == "lift":
            gs = [g for g in gs if g.name not in self.touch[k]]
        return gs

    def key(self, mode: str) -> tuple:
        """The cache key of ``mode`` ("lift" depends on what the target touched)."""
        if mode != "lift":
            return (mode, ())
        if self._touch_key is None:
            self._touch_key = tuple(sorted(map(frozenset, self.touch)))
        return (mode, self._touch_key)

    def layers(self, mode: str) -> list[list]:
        """Per sample, the broad-phase managers to check in ``mode`` ([common, own] or fewer)."""
        key = self.key(mode)
        if key in self._layer_cache:
            return self._layer_cache[key]
        sets = [{self.key_of(g): g for g in self.obstacles(k, mode)} for k in range(self.K)]
        common = set.intersection(*(set(s) for s in sets)) if sets else set()
        common_mgr = manager(self.obj(sets[0][c]) for c in sorted(common)) if common else None
        own_cache: dict[frozenset, object] = {}
        out = []
        union: dict[tuple, SceneGeom] = {}
        for s in sets:
            own = frozenset(set(s) - common)
            if own and own not in own_cache:
                own_cache[own] = manager(self.obj(s[c]) for c in sorted(own))
            out.append([m for m in (common_mgr, own_cache.get(own)) if m is not None])
            union.update({c: s[c] for c in own})
        self._layer_cache[key] = out
        # robust mode: the robot is free in every sample iff it is free of the union of them
        union_mgr = manager(self.obj(union[c]) for c in sorted(union)) if union else None
        self._union_cache[key] = [m for m in (common_mgr, union_mgr) if m is not None]
        return out

    def union_layers(self, mode: str) -> list:
        """The managers whose union is every sample's obstacles in ``mode`` (shared geometry
        once, plus every sample's own geometry): the robot is collision-free in all K samples
        iff it is free of these."""
        key = self.key(mode)
        if key not in self._union_cache:
            self.layers(mode)
        return self._union_cache[key]

    def obstacle_set(self, mode: str, k: int | None) -> Obstacles:
        """The obstacles of sample ``k`` in ``mode`` (``k`` None: of all samples, each geom
        shared by several samples once) as an ``Obstacles`` prefilter set (cached)."""
        key = (self.key(mode), k)
        if key not in self._obstacle_sets:
            ks = range(self.K) if k is None else (k,)
            geoms = {self.key_of(g): g for i in ks for g in self.obstacles(i, mode)}
            self._obstacle_sets[key] = Obstacles(
                [(geoms[c], self.obj(geoms[c])) for c in sorted(geoms)]
            )
        return self._obstacle_sets[key]

    def aabb(self, g: SceneGeom) -> tuple[np.ndarray, np.ndarray]:
        """World AABB (lo (3,), hi (3,)) [m] of a scene geom (infinite for a plane)."""
        k = self.key_of(g)
        box = self._aabbs.get(k)
        if box is None:
            v = g.world_vertices()
            box = (v.min(0), v.max(0)) if len(v) else (np.full(3, -np.inf), np.full(3, np.inf))
            self._aabbs[k] = box
        return box
