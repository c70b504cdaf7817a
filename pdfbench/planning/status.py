"""Every status a :class:`~pdfbench.planning.Plan` can carry, and what it means.

One fixed table, as scipy keeps ``MESSAGES``: a planner sets ``Plan.status`` to one of
these keys (never a free-form string), code compares against the constants below, and a
reader looks the meaning up here. A plan's ``success`` is a separate verdict: a plan can
have ``status == CONVERGED`` and still fail its independent check, in which case its
status becomes ``CHECK_FAILED``.

The IPOPT statuses are IPOPT's own return statuses (``ApplicationReturnStatus``), as
CasADi reports them; ``UNKNOWN`` is a solve CasADi reported no status for.
"""

from __future__ import annotations

from types import MappingProxyType

from ..validation import InputError

__all__ = [
    "STATUSES",
    "IPOPT_STATUS",
    "CONVERGED",
    "NO_ROOT",
    "CHECK_FAILED",
    "SYMMETRY_FAILED",
    "NOT_A_PLAN",
    "UNSUPPORTED",
    "METHOD_ERROR",
    "INFEASIBLE_BOUNDARY",
    "UNKNOWN",
    "SOLVE_SUCCEEDED",
    "INFEASIBLE_PROBLEM",
    "RESTORATION_FAILED",
    "NON_IPOPT_EXCEPTION",
    "USER_REQUESTED_STOP",
    "known_status",
]

#: The root finder, or the method's own solver, converged.
CONVERGED = "converged"
#: The Beta (shape-basis) amplitude equation has no root within the working limit.
NO_ROOT = "no root"
#: The solve converged but the independent check of the plan did not hold.
CHECK_FAILED = "check failed"
#: The amplitude's root leaves the fiber moving at T: the system violates the symmetry
#: condition (19), so no finer quadrature makes the plan rest-to-rest (not retried).
SYMMETRY_FAILED = "symmetry (19) fails"
#: A planner returned something that is not a Plan.
NOT_A_PLAN = "not a plan"
#: The method does not support the problem (refused before solving; the reason follows).
UNSUPPORTED = "unsupported"
#: The method raised an exception (its type and message follow).
METHOD_ERROR = "method error"
#: A transfer whose boundary states violate the problem's own bounds (refused unsolved).
INFEASIBLE_BOUNDARY = "Infeasible_Boundary"
#: A solver that reported no status.
UNKNOWN = "unknown"
#: IPOPT converged to the requested tolerance.
SOLVE_SUCCEEDED = "Solve_Succeeded"
#: IPOPT found the constraints infeasible.
INFEASIBLE_PROBLEM = "Infeasible_Problem_Detected"
#: IPOPT's feasibility restoration failed.
RESTORATION_FAILED = "Restoration_Failed"
#: The solve was interrupted (IPOPT swallows Ctrl-C and returns this).
USER_REQUESTED_STOP = "User_Requested_Stop"
#: The model evaluation (or anything else outside IPOPT) raised during the solve.
NON_IPOPT_EXCEPTION = "NonIpopt_Exception_Thrown"

#: IPOPT return statuses and what each means for a plan.
IPOPT_STATUS = MappingProxyType(
    {
        SOLVE_SUCCEEDED: "IPOPT converged to the requested tolerance",
        "Solved_To_Acceptable_Level": "IPOPT stopped at its acceptable (looser) tolerance",
        INFEASIBLE_PROBLEM: "IPOPT found the constraints infeasible: the shift "
        "cannot be reached within the bound on |q_b| in this T",
        "Search_Direction_Becomes_Too_Small": "IPOPT's search direction became too small",
        "Diverging_Iterates": "IPOPT's iterates diverged",
        USER_REQUESTED_STOP: "the solve was interrupted",
        "Feasible_Point_Found": "IPOPT found a feasible point (square problem)",
        "Maximum_Iterations_Exceeded": "IPOPT hit its iteration limit",
        RESTORATION_FAILED: "IPOPT's feasibility restoration failed",
        "Error_In_Step_Computation": "IPOPT could not compute a step",
        "Maximum_CpuTime_Exceeded": "IPOPT hit its time limit",
        "Maximum_WallTime_Exceeded": "IPOPT hit its wall-time limit",
        "Not_Enough_Degrees_Of_Freedom": "the NLP has fewer unknowns than equations",
        "Invalid_Problem_Definition": "IPOPT refused the problem definition",
        "Invalid_Option": "IPOPT refused an option",
        "Invalid_Number_Detected": "the model produced NaN or inf during the solve",
        "Unrecoverable_Exception": "IPOPT raised an unrecoverable exception",
        NON_IPOPT_EXCEPTION: "the model evaluation raised an error",
        "Insufficient_Memory": "IPOPT ran out of memory",
        "Internal_Error": "IPOPT reported an internal error",
    }
)

#: Every status a Plan may carry -> what it means.
STATUSES = MappingProxyType(
    {
        CONVERGED: "the root finder or the method's solver converged",
        NO_ROOT: "the amplitude equation has no root within the working limit on |q_b|",
        CHECK_FAILED: "the solve converged, but the independent check of the plan failed",
        SYMMETRY_FAILED: "the amplitude's root leaves the fiber moving at T: the base shape "
        "or the system violates the symmetry condition (19), which rest-to-rest shape plans "
        "need",
        NOT_A_PLAN: "the planner returned something that is not a Plan",
        UNSUPPORTED: "the method does not support this problem (refused before solving)",
        METHOD_ERROR: "the method raised an exception instead of returning a plan",
        INFEASIBLE_BOUNDARY: "the boundary states x0 or xf violate a bound of the problem",
        UNKNOWN: "the solver reported no status",
        **IPOPT_STATUS,
    }
)


def known_status(status: object) -> str:
    """``status`` itself if it is a key of :data:`STATUSES`.

    Parameters
    ----------
    status : object
        A plan's status.

    Returns
    -------
    str
        ``status``.

    Raises
    ------
    InputError
        Not one of :data:`STATUSES` (a ValueError; one line listing pdfbench's own).
    """
    if not isinstance(status, str) or status not in STATUSES:
        own = ", ".join(repr(s) for s in STATUSES if s not in IPOPT_STATUS)
        raise InputError(
            f"Plan status must be one of pdfbench.planning.STATUSES ({own}, or an IPOPT "
            f"return status), got {status!r}"
        )
    return status
