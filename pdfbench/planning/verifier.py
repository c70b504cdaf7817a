"""The one independent check of a plan against the problem it claims to solve.

Whatever method made it, a plan passes only if all of these hold:

1. **Dynamics, segment by segment.** ``[0, T]`` is cut into ``segments`` pieces; on each,
   the full nonlinear model (6) is integrated by classical RK4 under the plan's own input
   ``u(t)``, *from the plan's own state* at the segment's start, and must land on the
   plan's state at its end. Replaying from the plan's states keeps the check meaningful on
   open-loop-unstable systems (the inverted cart-pole, the upright ballbot), where one
   replay from ``x0`` diverges from any plan; that one replay is still run and reported as
   the plan's *open-loop sensitivity* (a number, not a verdict).
2. **Ends.** The plan starts at ``x0`` and ends at ``xf``; the replay of the last segment
   ends at ``xf`` too (``residual``).
3. **Cost.** ``J`` equals the cost of the sampled input (Simpson's rule, with the rule's own
   error estimate from halving the grid).
4. **Bounds.** Every bound the problem states (``qb_bound``, input and position bounds) holds
   on a dense grid, between the method's nodes as well as at them.

All tolerances are relative to ``max(1, max|xf - x0|)``. A check that fails only because of
its own discretisation is repeated with 4x the steps, up to a fixed budget.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..cache import compiled, shared
from ..models import PDFModel, System
from ..numerics import evaluate_columns, rk4_step
from .plan import Plan, breakpoints
from .problem import Problem
from .status import CHECK_FAILED

__all__ = [
    "Check",
    "check_plan",
    "verify",
    "judged",
    "BOUND_SLACK",
    "CHECK_STATUS",
    "DENSE_SAMPLES",
]

#: Relative slack on a bound (rounding, not discretisation): ``|v| <= b (1 + BOUND_SLACK)``.
BOUND_SLACK = 1e-9

#: Status of a plan that fails the check (the reason is in its message); the name planners
#: and plugins import, the value from the one table of statuses.
CHECK_STATUS = CHECK_FAILED

_STEPS = (16, 64, 256)  # RK4 steps per segment of the successive attempts
#: Samples of the bound checks (and of the cost check of a bounded problem) on [0, T].
DENSE_SAMPLES = 4001
_DENSE_COST = 1001  # samples of the cost check of a problem without bounds


@dataclass(frozen=True)
class Check:
    """What the independent check found.

    Attributes
    ----------
    ok : bool
        Every condition holds.
    why : str
        The first condition that fails ("" when ``ok``).
    defect : float
        Largest end-of-segment miss of the segment-wise replay.
    residual : ndarray, shape (4,)
        End of the last segment's replay minus ``xf``.
    sensitivity : float
        ``max|x(T) - xf|`` of one open-loop replay from ``x0`` (large on unstable systems).
    cost_error : float
        ``|J - J_sampled|`` relative to ``max(|J|, 1e-12)``.
    excess : dict
        Bound name -> largest relative excess on the dense grid (only bounds exceeded).
    qb_peak, input_peak : float
        ``max|q_b|`` [rad] and ``max|tau|`` [N or N m] on the dense grid.
    steps : int
        RK4 steps per segment of the deciding attempt.
    seconds : float
        Wall time of the check [s].
    bounds_only : bool
        The bounds in ``excess`` are all that fails (the motion, its ends and its cost hold).
    """

    ok: bool
    why: str
    defect: float
    residual: np.ndarray
    sensitivity: float
    cost_error: float
    excess: dict
    qb_peak: float
    input_peak: float
    steps: int
    seconds: float
    bounds_only: bool = False


def _build_step(model: PDFModel) -> ca.Function:
    """One RK4 step of the full model (6) with u given at the step's start, middle and end."""
    x, h = ca.SX.sym("x", 4), ca.SX.sym("h")
    u0, um, u1 = ca.SX.sym("u0"), ca.SX.sym("um"), ca.SX.sym("u1")

    def f(xx, s):  # u by the quadratic through the three samples: exact at RK4's stages
        u = u0 * (1 - s) * (1 - 2 * s) + um * 4 * s * (1 - s) + u1 * s * (2 * s - 1)
        return h * model.rhs(xx, u)

    return ca.Function("step", [x, u0, um, u1, h, model.pvec], [rk4_step(f, x, 0.0, 1.0)])


def _build_segments(system: System, steps: int, segments: int) -> ca.Function:
    # One per system: the parameters are an input, one column per step.
    return shared(system.symbolic(), _build_step).fn.mapaccum(steps).map(segments)


def _build_chain(system: System, n: int) -> ca.Function:
    return shared(system.symbolic(), _build_step).fn.mapaccum(n)


def _tau(model: PDFModel, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The physical input at the samples ``x`` (n, 4), ``u`` (n,), shape (n,)."""
    return model.physical_input.columns(x, u).ravel()


def _step_edges(T: float, b: np.ndarray, n: int) -> np.ndarray:
    """The ends of ``n`` RK4 steps on ``[0, T]``, the plan's breakpoints among them.

    RK4 keeps its order only where the input is smooth inside each step: a kink or a jump of
    ``u`` inside a step costs an O(h^2) local error, which on a fine mesh is the whole error.
    Each interval between breakpoints (:func:`~pdfbench.planning.plan.breakpoints`) gets
    steps in proportion to its length, at least one; a plan with more intervals than ``n``
    steps gets ``n`` equal steps. ``b`` holds the breakpoints, 0 and ``T`` included.
    """
    if b.size == 2 or b.size - 1 > n:
        return np.linspace(0.0, T, n + 1)
    share = n * np.diff(b) / T
    k = np.maximum(np.floor(share).astype(int), 1)
    if k.sum() > n:
        return np.linspace(0.0, T, n + 1)
    k[np.argsort(k - share)[: n - k.sum()]] += 1  # the largest remainders
    parts = [np.linspace(lo, hi, j + 1)[:-1] for lo, hi, j in zip(b[:-1], b[1:], k, strict=True)]
    return np.concatenate([*parts, [T]])


def _replay(model, plan, b, segments, steps):
    """Segment-wise and open-loop replays: (defects (K, 4), last end (4,), open-loop end);
    ``b`` holds the plan's breakpoints."""
    n = segments * steps
    edges = _step_edges(plan.T, b, n)
    t = np.empty(2 * n + 1)
    t[0::2], t[1::2] = edges, 0.5 * (edges[:-1] + edges[1:])
    x, u = plan.sample(t)
    u = np.asarray(u, dtype=float).ravel()
    if b.size > 2:  # u may jump: a step ends on its left
        u[2::2] = np.asarray(plan.sample(np.nextafter(edges[1:], -np.inf))[1]).ravel()
    if u.shape != t.shape or not (np.all(np.isfinite(u)) and np.all(np.isfinite(x))):
        nan = np.full(4, math.nan)
        return np.full((segments, 4), math.nan), nan, nan
    args = (u[0:-1:2], u[1::2], u[2::2], np.diff(edges))
    p = np.tile(np.asarray(model.pvec, dtype=float).ravel(), n)
    seg = compiled(model.system, _build_segments, steps, segments)
    ends = evaluate_columns(seg, x[0 : 2 * n : 2 * steps], *args, p)[steps - 1 :: steps]
    chain = evaluate_columns(compiled(model.system, _build_chain, n), x[0], *args, p)[-1]
    return ends - x[2 * steps :: 2 * steps], ends[-1], chain


def _simpson(y: np.ndarray, dt: float) -> float:
    w = np.ones(y.size)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    return float(w @ y) * dt / 3.0


def _cost(problem: Problem, plan: Plan, x: np.ndarray, u: np.ndarray, t: np.ndarray):
    """Sampled cost and its rule's error estimate (from every other sample)."""
    if problem.cost == "input":
        y = _tau(problem.model, x, u)
    else:
        y = u
    y = 0.5 * y**2
    fine = _simpson(y, t[1] - t[0])
    coarse = _simpson(y[::2], 2 * (t[1] - t[0]))
    return fine, abs(fine - coarse)


def _excess(problem: Problem, x: np.ndarray, tau: np.ndarray) -> dict:
    """Bound name -> largest relative excess on the samples (bounds that hold are left out)."""
    model, out = problem.model, {}
    checks = []
    if problem.qb_bound is not None:
        checks.append(("qb_bound", np.abs(x[:, 2]), -math.inf, problem.qb_bound))
    if problem.input_bounds is not None:
        checks.append(("input_bounds", tau, *problem.input_bounds))
    for name, (lo, hi) in problem.position_bounds.items():
        checks.append((f"position_bounds[{name!r}]", x[:, 2 * model.coords.index(name)], lo, hi))
    for name, v, lo, hi in checks:
        scale = max([1.0, *(abs(b) for b in (lo, hi) if math.isfinite(b))])
        over = max(float(np.max(v)) - hi, lo - float(np.min(v)), 0.0) / scale
        if over > BOUND_SLACK:
            out[name] = over
    return out


def check_plan(problem: Problem, plan: Plan, *, segments: int = 20, tol: float = 1e-6) -> Check:
    """Run the independent check (see the module docstring) without changing the plan.

    Parameters
    ----------
    problem : Problem
        What the plan claims to solve.
    plan : Plan
        A plan with a trajectory.
    segments : int, default 20
        Segments of the replay.
    tol : float, default 1e-6
        Tolerance on the states (relative to ``problem.scale``) and on the cost (relative).

    Returns
    -------
    Check
        The findings.
    """
    t0 = time.perf_counter()
    why = _mismatch(problem, plan)
    if why:
        nan = np.full(4, math.nan)
        return Check(False, why, math.nan, nan, math.nan, math.nan, {}, math.nan, math.nan, 0, 0.0)
    model, lim = problem.model, tol * problem.scale
    t = np.linspace(0.0, plan.T, DENSE_SAMPLES if problem.bounded else _DENSE_COST)
    x, u = plan.sample(t)
    u = np.asarray(u, dtype=float).ravel()
    tau = _tau(model, x, u)
    finite = bool(np.all(np.isfinite(x)) and np.all(np.isfinite(u)) and np.all(np.isfinite(tau)))
    excess = _excess(problem, x, tau) if finite else {}
    J, err = _cost(problem, plan, x, u, t) if finite else (math.nan, math.nan)
    cost_error = abs(J - plan.J) / max(abs(J), 1e-12)
    ends = max(float(np.max(np.abs(x[0] - problem.x0))), float(np.max(np.abs(x[-1] - problem.xf))))
    b = breakpoints(plan.trajectory, plan.T)
    for steps in _STEPS:
        defects, last, chain = _replay(model, plan, b, segments, steps)
        residual = last - problem.xf
        defect = float(np.max(np.abs(defects)))
        miss = max(defect, float(np.max(np.abs(residual))))
        if np.isfinite(miss) and miss <= lim:
            break
    claim = _false_claim(problem, plan)
    why = claim or _why(finite, ends, miss, lim, J, plan.J, cost_error, err, tol, excess)
    rest = claim or _why(finite, ends, miss, lim, J, plan.J, cost_error, err, tol, {})
    return Check(
        ok=not why,
        why=why,
        defect=defect,
        residual=residual,
        sensitivity=float(np.max(np.abs(chain - problem.xf))),
        cost_error=cost_error,
        excess=excess,
        qb_peak=float(np.max(np.abs(x[:, 2]))) if finite else math.nan,
        input_peak=float(np.max(np.abs(tau))) if finite else math.nan,
        steps=steps,
        seconds=time.perf_counter() - t0,
        bounds_only=bool(excess) and not rest,
    )


def _why(finite, ends, miss, lim, J, claimed, cost_error, err, tol, excess) -> str:
    if not finite:
        return "its trajectory is not finite"
    if not ends <= lim:
        return f"its trajectory does not join x0 to xf (miss {ends:.3g} > {lim:.3g})"
    if not (np.isfinite(miss) and miss <= lim):
        return (
            f"the segment-wise simulation of the full model misses the plan's states by "
            f"{miss:.3g} > {lim:.3g}"
        )
    if not cost_error * max(abs(J), 1e-12) <= tol * max(abs(J), 1e-12) + 2.0 * err:
        return f"its cost J = {claimed:.10g} differs from its sampled input's {J:.10g}"
    if excess:
        name, over = max(excess.items(), key=lambda kv: kv[1])
        return f"it exceeds {name} by {over:.3g} (relative) between its nodes"
    return ""


def verify(problem: Problem, plan: Plan, *, segments: int = 20, tol: float = 1e-6) -> Plan:
    """``plan`` judged by :func:`check_plan`: its success, message, residual and peaks set.

    Parameters
    ----------
    problem : Problem
        What the plan claims to solve.
    plan : Plan
        Any plan; one with ``success=False`` is returned unchanged.
    segments : int, default 20
        Segments of the replay.
    tol : float, default 1e-6
        As in :func:`check_plan`.

    Returns
    -------
    Plan
        On a pass, ``residual``, ``qb_peak``, ``input_peak`` and ``check_time_s`` from the
        check and the message naming the open-loop sensitivity; on a miss, ``success=False``,
        status ``CHECK_STATUS`` and the reason.
    """
    if not plan.success:
        return plan
    return judged(plan, check_plan(problem, plan, segments=segments, tol=tol))


def judged(plan: Plan, found: Check) -> Plan:
    """``plan`` with the verdict of ``found`` (see :func:`verify`).

    Parameters
    ----------
    plan : Plan
        The plan checked.
    found : Check
        What :func:`check_plan` found for it.

    Returns
    -------
    Plan
        As :func:`verify` returns it.
    """
    fields = {
        "check_time_s": plan.check_time_s + found.seconds,
        "residual": found.residual,
        "qb_peak": found.qb_peak,
        "input_peak": found.input_peak,
    }
    if found.why:
        fields.update(
            success=False,
            status=CHECK_STATUS,
            message=f"{plan.planner} plan fails the independent check: {found.why}",
        )
    else:
        miss = max(found.defect, float(np.max(np.abs(found.residual))))
        fields["message"] = (
            f"{plan.message}; verified segment-wise on the full dynamics (largest miss "
            f"{miss:.2g}; open-loop replay from x0 ends {found.sensitivity:.2g} from xf)"
        )
    return dataclasses.replace(plan, **fields)


def _mismatch(problem: Problem, plan: Plan) -> str:
    model = problem.model
    if plan.trajectory is None:
        return "it claims success but has no trajectory"
    if plan.system != model.name or dict(plan.params) != dict(model.params):
        return f"it was computed for {plan.system} {dict(plan.params)}, not this model"
    other = getattr(plan.trajectory, "model", model)  # its physical input is this model's
    if other is not model and (
        not isinstance(other, PDFModel)
        or other.name != model.name
        or dict(other.params) != dict(model.params)
    ):
        what = f"{other.name} {dict(other.params)}" if isinstance(other, PDFModel) else "no model"
        return f"its trajectory carries {what}, not this model"
    if not math.isclose(plan.T, problem.T, rel_tol=1e-12):
        return f"it lasts T = {plan.T:g} s, not the requested {problem.T:g} s"
    return ""


def _vec(v: np.ndarray) -> str:
    return ", ".join(f"{x:.6g}" for x in v)


def _false_claim(problem: Problem, plan: Plan) -> str:
    """What the plan's record says it solved, where that is not ``problem``, or "": its
    fields are what tables and a controller's target read, not only its trajectory."""
    for name in ("x0", "xf"):
        want = getattr(problem, name)
        try:
            claimed = np.asarray(getattr(plan, name), dtype=float)
        except (TypeError, ValueError):
            return f"its {name} is not four numbers: {getattr(plan, name)!r:.60}"
        if claimed.shape != (4,) or not np.allclose(claimed, want, rtol=1e-12, atol=1e-12):
            return f"it claims {name} = ({_vec(claimed.ravel())}), not the problem's ({_vec(want)})"
    try:
        shift = float(plan.shift)
    except (TypeError, ValueError):
        return f"its shift is not a number: {plan.shift!r:.60}"
    if not math.isclose(shift, problem.shift, rel_tol=1e-12, abs_tol=1e-12):
        return f"it claims shift = {shift:g}, not the problem's {problem.shift:g}"
    if plan.cost != problem.cost:
        return f"it claims the {plan.cost!r} cost, not the problem's {problem.cost!r}"
    return ""
