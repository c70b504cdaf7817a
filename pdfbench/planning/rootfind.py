"""The Beta planner's root finder on q_max, written once as CasADi Functions.

:func:`root_function` builds, from a system's residual ``(q_max, T, p) -> (q_f(T), q_f'(T),
d q_f(T)/d q_max)``, one CasADi Function that runs the whole search on a response table:
the first crossing of the table on either side of 0 (the smaller ``|q_max|`` wins, the slope's
side on a tie), a cubic Hermite start inside that bracket, one Newton step accepted when the
table's curvature bounds its error below tolerance, and otherwise Newton safeguarded by
bisection, at most :data:`MAX_ITER` iterations. The reference path evaluates that Function
through CasADi; the compiled fast path (``pdfbench.planning.native``) is C that CasADi
generates from the same Function. Neither path has an implementation of its own.

What the Function cannot finish it reports with a flag (:data:`FLAGS`), and the planner
decides: a shift beyond the table's reach is refused with the reach, and a Newton iteration
that does not converge is finished by Brent's method on the bracket the Function returns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = [
    "FLAGS",
    "MAX_ITER",
    "ROWS",
    "Table",
    "brent",
    "finite_side",
    "newton_function",
    "pack_table",
    "root_function",
    "table_of",
    "verdict_function",
]

#: Newton iterations of the safeguarded search, at most.
MAX_ITER = 100
#: Rows of a packed response table (see :func:`pack_table`).
ROWS = 9
#: The root function's flag: what happened, and what the planner does about it.
FLAGS = {
    0: "converged: q_max is the root",
    1: "no fiber motion near q_max = 0 (the table's slope is 0 or not finite)",
    2: "the shift is beyond the table's reach on both sides",
    3: "Newton did not converge inside the bracket [lo, hi] (Brent's method finishes)",
}
_EPS = float(np.finfo(float).eps)


def pack_table(g, vpos, vneg, dpos, dneg) -> np.ndarray:
    """A response table as :func:`root_function` reads it: nine rows of ``g.size`` doubles.

    Parameters
    ----------
    g, vpos, vneg, dpos, dneg : ndarray, shape (m,)
        Grid of ``|q_max|`` [rad] from 0, ``q_f(T; +g)``, ``q_f(T; -g)`` and their
        derivatives along ``|q_max|``.

    Returns
    -------
    ndarray, shape (9 m,)
        ``g, vpos, vneg, dpos, dneg`` then the running maxima of ``shift_sign *
        q_f(T; side g)`` (non-finite values as -inf, monotone: what the bracket search
        counts) for (side, shift sign) = (+, +), (+, -), (-, +), (-, -).
    """
    m = g.size
    out = np.empty((ROWS, m))
    out[0], out[1], out[2], out[3], out[4] = g, vpos, vneg, dpos, dneg
    run = out[5:].reshape(2, 2, m)
    run[:, 0] = out[1:3]
    np.negative(out[1:3], out=run[:, 1])
    run[~np.isfinite(run)] = -np.inf
    np.maximum.accumulate(run, axis=2, out=run)
    return out.ravel()


@dataclass(frozen=True)
class Table:
    """A response table: ``q_f(T; q)`` and its derivative along ``|q|`` on both sides of 0."""

    g: np.ndarray  # |q| grid, shape (m,)
    vpos: np.ndarray  # q_f(T; +g)
    vneg: np.ndarray  # q_f(T; -g)
    dpos: np.ndarray  # d q_f(T; +a) / da
    dneg: np.ndarray  # d q_f(T; -a) / da

    def __iter__(self):  # (g, vpos, vneg) for callers that need values only
        return iter((self.g, self.vpos, self.vneg))

    @property
    def packed(self) -> np.ndarray:
        """The table as :func:`pdfbench.planning.rootfind.root_function` reads it."""
        cache = self.__dict__.setdefault("_derived", {})
        if "packed" not in cache:
            cache["packed"] = pack_table(self.g, self.vpos, self.vneg, self.dpos, self.dneg)
        return cache["packed"]

    @property
    def packed_dm(self) -> ca.DM:
        """:attr:`packed` as a CasADi matrix: what CasADi itself evaluates the root function
        on (converting the table at every call would cost twice the search)."""
        cache = self.__dict__.setdefault("_derived", {})
        if "packed_dm" not in cache:
            cache["packed_dm"] = ca.DM(self.packed)
        return cache["packed_dm"]


def table_of(g: np.ndarray, vals: np.ndarray, der: np.ndarray) -> Table:
    """The table from q_f(T; q) and its derivative on the grid (-g[::-1], g) of q."""
    # per side, as functions of a = |q|: values and d/da
    n = g.size - 1
    return Table(g, vals[n:], vals[n::-1], der[n:], -der[n::-1])


def finite_side(vals: np.ndarray, shift_sign: float) -> np.ndarray:
    """shift_sign * q_f(T; q) along one side, with non-finite values never reachable."""
    v = shift_sign * vals
    return np.where(np.isfinite(v), v, -np.inf)


def brent(res, shift, lo, hi, it):
    """Brent's method on the bracket [lo, hi] where Newton did not converge.

    r changes sign on it, so it cannot miss the root; it stops when the bracket is a few
    ulps wide. Returns (q_max, iterations, ok, message).
    """

    def r_of(qq):
        return res(qq)[0] - shift

    rl, rh = r_of(lo), r_of(hi)
    if math.isfinite(rl) and math.isfinite(rh) and rl * rh <= 0.0:
        # lazily: importing scipy.optimize costs ~0.3 s of every process's start-up (half of
        # `pdfbench plan`), for a branch no shift of the shipped systems reaches
        from scipy.optimize import brentq

        q, info = brentq(r_of, lo, hi, xtol=1e-300, rtol=4 * _EPS, full_output=True, disp=False)
        if info.converged:
            return q, it + info.function_calls, True, ""
    a, b = sorted((abs(lo), abs(hi)))
    return (
        math.nan,
        it - 1,
        False,
        f"no root of q_f(T; q_max) = {shift:.6g} found in |q_max| in [{a:g}, {b:g}] rad: the "
        f"residual there is {rl:.3g} and {rh:.3g}, not of opposite signs as the response table "
        "said (the quadrature is not finite or not reproducible there)",
    )


def _finite(x):
    return ca.fabs(x) < ca.inf


def _py_min(a, b):
    """Python's ``min(a, b)``: ``a`` unless ``b`` is smaller (so NaN in ``a`` stays)."""
    return ca.if_else(b < a, b, a)


def _py_max(a, b):
    return ca.if_else(b > a, b, a)


def _clip01(x):
    return _py_min(_py_max(x, 0.0), 1.0)


def _call(fn: ca.Function, *args) -> list:
    """``fn(*args)`` as a call, not inlined: the generated code holds one copy of the
    residual, whichever function calls it."""
    return fn.call(list(args), False, True)


def _hermite(lo, hi, wl, wh, dl, dh, target):
    """Root of the cubic Hermite interpolant of w on [lo, hi] at w = target (error O(h^4)
    against the secant's O(h^2)); the secant point where the cubic misbehaves."""
    h = hi - lo
    secant = ca.if_else(wh != wl, _clip01((target - wl) / (wh - wl)), 1.0)
    x, bad = secant, 0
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
        bad = ca.logic_or(bad, ca.logic_or(df == 0.0, ca.logic_not(_finite(f / df))))
        x = ca.if_else(bad, x, _clip01(x - f / df))
    return ca.if_else(bad, lo + h * secant, lo + h * x)


def _searchsorted(tab, start, m: int, x):
    """``numpy.searchsorted(tab[start:start + m], x)`` (side "left") by bisection, for a
    symbolic ``start``: the first index whose value is not below ``x``, or ``m``."""
    lo, hi = ca.MX.zeros(x.shape), ca.MX.ones(x.shape) * float(m)
    for _ in range(math.ceil(math.log2(m + 1))):
        mid = lo + ca.floor((hi - lo) / 2)
        live = lo < hi
        below = tab[start + mid] < x
        lo = ca.if_else(ca.logic_and(live, below), mid + 1, lo)
        hi = ca.if_else(ca.logic_and(live, ca.logic_not(below)), mid, hi)
    return lo


def _bracket(tab, m: int, shift):
    """The table's first crossing of ``shift`` on either side: flag, side, j (see FLAGS)."""
    slope = tab[m + 1]
    no_slope = ca.logic_or(ca.logic_not(_finite(slope)), slope == 0.0)
    sgn = ca.if_else(slope * shift > 0, 1.0, -1.0)
    up = shift > 0
    reach = ca.fabs(shift)
    # the running maxima of (side, shift sign): rows 5 (+, +), 6 (+, -), 7 (-, +), 8 (-, -)
    pos = _searchsorted(tab, ca.if_else(up, 5.0 * m, 6.0 * m), m, reach)
    neg = _searchsorted(tab, ca.if_else(up, 7.0 * m, 8.0 * m), m, reach)
    j_slope, j_other = ca.if_else(sgn > 0, pos, neg), ca.if_else(sgn > 0, neg, pos)
    other = j_other < j_slope
    j = ca.if_else(other, j_other, j_slope)
    sgn = ca.if_else(other, -sgn, sgn)
    flag = ca.if_else(no_slope, 1.0, ca.if_else(j >= m, 2.0, 0.0))
    return flag, sgn, _py_max(j, 1.0)


def _each(fn: ca.Function, k: int, shared_in: list[int]) -> ca.Function:
    """``fn`` on each of ``k`` columns (itself for one), the inputs ``shared_in`` shared."""
    return fn if k == 1 else fn.map(f"{fn.name()}_{k}", "serial", k, shared_in, [])


def _head(residual: ca.Function, m: int, n_p: int, k: int) -> ca.Function:
    """Bracket, Hermite start and one accepted Newton step: ``(shift, T, tab, p) -> (flag,
    q, lo, hi, sgn, tol)``, flag 0 done, 1 and 2 as FLAGS, 4 Newton must go on from q; for
    a row of ``k`` shifts, column by column."""
    shift, T = ca.MX.sym("shift", 1, k), ca.MX.sym("T")
    tab, p = ca.MX.sym("tab", ROWS * m), ca.MX.sym("p", n_p)
    flag, sgn, j = _bracket(tab, m, shift)
    j = ca.fmin(j, m - 1.0)  # inside the table when flag says it is beyond its reach
    vals = ca.if_else(sgn > 0, float(m), 2.0 * m)  # rows 1 (vpos) and 2 (vneg); +2 m: d/da
    lo, hi = tab[j - 1], tab[j]
    wl, wh, dl, dh = (
        tab[vals + j - 1],
        tab[vals + j],
        tab[vals + 2 * m + j - 1],
        tab[vals + 2 * m + j],
    )
    a = _hermite(lo, hi, wl, wh, dl, dh, shift)
    tol = 1e-11 * _py_max(1.0, ca.fabs(shift))
    qfT, _, dr = _call(_each(residual, k, [1, 2]), sgn * a, T, p)
    r = qfT - shift
    # One Newton step from an O(h^4) start; its residual is at most 1/2 |q_f''| dq^2, and the
    # table bounds q_f'' on the bracket, so it is accepted without another call when that
    # bound is below tolerance (the independent check still verifies the plan).
    step = ca.if_else(dr != 0.0, -r / dr, math.nan)
    q1 = sgn * a + step
    curv = ca.fabs(dh - dl) / (hi - lo) * 4.0 + 1e-300
    inside = ca.logic_and(_finite(step), ca.logic_and(lo <= sgn * q1, sgn * q1 <= hi))
    accept = ca.logic_and(inside, 0.5 * curv * step * step <= tol)
    done = ca.logic_or(ca.fabs(r) <= tol, accept)
    q = ca.if_else(ca.fabs(r) <= tol, sgn * a, ca.if_else(inside, q1, sgn * a))
    flag = ca.if_else(flag != 0.0, flag, ca.if_else(done, 0.0, 4.0))
    return ca.Function(
        f"beta_head_{m}_{k}", [shift, T, tab, p], [flag, q, sgn * lo, sgn * hi, sgn, tol]
    )


#: state of the safeguarded Newton iteration: q, lo, hi, the previous step, done, ok, it.
_STATE = 7


def _newton_step(residual: ca.Function, n_p: int) -> ca.Function:
    """One iteration of Newton safeguarded by bisection inside the sign bracket (lo, hi).

    ``r(lo)`` has the sign of ``r(0) = -shift`` and ``r(hi)`` the other. A Newton step that
    leaves the bracket, is not finite or does not at least halve the previous step is
    replaced by bisection, so the bracket shrinks geometrically. The iteration is done when
    ``|r| <= tol`` (ok), or when the bracket has collapsed to a few units in the last place
    or no representable point is left between q and the other end (ok if r is finite):
    the root is then located to rounding.
    """
    state, shift, T = ca.SX.sym("state", _STATE), ca.SX.sym("shift"), ca.SX.sym("T")
    tol, p = ca.SX.sym("tol"), ca.SX.sym("p", n_p)
    q, lo, hi, step_old, _, _, it = (state[i] for i in range(_STATE))
    it = it + 1
    qfT, _, dr = _call(residual, q, T, p)
    r = qfT - shift
    fin = _finite(r)
    below = ca.copysign(1.0, r) == -ca.copysign(1.0, shift)  # r has the sign of r(0)
    lo_new = ca.if_else(ca.logic_and(fin, below), q, lo)
    hi_new = ca.if_else(ca.logic_and(fin, below), hi, q)
    a, b = _py_min(lo_new, hi_new), _py_max(lo_new, hi_new)
    collapsed = b - a <= 4.0 * _EPS * _py_max(_py_max(ca.fabs(a), ca.fabs(b)), 1e-300)
    qn = ca.if_else(ca.logic_and(dr != 0.0, fin), q - r / dr, math.nan)
    inside = ca.logic_and(_finite(qn), ca.logic_and(a < qn, qn < b))
    bisect = ca.logic_or(ca.logic_not(inside), ca.fabs(qn - q) > 0.5 * step_old)
    qn = ca.if_else(bisect, 0.5 * (a + b), qn)
    converged = ca.fabs(r) <= tol
    stop = ca.logic_or(converged, ca.logic_or(collapsed, qn == q))
    new = ca.vertcat(
        ca.if_else(stop, q, qn),
        lo_new,
        hi_new,
        ca.fabs(qn - q),
        ca.if_else(stop, 1.0, 0.0),
        ca.if_else(ca.logic_and(stop, fin), 1.0, 0.0),
        it,
    )
    # a finished iteration passes its state through (a batch iterates while any column goes on)
    out = ca.if_else(state[4] == 1.0, state, new)
    return ca.Function("beta_newton_step", [state, shift, T, tol, p], [out])


def newton_function(residual: ca.Function, k: int = 1) -> ca.Function:
    """The safeguarded Newton iteration of :func:`root_function`, to share among several.

    Parameters
    ----------
    residual : casadi.Function
        As for :func:`root_function`.
    k : int, default 1
        Columns (shifts) per call.

    Returns
    -------
    casadi.Function
        ``beta_newton``: ``(state (7, k), shift (1, k), T, tol (1, k), p) -> state``.
    """
    return _newton(residual, residual.size1_in(2), k)


def _newton(residual: ca.Function, n_p: int, k: int) -> ca.Function:
    """:data:`MAX_ITER` guarded iterations: once every column has finished, an iteration
    passes the state through without evaluating anything.

    The first :data:`_FIRST` iterations run unconditionally guarded; the rest only if those
    did not finish, so that the usual plan (one or two iterations) pays for a few no-ops.
    """
    step = _each(_newton_step(residual, n_p), k, [2, 4])
    s = [ca.MX.sym(n, *step.size_in(i)) for i, n in enumerate(("state", "shift", "T", "tol", "p"))]
    keep = ca.Function("beta_newton_keep", s, [s[0]])
    guarded = ca.Function.if_else("beta_newton_guard", keep, step)
    body = ca.Function("beta_newton_body", s, [guarded(ca.mmin(s[0][4, :]), *s)])

    def block(n: int, base: int) -> ca.Function:
        loop = body.mapaccum(f"beta_newton_{n}", n, 1, {"base": base})
        return ca.Function(f"beta_newton_block_{n}", s, [loop(*s)[:, -k:]])

    # the first iterations unrolled (one runs in most plans), the rare rest as loops of ten
    first, rest = block(_FIRST, -1), block(MAX_ITER - _FIRST, 10)
    state = first(*s)
    more = ca.Function.if_else("beta_newton_more", keep, rest)
    state = more(ca.mmin(state[4, :]), state, *s[1:])
    return ca.Function("beta_newton", s, [state])


#: Newton iterations run before the check whether more are needed.
_FIRST = 4


def root_function(
    residual: ca.Function, m: int, k: int = 1, newton: ca.Function | None = None
) -> ca.Function:
    """The whole root search on q_max as one CasADi Function.

    Parameters
    ----------
    residual : casadi.Function
        ``(q_max, T, p) -> (q_f(T), q_f'(T), d q_f(T)/d q_max)`` of a system, ``p`` its
        parameter vector.
    m : int
        Points per row of the packed response table (:func:`pack_table`) it reads.
    k : int, default 1
        Shifts per call: with more than one, ``shift`` and every output are rows of ``k``,
        each column searched exactly as one shift alone (the same operations).
    newton : casadi.Function, optional
        :func:`newton_function` of ``residual`` and ``k``, shared by the root functions of
        several table sizes (their generated code then holds it once).

    Returns
    -------
    casadi.Function
        ``beta_root_<m>`` (``beta_root_<m>x<k>``): ``(shift, T, tab, p) -> (flag, q_max,
        iterations, lo, hi)``.
        ``flag`` is a key of :data:`FLAGS`; with flag 3, ``[lo, hi]`` (signed, q_max units)
        brackets a sign change of ``q_f(T; q) - shift``. A zero shift gives q_max = 0 with
        no iteration.
    """
    n_p = residual.size1_in(2)
    head = _head(residual, m, n_p, k)
    newton = _newton(residual, n_p, k) if newton is None else newton
    shift, T = ca.MX.sym("shift", 1, k), ca.MX.sym("T")
    tab, p = ca.MX.sym("tab", ROWS * m), ca.MX.sym("p", n_p)
    head_flag, q, lo, hi, _, tol = head(shift, T, tab, p)
    iterating = head_flag == 4.0
    idle = ca.if_else(iterating, 0.0, 1.0)
    zeros = ca.MX.zeros(1, k)
    start = ca.vertcat(q, lo, hi, ca.fabs(hi - lo), idle, zeros, zeros)
    x = ca.MX.sym("state", _STATE, k)
    skip = ca.Function("beta_newton_skip", [x, *newton.mx_in()[1:]], [x])
    iterate = ca.Function.if_else("beta_newton_if", newton, skip)
    state = iterate(ca.mmax(iterating), start, shift, T, tol, p)
    flag = ca.if_else(iterating, ca.if_else(state[5, :] == 1.0, 0.0, 3.0), head_flag)
    searched = ca.logic_or(head_flag == 0.0, iterating)
    zero = shift == 0.0
    outs = [
        ca.if_else(zero, 0.0, flag),
        ca.if_else(zero, 0.0, ca.if_else(iterating, state[0, :], q)),
        ca.if_else(ca.logic_or(zero, ca.logic_not(searched)), 0.0, 1.0 + state[6, :]),
        lo,
        hi,
    ]
    return ca.Function(
        f"beta_root_{m}" + (f"x{k}" if k > 1 else ""),
        [shift, T, tab, p],
        outs,
        ["shift", "T", "tab", "p"],
        ["flag", "q_max", "iterations", "lo", "hi"],
    )


def verdict_function(checker: ca.Function, n_p: int) -> ca.Function:
    """The independent check of a Beta plan and its pass rule, as one Function.

    Parameters
    ----------
    checker : casadi.Function
        ``(p, T, mp) -> (x(T), max |q_b|, max |input|)``, the RK4 simulation of the full
        model under the planned input ``p = (q_max, T)``.
    n_p : int
        Length of the model parameter vector ``mp``.

    Returns
    -------
    casadi.Function
        ``beta_verdict``: ``(q_max, T, shift, check_tol, mp) -> (good, residual, qb_peak,
        input_peak)``: ``residual = x(T) - (shift, 0, 0, 0)``; ``good`` is 1 when it is
        finite and ``max |residual| <= check_tol * max(1, |shift|)``.
    """
    q, T, shift, ctol = (ca.MX.sym(n) for n in ("q_max", "T", "shift", "check_tol"))
    mp = ca.MX.sym("mp", n_p)
    xT, qb, peak = checker(ca.vertcat(q, T), T, mp)
    res = xT - ca.vertcat(shift, 0.0, 0.0, 0.0)
    worst = ca.mmax(ca.fabs(res))
    fin = ca.logic_and(_finite(res[0]), _finite(res[1]))
    fin = ca.logic_and(fin, ca.logic_and(_finite(res[2]), _finite(res[3])))
    good = ca.logic_and(fin, worst <= ctol * _py_max(1.0, ca.fabs(shift)))
    return ca.Function(
        "beta_verdict",
        [q, T, shift, ctol, mp],
        [good, res, qb, peak],
        ["q_max", "T", "shift", "check_tol", "mp"],
        ["good", "residual", "qb_peak", "input_peak"],
    )
