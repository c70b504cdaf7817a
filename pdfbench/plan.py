"""The one result type of every planner, and the independent forward-simulation check."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import casadi as ca
import numpy as np

from .models import PDFModel

__all__ = [
    "Plan",
    "Trajectory",
    "check_final_state",
    "checker",
    "validate_problem",
    "working_limit",
    "STATE_NAMES",
]

#: Column names of the state x = (q_f, q_f', q_b, q_b').
STATE_NAMES = ("q_f", "dq_f", "q_b", "dq_b")


class Trajectory(Protocol):
    """A planned motion that can be evaluated at any time in ``[0, T]``."""

    model: PDFModel

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``x`` (len(t), 4) and ``u`` (len(t),) at times ``t`` [s]."""
        ...


@dataclass(frozen=True, eq=False)
class Plan:
    """A rest-to-rest plan from ``x(0) = 0`` to ``x(T) = (shift, 0, 0, 0)``.

    Every planner returns this type with every field set; a field that does
    not apply holds None (``q_max`` for the OCP) and a failed plan holds NaN
    where no number was computed.

    Attributes
    ----------
    success : bool
        True only if the planner converged *and* the independent forward
        simulation of the full nonlinear model ends within ``check_tol``.
    message : str
        Human-readable outcome; on failure it says why.
    planner, system : str
        Planner (``"beta"``, ``"ocp"``) and system name.
    shift : float
        Requested fiber displacement q_des [fiber unit].
    T : float
        Duration [s].
    J : float
        Cost ``1/2 int_0^T u^2 dt`` [(rad/s^2)^2 s].
    q_max : float or None
        Amplitude of the Beta shape (eq. 15) [rad]; None for planners without one.
    solve_time_s : float
        Wall time of the solve, excluding the independent check [s].
    check_time_s : float
        Wall time of the independent check [s].
    residual : ndarray, shape (4,)
        ``x_sim(T) - (shift, 0, 0, 0)`` from the independent simulation.
    status : str
        Solver status (``"converged"``, IPOPT's return status, ...).
    iterations : int
        Newton or IPOPT iterations.
    n_grid : int
        Quadrature nodes (Beta) or shooting intervals (OCP).
    discretisation : str
        How the plan is represented.
    qb_peak : float
        max |q_b(t)| along the independent simulation [rad].
    input_peak : float
        max |physical input| along the independent simulation [N or N m].
    params : Mapping[str, float]
        Model parameters the plan was computed with.
    """

    success: bool
    message: str
    planner: str
    system: str
    shift: float
    T: float
    J: float
    q_max: float | None
    solve_time_s: float
    check_time_s: float
    residual: np.ndarray
    status: str
    iterations: int
    n_grid: int
    discretisation: str
    qb_peak: float
    input_peak: float
    params: Mapping[str, float]
    trajectory: Trajectory | None = field(repr=False, default=None)

    @classmethod
    def failed(
        cls,
        *,
        message: str,
        status: str,
        planner: str,
        model: PDFModel,
        shift: float,
        T: float,
        q_max: float | None,
        solve_time_s: float,
        iterations: int,
        n_grid: int,
        discretisation: str,
    ) -> Plan:
        """A plan that produced no trajectory: every computed field NaN, no trajectory."""
        return cls(
            success=False,
            message=message,
            planner=planner,
            system=model.name,
            shift=shift,
            T=T,
            J=math.nan,
            q_max=q_max,
            solve_time_s=solve_time_s,
            check_time_s=0.0,
            residual=np.full(4, math.nan),
            status=status,
            iterations=iterations,
            n_grid=n_grid,
            discretisation=discretisation,
            qb_peak=math.nan,
            input_peak=math.nan,
            params=model.params,
            trajectory=None,
        )

    @property
    def residual_norm(self) -> float:
        """Infinity norm of :attr:`residual`."""
        return float(np.max(np.abs(self.residual)))

    def sample(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Evaluate the plan.

        Parameters
        ----------
        t : array_like, shape (n,)
            Times in ``[0, T]`` [s].

        Returns
        -------
        x : ndarray, shape (n, 4)
            ``(q_f, q_f', q_b, q_b')``.
        u : ndarray, shape (n,)
            Auxiliary input ``q_b''`` [rad/s^2].

        Raises
        ------
        ValueError
            If the plan has no trajectory or a time lies outside ``[0, T]``.
        """
        if self.trajectory is None:
            raise ValueError(f"this {self.planner} plan has no trajectory: {self.message}")
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        if tt.ndim != 1 or not np.all(np.isfinite(tt)):
            raise ValueError("t must be a 1-D array of finite times")
        if tt.size and (tt.min() < -1e-12 * self.T or tt.max() > self.T * (1 + 1e-12)):
            raise ValueError(f"t must lie in [0, T] = [0, {self.T:g}] s")
        return self.trajectory.sample(np.clip(tt, 0.0, self.T))

    def physical_input(self, t: np.ndarray | float) -> np.ndarray:
        """Physical input (force [N] or torque [N m]) along the plan, shape (len(t),)."""
        x, u = self.sample(t)
        fn = self.trajectory.model.physical_input.map(u.size)
        return fn(x.T, u.reshape(1, -1)).full().ravel()

    def to_frame(self, t: np.ndarray | None = None, n: int = 201):
        """The plan sampled on ``t`` (default: ``n`` uniform points) as a pandas DataFrame.

        Columns: ``t`` [s], ``q_f``, ``dq_f``, ``q_b``, ``dq_b``, ``u`` [rad/s^2] and
        ``input`` (the physical force or torque).
        """
        import pandas as pd

        tt = np.linspace(0.0, self.T, n) if t is None else np.asarray(t, dtype=float)
        x, u = self.sample(tt)
        cols = {"t": tt}
        for i, nm in enumerate(STATE_NAMES):
            cols[nm] = x[:, i]
        cols["u"] = u
        cols["input"] = self.physical_input(tt)
        return pd.DataFrame(cols)

    def summary(self) -> dict:
        """Scalar facts of the plan as a JSON-ready dict (no trajectory)."""
        return {
            "system": self.system,
            "planner": self.planner,
            "shift": self.shift,
            "T": self.T,
            "params": dict(self.params),
            "success": self.success,
            "message": self.message,
            "status": self.status,
            "J": _num(self.J),
            "q_max": None if self.q_max is None else _num(self.q_max),
            "solve_time_s": self.solve_time_s,
            "check_time_s": self.check_time_s,
            "residual": [_num(r) for r in self.residual],
            "iterations": self.iterations,
            "n_grid": self.n_grid,
            "discretisation": self.discretisation,
            "qb_peak": _num(self.qb_peak),
            "input_peak": _num(self.input_peak),
        }


def _num(v: float) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def validate_problem(shift: float, T: float) -> tuple[float, float]:
    """Check the common planner arguments; return them as floats.

    Raises
    ------
    ValueError
        Non-numeric, NaN/inf shift, or T not positive and finite.
    """
    for nm, v in (("shift", shift), ("T", T)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
            raise ValueError(f"{nm} must be a number, got {v!r}")
    shift, T = float(shift), float(T)
    if not math.isfinite(shift):
        raise ValueError(f"shift must be finite, got {shift!r}")
    if not math.isfinite(T) or T <= 0.0:
        raise ValueError(f"T must be positive and finite, got {T!r}")
    return shift, T


#: Default working range near a singular base angle: |q_b| <= SINGULAR_MARGIN * qb_singular.
#: For the cart-pole that is 1.492 rad, where 1/cos(theta) = 12.7 already amplifies the
#: required force more than tenfold; an explicit ``qb_bound`` may go closer.
SINGULAR_MARGIN = 0.95


def working_limit(model: PDFModel, qb_bound: float | None) -> tuple[float, str]:
    """Largest |q_b| [rad] a planner may use, and a phrase naming what sets it.

    The smallest of: pi; ``SINGULAR_MARGIN`` times the model's singular angle (or the
    singular angle itself when ``qb_bound`` is given); ``qb_bound``.

    Raises
    ------
    ValueError
        ``qb_bound`` not a positive finite number.
    """
    qb = model.coords[1]
    lims = [(math.pi, f"|{qb}| <= pi")]
    if model.qb_singular is not None:
        lims.append(
            (
                SINGULAR_MARGIN * model.qb_singular,
                f"{SINGULAR_MARGIN:g} x the singularity of the partial feedback linearisation at "
                f"|{qb}| = {model.qb_singular:.6g} rad (pass qb_bound to go closer)",
            )
        )
    if qb_bound is not None:
        if isinstance(qb_bound, bool) or not isinstance(qb_bound, (int, float)):
            raise ValueError(f"qb_bound must be a number, got {qb_bound!r}")
        if not (math.isfinite(qb_bound) and qb_bound > 0):
            raise ValueError(f"qb_bound must be positive and finite, got {qb_bound!r}")
        lims = [lim for lim in lims if "singularity" not in lim[1]]
        if model.qb_singular is not None:
            lims.append(
                (model.qb_singular, f"the singularity at |{qb}| = {model.qb_singular:.6g} rad")
            )
        lims.append((float(qb_bound), f"the bound |{qb}| <= {qb_bound:g} rad"))
    return min(lims, key=lambda p: p[0])


UBuilder = Callable[[ca.SX, ca.SX], ca.SX]


def check_final_state(
    model: PDFModel,
    key: str,
    u_builder: UBuilder,
    n_par: int,
    par: np.ndarray,
    T: float,
    method: str,
    steps: int = 1000,
) -> tuple[np.ndarray, float, float]:
    """Forward-simulate the full nonlinear model (6) under a planned u(t).

    The input is given symbolically in normalised time ``s = t/T``:
    ``u = u_builder(s, p)`` with a parameter vector ``p`` of length ``n_par``.
    The compiled simulator is cached on the model under ``key``.

    Parameters
    ----------
    method : {"rk4", "cvodes"}
        ``"rk4"``: classical RK4 with ``steps`` fixed steps (fast; used to check the
        Beta planner, which integrates nothing itself). ``"cvodes"``: SUNDIALS'
        adaptive BDF, tolerances 1e-12, restarted on each of ``steps`` equal segments
        (used to check the RK4-based OCP, with one segment per shooting interval).

    Returns
    -------
    xT : ndarray, shape (4,)
        Simulated final state.
    qb_peak : float
        max |q_b| on the simulation grid [rad].
    input_peak : float
        max |physical input| on the simulation grid.
    """
    out = checker(model, key, u_builder, n_par, method, steps)(np.asarray(par, dtype=float), T)
    return out[0].full().ravel(), float(out[1]), float(out[2])


def checker(
    model: PDFModel, key: str, u_builder: UBuilder, n_par: int, method: str, steps: int
) -> ca.Function:
    """The compiled simulator behind :func:`check_final_state`, cached on the model."""
    ck = ("check", key, method, steps, n_par)
    fn = model._cache.get(ck)
    if fn is None:
        fn = _build_checker(model, u_builder, n_par, method, steps)
        model._cache[ck] = fn
    return fn


def _build_checker(model: PDFModel, u_builder: UBuilder, n_par: int, method: str, steps: int):
    x = ca.SX.sym("x", 4)
    s = ca.SX.sym("s")
    p = ca.SX.sym("p", n_par)
    T = ca.SX.sym("T")
    u = u_builder(s, p)
    ode = T * model.rhs(x, u)
    tau_f = ca.Function("tau", [x, s, p], [model.physical_input(x, u)])
    grid = np.linspace(0.0, 1.0, steps + 1)
    if method == "rk4":
        f = ca.Function("f", [x, s, p, T], [ode])
        hs = 1.0 / steps
        k1 = f(x, s, p, T)
        k2 = f(x + hs / 2 * k1, s + hs / 2, p, T)
        k3 = f(x + hs / 2 * k2, s + hs / 2, p, T)
        k4 = f(x + hs * k3, s + hs, p, T)
        step = ca.Function("step", [x, s, p, T], [x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
        X = step.mapaccum(steps)(
            ca.DM.zeros(4), ca.DM(grid[:-1]).T, ca.repmat(p, 1, steps), ca.repmat(T, 1, steps)
        )
        X = ca.horzcat(ca.DM.zeros(4), X)
        pin, Tin = p, T
    elif method == "cvodes":
        # One CVODES run per segment of ``steps`` equal segments: a planned u with kinks
        # (the OCP's first-order hold) must restart the adaptive integrator at each kink, or
        # its error estimate is fooled and the final state drifts by ~1e-6.
        sig, j = ca.SX.sym("sigma"), ca.SX.sym("j")
        ode_seg = ca.substitute(ode, s, (j + sig) / steps) / steps
        sim = ca.integrator(
            "check",
            "cvodes",
            {"x": x, "p": ca.vertcat(p, T, j), "t": sig, "ode": ode_seg},
            0.0,
            1.0,
            {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 100000},
        )
        pp, TT = ca.MX.sym("p", n_par), ca.MX.sym("T")
        seg = ca.Function("seg", [x, ca.vertcat(p, T, j)], [sim(x0=x, p=ca.vertcat(p, T, j))["xf"]])
        Pm = ca.vertcat(ca.repmat(ca.vertcat(pp, TT), 1, steps), ca.DM(np.arange(steps)).T)
        X = ca.horzcat(ca.DM.zeros(4), seg.mapaccum(steps)(ca.DM.zeros(4), Pm))
        pin, Tin = pp, TT  # the integrator call is MX, so the checker's inputs are too
    else:  # pragma: no cover - guarded by callers
        raise ValueError(f"unknown check method {method!r}")
    taus = tau_f.map(steps + 1)(X, ca.DM(grid).T, ca.repmat(pin, 1, steps + 1))
    return ca.Function(
        "checker", [pin, Tin], [X[:, -1], ca.mmax(ca.fabs(X[2, :])), ca.mmax(ca.fabs(taus))]
    )
