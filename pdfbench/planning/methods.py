"""Planning methods: the protocol, the built-ins, and :func:`solve`, which owns what they share.

A method is any object with

- ``name`` (str): the planner name its plans carry;
- ``supports(problem) -> str | None``: None, or one line saying why it cannot solve that
  problem (a transfer, an input cost, a bound it does not model);
- ``solve(problem) -> Plan``: a *candidate* plan. ``success=True`` means only that the
  method converged; :func:`solve` decides whether the plan is verified;
- optionally ``refined() -> method``: the same method on a finer discretisation, which
  :func:`solve` tries when a candidate fails the check.

:func:`solve` validates, times, runs the one independent check
(:func:`~pdfbench.planning.verifier.verify`), retries within a fixed budget (a finer
discretisation, or the problem's bounds tightened by the excess the check measured between
nodes) and returns one :class:`~pdfbench.planning.Plan`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import casadi as ca
import numpy as np
from scipy.optimize import brentq

from ..cache import compiled
from ..models import PDFModel
from ..validation import InputError, InputTypeError, instance, integer
from .limits import working_limit
from .ocp import IPOPT_STATUS, plan_ocp
from .plan import Plan
from .problem import Problem
from .transfer import plan_transfer
from .verifier import CHECK_STATUS, check_plan, judged

__all__ = [
    "Method",
    "solve",
    "ShapeBasis",
    "Collocation",
    "MultipleShooting",
    "HermiteSimpson",
    "UNSUPPORTED",
    "RETRIES",
]

#: Status of a plan refused because the method does not support the problem.
UNSUPPORTED = "unsupported"

#: Further attempts :func:`solve` makes after a failed check (finer grid or tighter bounds).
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


def solve(problem: Problem, method: Method, *, verify: bool = True, tol: float = 1e-6) -> Plan:
    """Solve ``problem`` with ``method`` and verify the plan independently.

    Parameters
    ----------
    problem : Problem
        The motion to plan.
    method : Method
        A built-in (:class:`ShapeBasis`, :class:`Collocation`, :class:`MultipleShooting`,
        :class:`HermiteSimpson`) or any object with the protocol of the module docstring.
    verify : bool, default True
        Run the independent check; with False a converged candidate is returned as it is.
    tol : float, default 1e-6
        Tolerance of the check (states relative to ``problem.scale``, cost relative).

    Returns
    -------
    Plan
        ``success`` only if the method converged and the check passed, within at most
        ``RETRIES`` further attempts. A method that raises (other than for bad input),
        returns something that is not a Plan, or does not support the problem gives a
        failed Plan saying so.

    Raises
    ------
    InputTypeError
        ``problem`` is not a Problem or ``method`` lacks the protocol.
    """
    instance(problem, "problem", Problem, "a pdfbench Problem")
    if not isinstance(method, Method):
        raise InputTypeError(
            f"method must have name, supports(problem) and solve(problem), got "
            f"{type(method).__name__}"
        )
    why = method.supports(problem)
    if why:
        return _failed(problem, str(method.name), UNSUPPORTED, f"{method.name}: {why}")
    spent, target = 0.0, problem
    for _ in range(RETRIES + 1):
        plan = _attempt(problem, target, method)
        spent += plan.solve_time_s if math.isfinite(plan.solve_time_s) else 0.0
        if not (verify and plan.success):
            break
        found = check_plan(problem, plan, tol=tol)
        plan = judged(plan, found)
        if plan.success or plan.status != CHECK_STATUS:
            break
        if found.excess and target.bounded:
            target = _tightened(problem, target, found.excess)
        elif hasattr(method, "refined"):
            method = method.refined()
        else:
            break
    return dataclasses.replace(plan, solve_time_s=spent)


def _attempt(problem: Problem, target: Problem, method: Method) -> Plan:
    t0 = time.perf_counter()
    try:
        plan = method.solve(target)
    except InputError:
        raise
    except Exception as e:  # a method's crash is a failed plan, not the caller's crash
        msg = str(e).strip().splitlines()
        text = f"{type(e).__name__}: {msg[0]}" if msg else type(e).__name__
        return _failed(problem, method.name, "method error", f"{method.name} raised {text}")
    if not isinstance(plan, Plan):
        return _failed(
            problem, method.name, "not a plan", f"{method.name} returned {type(plan).__name__}"
        )
    if not math.isfinite(plan.solve_time_s):
        plan = dataclasses.replace(plan, solve_time_s=time.perf_counter() - t0)
    return dataclasses.replace(plan, x0=problem.x0, xf=problem.xf, cost=problem.cost)


def _failed(problem: Problem, planner: str, status: str, message: str) -> Plan:
    return Plan.failed(
        message=message,
        status=status,
        planner=planner,
        model=problem.model,
        shift=problem.shift,
        T=problem.T,
        q_max=None,
        solve_time_s=0.0,
        iterations=0,
        n_grid=0,
        discretisation="",
        x0=problem.x0,
        xf=problem.xf,
        cost=problem.cost,
    )


def _tightened(problem: Problem, target: Problem, excess: dict) -> Problem:
    """``target`` with each exceeded bound moved inward by twice the excess measured."""
    opts = target.options()

    def inward(lo, hi, over):
        scale = max(1.0, *(abs(b) for b in (lo, hi) if math.isfinite(b)))
        d = 2.0 * over * scale
        return (lo + d if math.isfinite(lo) else lo, hi - d if math.isfinite(hi) else hi)

    if "qb_bound" in excess:
        opts["qb_bound"] = inward(-target.qb_bound, target.qb_bound, excess["qb_bound"])[1]
    if "input_bounds" in excess:
        opts["input_bounds"] = inward(*target.input_bounds, excess["input_bounds"])
    for name, pair in target.position_bounds.items():
        key = f"position_bounds[{name!r}]"
        if key in excess:
            opts["position_bounds"][name] = inward(*pair, excess[key])
    return Problem(problem.model, problem.T, x0=problem.x0, xf=problem.xf, **opts)


def candidate(problem: Problem, planner: str, trajectory, J: float, **fields) -> Plan:
    """A converged, unverified plan of ``problem``: what a method's ``solve`` returns.

    Parameters
    ----------
    problem : Problem
        The problem solved.
    planner : str
        The method's name.
    trajectory : Trajectory
        The motion (``sample(t) -> (x (n, 4), u (n,))``).
    J : float
        Its cost, as ``problem.cost`` defines it.
    **fields
        Any other :class:`Plan` field (``q_max``, ``iterations``, ``n_grid``,
        ``discretisation``, ``message``, ``status``, ``solve_time_s``).

    Returns
    -------
    Plan
        ``success=True``, the check's fields NaN until :func:`solve` runs it.
    """
    base = {
        "success": True,
        "message": "converged",
        "planner": planner,
        "system": problem.model.name,
        "shift": problem.shift,
        "T": problem.T,
        "J": float(J),
        "q_max": None,
        "solve_time_s": math.nan,
        "check_time_s": 0.0,
        "residual": np.full(4, math.nan),
        "status": "converged",
        "iterations": 0,
        "n_grid": 0,
        "discretisation": planner,
        "qb_peak": math.nan,
        "input_peak": math.nan,
        "params": problem.model.params,
        "trajectory": trajectory,
        "x0": problem.x0,
        "xf": problem.xf,
        "cost": problem.cost,
    }
    return Plan(**{**base, **fields})


# -- ShapeBasis: q_b(t) = a shape(t / T), the amplitude by one root finder -----------------


class ShapeBasis:
    """Rest-to-rest plans whose base motion is ``q_b(t) = a * shape(t / T)``.

    The shape is any function of a CasADi scalar ``tau`` in [0, 1] with
    ``shape = shape' = 0`` at both ends. Because the fiber acceleration of a PDF system
    does not depend on the fiber state, ``q_f(T; a)`` is one quadrature, and the amplitude
    ``a`` is the smallest-magnitude root of ``q_f(T; a) = shift`` on either side within the
    working limit of ``|q_b|`` (bracketed on a grid, then Brent's method). The paper's Beta
    planner is ``ShapeBasis(lambda s: 25 * 5 ** 0.5 * s**2 * (s - 1)**2 * (2 * s - 1))``.

    Parameters
    ----------
    shape : callable
        ``shape(tau) -> casadi.SX``, a scalar expression of ``tau``.
    name : str, default "shape"
        The planner name its plans carry.
    nodes : int, default 64
        Gauss-Legendre nodes of the quadratures (exact for polynomial shapes of low degree).
    grid : int, default 256
        Bracketing points per side.

    Raises
    ------
    InputError
        The shape is not a scalar expression of tau, is identically zero, or does not
        vanish with its slope at both ends.
    """

    def __init__(self, shape: Callable, name: str = "shape", *, nodes: int = 64, grid: int = 256):
        if not callable(shape):
            raise InputTypeError(f"shape must be callable, got {type(shape).__name__}")
        if not isinstance(name, str) or not name:
            raise InputTypeError(f"name must be a non-empty string, got {name!r}")
        self.name, self.nodes = name, integer(nodes, "nodes", 8, 1024)
        self.grid = integer(grid, "grid", 16, 100_000)
        tau = ca.SX.sym("tau")
        try:
            S = ca.SX(shape(tau))
        except Exception as e:
            raise InputError(f"shape({name}) is not a CasADi expression of tau: {e}") from None
        if S.numel() != 1:
            raise InputError(f"shape must return a scalar, got shape {S.shape}")
        dS = ca.jacobian(S, tau)
        self._S = ca.Function("shape", [tau], [S, dS, ca.jacobian(dS, tau)])
        ends = np.array([float(v) for e in (0.0, 1.0) for v in self._S(e)[:2]])
        s = np.linspace(0.0, 1.0, 4001)
        vals = np.asarray(self._S.map(s.size)(s.reshape(1, -1))[0]).ravel()
        self.peak = float(np.max(np.abs(vals)))
        if not self.peak > 0 or not np.isfinite(self.peak):
            raise InputError("shape must be finite and not identically zero on [0, 1]")
        if np.max(np.abs(ends)) > 1e-12 * self.peak:
            raise InputError("shape and its slope must vanish at tau = 0 and tau = 1 (rest)")
        g, w = np.polynomial.legendre.leggauss(self.nodes)
        self._tau, self._w = 0.5 * (g + 1.0), 0.5 * w
        dd = np.asarray(self._S.map(self.nodes)(self._tau.reshape(1, -1))[2]).ravel()
        self._c_u2 = float(self._w @ dd**2)  # int_0^1 shape''(tau)^2 dtau

    def __repr__(self) -> str:
        return f"ShapeBasis(name={self.name!r}, nodes={self.nodes})"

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
            return "a shape basis minimises nothing; it plans the effort cost's problem only"
        if problem.input_bounds or problem.position_bounds:
            return "a shape basis takes qb_bound only, not input or position bounds"
        return None

    def solve(self, problem: Problem) -> Plan:
        """The smallest-magnitude amplitude that reaches the shift (see the class).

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
        res = compiled(model, _shape_residual, self)
        amax = qlim / self.peak * (1.0 - 1e-9)
        a, iters = _smallest_root(res, T, shift, amax, self.grid)
        elapsed = time.perf_counter() - t0
        disc = f"shape basis {self.name}, {self.nodes}-node Gauss-Legendre"
        if a is None:
            return dataclasses.replace(
                _failed(problem, self.name, "no root", ""),
                message=(
                    f"shift {shift:g} is not reachable with q_b = a * {self.name}(t/T) in "
                    f"T = {T:g} s within |q_b| <= {qlim:.6g} rad ({why})"
                ),
                solve_time_s=elapsed,
                discretisation=disc,
            )
        traj = _ShapeTrajectory(model, self, a, T)
        J = 0.5 * a * a * self._c_u2 / T**3
        return candidate(
            problem, self.name, traj, J, q_max=a, iterations=iters, n_grid=self.nodes,
            discretisation=disc, solve_time_s=elapsed, qb_peak=abs(a) * self.peak,
        )  # fmt: skip

    def refined(self) -> ShapeBasis:
        """The same shape with 4x the quadrature nodes (at most 1024).

        Returns
        -------
        ShapeBasis
            A new method; this one is unchanged.
        """
        finer = object.__new__(ShapeBasis)
        finer.__dict__.update(self.__dict__)
        finer.nodes = min(4 * self.nodes, 1024)
        g, w = np.polynomial.legendre.leggauss(finer.nodes)
        finer._tau, finer._w = 0.5 * (g + 1.0), 0.5 * w
        return finer


def _fiber_h(model: PDFModel, basis: ShapeBasis, a, T, tau):
    """Fiber acceleration at normalised times ``tau`` (row) of the plan of amplitude a."""
    S, dS, ddS = basis._S.map(tau.shape[1])(tau)
    return model.fiber_acc.map(tau.shape[1])(a * S, a * dS / T, a * ddS / T**2)


def _shape_residual(model: PDFModel, basis: ShapeBasis) -> ca.Function:
    a, T = ca.SX.sym("a"), ca.SX.sym("T")
    tau = ca.DM(basis._tau).T
    h = _fiber_h(model, basis, a, T, tau)
    qfT = T**2 * ca.dot(ca.DM(basis._w * (1.0 - basis._tau)), h.T)
    return ca.Function("shape_residual", [a, T], [qfT])


def _shape_fiber(model: PDFModel, basis: ShapeBasis) -> ca.Function:
    """(a, T, t) -> x(t), u(t): the fiber by quadrature on [0, t], the base in closed form."""
    a, T, t = ca.SX.sym("a"), ca.SX.sym("T"), ca.SX.sym("t")
    h = _fiber_h(model, basis, a, T, ca.DM(basis._tau).T * (t / T))
    qf = t**2 * ca.dot(ca.DM(basis._w * (1.0 - basis._tau)), h.T)
    dqf = t * ca.dot(ca.DM(basis._w), h.T)
    S, dS, ddS = basis._S(t / T)
    x = ca.vertcat(qf, dqf, a * S, a * dS / T)
    return ca.Function("shape_motion", [a, T, t], [x, a * ddS / T**2])


def _smallest_root(res: ca.Function, T: float, shift: float, amax: float, n: int):
    """The smallest-|a| root of ``res(a, T) = shift`` in ``[-amax, amax]``, or None."""
    if shift == 0.0:
        return 0.0, 0
    a = amax * np.linspace(0.0, 1.0, n + 1)
    grid = np.concatenate([-a[:0:-1], a])
    f = np.asarray(res.map(grid.size)(grid.reshape(1, -1), T)).ravel() - shift
    best = None
    for side in (1, -1):  # walk outward from a = 0 on each side to the first sign change
        idx = np.arange(n, 2 * n + 1) if side > 0 else np.arange(n, -1, -1)
        fs = f[idx]
        ok = np.isfinite(fs)
        cross = np.nonzero(ok[:-1] & ok[1:] & (np.sign(fs[:-1]) != np.sign(fs[1:])))[0]
        if cross.size and (best is None or abs(grid[idx[cross[0]]]) < abs(best[0])):
            best = (grid[idx[cross[0]]], grid[idx[cross[0] + 1]])
    if best is None:
        return None, 0
    lo, hi = sorted(best)
    root, info = brentq(
        lambda q: float(res(q, T)) - shift, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps,
        maxiter=200, full_output=True, disp=False,
    )  # fmt: skip
    return (float(root), int(info.iterations)) if info.converged else (None, info.iterations)


class _ShapeTrajectory:
    """A ShapeBasis plan's motion, evaluated on demand."""

    def __init__(self, model: PDFModel, basis: ShapeBasis, a: float, T: float) -> None:
        self.model, self.basis, self.a, self.T = model, basis, a, T

    def __getstate__(self):
        raise TypeError("a ShapeBasis plan holds a CasADi shape and does not pickle")

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float).ravel()
        fn = compiled(self.model, _shape_fiber, self.basis).map(t.size)
        x, u = fn(self.a, self.T, t.reshape(1, -1))
        return x.full().T, u.full().ravel()


# -- the optimal-control methods, on the existing transcriptions ----------------------------


def _rest_effort_only(problem: Problem, what: str) -> str | None:
    if not problem.rest_to_rest:
        return f"{what} plans rest-to-rest motions only (use HermiteSimpson for a transfer)"
    if problem.cost != "effort":
        return f"{what} minimises the effort cost only (use HermiteSimpson for cost='input')"
    if problem.position_bounds:
        return f"{what} takes no position bounds (use HermiteSimpson)"
    return None


@dataclasses.dataclass(frozen=True)
class Collocation:
    """Minimum-effort OCP by Gauss-Legendre collocation and IPOPT (the default OCP).

    Parameters
    ----------
    N : int, optional
        Intervals (default: :func:`~pdfbench.planning.plan_ocp`'s).
    degree : int, default 7
        Collocation degree.
    """

    N: int | None = None
    degree: int = 7
    name: str = "ocp"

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
        return _rest_effort_only(problem, "collocation")

    def solve(self, problem: Problem) -> Plan:
        """The OCP plan on this grid.

        Parameters
        ----------
        problem : Problem
            The problem.

        Returns
        -------
        Plan
            A candidate plan (``success`` means converged; :func:`solve` verifies it).
        """
        return plan_ocp(
            problem.model, problem.shift, problem.T, method="collocation", N=self.N,
            degree=self.degree, qb_bound=problem.qb_bound, input_bounds=problem.input_bounds,
        )  # fmt: skip

    def refined(self) -> Collocation:
        """Twice the intervals.

        Returns
        -------
        Collocation
            A new method; this one is unchanged.
        """
        return dataclasses.replace(self, N=2 * (self.N or 8))


@dataclasses.dataclass(frozen=True)
class MultipleShooting:
    """Minimum-effort OCP by multiple shooting (RK4 substeps, piecewise-linear u) and IPOPT.

    Parameters
    ----------
    N : int, optional
        Shooting intervals (default: :func:`~pdfbench.planning.plan_ocp`'s).
    substeps : int, default 4
        RK4 steps per interval.
    """

    N: int | None = None
    substeps: int = 4
    name: str = "ocp"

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
        return _rest_effort_only(problem, "multiple shooting")

    def solve(self, problem: Problem) -> Plan:
        """The OCP plan on this grid.

        Parameters
        ----------
        problem : Problem
            The problem.

        Returns
        -------
        Plan
            A candidate plan (``success`` means converged; :func:`solve` verifies it).
        """
        return plan_ocp(
            problem.model, problem.shift, problem.T, method="shooting", N=self.N,
            substeps=self.substeps, qb_bound=problem.qb_bound,
            input_bounds=problem.input_bounds,
        )  # fmt: skip

    def refined(self) -> MultipleShooting:
        """Twice the intervals.

        Returns
        -------
        MultipleShooting
            A new method; this one is unchanged.
        """
        return dataclasses.replace(self, N=2 * (self.N or 200))


@dataclasses.dataclass(frozen=True)
class HermiteSimpson:
    """Optimal transfer between any two states on the full dynamics (Hermite-Simpson + IPOPT).

    Parameters
    ----------
    N : int, default 100
        Collocation intervals.
    """

    N: int = 100
    name: str = "transfer"

    def supports(self, problem: Problem) -> str | None:
        """None: every problem (any states, either cost, every bound).

        Parameters
        ----------
        problem : Problem
            The problem.

        Returns
        -------
        str or None
            None, or one line saying why not.
        """
        return None

    def solve(self, problem: Problem) -> Plan:
        """The transfer on this mesh; converged means IPOPT converged.

        Parameters
        ----------
        problem : Problem
            The problem.

        Returns
        -------
        Plan
            A candidate plan (``success`` means converged; :func:`solve` verifies it).
        """
        pb = dict(problem.position_bounds)
        if problem.qb_bound is not None:
            qb = problem.model.coords[1]
            lo, hi = pb.get(qb, (-math.inf, math.inf))
            pb[qb] = (max(lo, -problem.qb_bound), min(hi, problem.qb_bound))
        plan = plan_transfer(
            problem.model, problem.x0, problem.xf, problem.T, cost=problem.cost,
            input_bounds=problem.input_bounds, position_bounds=pb or None, N=self.N, refine=0,
        )  # fmt: skip
        if plan.status == "Solve_Succeeded" and not plan.success:
            text = IPOPT_STATUS.get(plan.status, plan.status)
            plan = dataclasses.replace(plan, success=True, message=text)
        return plan

    def refined(self) -> HermiteSimpson:
        """Twice the intervals (at most 20000).

        Returns
        -------
        HermiteSimpson
            A new method; this one is unchanged.
        """
        return dataclasses.replace(self, N=min(2 * self.N, 20000))
