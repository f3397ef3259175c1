"""Markdown tables a reader can set beside the paper's Tables I and III.

- :func:`reconstruction_table`: Table I columns (pose retention, complete F@5, input-view F@5),
  plus F@10, target counts and the steady-state reconstruction time per scene.
- :func:`diversity_table`: Table III (best F@10, visible F@10, D_vis, D_hid per occlusion group),
  only for runs with K >= 2 samples.
- :func:`runtime_table`: mean seconds per view of every stage.
"""

from __future__ import annotations

import math

from real2sim.eval.aggregate import Aggregate


def _f(x, nd: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "--"
    return f"{x:.{nd}f}"


def _label(a: Aggregate) -> str:
    return a.backend if a.samples <= 1 else f"{a.backend} (K={a.samples})"


def reconstruction_table(aggs: list[Aggregate], title: str = "") -> str:
    """Table I style: one row per backend."""
    lines = []
    if title:
        lines += [f"**{title}**", ""]
    lines += [
        (
            "| Method | Pose ret. ↑ | Complete F@5 ↑ | Input view F@5 ↑ | Complete F@10 ↑ | "
            "Input view F@10 ↑ | Targets (matched) | Views | Recon. s/scene ↓ |"
        ),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for a in aggs:
        lines.append(
            f"| {_label(a)} | {_f(a.retention)} | {_f(a.complete_f5)} | {_f(a.input_f5)} | "
            f"{_f(a.complete_f10)} | {_f(a.input_f10)} | {a.n_targets} ({a.n_matched}) | "
            f"{a.n_views} | {_f(a.runtime.get('reconstruct'), 2)} |"
        )
    return "\n".join(lines)


def diversity_table(aggs: list[Aggregate]) -> str:
    """Table III style: one row per occlusion group and run ('' if no run).

    With K = 1 the best and visible F@10 are the single sample's complete and input-view F@10
    (unweighted means over the group's targets) and D_vis / D_hid are undefined ("--").
    """
    multi = list(aggs)
    if not multi:
        return ""
    lines = [
        "| Group | Method | n | Best F@10 ↑ | Visible F@10 ↑ | D_vis ↓ | D_hid ↑ |",
        "|---|---|---|---|---|---|---|",
    ]
    for gname in ("easy", "mid", "hard"):
        for a in multi:
            g = next((r for r in a.groups if r.group == gname), None)
            if g is None:
                continue
            lines.append(
                f"| {gname.capitalize()} | {_label(a)} | {g.n} | {_f(g.best_f10)} | "
                f"{_f(g.visible_f10)} | {_f(g.d_vis)} | {_f(g.d_hid)} |"
            )
    return "\n".join(lines)


def runtime_table(aggs: list[Aggregate]) -> str:
    """Mean seconds per view of every stage (warm-up excluded)."""
    stages = sorted({k for a in aggs for k in a.runtime})
    if not stages:
        return ""
    lines = ["| Method | " + " | ".join(stages) + " |", "|---|" + "---|" * len(stages)]
    for a in aggs:
        lines.append(
            f"| {_label(a)} | " + " | ".join(_f(a.runtime.get(s), 2) for s in stages) + " |"
        )
    return "\n".join(lines)


def full_report(aggs: list[Aggregate], dataset: str = "") -> str:
    """All tables, as printed by ``real2sim eval``."""
    parts = [
        reconstruction_table(
            aggs, f"Reconstruction, pose retention, runtime — {dataset}" if dataset else ""
        )
    ]
    d = diversity_table(aggs)
    if d:
        parts += [
            "",
            (
                "**Object-wise reconstruction and diversity by occlusion group** "
                "(equal weight per target; D needs --samples K >= 2)"
            ),
            "",
            d,
        ]
    r = runtime_table(aggs)
    if r:
        parts += ["", "**Runtime per view [s], steady state (warm-up excluded)**", "", r]
    return "\n".join(parts) + "\n"
