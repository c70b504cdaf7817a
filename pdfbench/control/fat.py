"""FAT-based adaptive feedback control (paper, Section 3 and Appendix): the law and G*.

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
from dataclasses import dataclass, field
from types import MappingProxyType

import casadi as ca
import numpy as np
from scipy.linalg import solve_continuous_are

from ..models import PDFModel, pdf_model
from ..numerics import freeze
from ..validation import (
    InputError,
    bounded,
    integer,
    lookup,
    matrix,
    ndim,
    optional_positive,
    vector,
)

__all__ = [
    "BASES",
    "FATController",
    "fat_controller",
    "gstar_lqr",
    "gstar_pinv",
    "DEFAULT_Q",
    "DEFAULT_R",
    "as_vector4",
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

    Parameters
    ----------
    model : PDFModel
        The system (its linearisation (7) at the origin is used).
    K : ndarray, shape (4, 4)
        Positive-definite gain of (33).
    Q : sequence of 4 floats
        Diagonal LQR state weights.
    R : float
        LQR input weight.

    Returns
    -------
    G_star : ndarray, shape (1, 4)
    eigs : ndarray, shape (4,)
        Eigenvalues of ``A - B G* K`` (eq. A3); equal to those of ``A - B K_lqr``.
    """
    A, B = model.linearization()
    Qm = np.diag(np.asarray(Q, dtype=float))
    P = solve_continuous_are(A, B, Qm, np.array([[float(R)]]))
    K_lqr = B.T @ P / float(R)
    G_star = K_lqr @ np.linalg.inv(K)
    return G_star, np.linalg.eigvals(A - B @ G_star @ K)


def gstar_pinv(model: PDFModel, K: np.ndarray, W=(1.0, 1.0, 1.0, 1.0)):
    """(A5): G* = (G^T W G)^-1 G^T W at the equilibrium, and the eigenvalues of (A3).

    Parameters
    ----------
    model : PDFModel
        The system.
    K : ndarray, shape (4, 4)
        Positive-definite gain of (33).
    W : sequence of 4 floats
        Diagonal weights.

    Returns
    -------
    G_star : ndarray, shape (1, 4)
    eigs : ndarray, shape (4,)
        Eigenvalues of ``A - B G* K`` (eq. A3) at the equilibrium.
    """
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

    def __post_init__(self) -> None:
        freeze(self.__dict__)  # a frozen value: its arrays too

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        freeze(self.__dict__, copy=False)  # unpickled arrays are new and writable

    @property
    def stable_linearisation(self) -> bool:
        """True if every eigenvalue of A - B G* K has a negative real part."""
        return bool(np.all(self.eigs.real < 0))

    def psi(self, t):
        """Basis functions at time ``t``.

        Parameters
        ----------
        t : casadi.SX
            Time [s].

        Returns
        -------
        casadi.SX, shape (N + 1,)
            ``psi_0(t) .. psi_N(t)``.
        """
        return ca.vertcat(*BASES[self.basis](t, t / self.t_scale, self.N))

    def describe(self) -> str:
        """One line naming the design, gains, basis and robust term.

        Returns
        -------
        str
            The description.
        """
        rob = "none"
        if self.delta is not None:
            rob = f"delta={self.delta.tolist()}" + (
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
    model : PDFModel
        The model the controller is designed on.
    K : sequence of 4 floats or ndarray (4, 4)
        Diagonal of K, or the full positive-definite matrix.
    gstar : {"lqr", "pinv"} or ndarray (1, 4)
        Design of G*: (A2) via LQR with weights ``Q`` and ``R``; (A5) with weights ``W``;
        or a given matrix.
    Q : sequence of 4 floats
        Diagonal LQR state weights of (A2).
    R : float
        LQR input weight of (A2).
    W : sequence of 4 floats
        Diagonal weights of the pseudo-inverse (A5).
    basis : str
        Key of :data:`BASES`.
    N : int
        Highest basis index (N + 1 functions), 0..20.
    gamma : float
        Adaptation gain of (30); 0 switches adaptation off.
    delta : sequence of 4 floats, optional
        Robust term (35) bounds.
    boundary_layer : float, optional
        Width phi > 0 of the saturation that replaces sgn in the robust term.
    t_scale : float
        Time scale [s] of the bounded bases (e.g. the simulation length).

    Returns
    -------
    FATController
        The controller, with the eigenvalues of ``A - B G* K``.

    Raises
    ------
    InputError
        Bad shapes or values, unknown basis or design (a ValueError).
    InputTypeError
        An argument of the wrong type (a TypeError and a ValueError).
    """
    pdf_model(model)
    if ndim(K) == 2:
        Km = matrix(K, "K", (4, 4))
    else:
        Km = np.diag(vector(K, "K", 4, positive=True, max_abs=1e12))
    if np.any(np.linalg.eigvalsh(0.5 * (Km + Km.T)) <= 0):
        raise InputError("K must be positive definite")
    lookup(BASES, basis, "basis")
    N = integer(N, "N", 0, 20)
    gamma = bounded(gamma, "gamma", 0.0, 1e12)
    t_scale = bounded(t_scale, "t_scale", 1e-6, 1e9)
    R = bounded(R, "R", 1e-12, 1e12)
    dl = None if delta is None else vector(delta, "delta", 4, positive=True, max_abs=1e12)
    boundary_layer = optional_positive(boundary_layer, "boundary_layer")
    Wv = vector(W, "W", 4, positive=True, max_abs=1e12)
    Qv = vector(Q, "Q", 4, positive=True, max_abs=1e12)
    if isinstance(gstar, str):
        lookup({"lqr": 1, "pinv": 1}, gstar, "G* design")
        if gstar == "lqr":
            Gs, eigs = gstar_lqr(model, Km, Qv, R)
        else:
            Gs, eigs = gstar_pinv(model, Km, Wv)
        name = gstar
    else:
        if ndim(gstar) == 2:
            Gs = matrix(gstar, "gstar", (1, 4))
        else:
            Gs = vector(gstar, "gstar", 4).reshape(1, 4)
        A, B = model.linearization()
        eigs, name = np.linalg.eigvals(A - B @ Gs @ Km), "given"
    return FATController(
        Km, Gs, name, eigs, basis, N, float(gamma), dl, boundary_layer, float(t_scale), Wv
    )


def as_vector4(v, name: str, positive: bool = False) -> np.ndarray:
    """``v`` as 4 finite floats (positive ones if asked).

    Parameters
    ----------
    v : array_like
        Four numbers.
    name : str
        Argument name, for the message.
    positive : bool, default False
        Also require every entry > 0.

    Returns
    -------
    ndarray, shape (4,)
        The values.

    Raises
    ------
    ValueError
        Not 4 finite (positive) numbers.
    """
    try:
        a = np.asarray(v, dtype=float).ravel()
    except (TypeError, ValueError):
        raise InputError(f"{name} must be 4 numbers, got {v!r}") from None
    if a.size != 4 or not np.all(np.isfinite(a)) or (positive and np.any(a <= 0)):
        raise InputError(f"{name} must be 4 finite{' positive' if positive else ''} numbers")
    return a
