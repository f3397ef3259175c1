"""Initial object poses before settling: random orientations, dropped in loose piles.

Each object gets a random orientation (upright with a random yaw, or fully random), a random
x-y position in a region, and a height just above everything already placed under its
footprint (world AABBs), so nothing starts interpenetrating and piles form where objects meet.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from real2sim.synth.layouts import Region


def random_rotation(rng: np.random.Generator, upright_prob: float = 0.55) -> np.ndarray:
    """(3, 3) rotation: upright with random yaw (prob ``upright_prob``) or uniformly random."""
    if rng.random() < upright_prob:
        R = Rotation.from_euler("z", rng.uniform(0, 2 * np.pi)).as_matrix()
        if rng.random() < 0.25:  # lying on a side
            R = R @ Rotation.from_euler("x", np.pi / 2).as_matrix()
        return R
    q = rng.normal(size=4)
    return Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()


def place_objects(
    meshes,
    regions: tuple[Region, ...],
    rng: np.random.Generator,
    gap: float = 0.004,
    tries: int = 30,
) -> tuple[np.ndarray, list[int], list[int]]:
    """Initial poses for ``meshes`` (object frame) in ``regions``.

    Args:
        meshes: sequence of trimesh in the object frame.
        regions: where to place; a region is drawn per object in proportion to its area.
        rng: generator.
        gap: vertical clearance above what lies below [m].

    Returns:
        poses: (n, 4, 4) world poses of the placed objects (in input order, dropped ones
            excluded); kept: indices of ``meshes`` that were placed; region_of: region index of
            each kept object.
    """
    areas = np.array([r.area for r in regions])
    boxes: list[tuple[int, np.ndarray, np.ndarray]] = []  # (region, lo, hi)
    poses, kept, region_of = [], [], []
    for i, m in enumerate(meshes):
        v = np.asarray(m.vertices)
        for _ in range(tries):
            ri = int(rng.choice(len(regions), p=areas / areas.sum()))
            reg = regions[ri]
            R = random_rotation(rng)
            vr = v @ R.T
            lo, hi = vr.min(0), vr.max(0)
            size_xy = hi[:2] - lo[:2]
            room = np.subtract(reg.hi, reg.lo) - size_xy
            if (room < 0).any():
                continue
            xy = np.asarray(reg.lo) + rng.random(2) * room - lo[:2]
            z = reg.z + gap - lo[2]
            blo, bhi = lo + [xy[0], xy[1], z], hi + [xy[0], xy[1], z]
            for rj, olo, ohi in boxes:
                if rj == ri and (blo[:2] < ohi[:2]).all() and (bhi[:2] > olo[:2]).all():
                    lift = ohi[2] + gap - blo[2]
                    if lift > 0:
                        z += lift
                        blo[2] += lift
                        bhi[2] += lift
            # Under a shelf board the whole object must fit; on open surfaces piles stay low.
            if bhi[2] - reg.z > min(reg.max_height, 0.45):
                continue
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = [xy[0], xy[1], z]
            boxes.append((ri, blo, bhi))
            poses.append(T)
            kept.append(i)
            region_of.append(ri)
            break
    return np.array(poses).reshape(-1, 4, 4), kept, region_of
