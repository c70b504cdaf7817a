"""The paper's Beta-function planner (Section 2.2) as a one-parameter root finder on q_max.

The base follows eq. (15), ``q_b(t) = q_max P(t/T)`` with
``P(s) = 25 sqrt(5) s^2 (s - 1)^2 (2 s - 1)``, and ``u = q_b''``. Because the
fiber acceleration ``h(q_b, q_b', u)`` does not depend on ``q_f`` or ``q_f'``
(the PDF property), the fiber's final state is a plain integral::

    q_f(T)  = int_0^T (T - t) h(t; q_max) dt,      q_f'(T) = int_0^T h(t; q_max) dt

so the boundary value problem (17) + (22) collapses to one scalar equation
``q_f(T; q_max) = q_des``. It is evaluated by Gauss-Legendre quadrature (exact
to rounding for these analytic integrands), differentiated by CasADi's AD and
solved by a safeguarded Newton iteration started from the linearised model's
closed-form answer.

The common call runs all of that and the independent check in compiled C
(``pdfbench.planning.native``); this module keeps the reference CasADi path, which
every plan the C driver hands back and every plan without a C compiler takes.
"""

from __future__ import annotations

import dataclasses
import math
import time
import weakref
from collections import OrderedDict
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..cache import compiled, shared, shortcut
from ..models import Bound, PDFModel, pdf_model
from ..validation import boolean, integer, positive
from . import native
from .check import check_final_state, checker
from .limits import MAX_SHIFT, T_RANGE, validate_problem, working_limit
from .plan import ZERO_STATE, Plan, rest_target
from .shape import BetaInput, beta_base, beta_cost
from .status import CHECK_FAILED, CONVERGED, NO_ROOT, SYMMETRY_FAILED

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


def _hybrid_newton(res, shift, lo, hi, q, tol, maxit):
    """Newton on r(q) = q_f(T; q) - shift, safeguarded by bisection inside (lo, hi).

    ``r(lo)`` has the sign of ``r(0) = -shift`` and ``r(hi)`` the other one (a bracket from
    the response table, computed with the same quadrature). Every iteration keeps a sign
    bracket; a Newton step that leaves it, is not finite or does not at least halve the
    previous step is replaced by bisection, so the bracket shrinks geometrically. The
    iteration converges when ``|r| <= tol`` or when the bracket has collapsed to a few
    units in the last place: the root is then located to rounding, and ``|r|`` is as
    small as the quadrature's own rounding allows (the independent check still verifies
    the plan). Returns ``(q, iterations, converged)``.
    """
    s0 = -math.copysign(1.0, shift)
    step_old = abs(hi - lo)
    for it in range(1, maxit + 1):
        qfT, _, dr = res(q)
        r = qfT - shift
        if abs(r) <= tol:
            return q, it, True
        if not math.isfinite(r):
            hi = q  # past the root's side we can trust: shrink towards lo
        elif math.copysign(1.0, r) == s0:
            lo = q
        else:
            hi = q
        a, b = min(lo, hi), max(lo, hi)
        if b - a <= 4.0 * _EPS * max(abs(a), abs(b), 1e-300):
            return q, it, math.isfinite(r)
        qn = q - r / dr if dr != 0.0 and math.isfinite(r) else math.nan
        if not (math.isfinite(qn) and a < qn < b) or abs(qn - q) > 0.5 * step_old:
            qn = 0.5 * (a + b)
        step_old = abs(qn - q)
        if qn == q:  # no representable point left between q and the other end
            return q, it, math.isfinite(r)
        q = qn
    return q, maxit, False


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
    With the default ``nodes`` and ``check_steps`` the plan runs in compiled C where a C
    compiler exists (``pdfbench.planning.native``: the same bracket, Newton iteration and
    RK4 check, generated by CasADi and compiled once per model into the user cache), with
    the same result as the CasADi path to rounding (on the machine it was developed on,
    q_max and J bit for bit and the check's residual to 1e-17 absolute).
    Whatever the C driver does not finish (an unreachable shift, a failed check, Brent's
    method) runs on the CasADi path, as does every plan where no compiler exists or
    ``PDFBENCH_NO_COMPILE=1``; :func:`fast_backend` says which path a model gets.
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
        fast = _FAST.get(model) or fast_path(model)
        if type(fast) is not str:
            qlim = fast.limit[0] if qb_bound is None else working_limit(model, qb_bound)[0]
            plan = _fast_plan(fast, model, shift, T, qlim, verify, check_tol)
            if plan is not None:
                return plan
    pdf_model(model)
    shift, T = validate_problem(shift, T)
    qlim, why = working_limit(model, qb_bound)
    boolean(verbose, "verbose")
    verify = boolean(verify, "verify")
    nodes = integer(nodes, "nodes", 8, 1024)
    check_steps = integer(check_steps, "check_steps", 10, 4000)
    check_tol = positive(check_tol, "check_tol")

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
    fast = native.build(model, residual_function(model, nodes))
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
    """The packed response table of (T, qlim) for the C driver, or a leading part of it.

    A new (T, qlim) gets the first ``_PREFIX`` points of each side; a part of more than
    ``past`` points (``past`` the size of one the driver handed a plan back on) has 4x as
    many intervals, at most the whole table. The bracket the driver finds on a part is
    the one it finds on the whole table whenever the part holds it, since the running
    maxima of a part are prefixes of the whole table's; where it does not, the driver
    hands the plan back and :func:`_fast_plan` asks for more. Most plans need a sixteenth
    of the table (|q_max| within a sixteenth of the working limit), so a new parameter
    set costs that much.
    """
    key = (T, qlim)
    hit = fast.tables.get(key)
    if hit is None or hit[1] <= past:
        n = _PREFIX if past == 0 else min(4 * (past - 1), _TABLE_POINTS)
        g = (np.linspace(0.0, 1.0, _TABLE_POINTS + 1) * qlim * (1.0 - 1e-9))[: n + 1]
        vals, der = fast.scan(np.concatenate([-g[:0:-1], g]), T)
        tab = _table_of(g, vals, der)
        packed = native.pack_table(tab.g, tab.vpos, tab.vneg, tab.dpos, tab.dneg, tab.runmax)
        ctx = fast.context(packed)
        hit = fast.tables[key] = (packed.ctypes.data, g.size, packed, ctx.ctypes.data, ctx)
        fast.tables.move_to_end(key)
        if len(fast.tables) > _TABLE_CACHE:
            fast.tables.popitem(last=False)
    return hit


def _whole_table(fast: native.FastBeta, T: float, qlim: float) -> tuple:
    """The whole packed response table of (T, qlim) (see :func:`_fast_table`)."""
    return _fast_table(fast, T, qlim, past=_TABLE_POINTS)


#: Plan's fields; a plan built by :func:`_new_plan` must set exactly these.
_PLAN_FIELDS = frozenset(f.name for f in dataclasses.fields(Plan))
#: Plan keeps its fields in __dict__ (no slots) and its __post_init__ only fills the
#: rest-to-rest x0 and xf, so the fast path may set every field directly (x0 and xf
#: included): the frozen dataclass __init__ costs 2.5 us of the 5 us budget of a plan.
_DIRECT = not hasattr(Plan, "__slots__")


def _new_plan(fields: dict) -> Plan:
    """``Plan(**fields)``, without the frozen dataclass __init__ where that is equivalent."""
    if not _DIRECT:
        return Plan(**fields)
    plan = _NEW(Plan)
    plan.__dict__.update(fields)
    if "xf" not in fields:
        plan.__dict__["xf"] = rest_target(fields["shift"])
    return plan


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
    }
    return {**common, "message": _VERIFIED}, {**common, "message": _UNVERIFIED}


def _fast_plan(fast, model, shift, T, qlim, verify, check_tol) -> Plan | None:
    """The plan from the C driver, or None where the reference path must decide."""
    hit = fast.tables.get((T, qlim)) or _fast_table(fast, T, qlim)
    while True:
        with fast.lock:  # one output buffer per model: the call and its read, for one thread
            ctx = hit[3]
            back = fast.cplan_v(shift, T, check_tol, ctx) if verify else fast.cplan_u(shift, T, ctx)
            if not back:
                _, q, it, r0, r1, r2, r3, qb_peak, in_peak, t_solve, t_check = fast.out.tolist()
                break
        if hit[1] > _TABLE_POINTS:  # the whole table: the reference path decides
            return None
        hit = _fast_table(fast, T, qlim, past=hit[1])
    if verify:
        residual = np.array((r0, r1, r2, r3))
    else:
        residual, qb_peak, in_peak = _NO_RESIDUAL.copy(), abs(q), math.nan
    if _DIRECT:  # the fields set in place (see _new_plan)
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
    t0 = time.perf_counter()

    def res(q: float) -> tuple[float, float, float]:
        a, b, c = fn(q, T)
        return float(a), float(b), float(c)

    q_max, iters, ok, msg = _solve_q_max(model, nodes, res, shift, T, qlim, why)
    solve_time = time.perf_counter() - t0
    disc = f"Beta shape eq. (15), {nodes}-node Gauss-Legendre"
    if not ok:
        return Plan.failed(
            message=msg,
            status=NO_ROOT,
            planner="beta",
            model=model,
            shift=shift,
            T=T,
            q_max=math.nan,
            solve_time_s=solve_time,
            iterations=iters,
            n_grid=nodes,
            discretisation=disc,
        )
    base = dict(
        planner="beta",
        system=model.name,
        shift=shift,
        T=T,
        params=model.params,
        n_grid=nodes,
        discretisation=disc,
        J=beta_cost(q_max, T),
        q_max=q_max,
        solve_time_s=solve_time,
        status=CONVERGED,
        iterations=iters,
        trajectory=_BetaTrajectory(model, q_max, T, nodes),
    )
    if not verify:
        return Plan(
            success=True,
            message=_UNVERIFIED,
            check_time_s=0.0,
            residual=np.full(4, math.nan),
            qb_peak=abs(q_max),
            input_peak=math.nan,
            **base,
        )
    tol = check_tol * max(1.0, abs(shift))
    good, residual, qb_peak, in_peak, check_time = _check(model, shift, T, q_max, check_steps, tol)
    if good:
        message = _VERIFIED
    else:
        message, structural = _miss_message(
            model, nodes, res, shift, T, q_max, residual, tol, qlim, why
        )
        base["status"] = SYMMETRY_FAILED if structural else CHECK_FAILED
    return Plan(
        success=good,
        message=message,
        check_time_s=check_time,
        residual=residual,
        qb_peak=qb_peak,
        input_peak=in_peak,
        **base,
    )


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
_PREFIX = 16  # points per side a new table of the C driver starts with (_fast_table)


@dataclass(frozen=True)
class _Table:
    g: np.ndarray  # |q| grid, shape (m,)
    vpos: np.ndarray  # q_f(T; +g)
    vneg: np.ndarray  # q_f(T; -g)
    dpos: np.ndarray  # d q_f(T; +a) / da
    dneg: np.ndarray  # d q_f(T; -a) / da

    def __iter__(self):  # (g, vpos, vneg) for callers that need values only
        return iter((self.g, self.vpos, self.vneg))

    def runmax(self, side: float, shift_sign: float) -> np.ndarray:
        """Running max of shift_sign * q_f(T; side * a) along a: monotone, for searchsorted."""
        key = (side, shift_sign)
        cache = self.__dict__.setdefault("_runmax", {})
        if key not in cache:
            vals = self.vpos if side > 0 else self.vneg
            cache[key] = np.maximum.accumulate(_finite_side(vals, shift_sign))
        return cache[key]


def _hermite_guess(lo, hi, wl, wh, dl, dh, target):
    """Root of the cubic Hermite interpolant of w(a) on [lo, hi] at w = target (vectorised).

    Error O(h^4) against O(h^2) for the secant, so one Newton step on the real residual
    usually finishes; falls back to the secant point where the cubic misbehaves.
    """
    h = hi - lo
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.clip(np.where(wh != wl, (target - wl) / (wh - wl), 1.0), 0.0, 1.0)
        for _ in range(3):
            h00, h10 = 2 * x**3 - 3 * x**2 + 1, x**3 - 2 * x**2 + x
            h01, h11 = -2 * x**3 + 3 * x**2, x**3 - x**2
            f = h00 * wl + h10 * h * dl + h01 * wh + h11 * h * dh - target
            df = (
                (6 * x**2 - 6 * x) * wl
                + (3 * x**2 - 4 * x + 1) * h * dl
                + (-6 * x**2 + 6 * x) * wh
                + (3 * x**2 - 2 * x) * h * dh
            )
            x = np.clip(x - f / df, 0.0, 1.0)
        secant = np.clip(np.where(wh != wl, (target - wl) / (wh - wl), 1.0), 0.0, 1.0)
        x = np.where(np.isfinite(x), x, secant)
    return lo + h * x


def _hermite_guess_scalar(lo, hi, wl, wh, dl, dh, target) -> float:
    """Scalar twin of :func:`_hermite_guess` in plain floats (numpy costs ~1 us per call)."""
    h = hi - lo
    secant = min(max((target - wl) / (wh - wl), 0.0), 1.0) if wh != wl else 1.0
    x = secant
    for _ in range(3):
        x2, x3 = x * x, x * x * x
        f = (
            (2 * x3 - 3 * x2 + 1) * wl
            + (x3 - 2 * x2 + x) * h * dl
            + (-2 * x3 + 3 * x2) * wh
            + (x3 - x2) * h * dh
            - target
        )
        df = (
            (6 * x2 - 6 * x) * (wl - wh) + (3 * x2 - 4 * x + 1) * h * dl + (3 * x2 - 2 * x) * h * dh
        )
        if df == 0.0 or not math.isfinite(f / df):
            return lo + h * secant
        x = min(max(x - f / df, 0.0), 1.0)
    return lo + h * x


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


def _table_of(g: np.ndarray, vals: np.ndarray, der: np.ndarray) -> _Table:
    """The table from q_f(T; q) and its derivative on the grid (-g[::-1], g) of q."""
    # per side, as functions of a = |q|: values and d/da
    n = g.size - 1
    return _Table(g, vals[n:], vals[n::-1], der[n:], -der[n::-1])


def _tables(model: PDFModel, nodes: int) -> OrderedDict:
    return OrderedDict()


def _finite_side(vals: np.ndarray, shift_sign: float) -> np.ndarray:
    """shift_sign * q_f(T; q) along one side, with non-finite values never reachable."""
    v = shift_sign * vals
    return np.where(np.isfinite(v), v, -np.inf)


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
    (q_max, iterations, ok, message).
    """
    if shift == 0.0:
        return 0.0, 0, True, ""
    tab = response_table(model, nodes, T, qlim)
    g = tab.g
    if not math.isfinite(tab.vpos[1]):
        return math.nan, 0, False, _out_of_range(model, T, tab)
    sgn = _side(tab, shift)
    if sgn is None:
        return math.nan, 0, False, "the model gives no fiber motion (d q_f(T)/d q_max = 0)"
    ssg = 1.0 if shift > 0 else -1.0
    # q_f(T; q_max) need not be monotone: the first crossing on either side of 0, the
    # smaller in |q_max|, is the root (the slope's side first on a tie).
    first = [
        (int(np.searchsorted(tab.runmax(side, ssg), abs(shift))), side) for side in (sgn, -sgn)
    ]
    j, sgn = min(first, key=lambda c: c[0])
    if j >= g.size:
        return math.nan, 0, False, unreachable_message(model, nodes, shift, T, qlim, why)
    j = max(j, 1)
    vals, ders = (tab.vpos, tab.dpos) if sgn > 0 else (tab.vneg, tab.dneg)
    lo, hi = float(g[j - 1]), float(g[j])
    wl, wh, dl, dh = float(vals[j - 1]), float(vals[j]), float(ders[j - 1]), float(ders[j])
    a = _hermite_guess_scalar(lo, hi, wl, wh, dl, dh, shift)
    tol = 1e-11 * max(1.0, abs(shift))
    qfT, _, dr = res(sgn * a)
    r = qfT - shift
    if abs(r) <= tol:
        return sgn * a, 1, True, ""
    # One Newton step from an O(h^4) start. Its residual is at most 1/2 |q_f''| dq^2; the
    # table bounds q_f'' on the bracket, so the step is accepted without another call when
    # that bound is below tolerance (the independent check still verifies the plan).
    step = -r / dr if dr != 0.0 else math.nan
    q1 = sgn * a + step
    curv = abs(dh - dl) / (hi - lo) * 4.0 + 1e-300  # generous bound on |d2 q_f(T)/dq2|
    if math.isfinite(step) and lo <= sgn * q1 <= hi and 0.5 * curv * step * step <= tol:
        return q1, 1, True, ""
    # Otherwise: safeguarded Newton inside the bracket.
    q, it, ok = _hybrid_newton(
        res,
        shift,
        sgn * lo,
        sgn * hi,
        q1 if math.isfinite(step) and lo <= sgn * q1 <= hi else sgn * a,
        tol,
        100,
    )
    if ok:
        return q, it + 1, True, ""

    # Last resort: Brent's method on the table's bracket. r changes sign on it, so it
    # cannot miss the root; it stops when the bracket is a few ulps wide.
    def r_of(qq):
        return res(qq)[0] - shift

    rl, rh = r_of(sgn * lo), r_of(sgn * hi)
    if math.isfinite(rl) and math.isfinite(rh) and rl * rh <= 0.0:
        # lazily: importing scipy.optimize costs ~0.3 s of every process's start-up (half of
        # `pdfbench plan`), for a branch no shift of the shipped systems reaches
        from scipy.optimize import brentq

        q, info = brentq(
            r_of, sgn * lo, sgn * hi, xtol=1e-300, rtol=4 * _EPS, full_output=True, disp=False
        )
        if info.converged:
            return q, it + 1 + info.function_calls, True, ""
    return (
        math.nan,
        it,
        False,
        f"no root of q_f(T; q_max) = {shift:.6g} found in |q_max| in [{lo:g}, {hi:g}] rad: the "
        f"residual there is {rl:.3g} and {rh:.3g}, not of opposite signs as the response table "
        "said (the quadrature is not finite or not reproducible there)",
    )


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
