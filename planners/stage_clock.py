"""Wall time per planning stage: where a retrieval plan's seconds go.

``StageClock`` accumulates the wall time [s] and the number of entries of named stages
(``with clock("ik"): ...``); nested stages each count their own time (a stage's time includes
what runs inside it). The retrieval planner records its stages (``grasps``, ``ik``,
``approach``, ``lift_retreat``, ``transit_ompl``, ``transfer_ompl``, ``smoothing``, ``timing``,
``dense_check``, ...) in ``plan.stats["stage_s"]``; the collision checker adds
``collision_checks`` (the time inside its validity queries, across all stages).
"""

from __future__ import annotations

import time
from contextlib import contextmanager


class StageClock:
    """Accumulated wall seconds and entry counts per stage name."""

    def __init__(self, counter=None):
        """counter: optional callable returning a running count (e.g. the collision checker's
        ``n_checks``); its increase inside each stage is kept in ``counts``."""
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self._counter = counter
        self._current: tuple[str, float, int] | None = None

    def _count(self) -> int:
        return int(self._counter()) if self._counter is not None else 0

    def enter(self, stage: str) -> None:
        """End the running stage (if any) and start ``stage``: for a function that moves
        through stages and may return from any of them (call ``stop`` when it has returned)."""
        self.stop()
        self._current = (stage, time.perf_counter(), self._count())

    def stop(self) -> None:
        """End the stage started by ``enter`` (no-op when none runs)."""
        if self._current is not None:
            stage, t, n = self._current
            self._current = None
            self.add(stage, time.perf_counter() - t, count=self._count() - n)

    @contextmanager
    def __call__(self, stage: str):
        """Time the body of a ``with`` block as ``stage``."""
        t, n = time.perf_counter(), self._count()
        try:
            yield
        finally:
            self.add(stage, time.perf_counter() - t, count=self._count() - n)

    def add(self, stage: str, seconds: float, calls: int = 1, count: int = 0) -> None:
        """Add ``seconds`` [s] (``calls`` entries, ``count`` on the counter) to ``stage``."""
        self.seconds[stage] = self.seconds.get(stage, 0.0) + seconds
        self.calls[stage] = self.calls.get(stage, 0) + calls
        self.counts[stage] = self.counts.get(stage, 0) + count

    def merged(self, other: StageClock) -> StageClock:
        """A new clock with the stages of both."""
        out = StageClock()
        for c in (self, other):
            for k, s in c.seconds.items():
                out.add(k, s, c.calls[k], c.counts.get(k, 0))
        return out

    def as_dict(self, digits: int = 4) -> dict[str, float]:
        """{stage: seconds [s]}, rounded, in the order the stages were first entered."""
        return {k: round(v, digits) for k, v in self.seconds.items()}
