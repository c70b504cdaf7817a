"""Minimum-effort optimal control planner: Gauss-Legendre collocation (default) or
multiple shooting, solved by IPOPT.

Problem (paper, Section 4)::

    min  J = 1/2 int_0^T u^2 dt
    s.t. x' = f(x) + G(x) u      (eq. 6, the same model object the Beta planner uses)
         x(0) = 0,  x(T) = (q_des, 0, 0, 0),  |q_b| <= working limit
         lo <= tau(x, u) <= hi   (optional: the physical force or torque, ``input_bounds``)

``method="collocation"`` (default): ``N`` equal intervals, on each the state is the
polynomial of degree ``degree`` through the interval's start and its ``degree``
Gauss-Legendre points, where the dynamics hold exactly; ``u`` is the polynomial of degree
``degree - 1`` through its values at those points (so J, a polynomial of degree
``2 degree - 2``, is integrated exactly by the same Gauss rule). For a smooth optimum the
cost converges at order ``2 degree`` (superconvergence of Gauss collocation): with the
default ``N = 8``, ``degree = 7`` J is within about 1e-11 relative of the continuous
optimum on every system and shift of the tables (see :func:`refinement_study`).

``method="shooting"``: the earlier discretisation, kept as a cross-check: ``u``
continuous piecewise linear (first-order hold, nodal values ``u_0..u_N``), states
propagated over each interval by ``substeps`` RK4 steps, cost integrated exactly; J
converges as O(h^4) (1e-7 relative at N = 100).

Both are methods (:class:`Collocation`, :class:`FirstOrderHold`) whose ``solve`` gives
IPOPT's candidate; :func:`plan_ocp` hands them to :func:`~pdfbench.planning.solve`, which
runs the one independent check (:mod:`pdfbench.planning.verifier`) and the retries.

Every solver is built once per (model, discretisation, options) and cached outside the
frozen model (:mod:`pdfbench.cache`); T and the variable scales are parameters of the
solver and the shift enters through the bounds of the final state, so a sweep over
shifts and durations reuses one solver (:func:`plan_ocp_sweep` also warm-starts each
solve from the previous one).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, NamedTuple

import casadi as ca
import numpy as np

from ..cache import compiled, shared
from ..models import PDFModel, pdf_model
from ..numerics import evaluate_columns, frozen, observed_order, richardson, rk4
from ..validation import (
    InputError,
    InputTypeError,
    boolean,
    instance,
    integer,
    lookup,
    positive,
    vector,
)
from .beta import plan_beta
from .check import check_final_state
from .core import RETRIES, failed_plan, set_options, solve
from .ipopt import SolverOptions, ipopt_options, ipopt_stats, nlpsol_options, options_note
from .limits import rest_input_bounds, validate_problem, working_limit
from .plan import Plan
from .problem import Problem, candidate
from .status import (
    INFEASIBLE_PROBLEM,
    IPOPT_STATUS,
    NON_IPOPT_EXCEPTION,
    RESTORATION_FAILED,
)
from .verifier import BOUND_SLACK, DENSE_SAMPLES, Check

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "plan_ocp",
    "Collocation",
    "FirstOrderHold",
    "a_posteriori_error",
    "plan_ocp_sweep",
    "refinement_study",
    "converged_cost",
    "converged_optimum",
    "collocation_tables",
    "PiecewisePolynomialInput",
    "GUESSES",
    "METHODS",
    "IPOPT_STATUS",
    "ORDER",
    "DEFAULT_N",
    "DEGREE",
    "CHECK_STEPS",
    "MAX_INTERVALS",
    "ipopt_options",
    "options_note",
]

#: Convergence order of J for the shooting discretisation (first-order hold + RK4).
ORDER = 4.0

#: Discretisations plan_ocp offers.
METHODS = ("collocation", "shooting")

#: Default number of mesh intervals of each method.
DEFAULT_N = MappingProxyType({"collocation": 8, "shooting": 100})

#: Default collocation degree (Gauss-Legendre points per interval).
DEGREE = 7

#: Least number of RK4 steps of the collocation plan's independent check (rounded up to a
#: multiple of N, so that every step lies inside one interval of the piecewise input).
CHECK_STEPS = 1024

#: The finest grid of each of plan_ocp's discretisations, given or reached by refinement
#: (memory and time: a collocation interval of degree 7 holds eight times the variables).
MAX_INTERVALS = MappingProxyType({"collocation": 25_000, "shooting": 100_000})

#: Initial guesses plan_ocp accepts.
GUESSES = ("beta", "linear", "zero")

#: IPOPT statuses that mean "no point satisfies the constraints" (or none was found).
_INFEASIBLE = (INFEASIBLE_PROBLEM, RESTORATION_FAILED)

# --------------------------------------------------------------------------------------
# Gauss-Legendre collocation
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Tables:
    tau: np.ndarray  # (d,) Gauss-Legendre points on (0, 1)
    weights: np.ndarray  # (d,) their quadrature weights (sum 1)
    Dx: np.ndarray  # (d, d + 1): d/dsigma of the state basis at tau_i, basis on (0, tau)
    end: np.ndarray  # (d + 1,): the state basis at sigma = 1
    Cu: np.ndarray  # (d, d): monomial coefficients (increasing) of the input basis
    Cx: np.ndarray  # (d + 1, d + 1): monomial coefficients of the state basis


@functools.lru_cache(maxsize=16)
def collocation_tables(degree: int) -> _Tables:
    """Gauss-Legendre points, weights and Lagrange-basis matrices on [0, 1].

    Computed from numpy's Gauss-Legendre rule and barycentric formulas (accurate to a few
    ulps; expanding the basis polynomials in numpy.poly1d loses up to 1e-10 at degree 7).

    Parameters
    ----------
    degree : int
        Number of collocation points (1..12).

    Returns
    -------
    _Tables
        ``tau``, ``weights``, ``Dx`` (state-basis derivatives at the points), ``end``
        (state basis at the interval end), ``Cu`` and ``Cx`` (monomial coefficients of the
        input and state bases, for evaluation between the points).
    """
    d = integer(degree, "degree", 1, 12)
    x, w = np.polynomial.legendre.leggauss(d)
    tau, weights = (x + 1.0) / 2.0, w / 2.0
    pts = np.r_[0.0, tau]
    diff = pts[:, None] - pts[None, :]
    np.fill_diagonal(diff, 1.0)
    c = 1.0 / np.prod(diff, axis=1)  # barycentric weights
    D = (c[None, :] / c[:, None]) / diff
    np.fill_diagonal(D, 0.0)
    np.fill_diagonal(D, -D.sum(axis=1))
    ell = np.prod(1.0 - pts)
    end = ell * c / (1.0 - pts)
    Cx = np.linalg.inv(np.vander(pts, d + 1, increasing=True))
    Cu = np.linalg.inv(np.vander(tau, d, increasing=True))
    return _Tables(tau, weights, D[1:, :], end, Cu, Cx)


def _n_var(N: int, d: int) -> int:
    return 4 + N * (5 * d + 4)


def _layout(N: int, d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices into w of the mesh states (N+1, 4), collocation states (N, d, 4), inputs (N, d)."""
    per = 5 * d + 4
    base = 4 + per * np.arange(N)  # start of interval k's collocation block
    mesh = np.vstack([np.arange(4)[None, :], (base + 5 * d)[:, None] + np.arange(4)])
    cidx = base[:, None, None] + 5 * np.arange(d)[None, :, None] + np.arange(4)[None, None, :]
    uidx = base[:, None] + 5 * np.arange(d)[None, :] + 4
    return mesh, cidx, uidx


def _colloc_solver(model, N, d, tol, max_iter, verbose, extra: SolverOptions = ()):
    # One NLP per system and discretisation: the model parameters are NLP parameters
    # (after T, the J scale and the state scales), so a new parameter set builds nothing.
    return compiled(model.system, _build_colloc, N, d, tol, max_iter, verbose, extra)


def _build_colloc(system, N: int, d: int, tol: float, max_iter: int, verbose: bool, extra=()):
    model = system.symbolic()
    tb = collocation_tables(d)
    P = ca.SX.sym("P", 6)  # T, J scale, four state scales
    T, Js, Sx = P[0], P[1], P[2:6]
    h = T / N
    us = ca.sqrt(Js / T)
    w = ca.SX.sym("w", _n_var(N, d))
    mesh, cidx, uidx = _layout(N, d)
    g, J = [], 0
    for k in range(N):
        Xk = w[mesh[k].tolist()] * Sx
        Xc = [w[cidx[k, j].tolist()] * Sx for j in range(d)]
        Uc = [w[int(uidx[k, j])] * us for j in range(d)]
        Xn = w[mesh[k + 1].tolist()] * Sx
        Xend = tb.end[0] * Xk
        for j in range(d):
            dx = tb.Dx[j, 0] * Xk
            for r in range(d):
                dx = dx + tb.Dx[j, r + 1] * Xc[r]
            g.append((h * model.rhs(Xc[j], Uc[j]) - dx) / Sx)
            J = J + 0.5 * h * tb.weights[j] * Uc[j] ** 2
            Xend = Xend + tb.end[j + 1] * Xc[j]
        g.append((Xend - Xn) / Sx)
    g = ca.vertcat(*g)
    return ca.nlpsol(
        "ocp_colloc",
        "ipopt",
        {"x": w, "p": ca.vertcat(P, model.pvec), "f": J / Js, "g": g},
        _opts(tol, max_iter, verbose, extra),
    )


def _opts(tol: float, max_iter: int, verbose: bool, extra: SolverOptions = ()) -> dict:
    """pdfbench's IPOPT options of the OCP with the user's ``extra`` ones over them."""
    out = nlpsol_options(
        tol,
        max_iter,
        verbose,
        extra,
        linear_solver="mumps",
        hessian_approximation="exact",
        # The Beta guess is close to the optimum: skip the least-squares estimate of the
        # constraint multipliers (one KKT factorisation, ~1 ms) and start them at 0.
        constr_mult_init_max=0.0,
    )
    out["record_time"] = True  # stats()["t_wall_total"]: IPOPT's own time, for benchmarks
    return out


@dataclass(frozen=True)
class PiecewisePolynomialInput:
    """``u`` a polynomial of degree ``d - 1`` on each of ``N`` equal intervals, given by its
    values at the interval's Gauss-Legendre points (the collocation plan's input).

    Attributes
    ----------
    N : int
        Intervals.
    d : int
        Points per interval.
    """

    N: int
    d: int

    @property
    def n_par(self) -> int:
        """Parameters: the values at the points, ``N d``, interval by interval."""
        return self.N * self.d

    def __call__(self, s: ca.SX, p: ca.SX) -> ca.SX:
        """``u`` at normalised time ``s`` from the values ``p`` (shape (N d,)).

        Parameters
        ----------
        s : casadi.SX
            Normalised time.
        p : casadi.SX, shape (N d,)
            Values at the collocation points.

        Returns
        -------
        casadi.SX
            ``u(s)``; at a mesh point, the polynomial of the interval that starts there.
        """
        tb = collocation_tables(self.d)
        coef = ca.mtimes(ca.DM(tb.Cu), ca.reshape(p, self.d, self.N))  # (d, N)
        k = ca.fmin(ca.fmax(ca.floor(s * self.N), 0), self.N - 1)
        sig = s * self.N - k
        brk = ca.DM(np.arange(1, self.N) / self.N)
        u = 0
        for m in reversed(range(self.d)):
            u = u * sig + ca.pw_const(s, brk, coef[m, :].T)
        return u

    def peak(self, p: ca.SX) -> ca.SX:
        """``max |u|`` at the points (a scale for tolerances, not a bound).

        Parameters
        ----------
        p : casadi.SX, shape (N d,)
            Values at the points.

        Returns
        -------
        casadi.SX
            ``max_k |p_k|``.
        """
        return ca.mmax(ca.fabs(p))


@dataclass(frozen=True)
class _CollocationTrajectory:
    model: PDFModel
    T: float
    xs: np.ndarray  # (N+1, 4) mesh states
    xc: np.ndarray  # (N, d, 4) states at the collocation points
    uc: np.ndarray  # (N, d) inputs at the collocation points
    adjoint: np.ndarray  # (4,) dJ*/dx(T) from IPOPT's multipliers (a_posteriori_error)

    @property
    def breakpoints(self) -> np.ndarray:
        """The mesh's interval ends [s], shape (N + 1,): where the input's polynomials join."""
        return np.linspace(0.0, self.T, self.xs.shape[0])

    @functools.cached_property
    def _coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """Monomial coefficients per interval: state (d + 1, 4, N), input (d, N)."""
        tb = collocation_tables(self.uc.shape[1])
        nodes = np.concatenate([self.xs[:-1, None, :], self.xc], axis=1)  # (N, d + 1, 4)
        cx = np.einsum("ij,nja->ian", tb.Cx, nodes)
        cu = np.ascontiguousarray((self.uc @ tb.Cu.T).T)
        return frozen(np.ascontiguousarray(cx), copy=False), frozen(cu, copy=False)  # as xs

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        N, d = self.uc.shape
        h = self.T / N
        t = np.asarray(t, dtype=float)
        k = np.maximum(np.minimum((t / h).astype(int), N - 1), 0)
        sig = t / h - k
        cx, cu = self._coefficients
        cx, cu = np.take(cx, k, axis=2), np.take(cu, k, axis=1)  # contiguous: Horner is fast
        x, u = cx[d], cu[d - 1]
        for i in range(d - 1, -1, -1):  # Horner, interval by interval
            x = x * sig + cx[i]
            if i < d - 1:
                u = u * sig + cu[i]
        return x.T, u


def _scales(model, shift, T, qb_bound):
    """The Beta plan of the same problem (or None) and the solver's scales: J, states."""
    bp = plan_beta(model, shift, T, qb_bound=qb_bound, verify=False)
    ok = bp.success and bp.J > 0 and math.isfinite(bp.J)
    sf = abs(shift) if shift != 0 else 1.0
    qb = abs(bp.q_max) if ok and bp.q_max else 1.0
    Js = bp.J if ok else 1.0
    return (bp if bp.success else None), np.array([sf, sf / T, qb, qb / T]), Js


def _colloc_guess(model, shift, T, N, d, guess, bp, Sx, Js):
    tb = collocation_tables(d)
    h = T / N
    tm = np.linspace(0.0, T, N + 1)
    tc = (np.arange(N)[:, None] + tb.tau[None, :]).ravel() * h
    used = guess
    if guess == "beta" and bp is None:
        used = "linear"  # the Beta shape cannot reach it; the OCP may still
    if used == "beta":
        x, u = bp.sample(np.r_[tm, tc])
        xm, xc, uc = x[: N + 1], x[N + 1 :], u[N + 1 :]
    else:
        xm, xc, uc = np.zeros((N + 1, 4)), np.zeros((N * d, 4)), np.zeros(N * d)
        if used == "linear":
            for x, t in ((xm, tm), (xc, tc)):
                x[:, 0] = shift * t / T
                x[:, 1] = shift / T
    w = np.empty(_n_var(N, d))
    mesh, cidx, uidx = _layout(N, d)
    w[mesh] = xm / Sx
    w[cidx] = xc.reshape(N, d, 4) / Sx
    w[uidx] = uc.reshape(N, d) / math.sqrt(Js / T)
    return w, used


def _bound_text(model: PDFModel, ib: tuple[float, float]) -> str:
    return f"the input bound {ib[0]:g} <= {model.input_name} <= {ib[1]:g} {model.input_unit}"


def _rest_effort_only(problem: Problem, what: str) -> str | None:
    if not problem.rest_to_rest:
        return f"{what} plans rest-to-rest motions only (use HermiteSimpson for a transfer)"
    if problem.cost != "effort":
        return f"{what} minimises the effort cost only (use HermiteSimpson for cost='input')"
    if problem.position_bounds:
        return f"{what} takes no position bounds (use HermiteSimpson)"
    return None


class _RestToRestOCP:
    """What the rest-to-rest OCP methods share: their options, support and refinement.

    ``inward``: where a plan exceeds a bound between its nodes, ``solve`` moves the bound
    in by 1.05 times the excess (the hold's bulge past an active bound barely changes as
    the bound moves, and a larger move costs J).
    """

    _what = "the OCP"
    inward = 1.05
    _max_N = MAX_INTERVALS["shooting"]

    def __post_init__(self) -> None:
        set_options(self)

    def supports(self, problem: Problem) -> str | None:
        """None for a rest-to-rest effort problem (qb and input bounds allowed).

        Parameters
        ----------
        problem : Problem
            The problem.

        Returns
        -------
        str or None
            None, or one line saying why not.
        """
        return _rest_effort_only(problem, self._what)

    def refined(self, plan: Plan | None = None, check: Check | None = None):
        """Twice the intervals; None when a bound between the nodes is all that fails.

        Parameters
        ----------
        plan : Plan, optional
            The candidate that failed the check (the OCP starts from its Beta guess).
        check : Check, optional
            What the check found: with ``bounds_only``, ``solve`` moves the bound inward
            instead (a bulge of the polynomial past an active bound stays on any grid).

        Returns
        -------
        A method of the same class or None
            A new method with twice the intervals (None past the method's largest grid);
            this one is unchanged.
        """
        n = 2 * (self.N or DEFAULT_N["collocation"])
        if (check is not None and check.bounds_only) or n > self._max_N:
            return None
        return dataclasses.replace(self, N=n)

    def solve(self, problem: Problem) -> Plan:
        """The OCP candidate on this grid (its transcription's ``_candidate``).

        Parameters
        ----------
        problem : Problem
            The problem.

        Returns
        -------
        Plan
            A candidate plan (``success`` means converged; :func:`solve` verifies it).
        """
        return self._candidate(problem)


def _settle_ipopt_fields(method) -> None:
    """Validate the IPOPT fields a transcription method shares, in place (it is frozen)."""
    set_options(method)
    put = functools.partial(object.__setattr__, method)
    if not isinstance(method.name, str):
        raise InputTypeError(f"name must be a str, got {type(method.name).__name__}")
    if not method.name.strip():
        raise InputError("name must not be empty")
    if isinstance(method.guess, str):
        lookup(dict.fromkeys(GUESSES, True), method.guess, "guess")
    elif not isinstance(method.guess, Plan):
        raise InputTypeError(f"guess must be a name or a Plan, got {type(method.guess).__name__}")
    put("tol", float(positive(method.tol, "tol")))
    put("max_iter", integer(method.max_iter, "max_iter", 1, 1_000_000))
    put("verbose", boolean(method.verbose, "verbose"))


@dataclass(frozen=True)
class Collocation(_RestToRestOCP):
    """Minimum-effort OCP by Gauss-Legendre collocation and IPOPT (the default OCP).

    Its ``solve`` returns a candidate (``success`` means IPOPT converged);
    :func:`~pdfbench.planning.solve` verifies it and refines the grid.

    Parameters
    ----------
    N : int, optional
        Intervals (default ``DEFAULT_N["collocation"]``, 8; 2..25000).
    degree : int, default 7
        Collocation points per interval (1..12): J converges at order ``2 degree``.
    name : str, default "ocp"
        Planner name of its plans.
    solver_options : Mapping[str, str | int | float | bool], optional
        Further IPOPT options (see :func:`~pdfbench.planning.plan_ocp`), checked by IPOPT
        when the method is made and stored as sorted ``(name, value)`` pairs.
    guess : {"beta", "linear", "zero"} or Plan, default "beta"
        Initial guess, or a collocation plan of the same model and mesh to warm-start from
        (see :func:`~pdfbench.planning.plan_ocp`).
    tol : float, default 1e-10
        IPOPT's tolerance (on the problem scaled by the Beta plan's cost and amplitudes).
    max_iter : int, default 1000
        IPOPT's iteration limit.
    verbose : bool, default False
        Show IPOPT's log.
    shooting_N : int, optional
        Intervals of the multiple-shooting plan collocation hands an active bound on |q_b|
        to (default ``max(DEFAULT_N["shooting"], N)``; ``refined`` doubles it).
    """

    N: int | None = None
    degree: int = DEGREE
    name: str = "ocp"
    solver_options: Mapping[str, object] | SolverOptions | None = None
    guess: str | Plan = field(default="beta", compare=False, repr=False)
    tol: float = 1e-10
    max_iter: int = 1000
    verbose: bool = False
    shooting_N: int | None = field(default=None, compare=False, repr=False)
    _what = "collocation"
    _max_N = MAX_INTERVALS["collocation"]

    def __post_init__(self) -> None:
        _settle_ipopt_fields(self)
        if self.N is not None:
            object.__setattr__(self, "N", integer(self.N, "N", 2, self._max_N))
        object.__setattr__(self, "degree", integer(self.degree, "degree", 1, 12))
        if self.shooting_N is not None:
            n = integer(self.shooting_N, "shooting_N", 2, MAX_INTERVALS["shooting"])
            object.__setattr__(self, "shooting_N", n)

    def supports(self, problem: Problem) -> str | None:
        """None for a rest-to-rest effort problem without ``input_bounds``.

        Parameters
        ----------
        problem : Problem
            The problem.

        Returns
        -------
        str or None
            None, or one line saying why not.
        """
        if problem.input_bounds is not None:
            return (
                "collocation takes no input_bounds (with a bound on tau at its points it rings "
                "on a bounded arc): use FirstOrderHold or MultipleShooting"
            )
        return super().supports(problem)

    def refined(self, plan: Plan | None = None, check: Check | None = None):
        """Twice the intervals, and twice the shooting grid where |q_b|'s bound handed over.

        Parameters
        ----------
        plan : Plan, optional
            The candidate that failed the check: where it is the multiple-shooting plan
            collocation hands an active bound on |q_b| to, its grid is doubled too.
        check : Check, optional
            What the check found: with ``bounds_only``, None (``solve`` moves the bound).

        Returns
        -------
        Collocation or None
            A new method; None where only a bound between the nodes fails, or past
            ``MAX_INTERVALS``.
        """
        finer = super().refined(plan, check)
        if finer is not None and plan is not None and _handed_over(plan):
            n = 2 * plan.n_grid
            fits = n <= MAX_INTERVALS["shooting"]
            finer = dataclasses.replace(finer, shooting_N=n) if fits else None
        return finer

    def _candidate(self, problem: Problem) -> Plan:
        return _colloc_candidate(problem, self)


@dataclass(frozen=True)
class FirstOrderHold(_RestToRestOCP):
    """Minimum-effort OCP by multiple shooting with a first-order hold, RK4 and IPOPT.

    ``plan_ocp(method="shooting")``: ``u`` continuous piecewise linear, each interval
    propagated by ``substeps`` RK4 steps; J converges as O(h^4). The only discretisation
    here that takes ``input_bounds`` (enforced at the nodes; the verifier checks them
    between the nodes too).

    Parameters
    ----------
    N : int, default 100
        Shooting intervals (2..100000).
    substeps : int, default 4
        RK4 steps per interval (1..64).
    name, solver_options, guess, tol, max_iter, verbose
        As :class:`~pdfbench.planning.Collocation` (``guess`` a name only).
    """

    N: int = 100
    substeps: int = 4
    name: str = "ocp"
    solver_options: Mapping[str, object] | SolverOptions | None = None
    guess: str = "beta"
    tol: float = 1e-10
    max_iter: int = 1000
    verbose: bool = False
    _what = "multiple shooting"

    def __post_init__(self) -> None:
        _settle_ipopt_fields(self)
        if isinstance(self.guess, Plan):  # a warm start fits collocation only
            object.__setattr__(self, "guess", "beta")
        object.__setattr__(self, "N", integer(self.N, "N", 2, self._max_N))
        object.__setattr__(self, "substeps", integer(self.substeps, "substeps", 1, 64))

    def _candidate(self, problem: Problem) -> Plan:
        return _hold_candidate(problem, self)


def plan_ocp(
    model: PDFModel,
    shift: float,
    T: float = 10.0,
    *,
    method: str | None = None,
    N: int | None = None,
    degree: int = DEGREE,
    substeps: int = 4,
    guess: str | Plan = "beta",
    qb_bound: float | None = None,
    input_bounds: tuple[float, float] | None = None,
    tol: float = 1e-10,
    max_iter: int = 1000,
    verbose: bool = False,
    check_tol: float = 1e-6,
    refine: int = RETRIES,
    solver_options: Mapping[str, object] | None = None,
) -> Plan:
    """Minimum-effort rest-to-rest plan by direct collocation (or multiple shooting) and IPOPT.

    ``solve(Problem(model, T, shift=shift, ...), Collocation(...))``, or
    :class:`~pdfbench.planning.FirstOrderHold` for ``method="shooting"``: the method gives
    IPOPT's candidate, the one verifier (:func:`~pdfbench.planning.check_plan`) judges it,
    and a plan that fails the check is solved again on twice the intervals (or, where only
    a bound is exceeded between the nodes, with that bound moved inward).

    Parameters
    ----------
    model : PDFModel
        The system (the same object the Beta planner takes).
    shift : float
        Desired fiber displacement q_des.
    T : float, default 10.0
        Duration [s].
    method : {"collocation", "shooting"}, default "collocation"
        Gauss-Legendre collocation of degree ``degree`` (J converges at order
        ``2 degree``), or multiple shooting with a first-order hold and RK4 (order 4).
        The default is "shooting" when ``input_bounds`` is given.
    N : int, optional
        Mesh intervals (default ``DEFAULT_N``: 8 for collocation, 100 for shooting).
    degree : int, default 7
        Collocation points per interval (collocation only, 1..12).
    substeps : int, default 4
        RK4 steps per interval (shooting only).
    guess : {"beta", "linear", "zero"} or Plan, default "beta"
        Initial guess: the Beta plan of the same problem (falls back to "linear" if the
        Beta shape cannot reach the shift), a straight line in q_f, or all zeros; or a
        warm start: a successful collocation plan of this model on the same mesh (same
        ``N`` and ``degree``), whose solution starts the solver (a plan that does not fit
        falls back to "beta").
    qb_bound : float, optional
        Bound on |q_b| [rad], on top of the model's working limit; the NLP holds it at the
        nodes and the verifier on a dense grid between them. Where the bound is active,
        collocation hands the problem to multiple shooting (the message says so).
    input_bounds : (float, float), optional
        ``(lo, hi)``: bounds on the physical input tau (``model.input_name`` in
        ``model.input_unit``, e.g. the cart force [N]); ``-inf``/``inf`` leave a side
        free; must contain 0. Shooting only. Held by the NLP at every node and checked by
        the verifier between them. An unreachable shift under the bound gives
        ``success=False`` with a message naming the bound.
    tol : float, default 1e-10
        IPOPT's convergence tolerance (on the problem scaled by the Beta plan's cost and
        amplitudes).
    max_iter : int, default 1000
        IPOPT's iteration limit.
    verbose : bool, default False
        Show IPOPT's banner and iteration log.
    check_tol : float, default 1e-6
        Tolerance of the independent check, relative to max(1, |shift|) (``solve``'s
        ``tol``).
    refine : int, default RETRIES
        Further solves after a candidate fails the check (0..8), each on twice the
        intervals (at most ``MAX_INTERVALS[method]``) or with an exceeded bound moved inward;
        ``n_grid`` reports the grid used; 0 never retries, not even for a bound on |q_b|
        that the plan exceeds between the nodes.
    solver_options : Mapping[str, str | int | float | bool], optional
        Further IPOPT options (``{"max_iter": 3}``, ``{"mu_strategy": "monotone"}``),
        set over pdfbench's own (a value here wins, also over ``tol`` and ``max_iter``);
        checked by IPOPT before any solve (see ``pdfbench.planning.ipopt.ipopt_options``),
        part of the solver's cache key, and named at the end of the plan's message.

    Returns
    -------
    Plan
        ``planner="ocp"``, ``q_max=None``; ``status`` IPOPT's return status or
        ``"check failed"``; the message names the guess used and what the check found.
        The collocation trajectory keeps IPOPT's final-state multiplier for
        :func:`~pdfbench.planning.a_posteriori_error`.

    Raises
    ------
    InputError
        Bad arguments (a ValueError), including ``N`` above ``MAX_INTERVALS[method]``
        and an IPOPT option IPOPT refuses.
    InputTypeError
        An argument of the wrong type (a TypeError and a ValueError).
    """
    pdf_model(model)
    shift, T = validate_problem(shift, T)
    ib = rest_input_bounds(input_bounds, model.input_unit)
    if method is None:
        method = "collocation" if ib is None else "shooting"
    lookup(dict.fromkeys(METHODS, True), method, "method")
    if ib is not None and method != "shooting":
        raise InputError(
            "input_bounds needs method='shooting' (collocation with a bound on tau at its "
            "points rings on the bounded arcs and misses the check)"
        )
    degree, substeps = integer(degree, "degree", 1, 12), integer(substeps, "substeps", 1, 64)
    common = dict(
        solver_options=solver_options, guess=guess, tol=tol, max_iter=max_iter, verbose=verbose
    )
    if method == "collocation":
        how = Collocation(N=N, degree=degree, **common)
    else:
        how = FirstOrderHold(N=DEFAULT_N[method] if N is None else N, substeps=substeps, **common)
    check_tol, refine = positive(check_tol, "check_tol"), integer(refine, "refine", 0, 8)
    problem = Problem(model, T, shift=shift, qb_bound=qb_bound, input_bounds=ib)
    plan = solve(problem, how, tol=check_tol, retries=refine)
    if how.solver_options:
        plan = dataclasses.replace(plan, message=plan.message + options_note(how.solver_options))
    return plan


def _run(solver, w0, P, lbw, ubw, lbg, ubg, problem: Problem, N: int, disc: str):
    """One IPOPT call; (sol, status, iters, converged, seconds) or a failed Plan."""
    t0 = time.perf_counter()
    try:
        sol = solver(x0=w0, p=P, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
        status, iters, converged = ipopt_stats(solver)
    except RuntimeError as e:  # casadi raises on evaluation errors it cannot recover from
        return None, failed_plan(
            problem, "ocp", NON_IPOPT_EXCEPTION, str(e).splitlines()[0],
            solve_time_s=time.perf_counter() - t0, iterations=-1, n_grid=N,
            discretisation=disc,
        )  # fmt: skip
    return (sol, status, iters, converged, time.perf_counter() - t0), None


def _outcome(problem: Problem, m, out: tuple, traj, J: float, N: int, disc: str, **kw) -> Plan:
    """The candidate of a converged solve, or a failed plan saying why IPOPT stopped."""
    status, iters, converged, seconds, used = out
    model, ib = problem.model, problem.input_bounds
    text = IPOPT_STATUS.get(status, status)
    if ib is not None and status == INFEASIBLE_PROBLEM:
        text = (
            "IPOPT found the constraints infeasible: the shift cannot be reached within "
            f"{_bound_text(model, ib)} and the bound on |q_b| in this T"
        )
    fields = dict(iterations=iters, n_grid=N, discretisation=disc, solve_time_s=seconds)
    if converged:
        message = f"{text} (guess: {used})"
        return candidate(problem, m.name, traj, J, status=status, message=message, **fields, **kw)
    message = f"{text} ({status}) after {iters} iterations (guess: {used})"
    if status in _INFEASIBLE or ib is not None:
        message += f"; the working limit is {working_limit(model, problem.qb_bound)[1]}"
    if ib is not None and status != INFEASIBLE_PROBLEM:
        message += f"; {_bound_text(model, ib)} may be too tight for this shift in this T"
    return candidate(
        problem, m.name, traj, J, success=False, status=status, message=message, **fields, **kw
    )  # the last iterate, for diagnosis


def _colloc_candidate(problem: Problem, m: Collocation) -> Plan:
    """IPOPT's collocation plan of ``problem`` (or the shooting one where |q_b|'s bound is
    active), unverified."""
    model, shift, T, qb_bound = problem.model, problem.shift, problem.T, problem.qb_bound
    N, d = m.N or DEFAULT_N["collocation"], m.degree
    disc = _disc_colloc(N, d)
    solver = _colloc_solver(model, N, d, m.tol, m.max_iter, m.verbose, tuple(m.solver_options))
    qlim, _ = working_limit(model, qb_bound)
    bp, Sx, Js = _scales(model, shift, T, qb_bound)
    warm = _warm_start(m.guess, model, T, qb_bound) if isinstance(m.guess, Plan) else None
    if warm is not None and warm.size == _n_var(N, d):
        w0, used = warm, "previous solution"
    else:
        guess = m.guess if isinstance(m.guess, str) else "beta"
        w0, used = _colloc_guess(model, shift, T, N, d, guess, bp, Sx, Js)
    mesh, cidx, uidx = _layout(N, d)
    lbw, ubw, qrows = _colloc_bounds(N, d, shift, Sx)
    lbg = ubg = np.zeros(N * (4 * d + 4))
    P = np.r_[T, Js, Sx, np.asarray(model.pvec, dtype=float).ravel()]
    # The bound on |q_b| is left out of the first solve where the guess stays well inside
    # it (bounds cost IPOPT two or three more iterations); a solution that crosses it
    # hands the problem to multiple shooting (below).
    lazy = bp is not None and used != "linear" and used != "zero" and bp.qb_peak < 0.8 * qlim
    if not lazy:
        lbw[qrows], ubw[qrows] = -qlim / Sx[2], qlim / Sx[2]
    out, failed = _run(solver, w0, P, lbw, ubw, lbg, ubg, problem, N, disc)
    if failed is not None:
        return failed
    sol, status, iters, converged, solve_time = out
    wsol = sol["x"].full().ravel()
    qb_max = np.max(np.abs(wsol[qrows])) * Sx[2]
    if qb_max > qlim if lazy else qb_max >= qlim * (1 - 1e-6):
        # The bound on |q_b| is active: on a constrained arc Gauss collocation with the
        # bound at its points rings (u oscillates between the points and the check misses
        # by 1e-4 even at N = 128); multiple shooting with a first-order hold does not.
        return _shooting_instead(problem, m, N, solve_time, iters)
    xs, xc = wsol[mesh] * Sx, wsol[cidx] * Sx
    uc = wsol[uidx] * math.sqrt(Js / T)
    J = 0.5 * (T / N) * float(np.sum(uc**2 * collocation_tables(d).weights[None, :]))
    lam_T = -sol["lam_x"].full().ravel()[mesh[-1]] * Js / Sx  # dJ*/dx(T), physical units
    traj = _CollocationTrajectory(model, T, xs, xc, uc, lam_T)
    if qb_bound is not None and converged and _bulges(traj, T, qb_bound):
        return _shooting_instead(problem, m, N, solve_time, iters)  # the bound is active
    return _outcome(problem, m, (status, iters, converged, solve_time, used), traj, J, N, disc)


def _colloc_bounds(
    N: int, d: int, shift: float, Sx: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scaled variable bounds of the collocation NLP: rest at 0, ``(shift, 0, 0, 0)`` at T.

    Returns
    -------
    lbw, ubw : ndarray, shape (n_var,)
        Free except the end states (the bound on |q_b| is the caller's to set).
    qrows : ndarray
        Indices of q_b strictly inside (0, T): mesh and collocation points.
    """
    mesh, cidx, _ = _layout(N, d)
    nv = _n_var(N, d)
    lbw, ubw = np.full(nv, -np.inf), np.full(nv, np.inf)
    qrows = np.r_[mesh[1:-1, 2], cidx[:, :, 2].ravel()]  # q_b inside (0, T)
    lbw[mesh[0]] = ubw[mesh[0]] = 0.0
    lbw[mesh[-1]] = ubw[mesh[-1]] = np.array([shift, 0.0, 0.0, 0.0]) / Sx
    return lbw, ubw, qrows


def _bulges(traj: _CollocationTrajectory, T: float, bound: float) -> bool:
    """Whether |q_b| passes ``bound`` between the collocation points (the verifier's grid)."""
    x, _ = traj.sample(np.linspace(0.0, T, DENSE_SAMPLES))
    return float(np.max(np.abs(x[:, 2]))) > bound * (1.0 + BOUND_SLACK)


def _handed_over(plan: Plan) -> bool:
    """Whether a plan of :class:`Collocation` is the multiple-shooting one it handed to."""
    return plan.discretisation.startswith("multiple shooting")


def _shooting_instead(problem: Problem, m: Collocation, N: int, spent: float, iters: int) -> Plan:
    """The multiple-shooting candidate of ``problem``, after a collocation solve of
    ``spent`` s and ``iters`` iterations met the bound on |q_b| (the message says so)."""
    hold = FirstOrderHold(
        N=m.shooting_N or max(DEFAULT_N["shooting"], N), name=m.name,
        solver_options=m.solver_options, guess=m.guess if isinstance(m.guess, str) else "beta",
        tol=m.tol, max_iter=m.max_iter, verbose=m.verbose,
    )  # fmt: skip
    plan = _hold_candidate(problem, hold)
    why = working_limit(problem.model, problem.qb_bound)[1]
    note = f"the bound on |q_b| ({why}) is active: solved by multiple shooting; "
    return dataclasses.replace(
        plan,
        message=note + plan.message,
        solve_time_s=plan.solve_time_s + spent,
        iterations=plan.iterations + iters,
    )


def a_posteriori_error(plan: Plan, check: str = "cvodes") -> float:
    """The adjoint-weighted estimate of a collocation plan's relative error in J.

    The planned input is simulated on the full model (6) from rest (``check``: CVODES
    with tolerances 1e-12, or RK4 on at least ``CHECK_STEPS`` mesh-aligned steps); moving
    the target by the miss ``r`` changes the optimum by ``lambda_T . r`` to first order, so
    ``lambda_T . r / J`` estimates J's relative error (``lambda_T`` IPOPT's multiplier of
    the final state, in physical units).

    Parameters
    ----------
    plan : Plan
        A collocation plan of :func:`~pdfbench.planning.plan_ocp` (with its trajectory).
    check : {"cvodes", "rk4"}, default "cvodes"
        The integrator of the simulation.

    Returns
    -------
    float
        The signed estimate; NaN for a plan without a collocation trajectory or a
        simulation that fails.
    """
    instance(plan, "plan", Plan, "a pdfbench Plan")
    lookup(dict.fromkeys(("rk4", "cvodes"), True), check, "check")
    tr = plan.trajectory
    if not isinstance(tr, _CollocationTrajectory) or not plan.J > 0:
        return math.nan
    N, d = tr.uc.shape
    spec = PiecewisePolynomialInput(N, d)
    steps = N * -(-CHECK_STEPS // N) if check == "rk4" else N
    try:
        xT, _, _ = check_final_state(tr.model, spec, tr.uc.ravel(), plan.T, check, steps)
    except RuntimeError:  # CVODES gives up on NaN/inf
        return math.nan
    residual = xT - np.asarray(plan.xf, dtype=float)
    if not np.all(np.isfinite(residual)):
        return math.nan
    return float(tr.adjoint @ residual) / plan.J


def _disc_colloc(N: int, d: int) -> str:
    return f"Gauss-Legendre collocation, {N} intervals of degree {d}"


# --------------------------------------------------------------------------------------
# Multiple shooting (the earlier discretisation, kept as a cross-check)
# --------------------------------------------------------------------------------------


def _interval(model: PDFModel, substeps: int) -> ca.Function:
    """(x_k, u_k, u_k+1, h, frac) -> x after frac*h, u linear from u_k to u_k+1 over h."""
    return shared(model, _build_interval, substeps)


def _build_interval(model: PDFModel, substeps: int) -> ca.Function:
    x, u0, u1 = ca.SX.sym("x", 4), ca.SX.sym("u0"), ca.SX.sym("u1")
    h, frac = ca.SX.sym("h"), ca.SX.sym("frac")

    def f(xx, t):
        return model.rhs(xx, u0 + (u1 - u0) * t / h)

    xs = rk4(f, x, 0.0, frac * h / substeps, substeps)
    return ca.Function("interval", [x, u0, u1, h, frac, model.pvec], [xs])


def _solver(model, N, substeps, tol, max_iter, verbose, bounded=False, extra=()):
    # One NLP per system and discretisation; the model parameters follow T in its p.
    args = (N, substeps, tol, max_iter, verbose, bounded, extra)
    return compiled(model.system, _build_solver, *args)


def _build_solver(system, N, substeps, tol, max_iter, verbose, bounded, extra=()):
    model = system.symbolic()
    F = _interval(model, substeps)
    T = ca.SX.sym("T")
    h = T / N
    # Interleaving w = [x_0, u_0, x_1, u_1, ..., x_N, u_N] puts every shooting constraint's
    # variables next to each other, so the constraint Jacobian and the Lagrangian Hessian
    # are banded and MUMPS factorises them with no fill-in beyond the band.
    w = ca.SX.sym("w", 5 * (N + 1))
    X = ca.reshape(w, 5, N + 1)
    xs, us = X[:4, :], X[4, :]
    Fm = F.map(N)
    xnext = Fm(xs[:, :-1], us[:-1], us[1:], h, 1.0)
    g = ca.vec(xnext - xs[:, 1:])
    if bounded:  # the physical input at the N + 1 nodes
        g = ca.vertcat(g, model.physical_input.map(N + 1)(xs, us).T)
    J = h / 3 * ca.sumsqr(us[:-1]) + h / 3 * ca.sumsqr(us[1:]) + h / 3 * ca.dot(us[:-1], us[1:])
    J = 0.5 * J
    return ca.nlpsol(
        "ocp",
        "ipopt",
        {"x": w, "p": ca.vertcat(T, model.pvec), "f": J, "g": g},
        _opts(tol, max_iter, verbose, extra),
    )


@dataclass(frozen=True)
class _OCPTrajectory:
    model: PDFModel
    T: float
    xs: np.ndarray  # (N+1, 4) node states
    us: np.ndarray  # (N+1,) node inputs
    substeps: int

    @property
    def breakpoints(self) -> np.ndarray:
        """The shooting nodes [s], shape (N + 1,): where the piecewise-linear input kinks."""
        return np.linspace(0.0, self.T, self.us.size)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        N = self.us.size - 1
        h = self.T / N
        k = np.minimum((t / h).astype(int), N - 1)
        frac = (t - k * h) / h
        u = self.us[k] + (self.us[k + 1] - self.us[k]) * frac
        F = self.model.system.mapped(shared(self.model, _build_interval, self.substeps).fn, t.size)
        p = np.tile(np.asarray(self.model.pvec, dtype=float).ravel(), t.size)
        x = evaluate_columns(F, self.xs[k], self.us[k], self.us[k + 1], np.full(t.size, h), frac, p)
        return x, u


def _guess(model, shift, T, N, guess, qb_bound):
    t = np.linspace(0.0, T, N + 1)
    if guess == "beta":
        bp = plan_beta(model, shift, T, qb_bound=qb_bound, verify=False)
        if bp.success:
            x, u = bp.sample(t)
            return np.column_stack([x, u]).ravel(), "beta"
        guess = "linear"  # the Beta shape cannot reach it; the OCP may still
    z = np.zeros((N + 1, 5))
    if guess == "linear":
        z[:, 0] = shift * t / T
        z[:, 1] = shift / T
    return z.ravel(), guess


def _hold_candidate(problem: Problem, m: FirstOrderHold) -> Plan:
    """IPOPT's first-order-hold shooting plan of ``problem``, unverified."""
    model, shift, T, ib = problem.model, problem.shift, problem.T, problem.input_bounds
    N = m.N
    disc = _disc(N, m.substeps)
    extra = tuple(m.solver_options)
    solver = _solver(model, N, m.substeps, m.tol, m.max_iter, m.verbose, ib is not None, extra)
    qlim, _ = working_limit(model, problem.qb_bound)
    w0, used = _guess(model, shift, T, N, m.guess, problem.qb_bound)
    lbw = np.tile([-np.inf, -np.inf, -qlim, -np.inf, -np.inf], N + 1)
    ubw = -lbw
    lbw[:4] = ubw[:4] = 0.0
    lbw[5 * N : 5 * N + 4] = ubw[5 * N : 5 * N + 4] = [shift, 0.0, 0.0, 0.0]
    lbg, ubg = np.zeros(4 * N), np.zeros(4 * N)
    if ib is not None:
        lbg, ubg = np.r_[lbg, np.full(N + 1, ib[0])], np.r_[ubg, np.full(N + 1, ib[1])]
    P = np.r_[T, np.asarray(model.pvec, dtype=float).ravel()]
    out, failed = _run(solver, w0, P, lbw, ubw, lbg, ubg, problem, N, disc)
    if failed is not None:
        return failed
    sol, status, iters, converged, solve_time = out
    Z = sol["x"].full().ravel().reshape(N + 1, 5)
    xs, us = Z[:, :4].copy(), Z[:, 4].copy()
    J = 0.5 * (T / N) / 3 * float(np.sum(us[:-1] ** 2 + us[:-1] * us[1:] + us[1:] ** 2))
    traj = _OCPTrajectory(model, T, xs, us, m.substeps)
    return _outcome(problem, m, (status, iters, converged, solve_time, used), traj, J, N, disc)


def _disc(N: int, substeps: int) -> str:
    return f"multiple shooting, {N} intervals, piecewise-linear u, RK4 x{substeps}"


# --------------------------------------------------------------------------------------
# Sweeps, refinement, the continuous optimum
# --------------------------------------------------------------------------------------


def plan_ocp_sweep(
    model: PDFModel, shifts, T: float = 10.0, *, warm_start: bool = True, **options
) -> list[Plan]:
    """:func:`plan_ocp` along a sequence of shifts with one built solver, warm-started.

    The solver is built (or taken from the cache) once: T and the scales are its
    parameters and the shift enters through the bounds of the final state. With
    ``warm_start`` each solve (after the first) starts from the previous solution, in the
    solver's scaled variables (states relative to the shift and the Beta amplitude, so the
    previous optimum is a close guess for the next shift).

    Parameters
    ----------
    model : PDFModel
        The system.
    shifts : array_like, shape (n,)
        Desired fiber shifts, in the order they are solved.
    T : float, default 10.0
        Duration [s].
    warm_start : bool, default True
        Start each solve from the previous solution (else from ``guess``).
    **options
        Any keyword of :func:`~pdfbench.planning.plan_ocp` (collocation only).

    Returns
    -------
    list of Plan
        One per shift.

    Raises
    ------
    InputError
        Bad arguments, as :func:`~pdfbench.planning.plan_ocp`, or ``method="shooting"``.
    """
    ss = vector(shifts, "shifts")
    warm_start = boolean(warm_start, "warm_start")
    if options.get("method") not in (None, "collocation") or options.get("input_bounds"):
        raise InputError("plan_ocp_sweep needs method='collocation' (and no input_bounds)")
    plans, prev = [], None
    for s in ss:
        guess = prev if warm_start and prev is not None else options.get("guess", "beta")
        p = plan_ocp(model, float(s), T, **{**options, "guess": guess})
        plans.append(p)
        prev = p if p.success else None
    return plans


def _warm_start(plan: Plan, model: PDFModel, T: float, qb_bound) -> np.ndarray | None:
    """A previous collocation plan's solution as a start, or None if it cannot be one."""
    if not (plan.success and isinstance(plan.trajectory, _CollocationTrajectory)):
        return None
    if plan.system != model.name:
        return None
    return _rescaled(plan, model, T, qb_bound)


def _rescaled(plan: Plan, model: PDFModel, T: float, qb_bound) -> np.ndarray:
    """A plan's solution in the scaled variables of its own problem."""
    tr = plan.trajectory
    N, d = tr.uc.shape
    _, Sx, Js = _scales(model, plan.shift, T, qb_bound)
    mesh, cidx, uidx = _layout(N, d)
    w = np.empty(_n_var(N, d))
    w[mesh], w[cidx], w[uidx] = tr.xs / Sx, tr.xc / Sx, tr.uc / math.sqrt(Js / T)
    return w


def refinement_study(
    model: PDFModel,
    shift: float,
    T: float = 10.0,
    grids: tuple[int, ...] = (25, 50, 100, 200, 400),
    substeps: int = 4,
    *,
    method: str = "shooting",
    degree: int = DEGREE,
    reference: float | None = None,
    check: str | None = None,
) -> pd.DataFrame:
    """J on successively finer grids, the observed order and a Richardson limit.

    Parameters
    ----------
    model : PDFModel
        The system.
    shift : float
        Desired fiber shift.
    T : float, default 10.0
        Duration [s].
    grids : tuple of int
        Mesh intervals, each twice the previous.
    substeps : int, default 4
        RK4 steps per interval (shooting).
    method : {"shooting", "collocation"}, default "shooting"
        Discretisation refined.
    degree : int, default 7
        Collocation degree.
    reference : float, optional
        The continuous optimum to measure errors against (default: the Richardson limit
        of the finest three grids).
    check : {"rk4", "cvodes"}, optional
        The integrator of :func:`~pdfbench.planning.a_posteriori_error` (default RK4); it
        sets the floor of the estimate (about 5e-11 relative with either).

    Returns
    -------
    pandas.DataFrame
        One row per grid: ``N``, ``J``, ``success``, ``iterations``, ``solve_time_s``,
        ``order`` (observed from this and the two coarser grids), ``J_extrapolated``
        (Richardson with the observed order), ``rel_err`` (against ``reference``) and
        ``est_rel_err`` (the plan's a-posteriori estimate; NaN for shooting).
    """
    import pandas as pd  # lazily: pandas costs ~0.2 s of start-up the planners do not need

    rows = []
    for n in grids:
        kw = {"substeps": substeps} if method == "shooting" else {"degree": degree}
        p = plan_ocp(model, shift, T, method=method, N=int(n), refine=0, **kw)
        est = a_posteriori_error(p, check or "rk4")
        rows.append(
            dict(
                N=int(n),
                J=p.J,
                success=p.success,
                iterations=p.iterations,
                solve_time_s=p.solve_time_s,
                est_rel_err=est,
            )
        )
    df = pd.DataFrame(rows)
    Js, Ns = df["J"].to_numpy(), df["N"].to_numpy()
    order, extra = [math.nan, math.nan], [math.nan, math.nan]
    for i in range(2, len(Js)):
        ratio = Ns[i] / Ns[i - 1]
        p_obs = observed_order(Js[i - 2], Js[i - 1], Js[i], ratio)
        order.append(p_obs)
        extra.append(richardson(Js[i - 1], Js[i], ratio, p_obs))
    df["order"] = order
    df["J_extrapolated"] = extra
    ref = extra[-1] if reference is None else float(reference)
    df["rel_err"] = (df["J"] - ref) / ref
    return df[
        [
            "N",
            "J",
            "success",
            "iterations",
            "solve_time_s",
            "order",
            "J_extrapolated",
            "rel_err",
            "est_rel_err",
        ]
    ]


def converged_cost(model: PDFModel, shift: float, T: float = 10.0) -> tuple[float, bool]:
    """The continuous optimum by Richardson extrapolation of multiple shooting (N = 200 and
    400, order 4): a cross-check independent of the default collocation plan.

    Parameters
    ----------
    model : PDFModel
        The system.
    shift : float
        Desired fiber shift.
    T : float, default 10.0
        Duration [s].

    Returns
    -------
    J : float
        Extrapolated optimal cost.
    success : bool
        Both solves succeeded.
    """
    return converged_optimum(model, shift, T)[:2]


class Optimum(NamedTuple):
    """:func:`converged_optimum`'s result."""

    J: float  #: extrapolated optimal cost
    success: bool  #: both solves succeeded
    solve_time_s: float  #: the two solves' own time [s] (building the solvers excluded)


def converged_optimum(model: PDFModel, shift: float, T: float = 10.0) -> Optimum:
    """:func:`converged_cost` with the time its two solves took.

    Parameters
    ----------
    model : PDFModel
        The system.
    shift : float
        Desired fiber shift.
    T : float, default 10.0
        Duration [s].

    Returns
    -------
    Optimum
        ``J``, ``success`` and ``solve_time_s`` (the plans' own solve times: a first call
        in a process also builds both solvers, which is not solving).
    """
    a = plan_ocp(model, shift, T, method="shooting", N=200, refine=0)
    b = plan_ocp(model, shift, T, method="shooting", N=400, refine=0)
    J = richardson(a.J, b.J, 2.0, ORDER)
    return Optimum(J, a.success and b.success, a.solve_time_s + b.solve_time_s)
