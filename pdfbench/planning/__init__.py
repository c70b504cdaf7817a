"""Planning: the one :class:`Plan` result, the independent check, the planners and remedies.

- ``problem``: the :class:`Problem` every method solves (rest-to-rest or a transfer);
- ``core``: the :class:`Method` protocol and :func:`solve` (validate, solve, verify,
  retry, build the plan), which every planner goes through;
- ``methods``: the built-in rest-to-rest methods :class:`ShapeBasis` and
  :class:`MultipleShooting` (:class:`Collocation` and :class:`FirstOrderHold` are
  ``ocp``'s, :class:`HermiteSimpson` is ``transfer``'s);
- ``verifier``: the one independent check of any plan against its problem;
- :mod:`.plan`: the frozen :class:`Plan` every planner returns;
- :mod:`.limits`: shared argument checks and the working range of |q_b|;
- :mod:`.check`: the independent forward simulation of the full model;
- :mod:`.shape`: the Beta base shape of eq. (15);
- :mod:`.beta`, :mod:`.batch`: the paper's Beta planner, single and vectorised;
- :mod:`.ocp`: the minimum-effort optimal control planner;
- :mod:`.remedies`: the paper's Section 6 remedies;
- ``native``: the Beta planner and its check compiled to C (the fast path);
- ``transfer``: optimal transfer between any states on the full dynamics, with limits
  (the :class:`HermiteSimpson` method and its wrapper ``plan_transfer``);
- ``feasibility``: a plan's peak physical input against an actuator limit;
- :mod:`.registry`: planners by name, the planner protocol and the check of plugin plans.
"""

from .batch import BetaBatch, plan_beta_batch
from .beta import fast_backend, largest_reachable_shift, plan_beta
from .check import check_final_state
from .core import RETRIES, Method, solve
from .feasibility import InputFit, input_fit, input_fit_table, with_input_limit
from .limits import SINGULAR_MARGIN, validate_problem, working_limit
from .methods import MultipleShooting, ShapeBasis
from .ocp import (
    GUESSES,
    Collocation,
    FirstOrderHold,
    a_posteriori_error,
    converged_cost,
    converged_optimum,
    plan_ocp,
    refinement_study,
)
from .plan import STATE_NAMES, Plan, Trajectory
from .problem import COSTS, Problem, candidate
from .registry import PLANNERS, SHARED_OPTIONS, register_planner, run_planner, verify_plan
from .remedies import compare_remedies, min_duration, plan_segments
from .shape import BETA_SHAPE, beta_base, beta_cost
from .status import IPOPT_STATUS, STATUSES
from .transfer import (
    TRANSFER_COSTS,
    HermiteSimpson,
    plan_transfer,
    switch_mesh,
    transfer_planner,
    transfer_refinement,
)
from .verifier import Check, check_plan, verify

__all__ = [
    "Problem",
    "COSTS",
    "Method",
    "solve",
    "candidate",
    "RETRIES",
    "ShapeBasis",
    "Collocation",
    "MultipleShooting",
    "FirstOrderHold",
    "HermiteSimpson",
    "verify",
    "check_plan",
    "Check",
    "Plan",
    "STATUSES",
    "Trajectory",
    "STATE_NAMES",
    "plan_beta",
    "plan_beta_batch",
    "fast_backend",
    "largest_reachable_shift",
    "BetaBatch",
    "plan_ocp",
    "refinement_study",
    "a_posteriori_error",
    "converged_cost",
    "converged_optimum",
    "GUESSES",
    "IPOPT_STATUS",
    "check_final_state",
    "validate_problem",
    "working_limit",
    "SINGULAR_MARGIN",
    "PLANNERS",
    "SHARED_OPTIONS",
    "run_planner",
    "register_planner",
    "verify_plan",
    "compare_remedies",
    "min_duration",
    "plan_segments",
    "BETA_SHAPE",
    "beta_base",
    "beta_cost",
    "plan_transfer",
    "transfer_refinement",
    "transfer_planner",
    "switch_mesh",
    "TRANSFER_COSTS",
    "InputFit",
    "input_fit",
    "input_fit_table",
    "with_input_limit",
]
