"""Outcome codes of the solvers, each with a sentence that says what it means and what to do.

``Status`` is a ``StrEnum``: ``result.status == "converged"`` keeps working, and ``str(status)`` is the plain
name used in JSON summaries. A solver that fails says so here; it never calls a limit-breaking result converged.
"""

from __future__ import annotations

import enum

__all__ = ["Status"]


class Status(enum.StrEnum):
    """How a solve ended. ``status.advice`` is what to do about it."""

    CONVERGED = "converged"
    EXACT = "exact"
    MAX_ITERATIONS = "max_iterations"
    LIMITS_VIOLATED = "limits_violated"
    FAILED = "failed"
    INFEASIBLE = "infeasible"

    @property
    def ok(self) -> bool:
        """True when the result can be used as it is (converged, or the exact track is feasible)."""
        return self in (Status.CONVERGED, Status.EXACT)

    @property
    def advice(self) -> str:
        """What the outcome means and what to do about it, in one sentence."""
        return _ADVICE[self]


_ADVICE = {
    Status.CONVERGED: "the solver converged and every limit holds on the dense re-check",
    Status.EXACT: "the requested duration is at or above the minimum time: the track is followed exactly",
    Status.MAX_ITERATIONS: (
        "the solver stopped at its iteration limit; the returned profile holds every limit but may be slower than "
        "the optimum: raise the iteration limit in options"
    ),
    Status.LIMITS_VIOLATED: (
        "the solver's answer broke a limit between its check points and was slowed to hold them; refine the check "
        "grid (more spans or refinement rounds) for a faster answer"
    ),
    Status.INFEASIBLE: (
        "no motion was found that keeps the required clearance (or junction-angle bound) at every step; the result "
        "is the best reached: widen the corridor, lower the margin, or give a guide that leaves more room"
    ),
    Status.FAILED: "the solver failed (non-finite values or an infeasible problem); check the limits and the geometry",
}
