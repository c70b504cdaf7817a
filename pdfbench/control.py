"""FAT-based adaptive feedback control (paper, Section 3 and Appendix) and closed-loop simulation.

Control law (41), with the optional robust term of (35)/(38)::

    u   = u_ref(t) + G* ( -K e - sum_i dhat_i psi_i(t) + u_eps ),   e = x - x_ref(t)
    dhat_i' = gamma * e * psi_i(t),        dhat_i(0) = 0                 (update law 30)
    u_eps_j = -delta_j sgn(e_j)   or   -delta_j sat(e_j / phi)  (boundary layer)

For regulation ``x_ref = 0, u_ref = 0`` (the paper's Figs. 6 and 10); for tracking a
plan, ``x_ref, u_ref`` come from the plan and hold its final rest state after T.

The auxiliary matrix G* (1 x 4): method (A2), ``G* = K_lqr K^-1`` from an LQR design
on the linearisation (A, B), so that ``A - B G* K = A - B K_lqr`` is Hurwitz by
construction; or method (A5), the weighted pseudo-inverse ``(G^T W G)^-1 G^T W``
evaluated along the state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import casadi as ca
import numpy as np

from .models import PDFModel

__all__ = [
    "BASES",
    "FATController",
    "SimResult",
    "fat_controller",
    "gstar_lqr",
    "gstar_pinv",
    "simulate",
]

#: Default LQR weights of the (A2) design: the fiber error weighs 10x (reaching q_f is
#: the point of the motion), R = 0.1. See results/control.md for why and for the study.
DEFAULT_Q = (10.0, 1.0, 1.0, 1.0)
DEFAULT_R = 0.1


def _poly(t, s, N):
    return [t**i for i in range(N + 1)]


def _npoly(t, s, N):
    return [s**i for i in range(N + 1)]


def _cheb(t, s, N):
    z = 2 * s - 1
    out = [1 + 0 * s, z]
    for _ in range(2, N + 1):
        out.append(2 * z * out[-1] - out[-2])
    return out[: N + 1]


def _fourier(t, s, N):
    return [1 + 0 * s] + [ca.cos(math.pi * k * s) for k in range(1, N + 1)]


#: Basis families psi_i(t), i = 0..N: ``poly`` is the paper's t^i (unbounded);
#: ``npoly`` (t/t_scale)^i, ``chebyshev`` T_i(2 t/t_scale - 1) and ``fourier``
#: cos(pi i t/t_scale) are bounded on [0, t_scale].
BASES = MappingProxyType({"poly": _poly, "npoly": _npoly, "chebyshev": _cheb, "fourier": _fourier})


def gstar_lqr(model: PDFModel, K: np.ndarray, Q=DEFAULT_Q, R: float = DEFAULT_R):
    """(A2): constant G* = K_lqr K^-1 with K_lqr the LQR gain of the linearisation.

    Returns
    -------
    G_star : ndarray, shape (1, 4)
    eigs : ndarray, shape (4,)
        Eigenvalues of ``A - B G* K`` (eq. A3).
    """
    from scipy.linalg import solve_continuous_are

    A, B = model.linearization()
    Qm = np.diag(np.asarray(Q, dtype=float))
    P = solve_continuous_are(A, B, Qm, np.array([[float(R)]]))
    K_lqr = B.T @ P / float(R)
    G_star = K_lqr @ np.linalg.inv(K)
    return G_star, np.linalg.eigvals(A - B @ G_star @ K)


def gstar_pinv(model: PDFModel, K: np.ndarray, W=(1.0, 1.0, 1.0, 1.0)):
    """(A5): G* = (G^T W G)^-1 G^T W at the equilibrium, and the eigenvalues of (A3)."""
    A, B = model.linearization()
    G0 = model.G(np.zeros(4)).full()
    Wm = np.diag(np.asarray(W, dtype=float))
    G_star = np.linalg.solve(G0.T @ Wm @ G0, G0.T @ Wm)
    return G_star, np.linalg.eigvals(A - B @ G_star @ K)


@dataclass(frozen=True, eq=False)
class FATController:
    """FAT adaptive controller; build it with :func:`fat_controller`.

    Attributes
    ----------
    K : ndarray, shape (4, 4)
        Positive-definite gain of (33).
    G_star : ndarray, shape (1, 4)
        Auxiliary matrix (at the equilibrium for ``gstar="pinv"``).
    gstar : str
        ``"lqr"`` (A2), ``"pinv"`` (A5, evaluated along the state) or ``"given"``.
    eigs : ndarray, shape (4,)
        Eigenvalues of ``A - B G* K`` (A3).
    basis : str
        Key of :data:`BASES`.
    N : int
        Highest basis index (N + 1 functions).
    gamma : float
        Adaptation gain (0 switches adaptation off).
    delta : ndarray or None, shape (4,)
        Robust-term bounds delta_j of (35); None for law (41).
    boundary_layer : float or None
        Width phi of the saturation replacing sgn; None for the pure sign.
    t_scale : float
        Time scale [s] of the bounded bases.
    """

    K: np.ndarray
    G_star: np.ndarray
    gstar: str
    eigs: np.ndarray
    basis: str
    N: int
    gamma: float
    delta: np.ndarray | None
    boundary_layer: float | None
    t_scale: float
    W: np.ndarray = field(repr=False, default_factory=lambda: np.ones(4))

    @property
    def stable_linearisation(self) -> bool:
        """True if every eigenvalue of A - B G* K has a negative real part."""
        return bool(np.all(self.eigs.real < 0))

    def psi(self, t):
        """Basis functions at time t: CasADi column (N + 1,)."""
        return ca.vertcat(*BASES[self.basis](t, t / self.t_scale, self.N))

    def describe(self) -> str:
        rob = "none"
        if self.delta is not None:
            rob = f"delta={list(self.delta)}" + (
                f", boundary layer {self.boundary_layer:g}" if self.boundary_layer else ", sgn"
            )
        return (
            f"FAT: G* {self.gstar} {np.round(self.G_star.ravel(), 4).tolist()}, "
            f"K diag {np.diag(self.K).tolist()}, basis {self.basis} N={self.N}, "
            f"gamma={self.gamma:g}, robust {rob}"
        )


def fat_controller(
    model: PDFModel,
    K=(5.0, 5.0, 5.0, 5.0),
    *,
    gstar: str | np.ndarray = "lqr",
    Q=DEFAULT_Q,
    R: float = DEFAULT_R,
    W=(1.0, 1.0, 1.0, 1.0),
    basis: str = "poly",
    N: int = 0,
    gamma: float = 1.0,
    delta=None,
    boundary_layer: float | None = None,
    t_scale: float = 15.0,
) -> FATController:
    """Build a FAT controller for ``model``.

    Parameters
    ----------
    K : sequence of 4 floats or ndarray (4, 4)
        Diagonal of K, or the full positive-definite matrix.
    gstar : {"lqr", "pinv"} or ndarray (1, 4)
        Design of G*: (A2) via LQR with weights ``Q`` (diagonal, 4) and ``R``; (A5) with
        weights ``W`` (diagonal, 4); or a given matrix.
    basis : str
        Key of :data:`BASES`; ``N`` is the highest index.
    gamma : float
        Adaptation gain of (30); 0 switches adaptation off.
    delta : sequence of 4 floats, optional
        Robust term (35) bounds; with ``boundary_layer`` phi > 0, sgn becomes sat(e/phi).
    t_scale : float
        Time scale [s] of the bounded bases (e.g. the simulation length).

    Raises
    ------
    ValueError
        Bad shapes or values, unknown basis or design.
    """
    Km = np.diag(_vec(K, "K", positive=True)) if np.ndim(K) == 1 else np.asarray(K, float)
    if Km.shape != (4, 4) or not np.all(np.isfinite(Km)):
        raise ValueError(f"K must be 4 diagonal entries or a 4x4 matrix, got shape {Km.shape}")
    if np.any(np.linalg.eigvalsh(0.5 * (Km + Km.T)) <= 0):
        raise ValueError("K must be positive definite")
    if basis not in BASES:
        raise ValueError(f"unknown basis {basis!r} (known: {', '.join(BASES)})")
    if isinstance(N, bool) or not isinstance(N, int) or not 0 <= N <= 20:
        raise ValueError(f"N must be an integer in 0..20, got {N!r}")
    for nm, v in (("gamma", gamma), ("t_scale", t_scale), ("R", R)):
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ValueError(f"{nm} must be a finite non-negative number, got {v!r}")
    if t_scale <= 0 or R <= 0:
        raise ValueError("t_scale and R must be positive")
    dl = None
    if delta is not None:
        dl = _vec(delta, "delta", positive=True)
    if boundary_layer is not None and not (
        isinstance(boundary_layer, (int, float)) and boundary_layer > 0
    ):
        raise ValueError(f"boundary_layer must be positive, got {boundary_layer!r}")
    Wv = _vec(W, "W", positive=True)
    if isinstance(gstar, str):
        if gstar == "lqr":
            Gs, eigs = gstar_lqr(model, Km, _vec(Q, "Q", positive=True), R)
        elif gstar == "pinv":
            Gs, eigs = gstar_pinv(model, Km, Wv)
        else:
            raise ValueError(f"unknown G* design {gstar!r} (known: lqr, pinv)")
        name = gstar
    else:
        Gs = np.asarray(gstar, dtype=float).reshape(1, -1)
        if Gs.shape != (1, 4):
            raise ValueError(f"a given G* must have shape (1, 4), got {Gs.shape}")
        A, B = model.linearization()
        eigs, name = np.linalg.eigvals(A - B @ Gs @ Km), "given"
    return FATController(
        Km, Gs, name, eigs, basis, N, float(gamma), dl, boundary_layer, float(t_scale), Wv
    )


def _vec(v, name, positive=False) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 4 numbers, got {v!r}") from None
    if a.size != 4 or not np.all(np.isfinite(a)) or (positive and np.any(a <= 0)):
        raise ValueError(f"{name} must be 4 finite{' positive' if positive else ''} numbers")
    return a


@dataclass(frozen=True, eq=False)
class SimResult:
    """Closed-loop (or open-loop) simulation of the full nonlinear plant.

    Attributes
    ----------
    success, message
        False if the integrator failed; what was computed up to then is kept.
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

    def to_frame(self):
        """t, x, x_ref, u, input as a pandas DataFrame."""
        import pandas as pd

        cols = {"t": self.t}
        names = ("q_f", "dq_f", "q_b", "dq_b")
        for i, nm in enumerate(names):
            cols[nm] = self.x[:, i]
        for i, nm in enumerate(names):
            cols[nm + "_ref"] = self.x_ref[:, i]
        cols["u"] = self.u
        cols["input"] = self.input
        return pd.DataFrame(cols)

    def summary(self) -> dict:
        return {
            "success": self.success,
            "message": self.message,
            "t_end": float(self.t[-1]),
            "final_state": self.final_state.tolist(),
            "final_error": self.final_error.tolist(),
            "final_norm": self.final_norm,
            "peak_input": self.peak_input,
            "peak_state": self.peak_state.tolist(),
            "dhat_peak": self.dhat_peak,
            "controller": self.controller,
        }


def _reference(plan, t):
    """x_ref(t), u_ref(t), tau_ref(t) from a plan, holding its rest state after T."""
    if plan is None:
        return ca.DM.zeros(4), 0.0, 0.0, np.zeros(4)
    grid = np.linspace(0.0, plan.T, 4001)
    xs, us = plan.sample(grid)
    taus = plan.physical_input(grid)
    target = np.array([plan.shift, 0.0, 0.0, 0.0])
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
) -> SimResult:
    """Simulate the full nonlinear plant under a FAT controller (or open loop).

    The controller is designed on ``model`` and turns its auxiliary input u into the
    physical input with ``model``'s eq. (3); the plant (``plant``, default ``model``)
    integrates ``M q'' + h = B tau - diag(friction) q' + B * disturbance``.

    Parameters
    ----------
    controller : FATController or None
        None plays ``reference``'s physical input open loop (zero after T).
    x0 : sequence of 4 floats
        Initial plant state.
    t_end : float
        Final time [s].
    plant : PDFModel, optional
        The true system, e.g. ``model.with_params(mp=1.3)`` for a mismatch study.
    friction : (b_f, b_b)
        Viscous friction on the fiber and base coordinates [N s/m or N m s/rad].
    disturbance : float
        Constant generalised force on the actuated direction B [N or N m].
    reference : Plan, optional
        Track this plan (feedforward u_ref + FAT feedback on x - x_ref).
    n_out : int
        Output samples.
    method : {"auto", "cvodes", "rk4"}
        ``cvodes``: adaptive BDF (tolerances ``rtol``, ``atol``). ``rk4``: fixed steps of at
        most 1 ms, as a sampled implementation would run; needed by the discontinuous sgn
        robust term, on which an adaptive integrator stalls. ``auto`` picks rk4 exactly
        when the law contains sgn.

    Returns
    -------
    SimResult
        ``success=False`` with the integrator's message if it fails; output up to the
        last completed segment is kept.

    Raises
    ------
    ValueError
        Bad arguments.
    """
    x0 = _vec(x0, "x0")
    if not (isinstance(t_end, (int, float)) and math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end must be positive and finite, got {t_end!r}")
    fr = np.asarray(friction, dtype=float).ravel()
    if fr.size != 2 or not np.all(np.isfinite(fr)) or np.any(fr < 0):
        raise ValueError("friction must be two finite non-negative numbers")
    if not math.isfinite(float(disturbance)):
        raise ValueError("disturbance must be finite")
    if controller is None and reference is None:
        raise ValueError("open-loop simulation (controller=None) needs a reference plan")
    if reference is not None and not reference.success:
        raise ValueError(f"the reference plan failed: {reference.message}")
    if method not in ("auto", "cvodes", "rk4"):
        raise ValueError(f"unknown method {method!r} (known: auto, cvodes, rk4)")
    if isinstance(n_out, bool) or not isinstance(n_out, int) or n_out < 2:
        raise ValueError(f"n_out must be an integer >= 2, got {n_out!r}")
    plant = model if plant is None else plant
    if plant.B != model.B:
        raise ValueError("plant and model must have the same input map")

    nb = 0 if controller is None else controller.N + 1
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", 4)
    D = ca.SX.sym("D", 4, max(nb, 1))
    x_ref, u_ref, tau_ref, target = _reference(reference, t)
    e = x - x_ref
    if controller is None:
        u = ca.SX(0.0)
        tau = tau_ref
        Ddot = ca.SX.zeros(4, 1)
    else:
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
    q, dq = ca.vertcat(x[0], x[2]), ca.vertcat(x[1], x[3])
    dext = -ca.DM(fr) * dq + ca.DM(plant.B) * float(disturbance)
    ddq = plant.forward(q, dq, tau, dext)
    xdot = ca.vertcat(dq[0], ddq[0], dq[1], ddq[1])
    z = ca.vertcat(t, x, ca.vec(D))
    zdot = ca.vertcat(1.0, xdot, ca.vec(Ddot) if nb else ca.SX.zeros(4, 1))
    out = ca.Function("out", [z], [u, tau, x_ref])

    ts = np.linspace(0.0, float(t_end), n_out)
    dt = ts[1] - ts[0]
    discontinuous = (
        controller is not None
        and controller.delta is not None
        and (controller.boundary_layer is None)
    )
    if method == "auto":
        method = "rk4" if discontinuous else "cvodes"
    # Time is a state, so one integrator over [0, dt] serves every output interval, and a
    # failure keeps everything integrated before it.
    if method == "cvodes":
        opts = {
            "abstol": atol,
            "reltol": rtol,
            "max_num_steps": 20000,
            "disable_internal_warnings": True,
        }
        sim = ca.integrator("cl", "cvodes", {"x": z, "ode": zdot}, 0.0, dt, opts)
    else:
        sim = _rk4_map(z, zdot, dt, max(1, math.ceil(dt / 1e-3)))
    zk = np.concatenate([[0.0], x0, np.zeros(4 * max(nb, 1))])
    Z = [zk]
    success, message = True, "integrated to t_end"
    for k in range(1, n_out):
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
    Z = np.array(Z)
    n = len(Z)
    o = out.map(n)(Z.T)
    u_out, tau_out, xr = (np.asarray(v.full()) for v in o)
    X = Z[:, 1:5]
    Xr = xr.T
    dh = Z[:, 5:].reshape(n, max(nb, 1), 4).transpose(0, 2, 1) if nb else np.zeros((n, 4, 0))
    err_final = X[-1] - target
    if success and np.linalg.norm(err_final) > 1e6:
        success, message = False, "the closed loop diverged"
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
        final_norm=float(np.linalg.norm(err_final)),
        peak_input=float(np.max(np.abs(tau_out))),
        peak_state=np.max(np.abs(X - Xr), axis=0),
        dhat_peak=float(np.max(np.abs(dh), initial=0)),
        controller=desc,
    )


def _rk4_map(z, zdot, dt, substeps):
    f = ca.Function("f", [z], [zdot])
    h = dt / substeps
    zz = z
    for _ in range(substeps):
        k1 = f(zz)
        k2 = f(zz + h / 2 * k1)
        k3 = f(zz + h / 2 * k2)
        k4 = f(zz + h * k3)
        zz = zz + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("cl", [z], [zz], ["x0"], ["xf"])


def _first(err: Exception) -> str:
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    for ln in lines:
        if "mxstep" in ln or "CV_" in ln or "At t" in ln:
            return ln
    return lines[-1] if lines else type(err).__name__


def _summary_table(results: Mapping[str, SimResult]):
    import pandas as pd

    return pd.DataFrame(
        [
            {
                "case": k,
                "success": r.success,
                "final_norm": r.final_norm,
                "peak_input": r.peak_input,
                "peak_state_max": float(np.max(r.peak_state)),
                "dhat_peak": r.dhat_peak,
            }
            for k, r in results.items()
        ]
    )
