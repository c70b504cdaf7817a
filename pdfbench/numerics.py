"""Numerical building blocks shared by planners, checks and simulations.

One classical Runge-Kutta step and one Richardson extrapolation serve the whole package,
so that the independent check, the OCP's shooting intervals and the closed-loop
simulator integrate the same way and a fix reaches all of them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import TypeVar

import numpy as np

__all__ = [
    "rk4_step",
    "rk4",
    "richardson",
    "observed_order",
    "evaluate_columns",
    "frozen",
    "freeze",
]

X = TypeVar("X")


def rk4_step(f: Callable[[X, object], X], x: X, t: object, h: object) -> X:
    """One classical fourth-order Runge-Kutta step of ``x' = f(x, t)``.

    Parameters
    ----------
    f : callable
        Right-hand side ``f(x, t)``; works on numbers, numpy arrays or CasADi expressions.
    x : array_like or casadi.SX
        State at ``t``.
    t : float or casadi.SX
        Time (or any independent variable) at the start of the step.
    h : float or casadi.SX
        Step length.

    Returns
    -------
    array_like or casadi.SX
        State at ``t + h``.
    """
    k1 = f(x, t)
    k2 = f(x + h / 2 * k1, t + h / 2)
    k3 = f(x + h / 2 * k2, t + h / 2)
    k4 = f(x + h * k3, t + h)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4(f: Callable[[X, object], X], x: X, t0: object, h: object, steps: int) -> X:
    """``steps`` RK4 steps of length ``h`` from ``(t0, x)``; the state at ``t0 + steps h``.

    Parameters
    ----------
    f : callable
        Right-hand side ``f(x, t)``.
    x : array_like or casadi.SX
        Initial state.
    t0 : float or casadi.SX
        Initial time.
    h : float or casadi.SX
        Step length.
    steps : int
        Number of steps (unrolled: the result is one expression).

    Returns
    -------
    array_like or casadi.SX
        Final state.
    """
    t = t0
    for _ in range(steps):
        x = rk4_step(f, x, t, h)
        t = t + h
    return x


def observed_order(J_coarse: float, J_mid: float, J_fine: float, ratio: float) -> float:
    """Convergence order observed on three grids refined by ``ratio`` each time.

    Parameters
    ----------
    J_coarse, J_mid, J_fine : float
        The quantity on the three grids, coarse to fine.
    ratio : float
        Refinement ratio between consecutive grids (> 1).

    Returns
    -------
    float
        ``log((J_c - J_m) / (J_m - J_f)) / log(ratio)``; NaN when the differences do not
        shrink monotonically (no asymptotic order can be read off).
    """
    num, den = J_coarse - J_mid, J_mid - J_fine
    if den == 0.0 or num / den <= 0.0:
        return math.nan
    return math.log(num / den) / math.log(ratio)


def richardson(J_coarse: float, J_fine: float, ratio: float, order: float) -> float:
    """Richardson extrapolation of a quantity converging as ``O(h^order)``.

    Parameters
    ----------
    J_coarse, J_fine : float
        The quantity on two grids, the second ``ratio`` times finer.
    ratio : float
        Refinement ratio (> 1).
    order : float
        Convergence order (observed or known).

    Returns
    -------
    float
        The extrapolated limit; NaN if ``order`` is NaN.
    """
    if not math.isfinite(order):
        return math.nan
    return J_fine + (J_fine - J_coarse) / (ratio**order - 1.0)


def evaluate_columns(fn, *args: np.ndarray) -> np.ndarray:
    """A CasADi Function's first output, its dense inputs given column by column.

    Through CasADi's buffer interface: converting a few thousand numbers to and from DM
    costs several times the evaluation itself. The inputs stay referenced until the call
    returns; the output is a fresh array.

    Parameters
    ----------
    fn : casadi.Function
        A function with dense inputs and a dense first output (its other outputs, if any,
        are not computed).
    *args : ndarray
        One per input of ``fn``: ``a[j]`` is column j (shape (columns, rows), or (n,) for a
        row vector or a column vector), as many numbers as the input holds.

    Returns
    -------
    ndarray, shape (columns, rows)
        The first output, row j its column j.
    """
    buf, call = fn.buffer()
    keep = [np.ascontiguousarray(a, dtype=float).ravel() for a in args]
    for i, a in enumerate(keep):
        if a.size != fn.nnz_in(i):  # CasADi refuses too few numbers, not too many
            raise ValueError(f"input {i} of {fn.name()} holds {fn.nnz_in(i)} numbers, got {a.size}")
        buf.set_arg(i, memoryview(a))
    out = np.empty(fn.nnz_out(0))
    buf.set_res(0, memoryview(out))
    call()
    return out.reshape(fn.size2_out(0), fn.size1_out(0))


def frozen(a: np.ndarray, copy: bool = True) -> np.ndarray:
    """``a`` made read-only, as the arrays of pdfbench's frozen results are.

    Parameters
    ----------
    a : ndarray
        Any array.
    copy : bool, default True
        Copy first an array someone else could still write (writable, or a view), so that
        the caller's array stays theirs; False freezes ``a`` itself (an array just made,
        e.g. unpickled).

    Returns
    -------
    ndarray
        ``a`` or its copy, read-only.
    """
    if copy and (a.flags.writeable or not a.flags.owndata):
        a = a.copy()
    a.flags.writeable = False
    return a


def freeze(fields: dict, names: Iterable[str] | None = None, copy: bool = True) -> None:
    """Replace the arrays among ``fields`` (a value's ``__dict__``) by :func:`frozen` ones.

    Parameters
    ----------
    fields : dict
        Name -> value, changed in place; values that are not arrays are left alone.
    names : iterable of str, optional
        Only these names (default: every field).
    copy : bool, default True
        As :func:`frozen`.

    Returns
    -------
    None
    """
    for name in list(fields) if names is None else names:
        a = fields.get(name)
        if isinstance(a, np.ndarray):
            fields[name] = frozen(a, copy)
