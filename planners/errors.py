"""The one exception base of the planners package."""

from __future__ import annotations

from typing import TYPE_CHECKING

from real2sim.errors import Real2SimError

if TYPE_CHECKING:
    from planners.reasons import StageFailure, Unreachable


class PlanningError(Real2SimError):
    """A planning request could not be served: bad input, unreachable target, or no plan in time.

    The CLI prints the message and exits non-zero. Messages say what was expected, what was
    found, and what to try.
    """


class TargetError(PlanningError):
    """The named target does not exist in the scene (the message lists the valid names)."""


class _WithReason(PlanningError):
    """A planning failure with a structured reason (``.reason``: a
    :class:`planners.reasons.Unreachable` for a whole target, a
    :class:`planners.reasons.StageFailure` for one motion, or None)."""

    def __init__(self, message: str, reason: Unreachable | StageFailure | None = None):
        super().__init__(message)
        self.reason = reason


class UnreachableError(_WithReason):
    """No grasp of the target is reachable and collision-free in the required samples."""


class NoPlanError(_WithReason):
    """The planner found no valid motion within the time limit."""
