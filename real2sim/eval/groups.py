"""Occlusion groups of the paper's Table III, by the visible fraction of a target's silhouette.

visible fraction = visible (modal) silhouette pixels / unobstructed (amodal) silhouette pixels,
from the same camera. Groups (paper, "Occlusion Accuracy"): easy [0.75, 1.0], mid [0.40, 0.75),
hard [0.10, 0.40). Targets under 10 % visible are in no group (excluded from Table III, still
evaluated in Table I).
"""

from __future__ import annotations

GROUPS: tuple[tuple[str, float, float], ...] = (
    ("easy", 0.75, 1.0),
    ("mid", 0.40, 0.75),
    ("hard", 0.10, 0.40),
)
"""(name, lower bound inclusive, upper bound exclusive; easy's upper bound is inclusive)."""


def occlusion_group(visible_fraction: float) -> str | None:
    """Group name for a visible fraction in [0, 1], or None below 10 %.

    Values slightly above 1 (rounding in a renderer) count as easy.
    """
    v = float(visible_fraction)
    if v >= 0.75:
        return "easy"
    if v >= 0.40:
        return "mid"
    if v >= 0.10:
        return "hard"
    return None
