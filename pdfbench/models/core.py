"""Symbolic models of 2-DOF partially differentially flat (PDF) systems.

Every system is written once, as CasADi expressions of the paper's eq. (1)::

    M(q) q'' + h(q, q') = E (B_orig tau + d) = B tau + E d,        q = (q_f, q_b)

with ``q_f`` the fiber and ``q_b`` the base coordinate, ``B_orig`` the constant
generalised force of a unit input in the Lagrangian coordinates, ``d`` any other
generalised force (friction, disturbance) in those same coordinates and ``E`` a constant
invertible row combination (identity unless the printed equations are combinations of
the Lagrange equations, as the ballbot's eq. (45) is their sum), so ``B = E B_orig``.
Everything else -- the fiber acceleration of eq. (2)/(16), the partially linearised
state-space form (6), the physical input recovered from the actuated equation, the
forward dynamics used by the closed-loop plant -- is derived here by one code path,
whichever coordinate the input acts on.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import casadi as ca
import numpy as np

from ..validation import InputError, InputTypeError, instance

__all__ = ["PDFModel", "ParamSpec", "build_model", "validate_params", "pdf_model"]


@dataclass(frozen=True)
class ParamSpec:
    """One physical parameter: default value, unit and meaning."""

    default: float
    unit: str
    doc: str


@dataclass(frozen=True, eq=False)
class PDFModel:
    """Immutable symbolic model of a 2-DOF PDF system.

    Build it with a factory (:func:`cartpole`, :func:`ballbot`, :func:`make`)
    rather than directly. State ``x = (q_f, q_f', q_b, q_b')`` (shape (4,)),
    auxiliary input ``u = q_b''`` (scalar).

    Attributes
    ----------
    name : str
        System name, e.g. ``"cartpole"``.
    params : Mapping[str, float]
        Parameter values (read-only).
    param_units : Mapping[str, str]
        Unit of each parameter.
    coords : tuple[str, str]
        Names of ``(q_f, q_b)``, e.g. ``("s", "theta")``.
    coord_units : tuple[str, str]
        Units of ``(q_f, q_b)``.
    input_name, input_unit : str
        Name and unit of the physical input (cart force ``f`` [N], joint torque ``tau`` [N m]).
    qb_singular : float or None
        Smallest ``|q_b|`` [rad] at which the coefficient of ``q_f''`` in the
        unactuated equation vanishes (the partial feedback linearisation is
        singular there), or None if it never vanishes on ``|q_b| <= pi``.
    f, G : casadi.Function
        ``f(x)`` (4,) and ``G(x)`` (4,) of eq. (6).
    rhs : casadi.Function
        ``rhs(x, u) = f(x) + G(x) u``, shape (4,).
    fiber_acc : casadi.Function
        ``fiber_acc(q_b, q_b', u) = q_f''`` (eq. 16); independent of q_f, q_f' by construction.
    physical_input : casadi.Function
        ``physical_input(x, u)``: the force/torque that realises ``u`` (eq. 3 generalised).
    forward : casadi.Function
        ``forward(q, q', tau, d)`` -> ``q''`` (2,): full dynamics under the physical input ``tau``
        and an extra generalised force ``d`` (2,) (friction, disturbance) for plant simulation.
        ``d`` is always the generalised force in the Lagrangian coordinates ``(q_f, q_b)``,
        i.e. the right-hand side of ``d/dt dL/dq' - dL/dq = B_orig tau + d``, whatever row
        combination ``M``, ``h`` are written in: ``d = (F, 0)`` is a force doing work
        ``F dq_f`` for every system.
    B : tuple of float
        Input map on the rows of ``M q'' + h`` (``E B_orig``).
    B_orig : tuple of float
        Input map in the Lagrangian coordinates: the generalised force of a unit input.
    E : tuple of tuple of float
        The constant row combination ``M q'' + h = E (B_orig tau + d)`` (2 x 2, invertible).
    """

    name: str
    params: Mapping[str, float]
    param_units: Mapping[str, str]
    coords: tuple[str, str]
    coord_units: tuple[str, str]
    input_name: str
    input_unit: str
    qb_singular: float | None
    q: ca.SX = field(repr=False)
    dq: ca.SX = field(repr=False)
    M: ca.SX = field(repr=False)
    h: ca.SX = field(repr=False)
    B: tuple[float, float] = field(repr=False)
    B_orig: tuple[float, float] = field(repr=False)
    E: tuple[tuple[float, float], tuple[float, float]] = field(repr=False)
    f: ca.Function = field(repr=False)
    G: ca.Function = field(repr=False)
    rhs: ca.Function = field(repr=False)
    fiber_acc: ca.Function = field(repr=False)
    fiber_coeff: ca.Function = field(repr=False)
    physical_input: ca.Function = field(repr=False)
    forward: ca.Function = field(repr=False)
    factory: Callable[..., PDFModel] | None = field(repr=False, default=None)

    def __reduce__(self):
        # The CasADi expressions are rebuilt by the factory, not serialised: a pickled
        # model (or plan) is its factory and parameters, as small and as exact as that.
        if self.factory is None:
            raise TypeError(
                f"the {self.name} model was built without a factory and cannot be pickled: "
                "pass factory= to from_lagrangian or build_model"
            )
        return (_rebuild, (self.factory, dict(self.params)))

    @property
    def state_labels(self) -> tuple[str, str, str, str]:
        """Labels of the four states with units, e.g. ``"s [m]"``."""
        (qf, qb), (uf, ub) = self.coords, self.coord_units
        return (f"{qf} [{uf}]", f"d{qf}/dt [{uf}/s]", f"{qb} [{ub}]", f"d{qb}/dt [{ub}/s]")

    def with_params(self, **params: float) -> PDFModel:
        """A new model of the same system with some parameters changed.

        Parameters
        ----------
        **params : float
            Parameter overrides, by name.

        Returns
        -------
        PDFModel
            Built by the same factory as this model, so its definition is kept.

        Raises
        ------
        ValueError
            Unknown parameter, or a model built without a factory (a model from
            :func:`from_lagrangian` without ``factory=`` has its parameters baked into its
            expressions: build a new one instead).
        """
        if self.factory is None:
            raise InputError(
                f"{self.name!r} was built from expressions without a factory, so its "
                "parameters cannot be changed: build it again with new values"
            )
        return self.factory(**{**self.params, **params})

    def linearization(self) -> tuple[np.ndarray, np.ndarray]:
        """Linearisation (7) of eq. (6) at the origin.

        Returns
        -------
        A : ndarray, shape (4, 4)
        b : ndarray, shape (4, 1)
        """
        x = ca.SX.sym("x", 4)
        u = ca.SX.sym("u")
        e = self.rhs(x, u)
        AB = ca.Function("AB", [x, u], [ca.jacobian(e, x), ca.jacobian(e, u)])
        A, b = AB(np.zeros(4), 0.0)
        return A.full(), b.full()


@functools.lru_cache(maxsize=16)
def _rebuilt(factory: Callable[..., PDFModel], params: tuple) -> PDFModel:
    return factory(**dict(params))


def _rebuild(factory: Callable[..., PDFModel], params: dict) -> PDFModel:
    """The model a pickle names: ``factory(**params)``, shared by the plans loaded with it."""
    return _rebuilt(factory, tuple(sorted(params.items())))


def build_model(
    name: str,
    params: Mapping[str, float],
    param_units: Mapping[str, str],
    coords: tuple[str, str],
    coord_units: tuple[str, str],
    input_name: str,
    input_unit: str,
    q: ca.SX,
    dq: ca.SX,
    M: ca.SX,
    h: ca.SX,
    B: tuple[float, float],
    *,
    factory: Callable[..., PDFModel] | None = None,
    E=None,
) -> PDFModel:
    """Derive everything a planner or controller needs from ``M q'' + h = E (B tau + d)``.

    Parameters
    ----------
    name : str
        System name.
    params, param_units : Mapping
        Parameter values and their units (recorded on the model).
    coords, coord_units : tuple of str
        Names and units of ``(q_f, q_b)``.
    input_name, input_unit : str
        Name and unit of the physical input.
    q, dq : casadi.SX, shape (2,)
        Symbols ``(q_f, q_b)`` and ``(q_f', q_b')``.
    M : casadi.SX, shape (2, 2)
        Mass matrix (need not be symmetric: a row may be a combination of equations).
    h : casadi.SX, shape (2,)
        Coriolis, centrifugal and gravity terms.
    B : tuple of float, length 2
        Constant input map in the Lagrangian coordinates: the generalised force of a unit
        input (``B_orig``).
    factory : callable, optional
        Rebuilds the system with other parameters (used by :meth:`PDFModel.with_params`).
    E : array_like, shape (2, 2), optional
        Constant invertible row combination: the rows of ``M q'' + h`` are ``E`` times the
        Lagrange equations ``d/dt dL/dq' - dL/dq = B tau + d``. Default identity. The
        ballbot's eq. (45) is the sum of the hoop and body equations, so
        ``E = [[1, 1], [0, 1]]`` with ``B = (-1, 1)``; the model's ``PDFModel.B`` is then
        ``E B = (0, 1)``, and an external force ``d`` keeps its meaning in ``forward``.

    Returns
    -------
    PDFModel
        The immutable model.

    Raises
    ------
    ValueError
        If the system is not PDF in the paper's sense (the fiber acceleration
        depends on q_f or q_f'), ``B`` is zero or ``E`` is not a finite invertible 2 x 2.
    """
    B0 = np.asarray(B, dtype=float)
    if B0.shape != (2,) or not np.all(np.isfinite(B0)) or np.allclose(B0, 0.0):
        raise InputError(f"{name}: input map B must be a finite nonzero 2-vector, got {B!r}")
    Em = np.eye(2) if E is None else np.asarray(E, dtype=float)
    if (
        Em.shape != (2, 2)
        or not np.all(np.isfinite(Em))
        or abs(np.linalg.det(Em)) <= 1e-12 * max(1.0, np.abs(Em).max() ** 2)
    ):
        raise InputError(f"{name}: row combination E must be a finite invertible 2 x 2, got {E!r}")
    Bv = Em @ B0  # the input map on the rows of M q'' + h
    # The unactuated equation is the combination a^T (M q'' + h) = 0 with a orthogonal to B.
    # Using it, rather than "the first row", lets the cart-pole (input on the fiber) and the
    # ballbot (input on the base) go through the same derivation.
    a = ca.DM([-Bv[1], Bv[0]]).T
    u = ca.SX.sym("u")
    aM = a @ M
    c_f, c_b = aM[0], aM[1]
    ah = a @ h
    ddqf = -(c_b * u + ah) / c_f

    ddqf = _drop_fiber(name, "fiber acceleration", ddqf, q, dq, u)
    c_f = _drop_fiber(name, "coefficient of q_f''", c_f, q, dq, u)
    c_b = _drop_fiber(name, "coefficient of q_b''", c_b, q, dq, u)

    qb, dqb = q[1], dq[1]
    x = ca.vertcat(q[0], dq[0], qb, dqb)
    f_expr = ca.vertcat(dq[0], ca.substitute(ddqf, u, 0.0), dqb, 0.0)
    G_expr = ca.vertcat(0.0, ca.jacobian(ddqf, u), 0.0, 1.0)
    ddq = ca.vertcat(ddqf, u)
    BTB = float(Bv @ Bv)
    tau_expr = (ca.DM(Bv).T @ (M @ ddq + h)) / BTB

    tau = ca.SX.sym("tau")
    d = ca.SX.sym("d", 2)
    # d is a generalised force in the Lagrangian coordinates, like B_orig tau: both go through
    # the same row combination E as the equations M, h are written in.
    ddq_fwd = ca.solve(M, ca.DM(Bv) * tau + ca.DM(Em) @ d - h)

    fq = ca.Function("f", [x], [f_expr], ["x"], ["f"])
    Gq = ca.Function("G", [x], [G_expr], ["x"], ["G"])
    rhs = ca.Function("rhs", [x, u], [f_expr + G_expr * u], ["x", "u"], ["xdot"])
    fiber_acc = ca.Function("fiber_acc", [qb, dqb, u], [ddqf], ["q_b", "dq_b", "u"], ["ddq_f"])
    fiber_coeff = ca.Function("fiber_coeff", [qb], [c_f], ["q_b"], ["c_f"])
    phys = ca.Function("physical_input", [x, u], [tau_expr], ["x", "u"], [input_name])
    forward = ca.Function("forward", [q, dq, tau, d], [ddq_fwd], ["q", "dq", "tau", "d"], ["ddq"])

    return PDFModel(
        name=name,
        params=MappingProxyType(dict(params)),
        param_units=MappingProxyType(dict(param_units)),
        coords=coords,
        coord_units=coord_units,
        input_name=input_name,
        input_unit=input_unit,
        qb_singular=_first_zero(fiber_coeff),
        q=q,
        dq=dq,
        M=M,
        h=h,
        B=(float(Bv[0]), float(Bv[1])),
        B_orig=(float(B0[0]), float(B0[1])),
        E=((float(Em[0, 0]), float(Em[0, 1])), (float(Em[1, 0]), float(Em[1, 1]))),
        f=fq,
        G=Gq,
        rhs=rhs,
        fiber_acc=fiber_acc,
        fiber_coeff=fiber_coeff,
        physical_input=phys,
        forward=forward,
        factory=factory,
    )


def _drop_fiber(name, what, expr, q, dq, u):
    """Check eq. (2): ``expr`` must not depend on q_f or q_f'; return it without them.

    Symbolic derivation (from a Lagrangian, say) can leave terms that cancel only
    numerically (``a*b - b*a``), so a structural dependence is confirmed by evaluating the
    derivative at random states before the system is rejected.
    """
    fib = ca.vertcat(q[0], dq[0])
    if not ca.depends_on(expr, fib):
        return expr
    # Sampling proves an identity only for analytic expressions: a branch, a comparison or
    # a rounding of the fiber state can hide a dependence wherever no sample falls.
    ops = _nonsmooth_ops(expr, fib)
    if ops:
        raise InputError(
            f"{name}: the {what} holds the fiber coordinate or its rate together with "
            f"non-smooth operations ({', '.join(ops)}), so its independence of them (eq. 2) "
            "cannot be proven: write the system so that q_f and q_f' do not appear there"
        )
    jac = ca.Function("j", [q, dq, u], [ca.jacobian(expr, fib), expr])
    rng = np.random.default_rng(12345)
    for _ in range(64):
        qq, dd = rng.uniform(-3, 3, 2) * (1.0, 0.5), rng.uniform(-3, 3, 2)
        J, e = jac(qq, dd, rng.uniform(-3, 3))
        if np.max(np.abs(J.full())) > 1e-9 * max(1.0, abs(float(e))):
            raise InputError(
                f"{name}: the {what} depends on the fiber coordinate or its rate, so the "
                "system is not partially differentially flat in the sense of eq. (2)"
            )
    return ca.substitute(expr, fib, ca.DM.zeros(2))


#: CasADi operations that are not analytic: where they appear, sampled identity tests fail.
_NONSMOOTH = {
    getattr(ca, f"OP_{op}"): name
    for op, name in (
        ("IF_ELSE_ZERO", "if_else"),
        ("LT", "<"),
        ("LE", "<="),
        ("EQ", "=="),
        ("NE", "!="),
        ("NOT", "not"),
        ("AND", "and"),
        ("OR", "or"),
        ("FMIN", "fmin"),
        ("FMAX", "fmax"),
        ("FABS", "fabs"),
        ("SIGN", "sign"),
        ("FLOOR", "floor"),
        ("CEIL", "ceil"),
        ("FMOD", "fmod"),
        ("REMAINDER", "remainder"),
        ("COPYSIGN", "copysign"),
    )  # fmt: skip
}


def _nonsmooth_ops(expr: ca.SX, fib: ca.SX) -> list[str]:
    """Names of the non-analytic operations in ``expr`` that act on the fiber state."""
    found, seen, stack = set(), set(), [expr[k] for k in range(expr.numel())]
    while stack:
        node = stack.pop()
        key = node.element_hash()
        if key in seen or node.is_symbolic() or node.is_constant():
            continue
        seen.add(key)
        deps = [node.dep(i) for i in range(node.n_dep())]
        name = _NONSMOOTH.get(node.op())
        if name and any(ca.depends_on(d, fib) for d in deps):
            found.add(name)
        stack += deps
    return sorted(found)


def _first_zero(c: ca.Function, span: float = math.pi, n: int = 4001) -> float | None:
    """Smallest |q_b| <= span where c(q_b) changes sign or vanishes, refined by bisection."""
    grid = np.linspace(0.0, span, n)
    cf = c.map(n)
    best = None
    for sgn in (1.0, -1.0):
        vals = cf(sgn * grid).full().ravel()
        if vals[0] == 0.0:
            raise InputError("the coefficient of q_f'' vanishes at the equilibrium q_b = 0")
        hits = np.nonzero(np.sign(vals[1:]) != np.sign(vals[0]))[0]
        if hits.size == 0:
            continue
        lo, hi = grid[hits[0]], grid[hits[0] + 1]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if np.sign(float(c(sgn * mid))) == np.sign(vals[0]):
                lo = mid
            else:
                hi = mid
        best = hi if best is None else min(best, hi)
    return best


#: Physical parameters pdfbench accepts: far beyond any real system, and small enough that
#: the products and powers in a model's expressions (masses times lengths squared times g,
#: and their squares in the planners) stay inside double precision.
MIN_PARAM, MAX_PARAM = 1e-12, 1e12


def _short(v: object) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def validate_params(
    name: str, specs: Mapping[str, ParamSpec], given: Mapping[str, float]
) -> dict[str, float]:
    """Fill defaults and check every parameter of a system.

    Parameters
    ----------
    name : str
        System name, for messages.
    specs : Mapping[str, ParamSpec]
        The system's parameter table.
    given : Mapping[str, float]
        Overrides.

    Returns
    -------
    dict[str, float]
        Every parameter, as floats.

    Raises
    ------
    ValueError
        Unknown name, or a value that is not a positive finite number.
    """
    unknown = sorted(set(given) - set(specs))
    if unknown:
        known = ", ".join(specs)
        raise InputError(f"unknown parameter {unknown[0]!r} for {name} (known: {known})")
    out = {}
    for key, spec in specs.items():
        raw = given.get(key, spec.default)
        if isinstance(raw, bool) or not isinstance(raw, (int, float, np.floating, np.integer)):
            raise InputError(f"parameter {key!r} of {name} must be a number, got {raw!r}")
        try:
            val = float(raw)
        except OverflowError:  # an int past the float range
            val = math.inf
        if not math.isfinite(val) or val <= 0.0:
            raise InputError(
                f"parameter {key!r} of {name} must be positive and finite, got {_short(raw)}"
            )
        if not MIN_PARAM <= val <= MAX_PARAM:
            raise InputError(
                f"parameter {key!r} of {name} = {val:g} is outside [{MIN_PARAM:g}, "
                f"{MAX_PARAM:g}]: products of such values overflow or vanish in double "
                "precision"
            )
        out[key] = val
    return out


def pdf_model(value: object, name: str = "model"):
    """``value`` if it is a :class:`~pdfbench.models.PDFModel`.

    Parameters
    ----------
    value : object
        The argument.
    name : str, default "model"
        Argument name, for the message.

    Returns
    -------
    PDFModel
        ``value``.

    Raises
    ------
    InputTypeError
        Anything else, e.g. a system name (build it with ``pdfbench.models.make(name)``).
    """
    if type(value) is PDFModel:  # the common case, without the generic checks
        return value
    if isinstance(value, str):
        raise InputTypeError(
            f"{name} must be a PDFModel, got the string {value!r}: build it with "
            f"pdfbench.models.make({value!r})"
        )
    return instance(value, name, PDFModel, "a PDFModel")
