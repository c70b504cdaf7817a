"""Symbolic models of 2-DOF partially differentially flat (PDF) systems.

Every system is written once, as CasADi expressions of the paper's eq. (1)::

    M(q) q'' + h(q, q') = B tau,        q = (q_f, q_b)

with ``q_f`` the fiber and ``q_b`` the base coordinate and ``B`` a constant
input map. Everything else -- the fiber acceleration of eq. (2)/(16), the
partially linearised state-space form (6), the physical input recovered from
the actuated equation, the forward dynamics used by the closed-loop plant --
is derived here by one code path, whichever coordinate the input acts on.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import casadi as ca
import numpy as np

__all__ = [
    "PDFModel",
    "ParamSpec",
    "SYSTEMS",
    "PARAMS",
    "build_model",
    "from_lagrangian",
    "lagrangian_dynamics",
    "cartpole",
    "ballbot",
    "hoop_pendulum",
    "segway",
    "make",
]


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
    f: ca.Function = field(repr=False)
    G: ca.Function = field(repr=False)
    rhs: ca.Function = field(repr=False)
    fiber_acc: ca.Function = field(repr=False)
    fiber_coeff: ca.Function = field(repr=False)
    physical_input: ca.Function = field(repr=False)
    forward: ca.Function = field(repr=False)
    # Planner-compiled functions are cached per model; the model itself never changes.
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def state_labels(self) -> tuple[str, str, str, str]:
        """Labels of the four states with units, e.g. ``"s [m]"``."""
        (qf, qb), (uf, ub) = self.coords, self.coord_units
        return (f"{qf} [{uf}]", f"d{qf}/dt [{uf}/s]", f"{qb} [{ub}]", f"d{qb}/dt [{ub}/s]")

    def with_params(self, **params: float) -> PDFModel:
        """Return a new model of the same registered system with some parameters changed.

        Raises
        ------
        ValueError
            Unknown parameter, or a model not built by a registered factory (a model from
            :func:`from_lagrangian` has its parameters baked into its expressions: build a
            new one instead).
        """
        if self.name not in SYSTEMS:
            raise ValueError(
                f"with_params works on the registered systems ({', '.join(SYSTEMS)}); "
                f"{self.name!r} was built from expressions: build it again with new values"
            )
        return make(self.name, **{**self.params, **params})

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
) -> PDFModel:
    """Derive everything a planner or controller needs from ``M q'' + h = B tau``.

    Parameters
    ----------
    q, dq : casadi.SX, shape (2,)
        Symbols ``(q_f, q_b)`` and ``(q_f', q_b')``.
    M : casadi.SX, shape (2, 2)
        Mass matrix (need not be symmetric: a row may be a combination of equations).
    h : casadi.SX, shape (2,)
        Coriolis, centrifugal and gravity terms.
    B : tuple of float, length 2
        Constant input map.

    Raises
    ------
    ValueError
        If the system is not PDF in the paper's sense (the fiber acceleration
        depends on q_f or q_f'), or ``B`` is zero.
    """
    Bv = np.asarray(B, dtype=float)
    if Bv.shape != (2,) or not np.all(np.isfinite(Bv)) or np.allclose(Bv, 0.0):
        raise ValueError(f"{name}: input map B must be a finite nonzero 2-vector, got {B!r}")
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
    ddq_fwd = ca.solve(M, ca.DM(Bv) * tau + d - h)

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
        f=fq,
        G=Gq,
        rhs=rhs,
        fiber_acc=fiber_acc,
        fiber_coeff=fiber_coeff,
        physical_input=phys,
        forward=forward,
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
    jac = ca.Function("j", [q, dq, u], [ca.jacobian(expr, fib), expr])
    rng = np.random.default_rng(12345)
    for _ in range(64):
        qq, dd = rng.uniform(-3, 3, 2) * (1.0, 0.5), rng.uniform(-3, 3, 2)
        J, e = jac(qq, dd, rng.uniform(-3, 3))
        if np.max(np.abs(J.full())) > 1e-9 * max(1.0, abs(float(e))):
            raise ValueError(
                f"{name}: the {what} depends on the fiber coordinate or its rate, so the "
                "system is not partially differentially flat in the sense of eq. (2)"
            )
    return ca.substitute(expr, fib, ca.DM.zeros(2))


def _first_zero(c: ca.Function, span: float = math.pi, n: int = 4001) -> float | None:
    """Smallest |q_b| <= span where c(q_b) changes sign or vanishes, refined by bisection."""
    grid = np.linspace(0.0, span, n)
    cf = c.map(n)
    best = None
    for sgn in (1.0, -1.0):
        vals = cf(sgn * grid).full().ravel()
        if vals[0] == 0.0:
            raise ValueError("the coefficient of q_f'' vanishes at the equilibrium q_b = 0")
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


# --------------------------------------------------------------------------- parameters


def _validate(name: str, specs: Mapping[str, ParamSpec], given: Mapping[str, float]) -> dict:
    unknown = sorted(set(given) - set(specs))
    if unknown:
        raise ValueError(f"unknown parameter {unknown[0]!r} for {name} (known: {', '.join(specs)})")
    out = {}
    for key, spec in specs.items():
        raw = given.get(key, spec.default)
        if isinstance(raw, bool) or not isinstance(raw, (int, float, np.floating, np.integer)):
            raise ValueError(f"parameter {key!r} of {name} must be a number, got {raw!r}")
        val = float(raw)
        if not math.isfinite(val) or val <= 0.0:
            raise ValueError(
                f"parameter {key!r} of {name} must be positive and finite, got {val!r}"
            )
        out[key] = val
    return out


CARTPOLE_PARAMS: Mapping[str, ParamSpec] = MappingProxyType(
    {
        "m": ParamSpec(1.0, "kg", "cart mass"),
        "mp": ParamSpec(1.0, "kg", "pendulum mass"),
        "l": ParamSpec(0.1, "m", "half length of the pendulum (uniform beam of length 2l)"),
        "g": ParamSpec(9.8, "m/s^2", "gravitational acceleration"),
    }
)

BALLBOT_PARAMS: Mapping[str, ParamSpec] = MappingProxyType(
    {
        "m": ParamSpec(2.0, "kg", "hoop mass"),
        "mp": ParamSpec(1.0, "kg", "body mass"),
        "R": ParamSpec(0.2, "m", "hoop radius"),
        "l": ParamSpec(0.3, "m", "half length of the body (uniform beam of length 2l)"),
        "g": ParamSpec(9.8, "m/s^2", "gravitational acceleration"),
        "kc": ParamSpec(
            4.0 / 3.0,
            "1",
            "hoop inertia factor: J_c = (kc*m + mp) R^2; the paper prints kc = 4/3 "
            "(see results/REPRODUCTION.md for kc = 5/3, a thin spherical shell)",
        ),
    }
)


def cartpole(**params: float) -> PDFModel:
    """Cart-pole of the paper's eqs. (43)-(44).

    Fiber ``s`` [m] (cart position, actuated by the force ``f`` [N]), base
    ``theta`` [rad] (pendulum angle, unactuated). Defaults are Section 4.1's:
    ``m = 1 kg, mp = 1 kg, l = 0.1 m, g = 9.8 m/s^2``; ``J_p = 4/3 mp l^2``.

    Raises
    ------
    ValueError
        Unknown parameter name, or a non-positive / non-finite value.
    """
    p = _validate("cartpole", CARTPOLE_PARAMS, params)
    m, mp, l, g = p["m"], p["mp"], p["l"], p["g"]
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    th, dth = q[1], dq[1]
    Jp = 4.0 / 3.0 * mp * l**2
    c, s = ca.cos(th), ca.sin(th)
    M = ca.blockcat([[m + mp, -mp * l * c], [-mp * l * c, Jp]])
    h = ca.vertcat(mp * l * s * dth**2, mp * g * l * s)
    return build_model(
        "cartpole",
        p,
        {k: v.unit for k, v in CARTPOLE_PARAMS.items()},
        ("s", "theta"),
        ("m", "rad"),
        "f",
        "N",
        q,
        dq,
        M,
        h,
        (1.0, 0.0),
    )


def ballbot(**params: float) -> PDFModel:
    """Planar ballbot of the paper's eqs. (45)-(46).

    Fiber ``phi`` [rad] (hoop angle), base ``theta`` [rad] (body angle), joint
    torque ``tau`` [N m] between hoop and body. Defaults are Section 4.2's:
    ``m = 2 kg, mp = 1 kg, R = 0.2 m, l = 0.3 m, g = 9.8 m/s^2``, with
    ``J_c = (kc m + mp) R^2`` (``kc = 4/3`` as printed) and ``J_p = 4/3 mp l^2``.

    Raises
    ------
    ValueError
        Unknown parameter name, or a non-positive / non-finite value.
    """
    p = _validate("ballbot", BALLBOT_PARAMS, params)
    m, mp, R, l, g, kc = (p[k] for k in ("m", "mp", "R", "l", "g", "kc"))
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    th, dth = q[1], dq[1]
    Jc = (kc * m + mp) * R**2
    Jp = 4.0 / 3.0 * mp * l**2
    c, s = ca.cos(th), ca.sin(th)
    # Row 1 is eq. (45) exactly as printed (the sum of the hoop and body equations, in which
    # the joint torque cancels); row 2 is eq. (46).
    M = ca.blockcat([[Jc - mp * R * l * c, Jp - mp * R * l * c], [-mp * R * l * c, Jp]])
    h = ca.vertcat(mp * l * s * (R * dth**2 + g), mp * g * l * s)
    return build_model(
        "ballbot",
        p,
        {k: v.unit for k, v in BALLBOT_PARAMS.items()},
        ("phi", "theta"),
        ("rad", "rad"),
        "tau",
        "N m",
        q,
        dq,
        M,
        h,
        (0.0, 1.0),
    )


def lagrangian_dynamics(T_kin: ca.SX, V: ca.SX, q: ca.SX, dq: ca.SX) -> tuple[ca.SX, ca.SX]:
    """M(q) and h(q, q') of d/dt(dL/dq') - dL/dq = Q from L = T - V, by CasADi AD.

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
) -> PDFModel:
    """Build a PDF model from kinetic and potential energy.

    Parameters
    ----------
    name : str
        System name.
    T_kin, V : casadi.SX
        Kinetic and potential energy [J], expressions of ``q`` and ``dq`` with the
        parameter values already substituted.
    q, dq : casadi.SX, shape (2,)
        Symbols ``(q_f, q_b)`` and their rates, as passed to ``T_kin`` and ``V``.
    B : tuple of float, length 2
        Generalised force of a unit input on ``(q_f, q_b)``: ``(0, 1)`` for a torque on the
        base, ``(1, 0)`` on the fiber, ``(-1, 1)`` for a motor between the two bodies.
    params, param_units : Mapping, optional
        Recorded on the model (for reports); the expressions must already use them.

    Returns
    -------
    PDFModel

    Raises
    ------
    ValueError
        The energies are not functions of q, dq only; the mass matrix is singular at the
        origin; the fiber acceleration depends on q_f or q_f' (not PDF, eq. 2).
    """
    for nm, e in (("T_kin", T_kin), ("V", V)):
        if not isinstance(e, ca.SX) or e.numel() != 1:
            raise ValueError(f"{nm} must be a scalar casadi.SX expression")
        free = ca.symvar(e)
        allowed = {str(v) for v in ca.symvar(ca.vertcat(q, dq))}
        extra = sorted({str(v) for v in free} - allowed)
        if extra:
            raise ValueError(f"{nm} depends on symbols other than q, dq: {', '.join(extra)}")
    M, h = lagrangian_dynamics(T_kin, V, q, dq)
    M0 = ca.Function("M0", [q], [M])(np.zeros(2)).full()
    if abs(np.linalg.det(M0)) < 1e-14 * max(1.0, np.abs(M0).max() ** 2):
        raise ValueError(f"{name}: the mass matrix is singular at q = 0")
    params = dict(params or {})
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
    )


HOOP_PENDULUM_PARAMS: Mapping[str, ParamSpec] = MappingProxyType(
    {
        "M": ParamSpec(1.0, "kg", "hoop mass (thin ring, J_h = M R^2 about its axle)"),
        "R": ParamSpec(0.3, "m", "hoop radius"),
        "mp": ParamSpec(0.5, "kg", "pendulum mass"),
        "l": ParamSpec(0.2, "m", "half length of the pendulum (uniform rod of length 2l)"),
        "g": ParamSpec(9.81, "m/s^2", "gravitational acceleration"),
    }
)

SEGWAY_PARAMS: Mapping[str, ParamSpec] = MappingProxyType(
    {
        "mw": ParamSpec(1.0, "kg", "wheel mass (both wheels, uniform disks)"),
        "R": ParamSpec(0.1, "m", "wheel radius"),
        "mb": ParamSpec(10.0, "kg", "body mass"),
        "l": ParamSpec(0.3, "m", "axle-to-body-centre distance (uniform rod of length 2l)"),
        "g": ParamSpec(9.81, "m/s^2", "gravitational acceleration"),
    }
)


def hoop_pendulum(**params: float) -> PDFModel:
    """Hoop-pendulum: a ring spinning on a fixed horizontal axle, a pendulum hung from
    the axle and driven by a motor between ring and pendulum.

    Fiber ``phi`` [rad] (ring angle), base ``theta`` [rad] (pendulum angle from the
    downward vertical), motor torque ``tau`` [N m]: generalised forces ``(-tau, tau)``.
    Defaults: a 1 kg, 0.3 m ring and a 0.5 kg, 0.4 m rod, g = 9.81 m/s^2, loosely a desk-
    top demonstrator. Derived from its Lagrangian by :func:`from_lagrangian`.
    """
    p = _validate("hoop_pendulum", HOOP_PENDULUM_PARAMS, params)
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    Jh, Jp = p["M"] * p["R"] ** 2, 4.0 / 3.0 * p["mp"] * p["l"] ** 2
    T_kin = 0.5 * Jh * dq[0] ** 2 + 0.5 * Jp * dq[1] ** 2
    V = -p["mp"] * p["g"] * p["l"] * ca.cos(q[1])
    return from_lagrangian(
        "hoop_pendulum",
        T_kin,
        V,
        q,
        dq,
        (-1.0, 1.0),
        params=p,
        param_units={k: v.unit for k, v in HOOP_PENDULUM_PARAMS.items()},
        coords=("phi", "theta"),
        coord_units=("rad", "rad"),
    )


def segway(**params: float) -> PDFModel:
    """Planar wheeled inverted pendulum (segway).

    Fiber ``phi`` [rad] (wheel angle; the axle moves by R phi), base ``theta`` [rad] (body
    pitch from the upward vertical, unstable), motor torque ``tau`` [N m] between wheel
    and body: generalised forces ``(-tau, tau)``. Wheels roll without slipping. Defaults:
    1 kg of wheels of radius 0.1 m, a 10 kg body with its centre 0.3 m above the axle,
    g = 9.81 m/s^2, roughly a personal-transporter scale model.
    """
    p = _validate("segway", SEGWAY_PARAMS, params)
    mw, R, mb, l, g = (p[k] for k in ("mw", "R", "mb", "l", "g"))
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    Jw = 0.5 * mw * R**2
    Jb = 4.0 / 3.0 * mb * l**2  # body inertia about the axle
    c = ca.cos(q[1])
    T_kin = (
        0.5 * ((mw + mb) * R**2 + Jw) * dq[0] ** 2
        + mb * R * l * c * dq[0] * dq[1]
        + 0.5 * Jb * dq[1] ** 2
    )
    V = mb * g * l * c
    return from_lagrangian(
        "segway",
        T_kin,
        V,
        q,
        dq,
        (-1.0, 1.0),
        params=p,
        param_units={k: v.unit for k, v in SEGWAY_PARAMS.items()},
        coords=("phi", "theta"),
        coord_units=("rad", "rad"),
    )


#: Registry of built-in systems: name -> factory.
SYSTEMS: Mapping[str, Callable[..., PDFModel]] = MappingProxyType(
    {"cartpole": cartpole, "ballbot": ballbot, "hoop_pendulum": hoop_pendulum, "segway": segway}
)

#: Parameter tables of the built-in systems.
PARAMS: Mapping[str, Mapping[str, ParamSpec]] = MappingProxyType(
    {
        "cartpole": CARTPOLE_PARAMS,
        "ballbot": BALLBOT_PARAMS,
        "hoop_pendulum": HOOP_PENDULUM_PARAMS,
        "segway": SEGWAY_PARAMS,
    }
)


def make(system: str, **params: float) -> PDFModel:
    """Build a registered system by name, e.g. ``make("cartpole", l=0.2)``.

    Raises
    ------
    ValueError
        Unknown system or parameter.
    """
    try:
        factory = SYSTEMS[system]
    except KeyError:
        raise ValueError(f"unknown system {system!r} (known: {', '.join(SYSTEMS)})") from None
    return factory(**params)
