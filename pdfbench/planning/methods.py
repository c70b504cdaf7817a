"""The built-in rest-to-rest methods :class:`ShapeBasis` and :class:`MultipleShooting`
(:class:`~pdfbench.planning.Collocation`, :class:`~pdfbench.planning.FirstOrderHold` and
:class:`~pdfbench.planning.HermiteSimpson` live with their transcriptions). Each is a
:class:`~pdfbench.planning.core.Method`; :func:`~pdfbench.planning.core.solve` verifies,
retries and returns their plans.
"""

from __future__ import annotations

import dataclasses
import time
from collections import OrderedDict
from collections.abc import Mapping

import casadi as ca
import numpy as np

from ..cache import compiled, shared
from ..models import PDFModel
from ..validation import InputError, InputTypeError, integer
from . import rootfind
from .core import failed_plan, options_of
from .ipopt import SolverOptions
from .limits import working_limit
from .ocp import _RestToRestOCP
from .plan import Plan
from .problem import Problem, candidate
from .shooting import plan_shooting
from .status import NO_ROOT, SYMMETRY_FAILED
from .verifier import Check

__all__ = ["ShapeBasis", "MultipleShooting"]


# -- ShapeBasis: q_b(t) = sum_j c_j shape_j(t / T) -----------------------------------------


class ShapeBasis:
    """Rest-to-rest plans whose base motion is ``q_b(t) = sum_j c_j shape_j(t / T)``.

    Each shape is a function of a CasADi scalar ``tau`` in [0, 1] with
    ``shape = shape' = 0`` at both ends. Because the fiber acceleration of a PDF system
    does not depend on the fiber state, ``q_f(T; c)`` is one quadrature. With one shape the
    amplitude is the smallest-magnitude root of ``q_f(T; a) = shift`` on either side within
    the working limit of ``|q_b|`` (bracketed on a grid, then Brent's method): the paper's
    Beta planner is ``ShapeBasis(lambda s: 25 * 5 ** 0.5 * s**2 * (s - 1)**2 * (2 * s - 1))``.
    With several shapes (a basis, as python-control's ``BasisFamily``) the coefficients
    minimise the effort ``1/2 int u^2 dt = c' G c / (2 T^3)`` subject to
    ``q_f(T; c) = shift``, by Newton's method on the KKT system started from the first
    shape's root.

    The fiber must also come to rest, ``q_f'(T) = 0``, which no coefficient is solved for:
    on the systems of the symmetry condition (19) it holds for shapes odd about the middle,
    ``shape(1 - tau) = -shape(tau)`` (the Beta shape is). A plan that leaves the fiber
    moving faster than ``SYMMETRY_TOL * max(1, |shift|)`` fails at once with the status
    ``"symmetry (19) fails"``, not refined: no finer quadrature mends it.

    Parameters
    ----------
    shape : callable or sequence of callables
        ``shape(tau) -> casadi.SX``, a scalar expression of ``tau`` (or several).
    name : str, default "shape"
        The planner name its plans carry.
    nodes : int, default 64
        Gauss-Legendre nodes of the quadratures (exact for polynomial shapes of low degree).
    grid : int, default 256
        Bracketing points per side.

    Raises
    ------
    InputError
        A shape that is not a scalar expression of tau, is identically zero, or does not
        vanish with its slope at both ends.
    """

    def __init__(self, shape, name: str = "shape", *, nodes: int = 64, grid: int = 256):
        shapes = list(shape) if isinstance(shape, (list, tuple)) else [shape]
        if not shapes or not all(callable(f) for f in shapes):
            raise InputTypeError("shape must be a callable or a non-empty sequence of them")
        if not isinstance(name, str) or not name:
            raise InputTypeError(f"name must be a non-empty string, got {name!r}")
        self.name, self.k = name, len(shapes)
        self.nodes = integer(nodes, "nodes", 8, 1024)
        self.grid = integer(grid, "grid", 16, 100_000)
        self._S = _shape_function(shapes, name)
        s = np.linspace(0.0, 1.0, 4001)
        vals = np.asarray(self._S.map(s.size)(s.reshape(1, -1))[0])
        peaks = np.max(np.abs(vals), axis=1)
        if not np.all(np.isfinite(peaks)) or not np.all(peaks > 0):
            raise InputError("every shape must be finite and not identically zero on [0, 1]")
        ends = np.array([np.asarray(v).ravel() for e in (0.0, 1.0) for v in self._S(e)[:2]])
        if np.max(np.abs(ends)) > 1e-12 * float(np.max(peaks)):
            raise InputError("each shape and its slope must vanish at tau = 0 and 1 (rest)")
        self.peak = float(peaks[0])
        self._B = vals.T  # (4001, k): the shapes on the grid of the peak check
        self._quadrature(self.nodes)

    def _quadrature(self, nodes: int) -> None:
        g, w = np.polynomial.legendre.leggauss(nodes)
        self.nodes, self._tau, self._w = nodes, 0.5 * (g + 1.0), 0.5 * w
        dd = np.asarray(self._S.map(nodes)(self._tau.reshape(1, -1))[2])  # (k, nodes)
        self._G = (dd * self._w) @ dd.T  # G_ij = int_0^1 shape_i'' shape_j'' dtau

    def __repr__(self) -> str:
        return f"ShapeBasis(name={self.name!r}, k={self.k}, nodes={self.nodes})"

    def __getstate__(self) -> dict:
        return dict(self.__dict__)  # the CasADi shape function pickles; the callables are gone

    def supports(self, problem: Problem) -> str | None:
        """None for a rest-to-rest effort problem with no input or position bound.

        Parameters
        ----------
        problem : Problem
            The problem.

        Returns
        -------
        str or None
            None, or one line saying why not.
        """
        if not problem.rest_to_rest:
            return "a shape basis plans rest-to-rest motions only"
        if problem.cost != "effort":
            return "a shape basis minimises the effort cost only"
        if problem.input_bounds or problem.position_bounds:
            return "a shape basis takes qb_bound only, not input or position bounds"
        return None

    def solve(self, problem: Problem) -> Plan:
        """The coefficients (see the class): a root, then the KKT Newton for several shapes.

        Parameters
        ----------
        problem : Problem
            The problem.

        Returns
        -------
        Plan
            A candidate plan (``success`` means converged; :func:`solve` verifies it).
        """
        model, T, shift = problem.model, problem.T, problem.shift
        t0 = time.perf_counter()
        qlim, why = working_limit(model, problem.qb_bound)
        first = shared(model, _first_residual, self)
        amax = qlim / self.peak * (1.0 - 1e-9)
        table = _scan(compiled(model, _scans, self), first, T, amax, self.grid)
        root = shared(model, _root, self)
        a, iters = _smallest_root(first, root, T, shift, table)
        disc = f"shape basis {self.name} ({self.k} shapes), {self.nodes}-node Gauss-Legendre"
        fail = {"solve_time_s": time.perf_counter() - t0, "discretisation": disc}
        if a is None:
            text = (
                f"shift {shift:g} is not reachable with q_b = a * {self.name}(t/T) in "
                f"T = {T:g} s within |q_b| <= {qlim:.6g} rad ({why})"
            )
            return dataclasses.replace(failed_plan(problem, self.name, NO_ROOT, text), **fail)
        c = np.zeros(self.k)
        c[0] = a
        if self.k > 1:
            c, more, ok = _kkt_newton(shared(model, _kkt_function, self), self._G, T, shift, c)
            iters += more
            if not ok:
                text = f"Newton on the KKT system did not converge in {more} iterations"
                return dataclasses.replace(failed_plan(problem, self.name, NO_ROOT, text), **fail)
        v = float(shared(model, _fiber_velocity, self)(c, T))
        if abs(v) > SYMMETRY_TOL * max(1.0, abs(shift)):
            text = (
                f"the coefficients reach q_f(T) = {shift:g} but leave the fiber moving at "
                f"{v:.3g} {model.coord_units[0]}/s: {_ODD} for {self.name} on this system"
            )
            return dataclasses.replace(
                failed_plan(problem, self.name, SYMMETRY_FAILED, text), iterations=iters, **fail
            )
        traj = _ShapeTrajectory(model, self, c, T)
        peak = float(np.max(np.abs(self._B @ c)))
        if peak > qlim * (1.0 + 1e-12):
            text = f"the optimal coefficients reach |q_b| = {peak:.6g} rad, past {why}"
            return dataclasses.replace(failed_plan(problem, self.name, NO_ROOT, text), **fail)
        J = 0.5 * float(c @ self._G @ c) / T**3
        return candidate(
            problem, self.name, traj, J, q_max=float(c[0]), iterations=iters,
            n_grid=self.nodes, discretisation=disc, solve_time_s=time.perf_counter() - t0,
            qb_peak=peak,
        )  # fmt: skip

    def refined(self, plan: Plan | None = None, check: Check | None = None) -> ShapeBasis:
        """The same shapes with 4x the quadrature nodes (at most 1024).

        Parameters
        ----------
        plan : Plan, optional
            The candidate that failed the check (not needed: a root is its own start).
        check : Check, optional
            What the check found (the quadrature is the only error a shape plan has).

        Returns
        -------
        ShapeBasis
            A new method; this one is unchanged.
        """
        finer = object.__new__(ShapeBasis)
        finer.__dict__.update(self.__dict__)
        finer._quadrature(min(4 * self.nodes, 1024))
        return finer


def _shape_function(shapes, name: str) -> ca.Function:
    """tau -> (S, S', S''), each of shape (k,), from the shapes' CasADi expressions."""
    tau = ca.SX.sym("tau")
    exprs = []
    for f in shapes:
        try:
            e = ca.SX(f(tau))
        except Exception as err:  # a user's shape: its error is the message
            raise InputError(f"shape of {name} is not a CasADi expression of tau: {err}") from None
        if e.numel() != 1:
            raise InputError(f"each shape must return a scalar, got shape {e.shape}")
        exprs.append(e)
    S = ca.vertcat(*exprs)
    dS = ca.jacobian(S, tau)
    return ca.Function("shape", [tau], [S, dS, ca.jacobian(dS, tau)], {"cse": True})


def _fiber_h(model: PDFModel, basis: ShapeBasis, c, T, tau):
    """Fiber acceleration at normalised times ``tau`` (row) of the plan with coefficients c."""
    n = tau.shape[1]
    S, dS, ddS = basis._S.map(n)(tau)
    cT = c.T if isinstance(c, ca.SX) else ca.DM(c).T
    return model.fiber_acc.map(n)(cT @ S, cT @ dS / T, cT @ ddS / T**2)


def _qf_T(model: PDFModel, basis: ShapeBasis, c, T):
    h = _fiber_h(model, basis, c, T, ca.DM(basis._tau).T)
    return T**2 * ca.dot(ca.DM(basis._w * (1.0 - basis._tau)), h.T)


def _first_residual(model: PDFModel, basis: ShapeBasis) -> ca.Function:
    """(a, T) -> (q_f(T), 0, d q_f(T)/da) of ``a * shape_1``: the root finder's residual
    (:func:`pdfbench.planning.rootfind.root_function`; the fiber velocity is not used)."""
    a, T = ca.SX.sym("a"), ca.SX.sym("T")
    c = ca.vertcat(a, ca.SX.zeros(basis.k - 1))
    qf = _qf_T(model, basis, c, T)
    return ca.Function(
        "shape_residual", [a, T, model.pvec], [qf, ca.SX.zeros(1), ca.jacobian(qf, a)]
    )


def _root(model: PDFModel, basis: ShapeBasis) -> ca.Function:
    """The Beta planner's root search on the amplitude of ``shape_1``."""
    return rootfind.root_function(_first_residual(model, basis), basis.grid + 1)


#: Largest final fiber velocity a shape plan may keep, relative to ``max(1, |shift|)``
#: (the default tolerance of the check): past it, the plan cannot be rest-to-rest.
SYMMETRY_TOL = 1e-6
_ODD = (
    "the symmetry condition (19) does not hold (rest-to-rest needs a base motion odd about "
    "T/2, shape(1 - tau) = -shape(tau), on a system whose fiber acceleration is odd in it)"
)


def _fiber_velocity(model: PDFModel, basis: ShapeBasis) -> ca.Function:
    """(c, T) -> q_f'(T), the final fiber velocity of the plan with coefficients c."""
    c, T = ca.SX.sym("c", basis.k), ca.SX.sym("T")
    h = _fiber_h(model, basis, c, T, ca.DM(basis._tau).T)
    return ca.Function("shape_velocity", [c, T, model.pvec], [T * ca.dot(ca.DM(basis._w), h.T)])


def _kkt_function(model: PDFModel, basis: ShapeBasis) -> ca.Function:
    """(c, T) -> (q_f(T; c), its gradient (k,), its Hessian (k, k))."""
    c, T = ca.SX.sym("c", basis.k), ca.SX.sym("T")
    g = _qf_T(model, basis, c, T)
    grad, hess = ca.hessian(g, c)[::-1]
    return ca.Function("shape_kkt", [c, T, model.pvec], [g, grad, hess])


def _kkt_newton(kkt: ca.Function, G: np.ndarray, T: float, shift: float, c: np.ndarray):
    """Newton on min c'Gc/(2T^3) s.t. q_f(T; c) = shift, with backtracking on the residual."""
    k, Gs = c.size, G / T**3

    def resid(c, lam):
        g, a, H = (np.asarray(v) for v in kkt(c, T))
        a = a.ravel()
        return np.concatenate([Gs @ c + lam * a, [g.item() - shift]]), a, H

    r, a, H = resid(c, 0.0)
    lam = -float(a @ (Gs @ c)) / float(a @ a)  # the least-squares multiplier at the start
    r[:k] += lam * a
    scale = np.concatenate([np.full(k, max(np.linalg.norm(Gs @ c), 1e-300)), [max(1, abs(shift))]])
    for it in range(1, 51):
        if np.all(np.abs(r) <= 1e-12 * scale):
            return c, it - 1, True
        K = np.block([[Gs + lam * H, a[:, None]], [a[None, :], np.zeros((1, 1))]])
        try:
            dz = np.linalg.solve(K, -r)
        except np.linalg.LinAlgError:
            return c, it, False
        m0, step = np.linalg.norm(r / scale), 1.0
        while step > 1e-6:
            cn, ln = c + step * dz[:k], lam + step * dz[k]
            rn, an, Hn = resid(cn, ln)
            if np.all(np.isfinite(rn)) and np.linalg.norm(rn / scale) < (1 - 1e-4 * step) * m0:
                break
            step *= 0.5
        else:
            return c, it, False
        c, lam, r, a, H = cn, ln, rn, an, Hn
    return c, 50, bool(np.all(np.abs(r) <= 1e-12 * scale))


def _shape_point(model: PDFModel, basis: ShapeBasis) -> ca.Function:
    """(c, T, tau) -> (q_b, q_b', u, q_f''): the base and the fiber acceleration at t = tau T."""
    c, T, tau = ca.SX.sym("c", basis.k), ca.SX.sym("T"), ca.SX.sym("tau")
    S, dS, ddS = basis._S(tau)
    qb, dqb, u = ca.dot(c, S), ca.dot(c, dS) / T, ca.dot(c, ddS) / T**2
    out = ca.vertcat(qb, dqb, u, model.fiber_acc(qb, dqb, u))
    return ca.Function("shape_point", [c, T, tau, model.pvec], [out], {"cse": True})


#: Uniform breakpoints of a ShapeBasis trajectory's fiber quadrature, and nodes per piece.
_PIECES, _PIECE_NODES = 64, 10
_G, _W = (
    0.5 * (v + (1.0 if k == 0 else 0.0))
    for k, v in enumerate(np.polynomial.legendre.leggauss(_PIECE_NODES))
)


#: Response scans kept per (model, basis): (T, amax) -> (grid, q_f(T; grid)); the shift
#: does not enter a scan, so a sweep over shifts at one T scans once.
_SCANS_KEPT = 64


def _scans(model: PDFModel, basis: ShapeBasis) -> OrderedDict:
    return OrderedDict()


def _scan(cache: OrderedDict, res, T: float, amax: float, n: int) -> rootfind.Table:
    """The response table of ``res`` on ``|a| <= amax``, ``n + 1`` points a side, cached."""
    key = (T, amax, n)
    hit = cache.get(key)
    if hit is None:
        a = amax * np.linspace(0.0, 1.0, n + 1)
        grid = np.concatenate([-a[:0:-1], a])
        out = res.map(grid.size)(grid.reshape(1, -1), T)
        hit = cache[key] = rootfind.table_of(a, *(np.asarray(out[i]).ravel() for i in (0, 2)))
        if len(cache) > _SCANS_KEPT:
            cache.popitem(last=False)
    return hit


def _smallest_root(res, root, T: float, shift: float, table) -> tuple[float | None, int]:
    """The smallest-|a| root of ``res(a, T) = shift`` on the table's range, or None."""
    flag, a, it, lo, hi = (float(v) for v in root(shift, T, table.packed_dm))
    if flag == 0.0:
        return a, int(it)
    if flag == 3.0:
        a, it, ok, _ = rootfind.brent(lambda q: (float(res(q, T)[0]),), shift, lo, hi, int(it))
        return (a, it) if ok else (None, it)
    return None, 0


class _ShapeTrajectory:
    """A ShapeBasis plan's motion, evaluated on demand (it pickles with its basis).

    The fiber follows by Gauss-Legendre quadrature piece by piece between the requested
    times and ``_PIECES`` uniform breakpoints (``_PIECE_NODES`` nodes a piece), accumulated:
    ``q_f'(t_{i+1}) = q_f'(t_i) + int h`` and ``q_f(t_{i+1}) = q_f(t_i) + dt q_f'(t_i) +
    int (t_{i+1} - s) h(s) ds``, exact to rounding for the smooth integrands of a shape.
    """

    def __init__(self, model: PDFModel, basis: ShapeBasis, c: np.ndarray, T: float) -> None:
        self.model, self.basis, self.c, self.T = model, basis, np.asarray(c, float), T

    def _point(self, tau: np.ndarray) -> np.ndarray:
        fn = shared(self.model, _shape_point, self.basis).map(tau.size)
        return fn(self.c, self.T, tau.reshape(1, -1)).full()

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float).ravel()
        grid = np.union1d(np.linspace(0.0, self.T, _PIECES + 1), np.clip(t, 0.0, self.T))
        dt = np.diff(grid)
        s = (grid[:-1, None] + dt[:, None] * _G[None, :]).ravel()
        acc = self._point(s / self.T)[3].reshape(dt.size, _PIECE_NODES)
        dv = dt * (acc @ _W)
        dq = dt**2 * (acc @ (_W * (1.0 - _G)))
        v = np.concatenate([[0.0], np.cumsum(dv)])
        q = np.concatenate([[0.0], np.cumsum(dt * v[:-1] + dq)])
        at = np.searchsorted(grid, np.clip(t, 0.0, self.T))
        base = self._point(t / self.T)
        x = np.column_stack([q[at], v[at], base[0], base[1]])
        return x, base[2].copy()


# -- multiple shooting with exact interval maps, on planning.shooting ----------------------


@dataclasses.dataclass(frozen=True)
class MultipleShooting(_RestToRestOCP):
    """Minimum-effort OCP by multiple shooting and IPOPT (``planning.shooting.plan_shooting``).

    The control is a Legendre polynomial of ``degree`` on each of ``N`` intervals; each
    interval's end state is exact (the base by integrating the polynomial, the fiber by
    Gauss-Legendre quadrature of its acceleration, the PDF structure), so J is within
    about 1e-11 of the continuous optimum at the tables' shifts with N = 8.

    Parameters
    ----------
    N : int, default 8
        Shooting intervals.
    degree : int, default 7
        Degree of the control polynomial on each interval.
    name : str, default "ocp"
        Planner name of its plans.
    solver_options : Mapping[str, str | int | float | bool], optional
        Further IPOPT options (see :func:`~pdfbench.planning.shooting.plan_shooting`),
        checked by IPOPT when the method is made and stored as sorted pairs.
    """

    N: int = 8
    degree: int = 7
    name: str = "ocp"
    solver_options: Mapping[str, object] | SolverOptions | None = None
    _what = "multiple shooting"
    _max_N = 1000  # plan_shooting's largest N

    def _candidate(self, problem: Problem) -> Plan:
        return plan_shooting(
            problem.model, problem.shift, problem.T, N=self.N, degree=self.degree,
            qb_bound=problem.qb_bound, input_bounds=problem.input_bounds,
            solver_options=options_of(self),
        )  # fmt: skip
