"""The one exception base of the planners package."""

from __future__ import annotations

from real2sim.errors import Real2SimError


class PlanningError(Real2SimError):
    """A planning request could not be served: bad input, unreachable target, or no plan in time.

    The CLI prints the message and exits non-zero. Messages say what was expected, what was
    found, and what to try.
    """


class TargetError(PlanningError):
    """The named target does not exist in the scene (the message lists the valid names)."""


class UnreachableError(PlanningError):
    """No grasp of the target is reachable and collision-free in the required samples."""


class NoPlanError(PlanningError):
    """The planner found no valid motion within the time limit."""
