"""Any 2-DOF PDF system from its kinetic and potential energy, by automatic differentiation."""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from numbers import Real

import casadi as ca
import numpy as np

from ..validation import InputError, InputTypeError
from .core import PDFModel, build_model, check_input_pair

#: A system name: it names files and registry entries, so no path separators.
_SYSTEM_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")

__all__ = ["lagrangian_dynamics", "from_lagrangian"]


def lagrangian_dynamics(T_kin: ca.SX, V: ca.SX, q: ca.SX, dq: ca.SX) -> tuple[ca.SX, ca.SX]:
    """M(q) and h(q, q') of d/dt(dL/dq') - dL/dq = Q from L = T - V, by CasADi AD.

    Parameters
    ----------
    T_kin, V : casadi.SX
        Kinetic and potential energy [J] as expressions of ``q`` and ``dq``.
    q, dq : casadi.SX, shape (2,)
        Generalised coordinates and their rates.

    Returns
    -------
    M : casadi.SX, shape (2, 2)
        ``d^2 T / dq'^2``.
    h : casadi.SX, shape (2,)
        ``(d/dq (dT/dq')) q' - dT/dq + dV/dq`` (Coriolis, centrifugal, gravity).
    """
    p = ca.gradient(T_kin, dq)
    M = ca.jacobian(p, dq)
    h = ca.jacobian(p, q) @ dq - ca.gradient(T_kin, q) + ca.gradient(V, q)
    return ca.simplify(M), ca.simplify(h)


def from_lagrangian(
    name: str,
    T_kin: ca.SX,
    V: ca.SX,
    q: ca.SX,
    dq: ca.SX,
    B: tuple[float, float],
    *,
    params: Mapping[str, float] | None = None,
    param_units: Mapping[str, str] | None = None,
    coords: tuple[str, str] = ("q_f", "q_b"),
    coord_units: tuple[str, str] = ("rad", "rad"),
    input_name: str = "tau",
    input_unit: str = "N m",
    factory: Callable[..., PDFModel] | None = None,
    symbols: Mapping[str, ca.SX] | None = None,
) -> PDFModel:
    """Build a PDF model from kinetic and potential energy.

    Parameters
    ----------
    name : str
        System name.
    T_kin, V : casadi.SX
        Kinetic and potential energy [J], expressions of ``q`` and ``dq`` and of the
        parameter symbols of ``symbols`` (or, without it, with the parameter values
        already substituted).
    q, dq : casadi.SX, shape (2,)
        Symbols ``(q_f, q_b)`` and their rates, as passed to ``T_kin`` and ``V``.
    B : tuple of float, length 2
        Generalised force of a unit input on ``(q_f, q_b)``: ``(0, 1)`` for a torque on the
        base, ``(1, 0)`` on the fiber, ``(-1, 1)`` for a motor between the two bodies.
    params, param_units : Mapping, optional
        The parameter values (and their units, for reports): the values of the symbols
        of ``symbols``, or the values the expressions already use.
    coords, coord_units : tuple of str
        Names and units of ``(q_f, q_b)``.
    input_name, input_unit : str
        Name and unit of the physical input.
    factory : callable, optional
        ``factory(**params)`` rebuilds this system with other parameter values; it is what
        :meth:`PDFModel.with_params` calls and what a pickle names.
    symbols : Mapping[str, casadi.SX], optional
        One scalar symbol per name of ``params``, used in ``T_kin`` and ``V`` in place of
        the values: the parameters then stay inputs of every function of the model, so
        :meth:`PDFModel.with_params` is cheap and works without a factory, and every
        parameter set shares one compiled planner. Without ``symbols`` and ``factory``,
        the values are baked in and ``with_params`` refuses clearly.

    Returns
    -------
    PDFModel

    Raises
    ------
    ValueError
        The energies are not functions of q, dq only; the mass matrix is singular at the
        origin; the fiber acceleration depends on q_f or q_f' (not PDF, eq. 2).
    """
    _check_arguments(name, q, dq, B, params, coords, factory, symbols)
    given = [*ca.symvar(ca.vertcat(q, dq)), *(symbols or {}).values()]
    for nm, e in (("T_kin", T_kin), ("V", V)):
        if not isinstance(e, ca.SX) or e.numel() != 1:
            raise InputError(f"{nm} must be a scalar casadi.SX expression")
        # by identity, not by name: a second SX.sym("m") is another symbol
        extra = [v for v in ca.symvar(e) if not any(ca.is_equal(v, g) for g in given)]
        if extra:
            names = ", ".join(sorted({str(v) for v in extra}))
            twin = {str(v) for v in extra} & {str(g) for g in given}
            hint = f" (a second symbol named {sorted(twin)[0]!r}?)" if twin else ""
            raise InputError(f"{nm} depends on symbols other than q, dq: {names}{hint}")
    M, h = lagrangian_dynamics(T_kin, V, q, dq)
    if ca.depends_on(M, dq):
        raise InputError(
            f"{name}: the mass matrix d2T/d(dq)2 depends on dq: T_kin must be quadratic in "
            "dq (are q and dq swapped?)"
        )
    params = dict(params or {})
    if symbols is not None and set(symbols) != set(params):
        raise InputError(f"{name}: symbols must name exactly the parameters {sorted(params)}")
    names = list(params) if symbols is not None else []
    M_at = ca.Function("M0", [q, *(symbols[k] for k in names)], [M])
    M0 = M_at(np.zeros(2), *(params[k] for k in names)).full()
    if abs(np.linalg.det(M0)) < 1e-14 * max(1.0, np.abs(M0).max() ** 2):
        raise InputError(f"{name}: the mass matrix is singular at q = 0")
    return build_model(
        name,
        params,
        dict(param_units or {}),
        coords,
        coord_units,
        input_name,
        input_unit,
        q,
        dq,
        M,
        h,
        B,
        factory=factory,
        symbols=symbols,
    )


def _check_arguments(name, q, dq, B, params, coords, factory, symbols) -> None:
    """Refuse, in one line, what would fail later or inside CasADi (the error contract)."""
    if not isinstance(name, str):
        raise InputTypeError(f"name must be a str, got {type(name).__name__}")
    if not _SYSTEM_NAME.fullmatch(name):
        raise InputError(f"name must be 1 to 64 letters, digits, '_' or '-', got {name!r}")
    _symbols_pair(q, "q")
    _symbols_pair(dq, "dq")
    if len({str(v) for v in ca.symvar(ca.vertcat(q, dq))}) != 4:
        raise InputError(f"{name}: q and dq must be four distinct symbols")
    check_input_pair(name, B)
    if not (isinstance(coords, (tuple, list)) and len(coords) == 2):
        raise InputError(f"{name}: coords must name the two coordinates, got {coords!r}")
    if not all(isinstance(c, str) and c for c in coords) or coords[0] == coords[1]:
        raise InputError(f"{name}: coords must be two different non-empty names, got {coords!r}")
    if params is not None and not isinstance(params, Mapping):
        raise InputTypeError(f"{name}: params must be a mapping, got {type(params).__name__}")
    for key, value in dict(params or {}).items():
        _check_param(name, key, value)
    if factory is not None and not callable(factory):
        raise InputTypeError(f"{name}: factory must be callable, got {type(factory).__name__}")
    seen = [("q", q[0]), ("q", q[1]), ("dq", dq[0]), ("dq", dq[1])]
    for key, sym in dict(symbols or {}).items():
        if not (isinstance(sym, ca.SX) and sym.numel() == 1 and sym.is_symbolic()):
            raise InputError(f"{name}: symbols[{key!r}] must be a scalar casadi.SX symbol")
        same = next((k for k, other in seen if ca.is_equal(sym, other)), None)
        if same is not None:  # CasADi would refuse the inputs as not independent
            what = same if same in ("q", "dq") else f"symbols[{same!r}]"
            raise InputError(f"{name}: symbols[{key!r}] is the same symbol as {what}")
        seen.append((key, sym))


def _symbols_pair(value: object, what: str) -> None:
    """``value`` is a casadi.SX column of two pure symbols (not expressions of them)."""
    if not isinstance(value, ca.SX):
        raise InputTypeError(
            f"{what} must be a casadi.SX of shape (2, 1), got {type(value).__name__}"
        )
    if value.shape != (2, 1) or not all(value[i].is_symbolic() for i in range(2)):
        raise InputError(
            f"{what} must be a casadi.SX column of two symbols, e.g. SX.sym('{what}', 2)"
        )


def _check_param(name: str, key: object, value: object) -> None:
    """A parameter is an identifier with a finite real value."""
    if not isinstance(key, str) or not key.isidentifier():
        raise InputError(f"{name}: parameter names must be identifiers, got {key!r}")
    if isinstance(value, bool) or not isinstance(value, Real):
        raise InputTypeError(f"{name}: parameter {key!r} must be a number, got {value!r}")
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an int past the float range
        finite = False
    if not finite:
        raise InputError(f"{name}: parameter {key!r} must be finite, got {str(value)[:40]}")
