"""The paper's Beta-function planner (Section 2.2) as a one-parameter root finder on q_max.

The base follows eq. (15), ``q_b(t) = q_max P(t/T)`` with
``P(s) = 25 sqrt(5) s^2 (s - 1)^2 (2 s - 1)``, and ``u = q_b''``. Because the
fiber acceleration ``h(q_b, q_b', u)`` does not depend on ``q_f`` or ``q_f'``
(the PDF property), the fiber's final state is a plain integral::

    q_f(T)  = int_0^T (T - t) h(t; q_max) dt,      q_f'(T) = int_0^T h(t; q_max) dt

so the boundary value problem (17) + (22) collapses to one scalar equation
``q_f(T; q_max) = q_des``. It is evaluated by Gauss-Legendre quadrature (exact
to rounding for these analytic integrands), differentiated by CasADi's AD and
solved by a safeguarded Newton iteration started inside the bracket a response
table gives (:mod:`pdfbench.planning.rootfind`, written once as a CasADi Function).

The common call runs that Function and the independent check as C that CasADi
generates from them (``pdfbench.planning.native``); every plan the compiled call does
not finish, and every plan without a C compiler, has CasADi evaluate the same Functions.
"""

from __future__ import annotations

import dataclasses
import math
import time
import weakref
from collections import OrderedDict
from types import MappingProxyType

import casadi as ca
import numpy as np

from ..cache import compiled, shared, shared_function, shortcut
from ..models import Bound, PDFModel, pdf_model
from ..validation import boolean, integer, positive
from . import native, rootfind
from .check import check_final_state, checker
from .core import failed_plan
from .limits import MAX_SHIFT, T_RANGE, validate_problem, working_limit
from .plan import NO_BOUNDS, ZERO_STATE, Plan, rest_target, with_bounds
from .problem import Problem, candidate
from .rootfind import Table as _Table
from .rootfind import brent as _brent
from .rootfind import finite_side as _finite_side
from .rootfind import table_of as _table_of
from .shape import BetaInput, beta_base, beta_cost
from .status import CHECK_FAILED, CONVERGED, NO_ROOT, SYMMETRY_FAILED

_clock = time.perf_counter

__all__ = [
    "plan_beta",
    "fast_path",
    "fast_backend",
    "largest_reachable_shift",
    "residual_function",
    "response_table",
    "unreachable_message",
]

#: The Beta plan's input, as the independent check sees it.
BETA_INPUT = BetaInput()


class _BetaTrajectory:
    """The Beta plan's motion, evaluated on demand (fiber by quadrature on [0, t])."""

    __slots__ = ("model", "q_max", "T", "nodes")

    def __init__(self, model: PDFModel, q_max: float, T: float, nodes: int) -> None:
        self.model, self.q_max, self.T, self.nodes = model, q_max, T, nodes

    def __repr__(self) -> str:
        return f"_BetaTrajectory(model={self.model.name!r}, q_max={self.q_max!r}, T={self.T!r})"

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qb, dqb, u = beta_base(t / self.T, self.q_max, self.T)
        fn = shared(self.model, _fiber_at, self.nodes)
        qf, dqf = fn.map(t.size)(self.q_max, self.T, t.reshape(1, -1))
        x = np.column_stack([qf.full().ravel(), dqf.full().ravel(), qb, dqb])
        return x, u


def _nodes(n: int) -> tuple[np.ndarray, np.ndarray]:
    xs, ws = np.polynomial.legendre.leggauss(n)
    return 0.5 * (xs + 1.0), 0.5 * ws


def _h_at(model: PDFModel, qm: ca.SX, T: ca.SX, s: np.ndarray | ca.SX) -> ca.SX:
    """Fiber acceleration along the Beta plan at normalised times s (row)."""
    n = s.size if isinstance(s, np.ndarray) else s.numel()
    return model.fiber_acc.map(n)(*beta_base(s, qm, T))


def residual_function(model: PDFModel, nodes: int = 32) -> Bound:
    """The residual ``(q_max, T) -> (q_f(T), q_f'(T), d q_f(T) / d q_max)``.

    Parameters
    ----------
    model : PDFModel
        The system.
    nodes : int, default 32
        Gauss-Legendre nodes of the quadrature.

    Returns
    -------
    pdfbench.models.Bound
        The system's residual ``(q_max, T, p)``, built once per (system, nodes), with this
        model's parameters bound.
    """
    return shared(model, _build_residual, nodes)


def _build_residual(model: PDFModel, nodes: int) -> ca.Function:
    qm, T = ca.SX.sym("q_max"), ca.SX.sym("T")
    s, w = _nodes(nodes)
    hq = _h_at(model, qm, T, s)
    qfT = T**2 * ca.dot(ca.DM(w * (1.0 - s)), hq.T)
    dqfT = T * ca.dot(ca.DM(w), hq.T)
    return ca.Function(
        "beta_residual",
        [qm, T, model.pvec],
        [qfT, dqfT, ca.jacobian(qfT, qm)],
        ["q_max", "T", "p"],
        ["q_f_T", "dq_f_T", "dqfT_dqmax"],
    )


def _fiber_at(model: PDFModel, nodes: int) -> ca.Function:
    """(q_max, T, t) -> (q_f(t), q_f'(t)) by quadrature on [0, t]."""
    qm, T, t = ca.SX.sym("q_max"), ca.SX.sym("T"), ca.SX.sym("t")
    sg, w = _nodes(nodes)
    s = ca.DM(sg).T * (t / T)
    hq = _h_at(model, qm, T, s)
    qf = t**2 * ca.dot(ca.DM(w * (1.0 - sg)), hq.T)
    dqf = t * ca.dot(ca.DM(w), hq.T)
    return ca.Function("beta_fiber_at", [qm, T, t, model.pvec], [qf, dqf])


def _speed_scale(model: PDFModel, nodes: int, q_max: float, T: float) -> tuple[float, str]:
    """Scale of the plan's velocities, max(T int |q_f''| ds, max |q_b'|), and its unit."""
    fiber = float(shared(model, _build_speed, nodes)(q_max, T))
    base = abs(q_max) / T * _PEAK_DP
    return (fiber, model.coord_units[0]) if fiber >= base else (base, model.coord_units[1])


def _build_speed(model: PDFModel, nodes: int) -> ca.Function:
    qm, T = ca.SX.sym("q_max"), ca.SX.sym("T")
    s, w = _nodes(nodes)
    return ca.Function(
        "beta_speed",
        [qm, T, model.pvec],
        [T * ca.dot(ca.DM(w), ca.fabs(_h_at(model, qm, T, s)).T)],
    )


#: max |P'(s)| of the Beta shape on [0, 1].
_PEAK_DP = float(np.max(np.abs(beta_base(np.linspace(0.0, 1.0, 2001), 1.0, 1.0)[1])))


def _scan_fn(model: PDFModel, nodes: int, n: int) -> Bound:
    return residual_function(model, nodes).map(n)


def _scan(model: PDFModel, nodes: int, q: np.ndarray, T: float) -> np.ndarray:
    """q_f(T) at many q_max values in one vectorised call."""
    return _scan_fn(model, nodes, q.size)(q.reshape(1, -1), T)[0].full().ravel()


_EPS = float(np.finfo(float).eps)


def plan_beta(
    model: PDFModel,
    shift: float,
    T: float = 10.0,
    *,
    qb_bound: float | None = None,
    verbose: bool = False,
    nodes: int = 32,
    verify: bool = True,
    check_steps: int = 250,
    check_tol: float = 1e-6,
) -> Plan:
    """Plan a rest-to-rest motion with the Beta-function base trajectory (eq. 15).

    Parameters
    ----------
    model : PDFModel
        The system.
    shift : float
        Desired fiber displacement q_des [fiber unit]; negative and zero allowed.
    T : float, default 10.0
        Duration [s].
    qb_bound : float, optional
        Upper bound on |q_b| [rad]. The search for q_max never goes past it, nor past the
        model's singular limit :attr:`PDFModel.qb_singular`, nor past pi.
    verbose : bool, default False
        Accepted as every planner's shared option; the Beta planner runs no iterative
        solver with a log, so there is nothing to show.
    nodes : int, default 32
        Gauss-Legendre nodes of the quadrature of q_f(T) (about 1e-13 relative at 20pi on
        the cart-pole; a failed check retries with 4x the nodes, up to 1024).
    verify : bool, default True
        Run the independent forward simulation. With False, ``success`` reflects the root
        finder alone, ``residual`` is NaN and the message says the plan is unverified.
    check_steps : int, default 250
        RK4 steps of the independent simulation of the full model (6) (error about 1e-6
        at 20pi on the cart-pole, against a tolerance of 6e-5). A failed check is repeated
        with 4x the steps, up to 4000, before the plan is declared failed, so that the
        check's own discretisation never fails a good plan.
    check_tol : float, default 1e-6
        The plan succeeds if ``max|x_sim(T) - x_target| <= check_tol * max(1, |shift|)``.

    Returns
    -------
    Plan
        ``planner="beta"``; ``q_max`` is the amplitude (note ``q_b(t_max) = -q_max``:
        eq. (15) as printed has its extremum of -q_max at t_max of eq. (14)).

    Raises
    ------
    InputError
        Bad arguments (a ValueError): non-finite or huge shift, T outside ``T_RANGE``,
        bad bound or counts.
    InputTypeError
        An argument of the wrong type (a TypeError and a ValueError), e.g. a system name
        instead of a model.

    Notes
    -----
    The root search is one CasADi Function (:func:`pdfbench.planning.rootfind.root_function`)
    and so is the check with its pass rule. With the default ``nodes`` and ``check_steps``
    they run as C that CasADi generates from them, compiled once per system into the user
    cache (``pdfbench.planning.native``) where a C compiler exists; otherwise, and for
    whatever the compiled call does not finish (an unreachable shift, a failed check,
    Brent's method), CasADi evaluates the same Functions. Both give the same plan bit for
    bit (checked on 1,692 plans of the six systems, ``residual`` included).
    :func:`fast_backend` says which path a model gets.
    """
    if (
        type(model) is PDFModel
        and type(shift) is float
        and type(T) is float
        and type(check_tol) is float
        and nodes == native.FAST_NODES
        and check_steps == native.FAST_STEPS
        and type(nodes) is int
        and type(check_steps) is int
        and (verify is True or verify is False)
        and (verbose is False or verbose is True)
        and -MAX_SHIFT <= shift <= MAX_SHIFT
        and _T_LO <= T <= _T_HI
        and 0.0 < check_tol < math.inf
    ):  # the common call, validated without the general checks (which it would pass)
        plan = _fast_call(model, shift, T, qb_bound, verify, check_tol)
        if plan is not None:
            return plan
        tried = True
    else:
        tried = False
    pdf_model(model)
    shift, T = validate_problem(shift, T)
    qlim, why = working_limit(model, qb_bound)
    boolean(verbose, "verbose")
    verify = boolean(verify, "verify")
    nodes = integer(nodes, "nodes", 8, 1024)
    check_steps = integer(check_steps, "check_steps", 10, 4000)
    check_tol = positive(check_tol, "check_tol")
    if not tried and nodes == native.FAST_NODES and check_steps == native.FAST_STEPS:
        plan = _fast_call(model, shift, T, qb_bound, verify, check_tol)  # numpy floats, ...
        if plan is not None:
            return plan

    plan = _attempt(model, shift, T, qlim, why, nodes, verify, check_steps, check_tol)
    # The quadrature converges exponentially while 1/cos-type singular terms stay far away;
    # close to the singular limit it needs more nodes, so a failed check buys a finer one.
    # SYMMETRY_FAILED is not retried: condition (19) fails, no quadrature mends the plan.
    while verify and not plan.success and plan.status == CHECK_FAILED and plan.n_grid < 1024:
        finer = _attempt(
            model, shift, T, qlim, why, min(4 * plan.n_grid, 1024), verify, check_steps, check_tol
        )
        elapsed = plan.solve_time_s + plan.check_time_s
        plan = dataclasses.replace(finer, solve_time_s=finer.solve_time_s + elapsed)
    return with_bounds(plan, qb_bound=None if qb_bound is None else float(qb_bound))


def _fast_call(model, shift, T, qb_bound, verify, check_tol) -> Plan | None:
    """The plan from the compiled path, or None where it does not decide (or there is none)."""
    fast = _FAST.get(model) or fast_path(model)
    if type(fast) is str:
        return None
    qlim = fast.limit[0] if qb_bound is None else working_limit(model, qb_bound)[0]
    plan = _fast_plan(fast, model, shift, T, qlim, verify, check_tol)
    if plan is not None and qb_bound is not None:  # set in place: the plan is new, not shared
        plan.__dict__["bounds"] = MappingProxyType({"qb_bound": float(qb_bound)})
    return plan


_T_LO, _T_HI = T_RANGE
#: The structural failure no finer quadrature mends, as its message names it.
_STRUCTURAL = "the symmetry condition (19) does not hold"
_DISC = f"Beta shape eq. (15), {native.FAST_NODES}-node Gauss-Legendre"
_VERIFIED = "converged; rest-to-rest verified by independent simulation"
_UNVERIFIED = "converged (unverified: verify=False)"
_NO_RESIDUAL = np.full(4, math.nan)
_NO_RESIDUAL.flags.writeable = False


def _build_fast(model: PDFModel, nodes: int) -> native.FastBeta | str:
    fast = native.build(model, shared_function(model.system, _build_residual, nodes))
    if not isinstance(fast, str):
        fast.limit = working_limit(model, None)
        fast.templates = _templates(model, nodes)
    return fast


#: model -> its fast path: a lookup cheaper than the general cache's, emptied with it.
_FAST: weakref.WeakKeyDictionary = shortcut(weakref.WeakKeyDictionary())


def fast_path(model: PDFModel) -> native.FastBeta | str:
    """The compiled fast path of ``model`` (built or loaded once per process), or why not.

    Parameters
    ----------
    model : PDFModel
        The system.

    Returns
    -------
    pdfbench.planning.native.FastBeta or str
        The loaded library, or the reason :func:`plan_beta` uses its CasADi path.
    """
    fast = compiled(pdf_model(model), _build_fast, native.FAST_NODES)
    _FAST[model] = fast
    return fast


def fast_backend(model: PDFModel) -> str:
    """Which path :func:`plan_beta` takes for ``model`` with default options, and why.

    Parameters
    ----------
    model : PDFModel
        The system.

    Returns
    -------
    str
        ``"compiled: LIBRARY"`` (the C fast path, ``pdfbench.planning.native``) or
        ``"casadi: REASON"`` (the reference path, e.g. no C compiler, PDFBENCH_NO_COMPILE).
        Options other than the defaults of ``nodes`` and ``check_steps``, and plans the
        driver hands back (unreachable shifts, failed checks), use the CasADi path anyway.
    """
    fast = fast_path(model)
    return f"casadi: {fast}" if isinstance(fast, str) else f"compiled: {fast.path}"


def _fast_table(fast: native.FastBeta, T: float, qlim: float, past: int = 0) -> tuple:
    """The packed response table of (T, qlim) for the compiled root search, or a leading part.

    A new (T, qlim) gets the first ``_PREFIX`` points of each side; a part of more than
    ``past`` points (``past`` the size of one a plan was beyond the reach of) has twice as
    many intervals, at most the whole table, and scans only the points it adds
    (:func:`_extended`). The bracket the search finds on a part is
    the one it finds on the whole table whenever the part holds it, since the running
    maxima of a part are prefixes of the whole table's; where it does not, the search
    hands the plan back and :func:`_fast_plan` asks for more. A new parameter set or
    duration scans about twice the points its plan's ``|q_max|`` needs (at least a
    sixteenth of the table), never a point twice.
    """
    key = (T, qlim)
    hit = fast.tables.get(key)
    if hit is None or hit[1] <= past:
        n = _PREFIX if past == 0 else min(2 * (past - 1), _TABLE_POINTS)
        g = _UNIT[: n + 1] * qlim * (1.0 - 1e-9)
        packed = _extended(fast, T, g, None if hit is None else hit[2])
        hit = fast.tables[key] = (fast.root(packed), g.size, packed)
        fast.tables.move_to_end(key)
        if len(fast.tables) > _TABLE_CACHE:
            fast.tables.popitem(last=False)
    return hit


def _extended(fast: native.FastBeta, T: float, g: np.ndarray, part: np.ndarray | None):
    """The packed table on the grid ``g``, scanning only the points ``part`` (a packed
    table on a leading part of ``g``) does not hold: a point's values do not depend on the
    scan that computes them, so the table is the one a whole scan gives, bit for bit."""
    m = 0 if part is None else part.size // rootfind.ROWS
    new = g[m:] if m else g[1:]
    vals, der = fast.scan(np.concatenate([-new[::-1], [0.0] * (m == 0), new]), T)
    k = new.size
    if m == 0:
        whole = rootfind.table_of(g, vals, der)
        rows = whole.vpos, whole.vneg, whole.dpos, whole.dneg
    else:
        old = part.reshape(rootfind.ROWS, m)
        fresh = vals[k:], vals[k - 1 :: -1], der[k:], -der[k - 1 :: -1]
        rows = [np.concatenate([old[1 + i], fresh[i]]) for i in range(4)]
    return rootfind.pack_table(g, *rows)


def _whole_table(fast: native.FastBeta, T: float, qlim: float) -> tuple:
    """The whole packed response table of (T, qlim) (see :func:`_fast_table`)."""
    return _fast_table(fast, T, qlim, past=_TABLE_POINTS)


#: Plan's fields; a plan the fast path builds in place must set exactly these.
_PLAN_FIELDS = frozenset(f.name for f in dataclasses.fields(Plan))
#: Plan keeps its fields in __dict__ (no slots) and its __post_init__ only fills the
#: rest-to-rest x0 and xf, so the fast path may set every field directly (x0 and xf
#: included): the frozen dataclass __init__ costs 2.5 us of the 5 us budget of a plan.
_DIRECT = not hasattr(Plan, "__slots__")


_NEW = object.__new__


def _templates(model: PDFModel, nodes: int) -> tuple[dict, dict]:
    """The fields every fast verified / unverified plan of ``model`` shares."""
    common = {
        "success": True,
        "planner": "beta",
        "system": model.name,
        "status": CONVERGED,
        "n_grid": nodes,
        "discretisation": _DISC,
        "params": model.params,
        "x0": ZERO_STATE,
        "cost": "effort",
        "bounds": NO_BOUNDS,
    }
    return {**common, "message": _VERIFIED}, {**common, "message": _UNVERIFIED}


def _fast_plan(fast, model, shift, T, qlim, verify, check_tol) -> Plan | None:
    """The plan from the compiled functions, or None where the reference path must decide."""
    hit = fast.tables.get((T, qlim)) or _fast_table(fast, T, qlim)
    x, out = fast.x, fast.root_out
    with fast.lock:  # one set of buffers per system: the calls and their reads, one thread
        x[0], x[1] = shift, T
        while True:
            t0 = _clock()
            hit[0]()
            t_solve = _clock() - t0
            flag, q, it = out[:3]
            if flag != 2.0 or hit[1] > _TABLE_POINTS:  # not beyond the reach of a part
                break
            hit = _fast_table(fast, T, qlim, past=hit[1])
        if flag != 0.0:  # unreachable, no slope, or Brent's method: the reference path
            return None
        t_check = 0.0
        if verify:
            x[2], x[3] = check_tol, q
            t1 = _clock()
            fast.verdict()
            t_check = _clock() - t1
            good, r0, r1, r2, r3, qb_peak, in_peak = fast.verdict_out[:]
            if not good:  # the reference path's check repeats it with finer steps
                return None
    if verify:
        residual = np.array((r0, r1, r2, r3))
        residual.flags.writeable = False  # as Plan keeps its arrays
    else:
        residual, qb_peak, in_peak = _NO_RESIDUAL, abs(q), math.nan  # read-only: shared
    if _DIRECT:  # the fields set in place (see _DIRECT)
        plan = _NEW(Plan)
        fields = plan.__dict__
        fields.update(fast.templates[0 if verify else 1])
    else:
        fields = fast.templates[0 if verify else 1].copy()
    fields["shift"] = shift
    fields["xf"] = rest_target(shift)
    fields["T"] = T
    fields["J"] = beta_cost(q, T)
    fields["q_max"] = q
    fields["solve_time_s"] = t_solve
    fields["check_time_s"] = t_check
    fields["residual"] = residual
    fields["iterations"] = int(it)
    fields["qb_peak"] = qb_peak
    fields["input_peak"] = in_peak
    fields["trajectory"] = _BetaTrajectory(model, q, T, native.FAST_NODES)
    return plan if _DIRECT else Plan(**fields)


def _attempt(model, shift, T, qlim, why, nodes, verify, check_steps, check_tol) -> Plan:
    # Compile (once per model) before the clock starts: solve_time_s measures solving only.
    fn = residual_function(model, nodes)
    _scan_fn(model, nodes, 2 * _TABLE_POINTS + 1)
    root_function(model, nodes, _TABLE_POINTS + 1)
    t0 = time.perf_counter()

    def res(q: float) -> tuple[float, float, float]:
        a, b, c = fn(q, T)
        return float(a), float(b), float(c)

    q_max, iters, ok, msg = _solve_q_max(model, nodes, res, shift, T, qlim, why)
    solve_time = time.perf_counter() - t0
    if callable(msg):  # the explanation of a refusal is not part of solving
        msg = msg()
    problem = Problem(model, T, shift=shift)  # its bound is with_bounds's, in plan_beta
    disc = f"Beta shape eq. (15), {nodes}-node Gauss-Legendre"
    base = dict(n_grid=nodes, discretisation=disc, solve_time_s=solve_time, iterations=iters)
    if not ok:
        return failed_plan(problem, "beta", NO_ROOT, msg, q_max=math.nan, **base)
    traj = _BetaTrajectory(model, q_max, T, nodes)
    base.update(q_max=q_max, status=CONVERGED)
    if not verify:
        return candidate(
            problem, "beta", traj, beta_cost(q_max, T), message=_UNVERIFIED, qb_peak=abs(q_max),
            **base,
        )  # fmt: skip
    tol = check_tol * max(1.0, abs(shift))
    good, residual, qb_peak, in_peak, check_time = _check(model, shift, T, q_max, check_steps, tol)
    if good:
        message = _VERIFIED
    else:
        message, structural = _miss_message(
            model, nodes, res, shift, T, q_max, residual, tol, qlim, why
        )
        base["status"] = SYMMETRY_FAILED if structural else CHECK_FAILED
    return candidate(
        problem, "beta", traj, beta_cost(q_max, T), success=good, message=message,
        check_time_s=check_time, residual=residual, qb_peak=qb_peak, input_peak=in_peak,
        **base,
    )  # fmt: skip


def _check(model, shift, T, q_max, check_steps, tol):
    """The independent RK4 simulation of the Beta plan, repeated with 4x the steps (up to
    4000) while it misses, so that its own discretisation never fails a good plan.

    Returns
    -------
    good : bool
        ``max|x_sim(T) - x_target| <= tol``.
    residual : ndarray, shape (4,)
    qb_peak, in_peak : float
    check_time : float
        Seconds of all the simulations (compiling excluded).
    """
    checker(model, BETA_INPUT, "rk4", check_steps)
    t1 = time.perf_counter()
    steps = check_steps
    while True:
        xT, qb_peak, in_peak = check_final_state(
            model, BETA_INPUT, np.array([q_max, T]), T, "rk4", steps
        )
        residual = xT - np.array([shift, 0.0, 0.0, 0.0])
        good = bool(np.all(np.isfinite(residual)) and np.max(np.abs(residual)) <= tol)
        if good or steps >= 4000:
            break
        steps = min(4 * steps, 4000)
    return good, residual, qb_peak, in_peak, time.perf_counter() - t1


def _miss_message(model, nodes, res, shift, T, q_max, residual, tol, qlim, why):
    """Why a root failed the independent check: overflow, condition (19), rounding, limit.

    Returns
    -------
    message : str
        One line.
    structural : bool
        The final fiber velocity says condition (19) fails (:data:`SYMMETRY_FAILED`).
    """
    _, dqfT, _ = res(q_max)
    speed, vunit = _speed_scale(model, nodes, q_max, T)
    # What double precision can resolve at that speed: rounding in the velocities,
    # accumulated over the check's steps, is about 1e3 eps times their scale (measured
    # on the cart-pole from T = 1e-9 s to 1e-6 s: 1.1e3 to 1.2e3 eps).
    floor = 1e3 * _EPS * speed
    message = (
        f"q_max = {q_max:.6g} rad found, but the independent simulation misses the target "
        f"by {np.max(np.abs(residual)):.3g} > {tol:.3g}"
    )
    structural = bool(np.all(np.isfinite(residual)) and abs(dqfT) > max(tol, 1e-9 * speed))
    if not np.all(np.isfinite(residual)):
        message += " (the simulation left the representable range)"
    elif structural:
        message += f"; the final fiber velocity is {dqfT:.3g}, so {_STRUCTURAL} for this system"
    elif floor > tol:
        message += (
            f": the requested motion is too fast to represent (rounding): velocities reach "
            f"about {speed:.3g} {vunit}/s in T = {T:g} s, so double-precision rounding "
            f"(about {floor:.2g}) is above the tolerance; use a longer T"
        )
    elif abs(q_max) > 0.9 * qlim:
        message += f" (|q_max| is close to {why})"
    return message, structural


_TABLE_POINTS = 256  # q_max grid of the cached response table, per side
_TABLE_CACHE = 64  # response tables (durations T) kept per model
_PREFIX = 16  # points per side a new compiled table starts with (_fast_table)
_UNIT = np.linspace(0.0, 1.0, _TABLE_POINTS + 1)  # the table's grid, in units of its limit
_UNIT.flags.writeable = False


def response_table(model: PDFModel, nodes: int, T: float, qlim: float) -> _Table:
    """q_f(T; q) on a grid of q in [-qlim, qlim], cached per (model, T, limit).

    q_f(T; q) does not depend on the requested shift, so one vectorised evaluation per T
    brackets the smallest root for every shift, names the largest reachable shift, and
    gives Newton a start inside its basin.

    Parameters
    ----------
    model : PDFModel
        The system.
    nodes : int
        Quadrature nodes.
    T : float
        Duration [s].
    qlim : float
        Working limit on |q_max| [rad].

    Returns
    -------
    _Table
        Grid of |q| >= 0, values and derivatives on both sides.
    """
    tables = compiled(model, _tables, nodes)
    key = (T, qlim)
    tab = tables.get(key)
    if tab is None:
        g = np.linspace(0.0, 1.0, _TABLE_POINTS + 1) * qlim * (1.0 - 1e-9)
        qs = np.concatenate([-g[:0:-1], g])
        out = _scan_fn(model, nodes, qs.size)(qs.reshape(1, -1), T)
        tab = tables[key] = _table_of(g, out[0].full().ravel(), out[2].full().ravel())
        if len(tables) > _TABLE_CACHE:
            tables.popitem(last=False)
    return tab


def _tables(model: PDFModel, nodes: int) -> OrderedDict:
    return OrderedDict()


def _side(tab: _Table, shift: float) -> float | None:
    """The side of q_max the planner searches: the one the response near 0 gives ``shift``.

    None if the table has no finite, nonzero response near q_max = 0.
    """
    slope = tab.vpos[1]
    if slope == 0.0 or not math.isfinite(slope):
        return None
    return 1.0 if slope * shift > 0 else -1.0


def _reach(tab: _Table, side: float, shift_sign: float) -> float:
    """The largest shift_sign * q_f(T; side * a) on the planner's own table (its exact
    refusal threshold), or -inf if none is finite."""
    return float(np.max(_finite_side(tab.vpos if side > 0 else tab.vneg, shift_sign)))


def _out_of_range(model: PDFModel, T: float, tab: _Table) -> str:
    """Message for a response table that is not finite near q_max = 0 (overflow)."""
    v = tab.vpos[1]
    params = ", ".join(f"{k} = {val:g}" for k, val in model.params.items())
    return (
        f"the numbers are out of the representable range: q_f(T) evaluates to {v!r} already "
        f"at |q_max| = {tab.g[1]:.3g} rad with T = {T:g} s"
        + (f" and {params}" if params else "")
        + " (double-precision overflow); use values of ordinary magnitude"
    )


def _solve_q_max(model, nodes, res, shift, T, qlim, why):
    """Root of smallest |q_max| in (-qlim, qlim) with q_f(T; q_max) = shift.

    Both signs are searched: the root is the first crossing of the response table on
    either side, the smaller in |q_max|. The shift is refused exactly when it exceeds the
    table's reach on both sides, the figure ``unreachable_message`` quotes. Returns
    (q_max, iterations, ok, message); the message of an unreachable shift is a callable
    that builds it.
    """
    if shift == 0.0:
        return 0.0, 0, True, ""
    tab = response_table(model, nodes, T, qlim)
    g = tab.g
    if not math.isfinite(tab.vpos[1]):
        return math.nan, 0, False, _out_of_range(model, T, tab)
    root = root_function(model, nodes, g.size)
    flag, q, it, qlo, qhi = (float(v) for v in root(shift, T, tab.packed_dm))
    if flag == 1.0:
        return math.nan, 0, False, "the model gives no fiber motion (d q_f(T)/d q_max = 0)"
    if flag == 2.0:  # the message, called after the clock stops, builds finer tables
        return math.nan, 0, False, lambda: unreachable_message(model, nodes, shift, T, qlim, why)
    if flag == 0.0:
        return q, int(it), True, ""
    return _brent(res, shift, qlo, qhi, int(it))


def root_function(model: PDFModel, nodes: int, m: int, k: int = 1) -> Bound:
    """The root search of :func:`pdfbench.planning.rootfind.root_function`, for a system.

    Parameters
    ----------
    model : PDFModel
        The system.
    nodes : int
        Quadrature nodes of its residual.
    m : int
        Points per row of the response table.
    k : int, default 1
        Shifts per call (a row of them).

    Returns
    -------
    pdfbench.models.Bound
        ``(shift, T, packed table) -> (flag, q_max, iterations, lo, hi)``, built once per
        (system, nodes, m, k), with this model's parameters bound.
    """
    return shared(model, _build_root, nodes, m, k)


def verdict(model: PDFModel, steps: int) -> Bound:
    """The independent check of a Beta plan with its pass rule, for a system.

    Parameters
    ----------
    model : PDFModel
        The system.
    steps : int
        RK4 steps of the check.

    Returns
    -------
    pdfbench.models.Bound
        :func:`pdfbench.planning.rootfind.verdict_function` on the RK4 checker:
        ``(q_max, T, shift, check_tol) -> (good, residual, qb_peak, input_peak)``.
    """
    return shared(model, _build_verdict, steps)


def _build_verdict(model: PDFModel, steps: int) -> ca.Function:
    check = checker(model, BETA_INPUT, "rk4", steps).fn
    return rootfind.verdict_function(check, model.pvec.numel())


def _build_root(model: PDFModel, nodes: int, m: int, k: int) -> ca.Function:
    return rootfind.root_function(shared(model, _build_residual, nodes).fn, m, k)


def _chain_reach(model, nodes, T, qlim, side, shift_sign) -> float:
    """The smallest table reach over the quadratures plan_beta's retries use from ``nodes``.

    A coarse quadrature can overestimate q_f(T) next to its maximum; the retry with 4x the
    nodes then refuses what the coarse table bracketed. The sequence stops early once two
    successive reaches agree to 1e-10 (the quadrature has converged there).
    """
    m = nodes
    best = prev = _reach(response_table(model, m, T, qlim), side, shift_sign)
    while m < 1024:
        m *= 4
        r = _reach(response_table(model, m, T, qlim), side, shift_sign)
        best = min(best, r)
        if abs(r - prev) <= 1e-10 * max(1.0, abs(r)):
            break
        prev = r
    return best


def _toward_zero(x: float, digits: int = 6) -> str:
    """``x`` to ``digits`` significant digits, rounded towards zero: a quoted reach must be
    reachable itself, so it is never rounded up past the real one."""
    if x == 0.0 or not math.isfinite(x):
        return f"{x:g}"
    text = f"{x:.{digits}g}"
    if abs(float(text)) > abs(x):
        e = math.floor(math.log10(abs(x))) - digits + 1
        mant = math.trunc(x / 10.0**e)
        text = f"{mant * 10.0**e:.{digits}g}"
        if abs(float(text)) > abs(x):  # the product rounded up: one unit less
            text = f"{(mant - math.copysign(1, mant)) * 10.0**e:.{digits}g}"
    return text


def largest_reachable_shift(
    model: PDFModel, T: float = 10.0, *, qb_bound: float | None = None, nodes: int = 32
) -> float:
    """The largest positive shift :func:`plan_beta` reaches in ``T`` within its working limit.

    Parameters
    ----------
    model : PDFModel
        The system.
    T : float, default 10.0
        Duration [s].
    qb_bound : float, optional
        Bound on |q_b| [rad], as in :func:`plan_beta`.
    nodes : int, default 32
        Quadrature nodes of the planner.

    Returns
    -------
    float
        The planner's own refusal threshold (see ``unreachable_message``), NaN if the
        model gives no fiber motion.
    """
    _, T = validate_problem(0.0, T)
    qlim, _ = working_limit(model, qb_bound)
    if _side(response_table(model, nodes, T, qlim), 1.0) is None:
        return math.nan
    return max(max(_chain_reach(model, nodes, T, qlim, side, 1.0) for side in (1, -1)), 0.0)


def unreachable_message(model, nodes, shift, T, qlim, why) -> str:
    """The message of an unreachable shift, naming the limit and the largest reachable shift.

    The reach quoted is the planner's own refusal threshold: the largest value of
    ``sign(shift) q_f(T; q_max)`` on its response table (same grid, the side of q_max it
    searches, both signs), taken with every quadrature :func:`plan_beta` may retry with (``nodes``,
    4x, 16x, ... past 1024) and the smallest of them, so that every shift up to it is
    bracketed by each attempt and a larger one is refused. It is rounded towards zero.

    Parameters
    ----------
    model : PDFModel
        The system.
    nodes : int
        Quadrature nodes of the planner.
    shift, T : float
        The request.
    qlim : float
        Working limit [rad].
    why : str
        What sets it.

    Returns
    -------
    str
        One line.
    """
    tab = response_table(model, nodes, T, qlim)
    unit = model.coord_units[0]
    sgn = _side(tab, shift)
    if sgn is None:
        return "the model gives no fiber motion (d q_f(T)/d q_max = 0)"
    ssg = math.copysign(1.0, shift)
    vals = np.concatenate([tab.vpos, tab.vneg])
    reach = max(_chain_reach(model, nodes, T, qlim, side, ssg) for side in (1, -1))
    msg = (
        f"shift {shift:.6g} {unit} is not reachable with T = {T:g} s: the Beta plan would "
        f"need |q_max| past {why}; the largest shift reachable with this T is "
        f"{_toward_zero(ssg * max(reach, 0.0))} {unit}"
    )
    bad = ~np.isfinite(vals)
    if bad.any():
        msg += (
            f" (beyond |q_max| = {tab.g[int(np.argmax(bad))]:.3g} rad q_f(T) is out of the "
            "representable range)"
        )
    return msg
