"""Closed-loop (and open-loop) simulation of the full nonlinear plant under a FAT controller."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..models import PDFModel, pdf_model
from ..numerics import freeze, frozen, rk4
from ..planning.io import decode_field, encode_real, read_archive, write_archive
from ..planning.plan import plot_axes, plot_labels, successful_plan
from ..validation import (
    InputError,
    bounded,
    instance,
    integer,
    lookup,
    vector,
)
from .fat import FATController

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["SimResult", "simulate", "SIM_METHODS", "TOL"]

#: Integrators of :func:`simulate`.
SIM_METHODS = ("auto", "cvodes", "rk4")

#: Default convergence tolerance of :func:`simulate`, one absolute tolerance per state in
#: that state's own units: a run converged if ``|x_i(t_end) - target_i| <= TOL[i]`` for
#: every state ``x = (q_f, q_f', q_b, q_b')``: 0.01 m (or rad) and 0.01 m/s (or rad/s).
TOL = (0.01, 0.01, 0.01, 0.01)

#: Format name of a saved :class:`SimResult`.
SIM_FORMAT = "pdfbench-sim"
#: The fields of a SimResult kept as JSON in its file, with their kinds (see
#: ``pdfbench.planning.io.decode_field``), and its arrays with their dimensions.
SIM_FIELDS = {
    "success": "bool",
    "message": "str",
    "final_state": "vec4",
    "final_error": "vec4",
    "final_norm": "real",
    "peak_input": "real",
    "peak_state": "vec4",
    "dhat_peak": "real",
    "controller": "str",
    "converged": "bool",
    "tol": "vec4",
}
SIM_ARRAYS = {"t": 1, "x": 2, "x_ref": 2, "u": 1, "input": 1, "dhat": 3}


@dataclass(frozen=True, eq=False)
class SimResult:
    """Closed-loop (or open-loop) simulation of the full nonlinear plant.

    Attributes
    ----------
    success, message
        True only if the run integrated to ``t_end`` and converged; the message says why
        not (integrator failure: what was computed up to then is kept) or how far it ended.
    converged : bool
        ``|final_error_i| <= tol_i`` for every state: the run ended within ``tol`` of the
        target in each state.
    tol : ndarray, shape (4,)
        The absolute tolerance per state that was applied, in the states' units.
    t : ndarray, shape (n,)
        Output times [s].
    x : ndarray, shape (n, 4)
        Plant state ``(q_f, q_f', q_b, q_b')``.
    x_ref : ndarray, shape (n, 4)
        Reference (zeros for regulation).
    u : ndarray, shape (n,)
        Auxiliary input q_b'' command [rad/s^2].
    input : ndarray, shape (n,)
        Physical input applied to the plant [N or N m].
    dhat : ndarray, shape (n, 4, N + 1)
        Adaptive parameters.
    final_state, final_error : ndarray, shape (4,)
        ``x(t_end)`` and ``x(t_end) - x_target``.
    final_norm : float
        ``||x(t_end) - x_target||_2``.
    peak_input : float
        max |physical input|.
    peak_state : ndarray, shape (4,)
        max |x_j - x_ref,j| over the run.
    dhat_peak : float
        max |dhat|.
    controller : str
        Description of the controller (or of the open-loop input).

    Results pickle, and :meth:`save` / :meth:`load` write and read them as one ``.npz``
    file without pickle.
    """

    success: bool
    message: str
    t: np.ndarray
    x: np.ndarray
    x_ref: np.ndarray
    u: np.ndarray
    input: np.ndarray
    dhat: np.ndarray
    final_state: np.ndarray
    final_error: np.ndarray
    final_norm: float
    peak_input: float
    peak_state: np.ndarray
    dhat_peak: float
    controller: str
    converged: bool = False
    tol: np.ndarray = field(default_factory=lambda: np.full(4, math.nan))

    def __post_init__(self) -> None:
        freeze(self.__dict__)  # a frozen value: its arrays too

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        freeze(self.__dict__, copy=False)  # unpickled arrays are new and writable

    def to_frame(self) -> pd.DataFrame:
        """The run as a table.

        Returns
        -------
        pandas.DataFrame
            Columns ``t``, the four states, their references (``*_ref``), ``u``, ``input``.
        """
        cols = {"t": self.t}
        names = ("q_f", "dq_f", "q_b", "dq_b")
        for i, nm in enumerate(names):
            cols[nm] = self.x[:, i]
        for i, nm in enumerate(names):
            cols[nm + "_ref"] = self.x_ref[:, i]
        cols["u"] = self.u
        cols["input"] = self.input
        import pandas as pd  # lazily: pandas costs ~0.2 s of start-up the planners do not need

        return pd.DataFrame(cols)

    def summary(self) -> dict:
        """Scalar facts of the run as a JSON-ready dict.

        Returns
        -------
        dict
            Success, message, convergence and its threshold, final state and error, peaks,
            controller description.
        """
        return {
            "success": self.success,
            "message": self.message,
            "converged": self.converged,
            "tol": [float(v) for v in self.tol],
            "t_end": float(self.t[-1]),
            "final_state": self.final_state.tolist(),
            "final_error": self.final_error.tolist(),
            "final_norm": self.final_norm,
            "peak_input": self.peak_input,
            "peak_state": self.peak_state.tolist(),
            "dhat_peak": self.dhat_peak,
            "controller": self.controller,
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write the run to one ``.npz`` file, a documented format read without pickle.

        The format is that of ``pdfbench.planning.io`` with format name
        ``"pdfbench-sim"`` (``format_version`` 1): the JSON ``fields`` hold every field
        but the time series (``success``, ``message``, ``final_state``, ``final_error``,
        ``final_norm``, ``peak_input``, ``peak_state``, ``dhat_peak``, ``controller``,
        ``converged``, ``tol``); the arrays are ``t`` (n,) [s], ``x`` and ``x_ref``
        (n, 4), ``u`` (n,) [rad/s^2], ``input`` (n,) [N or N m] and ``dhat`` (n, 4, N + 1),
        exactly as simulated.

        Parameters
        ----------
        path : str or os.PathLike
            The file to write (exactly this name; ``.npz`` is customary).

        Returns
        -------
        pathlib.Path
            The file written.

        Raises
        ------
        InputError
            The file cannot be written.
        """
        fields = {}
        for name, kind in SIM_FIELDS.items():
            v = getattr(self, name)
            if kind == "vec4":
                fields[name] = [encode_real(a) for a in np.asarray(v, dtype=float).ravel()]
            else:
                fields[name] = encode_real(v) if kind == "real" else v
        arrays = {k: getattr(self, k) for k in SIM_ARRAYS}
        return write_archive(path, SIM_FORMAT, fields, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> SimResult:
        """Read a run written by :meth:`save`; every field comes back bit for bit.

        Parameters
        ----------
        path : str or os.PathLike
            The file.

        Returns
        -------
        SimResult
            The run.

        Raises
        ------
        InputError
            A missing file, not an ``.npz``, another format, a newer format version ("written
            by a newer pdfbench: format version 3 > 1"), or a damaged file: arrays of
            inconsistent shapes, non-finite times or states (a ValueError, in one line).
        """
        meta, arrays = read_archive(path, SIM_FORMAT, SIM_ARRAYS)
        fields = {n: decode_field(meta["fields"], n, k, path) for n, k in SIM_FIELDS.items()}
        n = arrays["t"].size
        want = {"t": (n,), "x": (n, 4), "x_ref": (n, 4), "u": (n,), "input": (n,)}
        bad = [k for k, shape in want.items() if arrays[k].shape != shape]
        if n < 1 or bad or arrays["dhat"].shape[:2] != (n, 4):
            what = ", ".join(bad or ["dhat"]) if n else "t"
            raise InputError(f"{str(path)!r} is damaged: {what} of the wrong shape for {n} times")
        finite = np.all(np.isfinite(arrays["t"])) and np.all(np.isfinite(arrays["x"]))
        if not finite or np.any(np.diff(arrays["t"]) <= 0):
            raise InputError(f"{str(path)!r} is damaged: t or x non-finite, or t not increasing")
        return cls(**fields, **arrays)

    def plot(self, ax: Sequence | None = None, model: PDFModel | None = None) -> np.ndarray:
        """Draw the four states (the reference dashed) and the physical input against time.

        Parameters
        ----------
        ax : sequence of 5 matplotlib Axes, optional
            Where to draw, top to bottom; default a new figure of 5 stacked axes.
        model : PDFModel, optional
            The system simulated, for labels with units (``model.state_labels``, its input's
            name and unit); without it the labels are ``q_f``, ``dq_f/dt``, ... and
            ``input``, as a run does not record its system.

        Returns
        -------
        ndarray of 5 matplotlib.axes.Axes
            The axes drawn on.

        Raises
        ------
        InputError
            ``ax`` is not 5 Axes.
        InputTypeError
            ``model`` is not a PDFModel.
        """
        if model is not None:
            pdf_model(model)
        axes = plot_axes(ax, 5)
        labels = plot_labels(model)
        for j in range(4):
            axes[j].plot(self.t, self.x[:, j], label="simulated")
            axes[j].plot(self.t, self.x_ref[:, j], "--", label="reference")
            axes[j].set_ylabel(labels[j])
        axes[0].legend(loc="best", fontsize="small")
        axes[4].plot(self.t, self.input)
        axes[4].set_ylabel(labels[5])
        axes[4].set_xlabel("t [s]")
        axes[0].set_title(self.message if len(self.message) <= 80 else self.message[:77] + "...")
        return axes


def _reference(plan, t):
    """x_ref(t), u_ref(t), tau_ref(t) from a plan, holding its rest state after T."""
    if plan is None:
        return ca.DM.zeros(4), 0.0, 0.0, np.zeros(4)
    grid = np.linspace(0.0, plan.T, 4001)
    xs, us = plan.sample(grid)
    taus = plan.physical_input(grid)
    target = np.array(plan.xf, dtype=float)
    vals = np.column_stack([xs, us, taus])
    itp = ca.interpolant("ref", "linear", [grid], vals.T.ravel(order="F"))
    r = itp(ca.fmin(ca.fmax(t, 0.0), plan.T))
    inside = t <= plan.T
    x_ref = ca.if_else(inside, r[:4], ca.DM(target))
    u_ref = ca.if_else(inside, r[4], 0.0)
    tau_ref = ca.if_else(inside, r[5], 0.0)
    return x_ref, u_ref, tau_ref, target


def simulate(
    model: PDFModel,
    controller: FATController | None,
    x0=(0.0, 0.0, 0.0, 0.0),
    t_end: float = 15.0,
    *,
    plant: PDFModel | None = None,
    friction=(0.0, 0.0),
    disturbance: float = 0.0,
    reference=None,
    n_out: int = 1501,
    method: str = "auto",
    rtol: float = 1e-8,
    atol: float = 1e-10,
    tol=TOL,
) -> SimResult:
    """Simulate the full nonlinear plant under a FAT controller (or open loop).

    The controller is designed on ``model`` and turns its auxiliary input u into the
    physical input with ``model``'s eq. (3); the plant (``plant``, default ``model``)
    integrates its Lagrange equations ``d/dt dL/dq' - dL/dq = B_orig (tau + disturbance)
    - diag(friction) q'`` in the coordinates ``(q_f, q_b)`` (see ``PDFModel.forward``).

    Parameters
    ----------
    model : PDFModel
        The model the controller is designed on (and the plant, unless ``plant`` is given).
    controller : FATController or None
        None plays ``reference``'s physical input open loop (zero after T).
    x0 : sequence of 4 floats
        Initial plant state.
    t_end : float
        Final time [s].
    plant : PDFModel, optional
        The true system, e.g. ``model.with_params(mp=1.3)`` for a mismatch study.
    friction : (b_f, b_b)
        Viscous friction on the fiber and base coordinates [N s/m or N m s/rad]: the
        generalised forces ``-b_f q_f'`` and ``-b_b q_b'`` in the Lagrangian coordinates.
    disturbance : float
        Constant disturbance added to the physical input [N or N m] (the generalised force
        ``B_orig * disturbance``).
    reference : Plan, optional
        Track this plan (feedforward u_ref + FAT feedback on x - x_ref).
    n_out : int
        Output samples.
    method : {"auto", "cvodes", "rk4"}
        ``cvodes``: adaptive BDF (tolerances ``rtol``, ``atol``). ``rk4``: fixed steps of at
        most 1 ms, as a sampled implementation would run; needed by the discontinuous sgn
        robust term, on which an adaptive integrator stalls. ``auto`` picks rk4 exactly
        when the law contains sgn.
    rtol, atol : float
        Relative and absolute tolerances of CVODES.
    tol : float or sequence of 4 floats, default TOL
        Absolute convergence tolerance per state, in the states' units: converged if
        ``|x_i(t_end) - target_i| <= tol_i`` for every state (one number: the same for all).

    Returns
    -------
    SimResult
        ``success`` is True only if the run reached ``t_end`` and converged within
        ``tol``; otherwise the message says how far it ended, or the integrator's message
        if that failed (output up to the last completed segment is kept).

    Raises
    ------
    InputError
        Bad arguments (a ValueError), e.g. a reference plan that failed or that was made
        for another system.
    InputTypeError
        An argument of the wrong type (a TypeError and a ValueError).
    """
    pdf_model(model)
    if controller is not None:
        instance(controller, "controller", FATController, "a FATController or None")
    x0 = vector(x0, "x0", 4, max_abs=1e12)
    t_end = bounded(t_end, "t_end", 1e-6, 1e6)
    fr = vector(friction, "friction", 2, non_negative=True, max_abs=1e12)
    disturbance = bounded(disturbance, "disturbance", -1e12, 1e12)
    if reference is not None:
        successful_plan(reference, "reference", model)
    if controller is None and reference is None:
        raise InputError("open-loop simulation (controller=None) needs a reference plan")
    lookup(dict.fromkeys(SIM_METHODS, True), method, "method")
    n_out = integer(n_out, "n_out", 2, 1_000_000)
    rtol = bounded(rtol, "rtol", 1e-15, 1.0)
    atol = bounded(atol, "atol", 1e-20, 1e6)
    plant = model if plant is None else pdf_model(plant, "plant")
    if plant.B != model.B:
        raise InputError("plant and model must have the same input map")

    nb = 0 if controller is None else controller.N + 1
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", 4)
    D = ca.SX.sym("D", 4, max(nb, 1))
    x_ref, u_ref, tau_ref, target = _reference(reference, t)
    threshold = _tolerance(tol)
    u, tau, Ddot = _control_law(model, controller, t, x, D, x - x_ref, u_ref, tau_ref)
    q, dq = ca.vertcat(x[0], x[2]), ca.vertcat(x[1], x[3])
    # External generalised forces in the plant's Lagrangian coordinates (what forward's d
    # means): viscous friction on each coordinate, and the disturbance added to the input,
    # so it acts through the same map B_orig as tau does.
    dext = -ca.DM(fr) * dq + ca.DM(plant.B_orig) * float(disturbance)
    ddq = plant.forward(q, dq, tau, dext)
    xdot = ca.vertcat(dq[0], ddq[0], dq[1], ddq[1])
    z = ca.vertcat(t, x, ca.vec(D))
    zdot = ca.vertcat(1.0, xdot, ca.vec(Ddot) if nb else ca.SX.zeros(4, 1))
    out = ca.Function("out", [z], [u, tau, x_ref])

    ts = np.linspace(0.0, float(t_end), n_out)
    sim = _integrator(controller, method, z, zdot, ts[1] - ts[0], rtol, atol)
    zk = np.concatenate([[0.0], x0, np.zeros(4 * max(nb, 1))])
    Z, success, message = _integrate(sim, zk, ts)
    n = len(Z)
    o = out.map(n)(Z.T)
    u_out, tau_out, xr = (np.asarray(v.full()) for v in o)
    X = Z[:, 1:5]
    Xr = xr.T
    dh = Z[:, 5:].reshape(n, max(nb, 1), 4).transpose(0, 2, 1) if nb else np.zeros((n, 4, 0))
    err_final = X[-1] - target
    final_norm = float(np.linalg.norm(err_final))
    converged = bool(success and np.all(np.abs(err_final) <= threshold))
    if success:
        success, message = converged, _verdict(err_final, threshold, ts[-1], x0, target)
    desc = "open loop (planned physical input)" if controller is None else controller.describe()
    return SimResult(
        success=success,
        message=message,
        t=ts[:n],
        x=X,
        x_ref=Xr,
        u=u_out.ravel(),
        input=tau_out.ravel(),
        dhat=dh,
        final_state=X[-1],
        final_error=err_final,
        final_norm=final_norm,
        peak_input=float(np.max(np.abs(tau_out))),
        peak_state=np.max(np.abs(X - Xr), axis=0),
        dhat_peak=float(np.max(np.abs(dh), initial=0)),
        controller=desc,
        converged=converged,
        tol=threshold,
    )


def _control_law(model, controller, t, x, D, e, u_ref, tau_ref):
    """The FAT law (or the open-loop input) as expressions of t, x and the parameters D.

    Returns
    -------
    u : casadi.SX
        The auxiliary input q_b'' (0 open loop).
    tau : casadi.SX
        The physical input, from ``model``'s eq. (3) (the reference's open loop).
    Ddot : casadi.SX
        The adaptation law (30) (zeros open loop).
    """
    if controller is None:
        return ca.SX(0.0), tau_ref, ca.SX.zeros(4, 1)
    psi = controller.psi(t)
    ustar = -ca.DM(controller.K) @ e - D @ psi
    if controller.delta is not None:
        phi = controller.boundary_layer
        sw = ca.sign(e) if phi is None else ca.fmin(ca.fmax(e / phi, -1.0), 1.0)
        ustar = ustar - ca.DM(controller.delta) * sw
    if controller.gstar == "pinv":
        G = model.G(x)
        Wm = ca.DM(np.diag(controller.W))
        Gs = (G.T @ Wm) / (G.T @ Wm @ G)
    else:
        Gs = ca.DM(controller.G_star)
    u = u_ref + Gs @ ustar
    tau = model.physical_input(x, u)
    Ddot = controller.gamma * e @ psi.T
    return u, tau, Ddot


def _integrator(controller, method: str, z, zdot, dt: float, rtol: float, atol: float):
    """One step of the closed loop over ``dt``: CVODES or fixed RK4 steps of at most 1 ms.

    Time is a state, so one integrator over [0, dt] serves every output interval, and a
    failure keeps everything integrated before it. ``"auto"`` takes RK4 exactly when the
    law contains sgn (an adaptive integrator stalls on it).
    """
    discontinuous = (
        controller is not None
        and controller.delta is not None
        and (controller.boundary_layer is None)
    )
    if method == "auto":
        method = "rk4" if discontinuous else "cvodes"
    if method == "cvodes":
        opts = {
            "abstol": atol,
            "reltol": rtol,
            "max_num_steps": 20000,
            "disable_internal_warnings": True,
        }
        return ca.integrator("cl", "cvodes", {"x": z, "ode": zdot}, 0.0, dt, opts)
    return _rk4_map(z, zdot, dt, max(1, math.ceil(dt / 1e-3)))


def _integrate(sim, zk: np.ndarray, ts: np.ndarray) -> tuple[np.ndarray, bool, str]:
    """The states at the output times from ``zk``, up to the first failure.

    Returns
    -------
    Z : ndarray, shape (n, nz)
        States at ``ts[:n]``.
    success : bool
        Integrated to ``ts[-1]`` with finite states.
    message : str
        ``"integrated to t_end"`` or where and why it stopped.
    """
    Z = [zk]
    success, message = True, "integrated to t_end"
    for k in range(1, ts.size):
        try:
            zk = sim(x0=zk)["xf"].full().ravel()
        except RuntimeError as err:
            success = False
            message = f"integration failed after t = {ts[k - 1]:.4g} s: " + _first(err)
            break
        if not np.all(np.isfinite(zk)):
            success, message = False, f"state became non-finite after t = {ts[k - 1]:.4g} s"
            break
        Z.append(zk)
    return np.array(Z), success, message


def _tolerance(tol) -> np.ndarray:
    """The absolute tolerance per state, shape (4,), from one number or four."""
    arr = vector(tol, "tol", allow_scalar=True, positive=True)  # type errors: InputTypeError
    if arr.size not in (1, 4):
        raise InputError(
            "tol must be a number or 4 numbers (one per state, in its units), got "
            f"{arr.size} numbers"
        )
    return frozen(np.broadcast_to(arr, (4,)).astype(float), copy=False)


#: State names in messages.
_STATES = ("q_f", "q_f'", "q_b", "q_b'")


def _verdict(err: np.ndarray, tol: np.ndarray, t_end: float, x0, target) -> str:
    """The message of a run that reached t_end: converged, or which state missed by how much."""
    ratio = np.abs(err) / tol
    worst = int(np.argmax(ratio))
    if ratio[worst] <= 1.0:
        return (
            f"converged: every state within its tolerance at t_end = {t_end:g} s (largest "
            f"{_STATES[worst]}: |error| {abs(err[worst]):.3g} <= {tol[worst]:.3g})"
        )
    text = (
        f"did not converge: at t_end = {t_end:g} s {_STATES[worst]} misses its target by "
        f"{abs(err[worst]):.3g} > tol {tol[worst]:.3g}"
    )
    if np.linalg.norm(err) > 1e3 * max(1.0, float(np.linalg.norm(x0 - target))):
        text += " (the loop diverged)"
    return text


def _rk4_map(z, zdot, dt, substeps):
    f = ca.Function("f", [z], [zdot])
    zz = rk4(lambda zk, _t: f(zk), z, 0.0, dt / substeps, substeps)
    return ca.Function("cl", [z], [zz], ["x0"], ["xf"])


def _first(err: Exception) -> str:
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    for ln in lines:
        if "mxstep" in ln or "CV_" in ln or "At t" in ln:
            return ln
    return lines[-1] if lines else type(err).__name__
