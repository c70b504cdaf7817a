"""The forward simulations of the rest-to-rest planners' own checks: the full nonlinear
model (6) under the planned input, compiled once per (model, input, method); and the full
dynamics ``M(q) q'' + h = B tau`` (:func:`forward_dynamics`, valid through the singularity
of form (6)), which the transfer's NLP and the one verifier integrate."""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass
from typing import Protocol

import casadi as ca
import numpy as np

from ..cache import compiled, shared
from ..models import PDFModel
from ..numerics import rk4_step
from ..validation import lookup

__all__ = [
    "InputSpec",
    "PiecewiseLinearInput",
    "check_final_state",
    "checker",
    "rk4_parts",
    "forward_dynamics",
    "CHECK_METHODS",
]

#: Integrators of the independent check.
CHECK_METHODS = ("rk4", "cvodes")


class InputSpec(Protocol, Hashable):
    """A planned input ``u(s; p)`` in normalised time ``s = t/T`` with ``n_par`` parameters.

    Implementations are frozen dataclasses: equal specs share one compiled checker.
    """

    n_par: int

    def __call__(self, s: ca.SX, p: ca.SX) -> ca.SX: ...


@dataclass(frozen=True)
class PiecewiseLinearInput:
    """``u`` linear between ``N + 1`` equally spaced nodal values (first-order hold).

    Attributes
    ----------
    N : int
        Intervals.
    """

    N: int

    @property
    def n_par(self) -> int:
        """Parameters: the nodal values, ``N + 1``."""
        return self.N + 1

    def __call__(self, s: ca.SX, p: ca.SX) -> ca.SX:
        """``u`` at normalised time ``s`` from nodal values ``p`` (shape (N + 1,)).

        Parameters
        ----------
        s : casadi.SX
            Normalised time.
        p : casadi.SX, shape (N + 1,)
            Nodal values.

        Returns
        -------
        casadi.SX
            ``u(s)``.
        """
        return ca.pw_lin(s, ca.DM(np.linspace(0.0, 1.0, self.N + 1)), p)

    def peak(self, p: ca.SX) -> ca.SX:
        """``max |u|``: the largest nodal value (exact for a first-order hold).

        Parameters
        ----------
        p : casadi.SX, shape (N + 1,)
            Nodal values.

        Returns
        -------
        casadi.SX
            ``max_k |p_k|``.
        """
        return ca.mmax(ca.fabs(p))


def check_final_state(
    model: PDFModel,
    spec: InputSpec,
    par: np.ndarray,
    T: float,
    method: str,
    steps: int,
) -> tuple[np.ndarray, float, float]:
    """Forward-simulate the full nonlinear model (6) under a planned ``u(t)``.

    Parameters
    ----------
    model : PDFModel
        The system.
    spec : InputSpec
        The planned input in normalised time.
    par : ndarray, shape (spec.n_par,)
        Its parameters.
    T : float
        Duration [s].
    method : {"rk4", "cvodes"}
        ``"rk4"``: classical RK4 with ``steps`` fixed steps (used to check the Beta planner,
        which integrates nothing itself). ``"cvodes"``: SUNDIALS' adaptive BDF, tolerances
        1e-12 on states scaled to their natural size for any T (velocities as d/ds, the
        base by ``T^2 max|u|``), restarted on each of ``steps`` equal segments (used to check
        the RK4-based OCP, one segment per shooting interval, so that each kink of u
        restarts it).
    steps : int
        RK4 steps or CVODES segments.

    Returns
    -------
    xT : ndarray, shape (4,)
        Simulated final state.
    qb_peak : float
        max |q_b| on the simulation grid [rad].
    input_peak : float
        max |physical input| on the simulation grid.
    """
    out = checker(model, spec, method, steps)(np.asarray(par, dtype=float), T)
    return out[0].full().ravel(), float(out[1]), float(out[2])


def checker(model: PDFModel, spec: InputSpec, method: str, steps: int) -> ca.Function:
    """The compiled simulator behind :func:`check_final_state`, cached per model.

    Parameters
    ----------
    model : PDFModel
        The system.
    spec : InputSpec
        The planned input.
    method : {"rk4", "cvodes"}
        Integrator.
    steps : int
        RK4 steps or CVODES segments.

    Returns
    -------
    casadi.Function or pdfbench.models.Bound
        ``(p, T) -> (x(T), max |q_b|, max |input|)``; the RK4 one is built once per system.
    """
    if method == "rk4":  # one function per system, every parameter set shares it
        return shared(model, _build_checker, spec, method, steps)
    return compiled(model, _build_checker, spec, method, steps)


def _peak(spec: InputSpec, p: ca.SX) -> ca.SX:
    """max |u| of a planned input: its own ``peak`` if it has one, else sampled at 65 points
    (a scale for the tolerances, not a bound)."""
    if hasattr(spec, "peak"):
        return spec.peak(p)
    return ca.mmax(ca.fabs(ca.vertcat(*[spec(float(sk), p) for sk in np.linspace(0, 1, 65)])))


def rk4_parts(model: PDFModel, spec: InputSpec, steps: int) -> tuple[ca.Function, ca.Function]:
    """The two pieces of the RK4 check: one step and the physical input at a node.

    The compiled fast path (:mod:`pdfbench.planning.compiled`) generates C from exactly
    these functions and runs the same loop as :func:`checker`'s ``mapaccum``.

    Parameters
    ----------
    model : PDFModel
        The system.
    spec : InputSpec
        The planned input.
    steps : int
        RK4 steps over ``s in [0, 1]``.

    Returns
    -------
    step : casadi.Function
        ``(x, s, p, T[, mp]) -> x`` one step of length ``1 / steps`` in normalised time.
    tau : casadi.Function
        ``(x, s, p[, mp]) -> physical input``. Both take the model parameters ``mp`` as
        their last input when ``model`` is symbolic (:meth:`pdfbench.models.System.symbolic`).
    """
    x = ca.SX.sym("x", 4)
    s = ca.SX.sym("s")
    p = ca.SX.sym("p", spec.n_par)
    T = ca.SX.sym("T")
    mp = _model_inputs(model)
    u = spec(s, p)
    f = ca.Function("f", [x, s, p, T, *mp], [T * model.rhs(x, u)])
    step = ca.Function(
        "rk4_step",
        [x, s, p, T, *mp],
        [rk4_step(lambda xx, ss: f(xx, ss, p, T, *mp), x, s, 1.0 / steps)],
    )
    tau = ca.Function("phys_tau", [x, s, p, *mp], [model.physical_input(x, u)])
    return step, tau


def rk4_fused(model: PDFModel, spec: InputSpec, steps: int) -> ca.Function:
    """One RK4 step and the physical input at its start node, in one function.

    They share the trigonometry of the state at that node: the check's time is mostly
    libm's sincos, one call per RK4 stage. Common subexpressions are merged (``ca.cse``):
    the same operations on the same values, done once, so the results are those of the
    two functions of :func:`rk4_parts`.

    Returns
    -------
    casadi.Function
        ``(x, s, p, T[, mp]) -> (x after the step, input at (x, s))``.
    """
    step1, tau = rk4_parts(model, spec, steps)
    x, s, p, T = ca.SX.sym("x", 4), ca.SX.sym("s"), ca.SX.sym("p", spec.n_par), ca.SX.sym("T")
    mp = _model_inputs(model)
    outs = ca.cse([step1(x, s, p, T, *mp), tau(x, s, p, *mp)])
    return ca.Function("rk4_step", [x, s, p, T, *mp], outs)


def rk4_checker(model: PDFModel, spec: InputSpec, steps: int) -> ca.Function:
    """The RK4 check: ``steps`` fused steps (:func:`rk4_fused`) from rest, and the peaks.

    The steps are one ``fold`` of a stage whose state carries, besides ``x``, the running
    peaks and the plan's constants (so a step copies nothing but its node's time): the
    generated code is a short loop nest, not one call site per step.

    Returns
    -------
    casadi.Function
        ``(p, T[, mp]) -> (x(T), max |q_b|, max |input|)`` over the nodes of the grid.
    """
    fused, tau = rk4_fused(model, spec, steps), rk4_parts(model, spec, steps)[1]
    n_mp = [m.numel() for m in _model_inputs(model)]
    n = 6 + spec.n_par + 1 + sum(n_mp)
    z, s = ca.SX.sym("z", n), ca.SX.sym("s")
    p, T = z[6 : 6 + spec.n_par], z[6 + spec.n_par]
    mp = [z[7 + spec.n_par :]] if n_mp else []
    xn, tk = fused(z[:4], s, p, T, *mp)
    peaks = ca.vertcat(ca.fmax(z[4], ca.fabs(xn[2])), ca.fmax(z[5], ca.fabs(tk)))
    stage = ca.Function("rk4_stage", [z, s], [ca.vertcat(xn, peaks, z[6:])])
    P, TT = ca.MX.sym("p", spec.n_par), ca.MX.sym("T")
    MP = [ca.MX.sym("mp", k) for k in n_mp]
    grid = np.linspace(0.0, 1.0, steps + 1)
    zT = stage.fold(steps)(ca.vertcat(ca.DM.zeros(6), P, TT, *MP), ca.DM(grid[:-1]).T)
    last = ca.fabs(tau(zT[:4], float(grid[-1]), P, *MP))
    return ca.Function("checker", [P, TT, *MP], [zT[:4], zT[4], ca.fmax(zT[5], last)])


def _model_inputs(model: PDFModel) -> list[ca.SX]:
    """``[p]`` for a symbolic model (its parameters are a function input), else ``[]``."""
    return [model.pvec] if isinstance(model.pvec, ca.SX) else []


def _build_checker(model: PDFModel, spec: InputSpec, method: str, steps: int) -> ca.Function:
    if method == "rk4":  # expanded to SX: the virtual machine runs it 1.5x faster than a loop
        return rk4_checker(model, spec, steps).expand()
    x = ca.SX.sym("x", 4)
    s = ca.SX.sym("s")
    p = ca.SX.sym("p", spec.n_par)
    T = ca.SX.sym("T")
    u = spec(s, p)
    ode = T * model.rhs(x, u)
    grid = np.linspace(0.0, 1.0, steps + 1)
    mp = _model_inputs(model)
    if method == "cvodes":
        # CVODES' tolerances act on the states it integrates, so those are scaled to their
        # natural size for any T: velocities as d/ds (= T x'), the base by the amplitude the
        # input can give it, S_b = T^2 max|u|. Without this, at T = 1e3 s the base moves by
        # 1e-7 rad at 1e-10 rad/s, below the absolute tolerance, and the check was 2e-5 off
        # (5e-3 at T = 1e4 s) for a plan that RK4 and DOP853 reproduce to 1e-11.
        sig, j, Sb = ca.SX.sym("sigma"), ca.SX.sym("j"), ca.SX.sym("S_b")
        z = ca.SX.sym("z", 4)
        D = ca.vertcat(1.0, 1.0 / T, Sb, Sb / T)
        zdot = ca.substitute(ca.substitute(ode, s, (j + sig) / steps), x, D * z) / (D * steps)
        sim = ca.integrator(
            "check",
            "cvodes",
            {"x": z, "p": ca.vertcat(p, T, j, Sb), "t": sig, "ode": zdot},
            0.0,
            1.0,
            {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 100000},
        )
        pp, TT = ca.MX.sym("p", spec.n_par), ca.MX.sym("T")
        peak_u = _peak(spec, p)
        sb = ca.fmax(T**2 * peak_u, 1e-300)
        pj = ca.vertcat(p, T, j, sb)
        Dj = ca.substitute(D, Sb, sb)
        seg = ca.Function("seg", [x, ca.vertcat(p, T, j)], [Dj * sim(x0=x / Dj, p=pj)["xf"]])
        Pm = ca.vertcat(ca.repmat(ca.vertcat(pp, TT), 1, steps), ca.DM(np.arange(steps)).T)
        X = ca.horzcat(ca.DM.zeros(4), seg.mapaccum(steps)(ca.DM.zeros(4), Pm))
        pin, Tin = pp, TT  # the integrator call is MX, so the checker's inputs are too
    else:
        lookup(dict.fromkeys(CHECK_METHODS), method, "check method")
    tau_f = rk4_parts(model, spec, steps)[1]
    taus = tau_f.map(steps + 1)(
        X, ca.DM(grid).T, ca.repmat(pin, 1, steps + 1), *(ca.repmat(m, 1, steps + 1) for m in mp)
    )
    return ca.Function(
        "checker",
        [pin, Tin, *mp],
        [X[:, -1], ca.mmax(ca.fabs(X[2, :])), ca.mmax(ca.fabs(taus))],
    )


# -- the check on the full dynamics M(q) q'' + h = B tau (valid through the PFL singularity)


def forward_dynamics(model: PDFModel) -> ca.Function:
    """``(x, tau) -> x'`` from the model's full forward dynamics (no external force).

    Parameters
    ----------
    model : PDFModel
        The system.

    Returns
    -------
    pdfbench.models.Bound
        State ``x`` (shape (4,), model order) and physical input ``tau`` to ``x'``; one
        function per system, with the model's parameters bound.
    """
    return shared(model, _build_forward_dynamics)


def _build_forward_dynamics(model: PDFModel) -> ca.Function:
    x, tau = ca.SX.sym("x", 4), ca.SX.sym("tau")
    q, dq = ca.vertcat(x[0], x[2]), ca.vertcat(x[1], x[3])
    ddq = model.forward(q, dq, tau, ca.DM.zeros(2))
    out = ca.vertcat(dq[0], ddq[0], dq[1], ddq[1])
    return ca.Function("fwd", [x, tau, model.pvec], [out])
