"""What collides with what at one configuration, for failure messages (not a validity check).

``list_collisions(checker, q)`` goes pair by pair through the robot's links (and the held target)
against every sample's obstacles in the checker's mode, and names each colliding pair with the
samples it collides in (``planners.reasons.describe_collisions`` turns the list into a sentence).
"""

from __future__ import annotations

import numpy as np

#: the slack [m] of ``_maybe_near`` over the exact sphere-box test (rounding of its sums)
_SLACK = 1e-9


def _maybe_near(layers, geoms: list, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(G, I) bool: whether sphere i ((I, 3) centres, (I,) radii [m], world) may reach the
    world AABB of ``geoms[g]`` (``layers.aabb``; a plane's is infinite), in array operations:
    every pair within the radius plus ``_SLACK``, so a superset of the pairs the exact
    one-pair test (``near`` in ``list_collisions``) accepts; that test then decides."""
    if not geoms:
        return np.zeros((0, len(radii)), dtype=bool)
    boxes = [layers.aabb(g) for g in geoms]
    lo = np.array([b[0] for b in boxes])[:, None, :]  # (G, 1, 3)
    hi = np.array([b[1] for b in boxes])[:, None, :]
    d = np.clip(centres[None], lo, hi) - centres[None]  # (G, I, 3)
    return np.einsum("gik,gik->gi", d, d) <= (np.asarray(radii) + _SLACK) ** 2


def list_collisions(ck, q: np.ndarray) -> list[dict]:
    """What collides at ``q`` in ``ck``'s (a ``CollisionChecker``) current mode. One entry per
    colliding pair: ``{"robot": link | "held <target>", "obstacle": body (or link, for
    self-collision), "geom": scene geom name or None, "samples": [k, ...],
    "partial_samples": bool}``, in the order robot links, held target; self-collisions first.
    Not counted in ``n_checks``."""
    import fcl

    ck._update(q)
    body, layers, held = ck.body, ck.obstacle_layers, ck.held
    req = fcl.CollisionRequest()
    hit = lambda a, b: fcl.collide(a, b, req, fcl.CollisionResult()) > 0
    found: dict[tuple, list[int]] = {}
    every = list(range(ck.K))
    links = [g.link for g in ck.robot.geoms]
    held_name = f"held {ck.target}"
    for a, b in ck.robot.self_pairs:
        if hit(body.objs[a], body.objs[b]):
            found.setdefault((links[a], links[b], None), []).extend(every)
    if ck.mode != "free":
        for k, items in enumerate(held.arm_parts(ck.mode)):
            for o, _, _ in items:
                for i in body.nonhand:
                    if hit(o, body.objs[i]):
                        found.setdefault((held_name, links[i], None), []).append(k)
    P = ck._geom_poses
    centres, radii = P[:, :3, 3], body.radius

    def near(c, r, g):
        lo, hi = layers.aabb(g)
        return np.linalg.norm(np.clip(c, lo, hi) - c) <= r

    for k in range(ck.K):
        geoms = layers.obstacles(k, ck.mode)
        maybe = _maybe_near(layers, geoms, centres, radii)
        for g, row in zip(geoms, maybe):
            o = layers.obj(g)
            for i in np.flatnonzero(row).tolist():
                if near(centres[i], radii[i], g) and hit(body.objs[i], o):
                    found.setdefault((links[i], g.body, g.name), []).append(k)
        if ck.mode == "free":
            continue
        # the padded target against what it did not touch at the grasp; in "attached"
        # mode the exact target against what it touched
        against = [(held.parts[k], layers.obstacles(k, "lift"), held_name)]
        if ck.mode == "attached":
            touched = [g for g in ck.samples[k].other_geoms(ck.target) if g.name in held.touch[k]]
            against.append(([(o, T, 0.0) for o, T in held.exact[k]], touched, held_name))
            # the hidden extent (behind the believed back) against everything but the target
            ghost = (held.ghost[k], layers.obstacles(k, "attached"), f"{held_name} (hidden extent)")
            against.append(ghost)
        for items, geoms, name in against:
            for o, _, rad in items:
                c = np.asarray(o.getTranslation())
                maybe = _maybe_near(layers, geoms, c[None], np.array([rad]))[:, 0]
                for g, m in zip(geoms, maybe.tolist()):
                    if (rad == 0.0 or (m and near(c, rad, g))) and hit(o, layers.obj(g)):
                        found.setdefault((name, g.body, g.name), []).append(k)
    return [
        {
            "robot": r,
            "obstacle": ob,
            "geom": gn,
            "samples": sorted(set(ks)),
            "partial_samples": len(set(ks)) < ck.K,
        }
        for (r, ob, gn), ks in found.items()
    ]
