"""The planning core: the Method protocol and :func:`solve`, which owns what methods share.

A method is any object with

- ``name`` (str): the planner name its plans carry;
- ``supports(problem) -> str | None``: None, or one line saying why it cannot solve that
  problem (a transfer, an input cost, a bound it does not model);
- ``solve(problem) -> Plan``: a *candidate* plan. ``success=True`` means only that the
  method converged; :func:`solve` decides whether the plan is verified;
- optionally ``refined(plan, check) -> method or None``: the same method made more
  accurate for what the check found (a :class:`~pdfbench.planning.verifier.Check`): a finer
  discretisation, warm-started from ``plan`` (the candidate that failed) where it can, or
  a tighter solver tolerance where only a bound is exceeded by solver noise. None leaves
  the retry to :func:`solve` (a bound moved inward) or ends it. A ``refined()`` without
  arguments is called without them;
- optionally ``inward`` (a number in [1, 10]): how far :func:`solve` moves a bound the
  check finds exceeded between nodes, in units of the excess (default ``INWARD``, 2;
  the OCP methods take 1.05, since their solver holds the moved bound at every node).

:func:`solve` validates, times, runs the one independent check
(:func:`~pdfbench.planning.verifier.check_plan`), retries within a fixed budget (a finer
discretisation, or the problem's bounds tightened by the excess the check measured between
nodes) and returns one :class:`~pdfbench.planning.Plan`. The built-in methods live beside
their transcriptions (:mod:`pdfbench.planning.methods`, ``planning.transfer``) and the
wrappers ``plan_transfer`` and the registry's planners call :func:`solve`.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import numbers
import time
from collections.abc import Mapping
from typing import Protocol, runtime_checkable

import numpy as np

from ..validation import InputError, InputTypeError, boolean, instance, integer, positive
from .ipopt import ipopt_options
from .plan import Plan
from .problem import Problem
from .status import METHOD_ERROR, NO_ROOT, NOT_A_PLAN, SYMMETRY_FAILED, UNSUPPORTED
from .verifier import CHECK_STATUS, Check, check_plan, judged

__all__ = ["Method", "solve", "RETRIES", "UNSUPPORTED", "failed_plan"]


#: Further attempts :func:`solve` makes after a failed check (finer grid or tighter bounds),
#: unless its ``retries`` says otherwise.
RETRIES = 3


@runtime_checkable
class Method(Protocol):
    """What :func:`solve` needs of a planning method (see the module docstring)."""

    name: str

    def supports(self, problem: Problem) -> str | None:
        """None if the method can solve ``problem``, else one line saying why not.

        Parameters
        ----------
        problem : Problem
            The problem.

        Returns
        -------
        str or None
            None, or one line saying why not.
        """
        ...

    def solve(self, problem: Problem) -> Plan:
        """A candidate plan of ``problem`` (verified by :func:`solve`, not here).

        Parameters
        ----------
        problem : Problem
            The problem.

        Returns
        -------
        Plan
            A candidate plan (``success`` means converged; :func:`solve` verifies it).
        """
        ...


def solve(
    problem: Problem,
    method: Method,
    *,
    verify: bool = True,
    tol: float = 1e-6,
    retries: int = RETRIES,
) -> Plan:
    """Solve ``problem`` with ``method`` and verify the plan independently.

    Parameters
    ----------
    problem : Problem
        The motion to plan.
    method : Method
        A built-in (:class:`~pdfbench.planning.ShapeBasis`,
        :class:`~pdfbench.planning.Collocation`, :class:`~pdfbench.planning.MultipleShooting`,
        :class:`~pdfbench.planning.HermiteSimpson`) or any object with the protocol of the
        module docstring.
    verify : bool, default True
        Run the independent check; with False a converged candidate is returned as it is.
    tol : float, default 1e-6
        Tolerance of the check (states relative to ``problem.scale``, cost relative).
    retries : int, default RETRIES
        Further attempts after a candidate fails the check (0 .. 8): the method's
        ``refined(plan, check)``, or where it gives None and the check found a bound
        exceeded between nodes, the problem's bounds moved inward by twice the excess. A
        candidate that after these (at least one) still fails only by a bound between its
        nodes gets one attempt more, with that bound moved inward; ``retries=0`` solves
        once.

    Returns
    -------
    Plan
        ``success`` only if the method converged and the check passed, within at most
        ``retries`` further attempts (and the one for a bound, see ``retries``); the message
        ends with the grid a refinement took and says when bounds were moved inward.
        A method whose ``supports``, ``solve`` or trajectory raises (a third-party
        method's ``InputError`` too: the problem was validated), that returns something that
        is not a Plan or a Plan with fields of the wrong type, or that does not support the
        problem gives a failed Plan saying so; a ``refined`` that raises ends the retries.
        The plan's ``shift``, ``x0``, ``xf``, ``cost`` and bounds are the problem's.

    Raises
    ------
    InputTypeError
        ``problem`` is not a Problem, or ``method`` lacks the protocol or is a class.
    InputError
        ``retries`` out of range, or ``tol`` not a finite positive number.
    """
    instance(problem, "problem", Problem, "a pdfbench Problem")
    if isinstance(method, type):
        raise InputTypeError(
            f"method must be an instance, e.g. {method.__name__}(), got the class {method.__name__}"
        )
    try:
        protocol = isinstance(method, Method)
    except Exception:  # noqa: BLE001 - an attribute (its name) that raises: ask its class
        protocol = all(hasattr(type(method), a) for a in ("name", "supports", "solve"))
    if not protocol:
        raise InputTypeError(
            f"method must have name, supports(problem) and solve(problem), got "
            f"{type(method).__name__}"
        )
    retries = integer(retries, "retries", 0, 8)
    verify, tol = boolean(verify, "verify"), positive(tol, "tol")
    try:
        name = method.name
        name = name if isinstance(name, str) and name else type(method).__name__
    except Exception:  # noqa: BLE001 - a name that raises: the class names the method
        name = type(method).__name__
    try:
        why = method.supports(problem)
        why = None if why is None else str(why)
    except Exception as e:  # a method's bug is its failed plan, not the caller's crash
        return failed_plan(problem, name, METHOD_ERROR, raised(name, "supports", e))
    if why:
        return failed_plan(problem, name, UNSUPPORTED, f"{name}: {why}")
    spent, checked, target, tightened, first_grid = 0.0, 0.0, problem, False, None
    for attempt in range(retries + 2):
        plan = _attempt(problem, target, method, name)
        first_grid = plan.n_grid if first_grid is None else first_grid
        spent += plan.solve_time_s if math.isfinite(plan.solve_time_s) else 0.0
        if not (verify and plan.success):
            break
        found = checked_safely(problem, plan, tol)
        if not isinstance(found, Check):  # the plan's own trajectory raised: its failure
            plan = found
            break
        checked += plan.check_time_s + found.seconds
        plan = judged(plan, found)
        if plan.success or plan.status != CHECK_STATUS or attempt > retries:
            break
        # past the refinements, a plan that misses only a bound between its nodes gets one
        # attempt more with the bound moved inward: a finer grid shrinks that excess only
        # by a power of h (a bounded transfer at N = 800 still exceeded by 3e-8). With
        # retries=0 there is none: that caller solves the problem it gave, once.
        last = attempt == retries
        if last and (retries == 0 or not found.bounds_only):
            break
        finer = None if last else _refined(method, plan, found)
        if finer is not None:
            method = finer
        elif found.excess and target.bounded:
            tighter = _tightened(problem, target, found.excess, _inward(method))
            if tighter is None:
                break
            target, tightened = tighter, True
        else:
            break
    if plan.n_grid != first_grid:
        plan = dataclasses.replace(
            plan, message=f"{plan.message} (grid refined to N = {plan.n_grid})"
        )
    if tightened:
        k = _inward(method)
        times = "twice" if k == 2.0 else f"{k:g} times"
        note = f" (bounds moved inward by {times} their excess between nodes)"
        plan = dataclasses.replace(plan, message=plan.message + note)
    if checked:
        plan = dataclasses.replace(plan, check_time_s=checked)
    return dataclasses.replace(plan, solve_time_s=spent)


#: How far ``solve`` moves a bound a plan exceeds between its nodes, in units of the excess,
#: for a method without its own ``inward`` attribute.
INWARD = 2.0


def _inward(method: Method) -> float:
    try:
        k = getattr(method, "inward", INWARD)
    except Exception:  # noqa: BLE001 - a property that raises: the default
        return INWARD
    return float(k) if isinstance(k, (int, float)) and 1.0 <= k <= 10.0 else INWARD


def _refined(method: Method, plan: Plan, found):
    """The method's ``refined(plan, check)`` (or ``refined()``), or None without one (or
    where it raises or gives something that is not a method: the retries end there)."""
    try:
        refine = getattr(method, "refined", None)
    except Exception:  # noqa: BLE001 - a property that raises: no refinement
        return None
    if refine is None:
        return None
    try:
        takes = bool(inspect.signature(refine).parameters)
    except (TypeError, ValueError):  # a builtin without a signature: call it plainly
        takes = False
    try:
        finer = refine(plan, found) if takes else refine()
    except Exception:  # noqa: BLE001 - a broken refinement ends the retries, not the call
        return None
    return finer if isinstance(finer, Method) and not isinstance(finer, type) else None


def raised(method: object, where: str, e: BaseException) -> str:
    """One line saying that ``method``'s ``where`` raised ``e`` (whatever its ``str`` does).

    Parameters
    ----------
    method : object
        A method (its ``name``) or a planner's name.
    where : str
        What raised: ``"solve"``, ``"supports"``, ...
    e : BaseException
        The exception.

    Returns
    -------
    str
    """
    try:
        lines = str(e).strip().splitlines()
    except Exception:  # noqa: BLE001 - an exception whose str raises still has a type
        lines = []
    text = f"{type(e).__name__}: {lines[0]}" if lines else type(e).__name__
    name = getattr(method, "name", method)
    return f"{name} raised {text}" if where == "solve" else f"{name}.{where} raised {text}"


def malformed(plan: Plan) -> str:
    """Why ``plan``'s fields cannot be a plan's (a wrong type), or "".

    Parameters
    ----------
    plan : Plan
        A method's or planner's candidate.

    Returns
    -------
    str
        One line naming the first bad field, or "".
    """
    if not isinstance(plan.success, (bool, np.bool_)):
        return f"success is {type(plan.success).__name__}, not bool"
    q_max = () if plan.q_max is None else ("q_max",)
    for name in ("J", "T", "shift", "solve_time_s", "check_time_s", *q_max):
        if not _is_real(getattr(plan, name)):
            return f"{name} is {type(getattr(plan, name)).__name__}, not a real number"
    for name in ("solve_time_s", "check_time_s"):
        if getattr(plan, name) < 0:
            return f"{name} is negative"
    for name in ("qb_peak", "input_peak"):
        if not _is_real(getattr(plan, name)):
            return f"{name} is {type(getattr(plan, name)).__name__}, not a real number"
    residual = plan.residual
    if not (isinstance(residual, np.ndarray) and residual.shape == (4,)
            and residual.dtype.kind == "f"):  # fmt: skip
        return "residual is not four floats"
    if plan.success and plan.status in _FAILURES:
        return f"it claims success with the status {plan.status!r}"
    for name in ("iterations", "n_grid"):
        v = getattr(plan, name)
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
            return f"{name} is {type(v).__name__}, not an integer"
    for name in ("message", "planner", "discretisation", "cost", "status", "system"):
        if not isinstance(getattr(plan, name), str):
            return f"{name} is {type(getattr(plan, name)).__name__}, not a str"
    if not isinstance(plan.params, Mapping):
        return f"params is {type(plan.params).__name__}, not a mapping"
    return ""


#: Statuses no successful plan has.
_FAILURES = frozenset(
    {CHECK_STATUS, NO_ROOT, SYMMETRY_FAILED, NOT_A_PLAN, UNSUPPORTED, METHOD_ERROR}
)


def _is_real(v: object) -> bool:
    return not isinstance(v, (bool, np.bool_)) and isinstance(v, (numbers.Real, np.floating))


def checked_safely(problem: Problem, plan: Plan, tol: float):
    """:func:`check_plan` of ``plan``, or its failed plan where sampling the plan raises.

    Parameters
    ----------
    problem : Problem
    plan : Plan
    tol : float

    Returns
    -------
    Check or Plan
        The findings, or ``plan`` failed with status ``CHECK_STATUS`` and the reason.
    """
    try:
        return check_plan(problem, plan, tol=tol)
    except Exception as e:  # noqa: BLE001 - mostly a trajectory that cannot be sampled
        why = raised("the check of its trajectory", "solve", e)
        message = f"{plan.planner} plan fails the independent check: {why}"
        return dataclasses.replace(plan, success=False, status=CHECK_STATUS, message=message)


def _attempt(problem: Problem, target: Problem, method: Method, name: str) -> Plan:
    t0 = time.perf_counter()
    try:
        plan = method.solve(target)
    except InputError as e:
        # the problem was validated: a built-in's InputError is its options' (the caller's
        # input); a third-party method's, its own failure
        if type(method).__module__.startswith("pdfbench."):
            raise
        return failed_plan(problem, name, METHOD_ERROR, raised(name, "solve", e))
    except Exception as e:  # a method's crash is a failed plan, not the caller's crash
        return failed_plan(problem, name, METHOD_ERROR, raised(name, "solve", e))
    if not isinstance(plan, Plan):
        return failed_plan(problem, name, NOT_A_PLAN, f"{name} returned {type(plan).__name__}")
    bad = malformed(plan)
    if bad:
        return failed_plan(problem, name, NOT_A_PLAN, f"{name}'s plan: {bad}")
    if not math.isfinite(plan.solve_time_s):
        plan = dataclasses.replace(plan, solve_time_s=time.perf_counter() - t0)
    return dataclasses.replace(
        plan,
        success=bool(plan.success),
        planner=name,
        shift=problem.shift,
        x0=problem.x0,
        xf=problem.xf,
        cost=problem.cost,
        bounds=problem.bounds,
    )


def failed_plan(problem: Problem, planner: str, status: str, message: str, **fields) -> Plan:
    """A failed plan of ``problem``: what a method returns when it has no candidate.

    Parameters
    ----------
    problem : Problem
        The problem.
    planner : str
        The method's name.
    status : str
        A status of :mod:`pdfbench.planning.status` (or IPOPT's).
    message : str
        One line saying why.
    **fields
        Other :class:`~pdfbench.planning.Plan` fields (``solve_time_s``, ``iterations``,
        ``n_grid``, ``discretisation``).

    Returns
    -------
    Plan
    """
    base = dict(q_max=None, solve_time_s=0.0, iterations=0, n_grid=0, discretisation="")
    return Plan.failed(
        message=message,
        status=status,
        planner=planner,
        model=problem.model,
        shift=problem.shift,
        T=problem.T,
        x0=problem.x0,
        xf=problem.xf,
        cost=problem.cost,
        bounds=problem.bounds,
        **{**base, **fields},
    )


def _tightened(problem: Problem, target: Problem, excess: dict, factor: float) -> Problem:
    """``target`` with each exceeded bound moved inward by ``factor`` times the excess
    measured, or None where that leaves no valid problem."""
    opts = target.options()

    def inward(lo, hi, over):
        scale = max([1.0, *(abs(b) for b in (lo, hi) if math.isfinite(b))])
        d = factor * over * scale
        return (lo + d if math.isfinite(lo) else lo, hi - d if math.isfinite(hi) else hi)

    if "qb_bound" in excess:
        opts["qb_bound"] = inward(-target.qb_bound, target.qb_bound, excess["qb_bound"])[1]
    if "input_bounds" in excess:
        opts["input_bounds"] = inward(*target.input_bounds, excess["input_bounds"])
    for name, pair in target.position_bounds.items():
        key = f"position_bounds[{name!r}]"
        if key in excess:
            opts["position_bounds"][name] = inward(*pair, excess[key])
    try:
        return Problem(problem.model, problem.T, x0=problem.x0, xf=problem.xf, **opts)
    except InputError:  # the bounds would cross or shut out a boundary state: no retry
        return None


class _Options(tuple):
    """IPOPT options already checked by ``pdfbench.planning.ipopt.ipopt_options``:
    sorted ``(name, value)`` pairs, hashable, as the methods store them."""

    __slots__ = ()


def set_options(method: object) -> None:
    """Check a method's ``solver_options`` once and store them as sorted, hashable pairs.

    Parameters
    ----------
    method : object
        A frozen dataclass with a ``solver_options`` field.
    """
    value = method.solver_options
    if not isinstance(value, _Options):
        object.__setattr__(method, "solver_options", _Options(ipopt_options(value)))


def options_of(method: object) -> dict | None:
    """A method's IPOPT options as the planners take them (None for none).

    Parameters
    ----------
    method : object
        A method whose options :func:`set_options` stored.

    Returns
    -------
    dict or None
    """
    return dict(method.solver_options) or None
