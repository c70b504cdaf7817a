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
optimum on every system and shift of the tables (see :func:`refinement_study`). The
independent check simulates the full model under the planned ``u(t)`` with RK4 on at
least 1024 steps aligned with the mesh (an integrator the plan was not made with).

``method="shooting"``: the earlier discretisation, kept as a cross-check: ``u``
continuous piecewise linear (first-order hold, nodal values ``u_0..u_N``), states
propagated over each interval by ``substeps`` RK4 steps, cost integrated exactly; J
converges as O(h^4) (1e-7 relative at N = 100), checked by CVODES.

Every solver is built once per (model, discretisation, options) and cached outside the
frozen model (:mod:`pdfbench.cache`); T and the variable scales are parameters of the
solver and the shift enters through the bounds of the final state, so a sweep over
shifts and durations reuses one solver (:func:`plan_ocp_sweep` also warm-starts each
solve from the previous one).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..cache import compiled, shared
from ..models import PDFModel, pdf_model
from ..numerics import observed_order, richardson, rk4
from ..validation import (
    InputError,
    InputTypeError,
    boolean,
    integer,
    lookup,
    positive,
    vector,
)
from .beta import plan_beta
from .check import PiecewiseLinearInput, check_final_state, checker
from .limits import bound_pair, validate_problem, working_limit
from .plan import Plan, with_bounds
from .status import (
    CHECK_FAILED,
    INFEASIBLE_PROBLEM,
    IPOPT_STATUS,
    NON_IPOPT_EXCEPTION,
    RESTORATION_FAILED,
    SOLVE_SUCCEEDED,
    UNKNOWN,
    USER_REQUESTED_STOP,
)
from .verifier import BOUND_SLACK, dense_qb_peak

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "plan_ocp",
    "plan_ocp_sweep",
    "refinement_study",
    "converged_cost",
    "collocation_tables",
    "PiecewisePolynomialInput",
    "GUESSES",
    "METHODS",
    "IPOPT_STATUS",
    "ORDER",
    "DEFAULT_N",
    "DEGREE",
    "CHECK_STEPS",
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

#: Initial guesses plan_ocp accepts.
GUESSES = ("beta", "linear", "zero")

#: IPOPT statuses that mean "no point satisfies the constraints" (or none was found).
_INFEASIBLE = (INFEASIBLE_PROBLEM, RESTORATION_FAILED)

#: Normalised IPOPT options: sorted ``(name, value)`` pairs, hashable (a cache key).
SolverOptions = tuple[tuple[str, "str | int | float | bool"], ...]


# --------------------------------------------------------------------------------------
# User IPOPT options (``solver_options``)
# --------------------------------------------------------------------------------------


def ipopt_options(options: object, name: str = "solver_options") -> SolverOptions:
    """Validate user IPOPT options and return them as sorted ``(name, value)`` pairs.

    The pairs are hashable, so they can be part of a solver's cache key, and are passed
    to IPOPT as ``ipopt.<name>`` over pdfbench's own defaults (a user value wins). Every
    name and value is checked by IPOPT itself, on a solver of a one-variable problem built
    once per set of options (no solve), so a bad option is refused before any work.

    Parameters
    ----------
    options : Mapping[str, str | int | float | bool] or None
        IPOPT option names and values (e.g. ``{"max_iter": 3}``); None for none.
    name : str, default "solver_options"
        Argument name, for the message.

    Returns
    -------
    tuple of (str, value) pairs
        Sorted by name; empty for None or an empty mapping.

    Raises
    ------
    InputTypeError
        Not a mapping, a name that is not a str, or a value that is not a str, int, float
        or bool.
    InputError
        A name IPOPT does not know or a value it refuses (one line naming the option), or
        a NaN value.
    """
    if options is None:
        return ()
    if not isinstance(options, Mapping):
        raise InputTypeError(
            f"{name} must be a mapping of IPOPT option names to values, got "
            f"{type(options).__name__}"
        )
    items = tuple(sorted(_option_item(k, v, name) for k, v in options.items()))
    why = _probe(items)
    if why is not None:
        raise InputError(f"{name}: {why}")
    return items


def _option_item(key: object, value: object, name: str) -> tuple[str, object]:
    """One option as a (str, exact scalar) pair; a wrong type is refused."""
    if not isinstance(key, str) or not key:
        raise InputTypeError(f"{name}: option names must be non-empty strings, got {key!r:.60}")
    if isinstance(value, np.generic):
        value = value.item()
    for kind in (bool, int, float, str):  # bool first: it is an int too
        if isinstance(value, kind):
            value = kind(value)
            break
    else:
        raise InputTypeError(
            f"{name}[{key!r}] must be a str, int, float or bool, got {type(value).__name__}"
        )
    if isinstance(value, float) and math.isnan(value):
        raise InputError(f"{name}[{key!r}] must not be NaN")
    return key, value


@functools.lru_cache(maxsize=256)
def _probe(items: SolverOptions) -> str | None:
    """None if IPOPT accepts the options, else one line naming the first it refuses."""
    if _try_options(items) is None:
        return None
    for item in items:  # find the culprit, for a message that names it
        why = _try_options((item,))
        if why is not None:
            return why
    return _try_options(items)  # only the combination is refused


def _try_options(items: SolverOptions) -> str | None:
    x = ca.SX.sym("x")
    opts = {"ipopt": {"print_level": 0, "sb": "yes", **dict(items)}, "print_time": False}
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):  # IPOPT's own explanation goes to stdout
            ca.nlpsol("solver_options_probe", "ipopt", {"x": x, "f": x**2}, opts)
    except RuntimeError as e:
        return _refusal(str(e), out.getvalue(), items)
    return None


def _refusal(error: str, printed: str, items: SolverOptions) -> str:
    """One line from CasADi's error and IPOPT's printed explanation."""
    lines = [ln.strip() for ln in error.splitlines() if ln.strip()]
    last = lines[-1] if lines else "refused"
    if "No such IPOPT option" in last:
        return "IPOPT has no option " + repr(last.rsplit(":", 1)[-1].strip())
    said = [ln.strip() for ln in printed.splitlines() if "Option:" in ln or "option" in ln]
    if said:
        return "IPOPT: " + said[0]
    if "type mismatch" in error and len(items) == 1:
        key, value = items[0]
        return f"IPOPT option {key!r} does not take a {type(value).__name__} ({value!r})"
    return "IPOPT refused " + ", ".join(f"{k}={v!r}" for k, v in items) + f" ({last})"


def options_note(options: SolverOptions) -> str:
    """``"; IPOPT options: a=1, b='x'"``, or "" for none (the plan's message records them).

    Parameters
    ----------
    options : tuple of (str, value) pairs
        As ``ipopt_options`` returns.

    Returns
    -------
    str
        The note to append to a plan's message.
    """
    if not options:
        return ""
    return "; IPOPT options: " + ", ".join(f"{k}={v!r}" for k, v in options)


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
    """pdfbench's IPOPT options with the user's ``extra`` ones over them."""
    out = _default_opts(tol, max_iter, verbose)
    out["ipopt"].update(extra)
    return out


def _default_opts(tol: float, max_iter: int, verbose: bool) -> dict:
    return {
        "ipopt": {
            "tol": tol,
            "max_iter": max_iter,
            "print_level": 5 if verbose else 0,
            "sb": "no" if verbose else "yes",
            "mu_strategy": "adaptive",
            "linear_solver": "mumps",
            "hessian_approximation": "exact",
            # IPOPT relaxes bounds by 1e-8 internally; give back a point inside the bounds.
            "honor_original_bounds": "yes",
            # The Beta guess is close to the optimum: skip the least-squares estimate of
            # the constraint multipliers (one KKT factorisation, ~1 ms) and start them at 0.
            "constr_mult_init_max": 0.0,
        },
        "print_time": verbose,
        "record_time": True,  # stats()["t_wall_total"]: IPOPT's own time, for benchmarks
    }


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
    error_estimate: float  # a-posteriori estimate of J's relative error (see plan_ocp)

    @property
    def breakpoints(self) -> np.ndarray:
        """The mesh's interval ends [s], shape (N + 1,): where the input's polynomials join."""
        return np.linspace(0.0, self.T, self.xs.shape[0])

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        N, d = self.uc.shape
        tb = collocation_tables(d)
        h = self.T / N
        t = np.asarray(t, dtype=float)
        k = np.clip((t / h).astype(int), 0, N - 1)
        sig = t / h - k
        cu = self.uc[k] @ tb.Cu.T  # (n, d) monomial coefficients
        u = np.polynomial.polynomial.polyval(sig, cu.T, tensor=False)
        nodes = np.concatenate([self.xs[:-1, None, :], self.xc], axis=1)  # (N, d+1, 4)
        cx = np.einsum("ij,nja->nia", tb.Cx, nodes[k])  # (n, d+1, 4)
        powers = sig[:, None] ** np.arange(d + 1)[None, :]
        x = np.einsum("ni,nia->na", powers, cx)
        return x, u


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


def _input_bounds(model: PDFModel, input_bounds) -> tuple[float, float] | None:
    if input_bounds is None:
        return None
    name = "input_bounds"
    lo, hi = bound_pair(input_bounds, name)
    if lo > 0 or hi < 0:
        raise InputError(
            f"{name} must contain 0 (the input that holds the system at rest), got "
            f"({lo:g}, {hi:g}) {model.input_unit}"
        )
    return float(lo), float(hi)


def _bound_note(model, traj, T, N, ib, where) -> str:
    """Where the input bound holds, and the largest excess on a 16-per-interval sample."""
    tt = np.linspace(0.0, T, 16 * N + 1)
    x, u = traj.sample(tt)
    tau = model.physical_input.map(tt.size)(x.T, u.reshape(1, -1)).full().ravel()
    excess = max(float(np.max(tau - ib[1])), float(np.max(ib[0] - tau)), 0.0)
    tail = f", exceeded by at most {excess:.2g} between them" if excess > 0 else ""
    return f"; {_bound_text(model, ib)} holds at the {where}{tail}"


def _bound_text(model: PDFModel, ib: tuple[float, float]) -> str:
    return f"the input bound {ib[0]:g} <= {model.input_name} <= {ib[1]:g} {model.input_unit}"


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
    check: str | None = None,
    refine: int = 2,
    solver_options: Mapping[str, object] | None = None,
) -> Plan:
    """Minimum-effort rest-to-rest plan by direct collocation (or multiple shooting) and IPOPT.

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
        Bound on |q_b| [rad] at the nodes, on top of the model's working limit.
    input_bounds : (float, float), optional
        ``(lo, hi)``: bounds on the physical input tau (``model.input_name`` in
        ``model.input_unit``, e.g. the cart force [N]); ``-inf``/``inf`` leave a side
        free; must contain 0. Collocation only. Enforced exactly at every collocation
        point and at both ends of every interval (the planned tau there is
        ``physical_input`` of the planned state and input); between those points tau is
        not constrained, and the largest excess found by sampling 16 points per interval
        is named in the message (it shrinks as O(h^degree)). An unreachable shift under
        the bound gives ``success=False`` with a message naming the bound.
    tol : float, default 1e-10
        IPOPT's convergence tolerance (on the problem scaled by the Beta plan's cost and
        amplitudes).
    max_iter : int, default 1000
        IPOPT's iteration limit.
    verbose : bool, default False
        Show IPOPT's banner and iteration log.
    check_tol : float, default 1e-6
        Tolerance of the independent simulation, relative to max(1, |shift|).
    check : {"rk4", "cvodes"}, optional
        Integrator of the independent simulation of the full model (6) under the planned
        input. Default: RK4 with at least ``CHECK_STEPS`` steps for collocation
        (an integrator the plan was not made with), CVODES for shooting (whose plan is
        made with RK4).
    refine : int, default 2
        If IPOPT converges but the independent simulation misses the target (the grid
        is too coarse for a fast, large motion), solve again on a grid twice as fine, at
        most this many times. ``n_grid`` reports the grid used; 0 never refines.
    solver_options : Mapping[str, str | int | float | bool], optional
        Further IPOPT options (``{"max_iter": 3}``, ``{"mu_strategy": "monotone"}``),
        set over pdfbench's own (a value here wins, also over ``tol`` and ``max_iter``);
        checked by IPOPT before any solve (see ``ipopt_options``), part of the
        solver's cache key, and named at the end of the plan's message.

    Returns
    -------
    Plan
        ``planner="ocp"``, ``q_max=None``; ``status`` is IPOPT's return status and
        ``message`` also names the guess actually used and, for collocation, the
        a-posteriori estimate of J's relative error: the adjoint-weighted miss of the
        independent simulation, ``lambda_T . r / J`` (J of the planned input is exact;
        moving the target by the miss ``r`` changes the optimum by ``lambda_T . r`` to
        first order).

    Raises
    ------
    InputError
        Bad arguments (a ValueError), including ``N * 2**refine`` above 100000 intervals
        and an IPOPT option IPOPT refuses.
    InputTypeError
        An argument of the wrong type (a TypeError and a ValueError).
    """
    pdf_model(model)
    shift, T = validate_problem(shift, T)
    ib = _input_bounds(model, input_bounds)
    if method is None:
        method = "collocation" if ib is None else "shooting"
    lookup(dict.fromkeys(METHODS, True), method, "method")
    if ib is not None and method != "shooting":
        raise InputError(
            "input_bounds needs method='shooting' (collocation with a bound on tau at its "
            "points rings on the bounded arcs and misses the check)"
        )
    N = DEFAULT_N[method] if N is None else integer(N, "N", 2, 100_000)
    degree = integer(degree, "degree", 1, 12)
    substeps = integer(substeps, "substeps", 1, 64)
    max_iter = integer(max_iter, "max_iter", 1, 1_000_000)
    warm = None
    if isinstance(guess, Plan):
        warm = _warm_start(guess, model, T, qb_bound)
        guess = "beta"
    elif isinstance(guess, str):
        lookup(dict.fromkeys(GUESSES, True), guess, "guess")
    else:
        raise InputTypeError(f"guess must be a name or a Plan, got {type(guess).__name__}")
    tol, check_tol = positive(tol, "tol"), positive(check_tol, "check_tol")
    if check is None:
        check = "rk4" if method == "collocation" else "cvodes"
    lookup(dict.fromkeys(("rk4", "cvodes"), True), check, "check")
    refine = integer(refine, "refine", 0, 8)
    if N * 2**refine > 100_000:  # the finest grid refinement may reach: memory and time
        raise InputError(f"N * 2**refine must be at most 100000, got {N} * 2**{refine}")
    verbose = boolean(verbose, "verbose")
    extra = ipopt_options(solver_options)
    qlim, why = working_limit(model, qb_bound)
    if method == "collocation":
        opts = (degree, check, warm)
        solve = _solve_colloc
    else:
        opts = (substeps, check, ib)
        solve = _solve_shooting
    args = (model, shift, T, guess, qb_bound, float(tol), max_iter, verbose, check_tol, qlim, why)
    plan = solve(N, *args, *opts, extra=extra)
    spent = plan.solve_time_s
    for _ in range(refine):
        if plan.success or plan.status != SOLVE_SUCCEEDED:
            break
        if method == "collocation":
            opts = (degree, check, None)
        plan = solve(2 * plan.n_grid, *args, *opts, extra=extra)
        spent += plan.solve_time_s
        plan = dataclasses.replace(
            plan, solve_time_s=spent, message=plan.message + f" (grid refined to N = {plan.n_grid})"
        )
    if qb_bound is not None and plan.success:
        plan = _held_between_nodes(plan, qb_bound, qlim, lambda q: solve(
            plan.n_grid, *args[:9], q, why, *opts, extra=extra))  # fmt: skip
    if extra:
        plan = dataclasses.replace(plan, message=plan.message + options_note(extra))
    return with_bounds(plan, qb_bound=qb_bound, input_bounds=ib)


#: Re-solves with a bound moved inward where the plan exceeds ``qb_bound`` between nodes.
_BOUND_RETRIES = 3


def _held_between_nodes(plan: Plan, qb_bound: float, qlim: float, resolve) -> Plan:
    """``plan`` if ``|q_b| <= qb_bound`` holds on the verifier's dense grid, not only at the
    nodes.

    The NLP bounds ``q_b`` at its nodes; the collocation polynomial (or the RK4 motion of a
    shooting interval) may bulge past it in between. Where it does, the bound the NLP sees
    moves inward by twice the excess and the problem is solved again, at most
    ``_BOUND_RETRIES`` times; a plan that still exceeds it fails with ``CHECK_FAILED``.
    ``qb_peak`` is the dense grid's.
    """
    spent = plan.solve_time_s
    for attempt in range(_BOUND_RETRIES + 1):
        peak = dense_qb_peak(plan)
        if peak <= qb_bound * (1.0 + BOUND_SLACK):
            return dataclasses.replace(plan, qb_peak=peak, solve_time_s=spent)
        if attempt == _BOUND_RETRIES:
            break
        qlim -= 1.05 * (peak - qb_bound)
        plan = resolve(qlim)
        spent += plan.solve_time_s
        if not plan.success:  # the tighter problem failed: its own status says why
            return dataclasses.replace(plan, solve_time_s=spent)
    return dataclasses.replace(
        plan,
        success=False,
        status=CHECK_FAILED,
        solve_time_s=spent,
        qb_peak=peak,
        message=f"{plan.message}; but |q_b| reaches {peak:.6g} between the nodes, beyond "
        f"qb_bound = {qb_bound:g} (after {_BOUND_RETRIES} re-solves with the bound moved in)",
    )


def _run(solver, w0, P, lbw, ubw, lbg, ubg, model, shift, T, N, disc):
    """One IPOPT call; (sol, status, iters, converged, seconds) or a failed Plan."""
    t0 = time.perf_counter()
    try:
        sol = solver(x0=w0, p=P, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
        status, iters, converged = _ipopt_stats(solver)
    except RuntimeError as e:  # casadi raises on evaluation errors it cannot recover from
        return None, Plan.failed(
            message=str(e).splitlines()[0],
            status=NON_IPOPT_EXCEPTION,
            planner="ocp",
            model=model,
            shift=shift,
            T=T,
            q_max=None,
            solve_time_s=time.perf_counter() - t0,
            iterations=-1,
            n_grid=N,
            discretisation=disc,
        )
    return (sol, status, iters, converged, time.perf_counter() - t0), None


def _ipopt_stats(solver: ca.Function) -> tuple[str, int, bool]:
    """IPOPT's return status, iteration count and success flag after a solve.

    Parameters
    ----------
    solver : casadi.Function
        An IPOPT ``nlpsol`` just called.

    Returns
    -------
    status : str
    iterations : int
        -1 if IPOPT did not report them.
    converged : bool

    Raises
    ------
    KeyboardInterrupt
        IPOPT stopped at the user's request: it swallows Ctrl-C, so it is handed back.
    """
    stats = solver.stats()
    status = str(stats.get("return_status", UNKNOWN))
    iters = int(stats.get("iter_count", -1))
    converged = bool(stats.get("success", False))
    if status == USER_REQUESTED_STOP:  # IPOPT swallows Ctrl-C; hand it back
        raise KeyboardInterrupt
    return status, iters, converged


def _verdict(status, converged, residual, ctol, iters, used, why, ib, model):
    checked = bool(np.all(np.isfinite(residual)) and np.max(np.abs(residual)) <= ctol)
    text = IPOPT_STATUS.get(status, status)
    if ib is not None and status == INFEASIBLE_PROBLEM:
        text = (
            "IPOPT found the constraints infeasible: the shift cannot be reached within "
            f"{_bound_text(model, ib)} and the bound on |q_b| in this T"
        )
    if converged and checked:
        message = f"{text}; rest-to-rest verified by independent simulation (guess: {used})"
    elif converged:
        message = (
            f"{text}, but the independent simulation misses the target by "
            f"{np.max(np.abs(residual)):.3g} > {ctol:.3g}: refine N"
        )
    else:
        message = f"{text} ({status}) after {iters} iterations (guess: {used})"
        if status in _INFEASIBLE or ib is not None:
            message += f"; the working limit is {why}"
        if ib is not None and status != INFEASIBLE_PROBLEM:
            message += f"; {_bound_text(model, ib)} may be too tight for this shift in this T"
    return converged and checked, message


def _solve_colloc(
    N,
    model,
    shift,
    T,
    guess,
    qb_bound,
    tol,
    max_iter,
    verbose,
    check_tol,
    qlim,
    why,
    d,
    check,
    warm,
    extra=(),
) -> Plan:
    disc = _disc_colloc(N, d)
    solver = _colloc_solver(model, N, d, tol, max_iter, verbose, extra)
    bp, Sx, Js = _scales(model, shift, T, qb_bound)
    if warm is not None and warm.size == _n_var(N, d):
        w0, used = warm, "previous solution"
    else:
        w0, used = _colloc_guess(model, shift, T, N, d, guess, bp, Sx, Js)
    mesh, cidx, uidx = _layout(N, d)
    lbw, ubw, qrows = _colloc_bounds(N, d, shift, Sx)
    lbg = ubg = np.zeros(N * (4 * d + 4))
    P = np.r_[T, Js, Sx, np.asarray(model.pvec, dtype=float).ravel()]
    # The bound on |q_b| is left out of the first solve where the guess stays well inside
    # it (bounds cost IPOPT two or three more iterations); it is added, and the problem
    # solved again from that solution, only if the solution crosses it.
    lazy = bp is not None and used != "linear" and used != "zero" and bp.qb_peak < 0.8 * qlim
    if not lazy:
        lbw[qrows], ubw[qrows] = -qlim / Sx[2], qlim / Sx[2]
    out, failed = _run(solver, w0, P, lbw, ubw, lbg, ubg, model, shift, T, N, disc)
    if failed is not None:
        return failed
    sol, status, iters, converged, solve_time = out
    qb_max = np.max(np.abs(sol["x"].full().ravel()[qrows])) * Sx[2]
    if qb_max > qlim if lazy else qb_max >= qlim * (1 - 1e-6):
        # The bound on |q_b| is active: on a constrained arc Gauss collocation with the
        # bound at its points rings (u oscillates between the points and the check misses
        # by 1e-4 even at N = 128); multiple shooting with a first-order hold does not.
        args = (model, shift, T, guess, qb_bound, tol, max_iter, verbose, check_tol, qlim, why)
        return _shooting_instead(N, args, why, solve_time, iters, extra)
    wsol = sol["x"].full().ravel()
    xs, xc = wsol[mesh] * Sx, wsol[cidx] * Sx
    uc = wsol[uidx] * math.sqrt(Js / T)
    tb = collocation_tables(d)
    J = 0.5 * (T / N) * float(np.sum(uc**2 * tb.weights[None, :]))
    spec = PiecewisePolynomialInput(N, d)
    ctol = check_tol * max(1.0, abs(shift))
    xT, qb_peak, in_peak, residual, check_time = _colloc_check(
        model, spec, uc, T, shift, check, status, converged, ctol
    )
    lam_T = -sol["lam_x"].full().ravel()[mesh[-1]] * Js / Sx  # dJ*/dx(T), physical units
    est = float(lam_T @ residual) / J if J > 0 and np.all(np.isfinite(residual)) else math.nan
    traj = _CollocationTrajectory(model, T, xs, xc, uc, est)
    ok, message = _verdict(status, converged, residual, ctol, iters, used, why, None, model)
    if converged:
        message += f"; a-posteriori |dJ|/J ~ {abs(est):.1e}"
    return _ocp_plan(
        model,
        shift,
        T,
        N,
        disc,
        traj,
        success=ok,
        message=message,
        J=J,
        status=status,
        iterations=iters,
        solve_time_s=solve_time,
        check_time_s=check_time,
        residual=residual,
        qb_peak=qb_peak,
        input_peak=in_peak,
    )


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


def _shooting_instead(N: int, args: tuple, why: str, spent: float, iters: int, extra) -> Plan:
    """The multiple-shooting plan of the problem, after a collocation solve of ``spent`` s
    and ``iters`` iterations met the bound on |q_b| (the message says so)."""
    plan = _solve_shooting(max(DEFAULT_N["shooting"], N), *args, 4, "cvodes", extra=extra)
    note = f"the bound on |q_b| ({why}) is active: solved by multiple shooting; "
    return dataclasses.replace(
        plan,
        message=note + plan.message,
        solve_time_s=plan.solve_time_s + spent,
        iterations=plan.iterations + iters,
    )


def _colloc_check(model, spec, uc, T, shift, check, status, converged, ctol):
    """Independent simulation of the collocation plan's input: RK4 (or CVODES) from rest.

    A miss of the fixed-step RK4 screen on a converged plan is confirmed with CVODES.

    Returns
    -------
    xT : ndarray, shape (4,)
        Final simulated state (NaN if the simulation failed or was skipped).
    qb_peak, in_peak : float
    residual : ndarray, shape (4,)
        ``xT - (shift, 0, 0, 0)``.
    check_time : float
        Seconds of the (last) simulation.
    """
    N = spec.N
    steps = N * -(-CHECK_STEPS // N) if check == "rk4" else N
    checker(model, spec, check, steps)  # compile outside the clock
    t1 = time.perf_counter()
    xT, qb_peak, in_peak = np.full(4, math.nan), math.nan, math.nan
    if status != "Invalid_Number_Detected":  # the simulation would meet the same NaN
        try:
            xT, qb_peak, in_peak = check_final_state(model, spec, uc.ravel(), T, check, steps)
        except RuntimeError:  # CVODES gives up on NaN/inf: a failed check, not a crash
            pass
    residual = xT - np.array([shift, 0.0, 0.0, 0.0])
    if check == "rk4" and converged and not np.max(np.abs(residual)) <= ctol:
        # The fixed-step RK4 screen can be the inaccurate party for a fast motion: confirm
        # a miss with CVODES (tolerances 1e-12, one segment per interval) before refining.
        checker(model, spec, "cvodes", N)
        t1 = time.perf_counter()
        try:
            xT, qb_peak, in_peak = check_final_state(model, spec, uc.ravel(), T, "cvodes", N)
        except RuntimeError:
            xT = np.full(4, math.nan)
        residual = xT - np.array([shift, 0.0, 0.0, 0.0])
    return xT, qb_peak, in_peak, residual, time.perf_counter() - t1


def _ocp_plan(model, shift: float, T: float, N: int, disc: str, traj, **outcome) -> Plan:
    """The Plan of one OCP solve (collocation or shooting).

    ``outcome`` holds the solve's own fields: ``success``, ``message``, ``J``, ``status``,
    ``iterations``, ``solve_time_s``, ``check_time_s``, ``residual``, ``qb_peak`` and
    ``input_peak``.
    """
    return Plan(
        planner="ocp",
        system=model.name,
        shift=shift,
        T=T,
        q_max=None,
        n_grid=N,
        discretisation=disc,
        params=model.params,
        trajectory=traj,
        **outcome,
    )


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
        F = _interval(self.model, self.substeps).map(t.size)
        x = (
            F(
                self.xs[k].T,
                self.us[k].reshape(1, -1),
                self.us[k + 1].reshape(1, -1),
                h,
                frac.reshape(1, -1),
            )
            .full()
            .T
        )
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


def _solve_shooting(
    N,
    model,
    shift,
    T,
    guess,
    qb_bound,
    tol,
    max_iter,
    verbose,
    check_tol,
    qlim,
    why,
    substeps,
    check,
    ib=None,
    extra=(),
) -> Plan:
    disc = _disc(N, substeps)
    solver = _solver(model, N, substeps, float(tol), max_iter, verbose, ib is not None, extra)
    w0, used = _guess(model, shift, T, N, guess, qb_bound)
    lbw = np.tile([-np.inf, -np.inf, -qlim, -np.inf, -np.inf], N + 1)
    ubw = -lbw
    lbw[:4] = ubw[:4] = 0.0
    lbw[5 * N : 5 * N + 4] = ubw[5 * N : 5 * N + 4] = [shift, 0.0, 0.0, 0.0]
    lbg, ubg = np.zeros(4 * N), np.zeros(4 * N)
    if ib is not None:
        lbg, ubg = np.r_[lbg, np.full(N + 1, ib[0])], np.r_[ubg, np.full(N + 1, ib[1])]
    P = np.r_[T, np.asarray(model.pvec, dtype=float).ravel()]
    out, failed = _run(solver, w0, P, lbw, ubw, lbg, ubg, model, shift, T, N, disc)
    if failed is not None:
        return failed
    sol, status, iters, converged, solve_time = out
    w = sol["x"].full().ravel()
    Z = w.reshape(N + 1, 5)
    xs, us = Z[:, :4], Z[:, 4]
    h = T / N
    J = 0.5 * h / 3 * float(np.sum(us[:-1] ** 2 + us[:-1] * us[1:] + us[1:] ** 2))
    traj = _OCPTrajectory(model, T, xs.copy(), us.copy(), substeps)
    spec = PiecewiseLinearInput(N)
    steps = N if check == "cvodes" else N * -(-CHECK_STEPS // N)
    checker(model, spec, check, steps)  # compile outside the clock
    t1 = time.perf_counter()
    xT, qb_peak, in_peak = np.full(4, math.nan), math.nan, math.nan
    if status != "Invalid_Number_Detected":  # the simulation would meet the same NaN
        try:
            xT, qb_peak, in_peak = check_final_state(model, spec, us, T, check, steps)
        except RuntimeError:  # CVODES gives up on NaN/inf: a failed check, not a crash
            pass
    check_time = time.perf_counter() - t1
    residual = xT - np.array([shift, 0.0, 0.0, 0.0])
    ctol = check_tol * max(1.0, abs(shift))
    ok, message = _verdict(status, converged, residual, ctol, iters, used, why, ib, model)
    if ib is not None and converged:
        message += _bound_note(model, traj, T, N, ib, "nodes")
    return _ocp_plan(
        model,
        shift,
        T,
        N,
        disc,
        traj,
        success=ok,
        message=message,
        J=J,
        status=status,
        iterations=iters,
        solve_time_s=solve_time,
        check_time_s=check_time,
        residual=residual,
        qb_peak=qb_peak,
        input_peak=in_peak,
    )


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
        Any keyword of :func:`plan_ocp` (collocation only).

    Returns
    -------
    list of Plan
        One per shift.

    Raises
    ------
    InputError
        Bad arguments, as :func:`plan_ocp`, or ``method="shooting"``.
    """
    ss = vector(shifts, "shifts")
    warm_start = boolean(warm_start, "warm_start")
    if options.get("method", "collocation") != "collocation":
        raise InputError("plan_ocp_sweep needs method='collocation'")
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
        The plans' independent check (as :func:`plan_ocp`); it also sets the floor of
        the a-posteriori estimate (about 5e-11 relative with either).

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
        p = plan_ocp(model, shift, T, method=method, N=int(n), refine=0, check=check, **kw)
        est = getattr(p.trajectory, "error_estimate", math.nan)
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
    a = plan_ocp(model, shift, T, method="shooting", N=200, refine=0)
    b = plan_ocp(model, shift, T, method="shooting", N=400, refine=0)
    return richardson(a.J, b.J, 2.0, ORDER), a.success and b.success
