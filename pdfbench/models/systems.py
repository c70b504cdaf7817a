"""The built-in systems: the paper's cart-pole and planar ballbot (eqs. 43-46), and two
more built from their Lagrangians, with validated parameters and units."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType

import casadi as ca

from ..validation import InputTypeError, lookup
from .core import Labels, ParamSpec, PDFModel, build_model, parametric
from .lagrangian import from_lagrangian

__all__ = [
    "SYSTEMS",
    "PARAMS",
    "LABELS",
    "labels",
    "cartpole",
    "ballbot",
    "hoop_pendulum",
    "segway",
    "inverted_cartpole",
    "upright_ballbot",
    "make",
]


def _defaults(specs: Mapping[str, ParamSpec]) -> dict[str, float]:
    """The default value of every parameter: where a definition's structural checks sample."""
    return {k: v.default for k, v in specs.items()}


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


#: Coordinates and input of the cart-poles (the printed and the inverted one).
CARTPOLE_LABELS = Labels(("s", "theta"), ("m", "rad"), "f", "N")
#: Coordinates and input of the wheeled systems: wheel (hoop) angle, body angle, motor torque.
WHEEL_LABELS = Labels(("phi", "theta"), ("rad", "rad"), "tau", "N m")


@parametric(CARTPOLE_PARAMS)
def cartpole(p: Mapping[str, ca.SX]) -> PDFModel:
    """Cart-pole of the paper's eqs. (43)-(44).

    Fiber ``s`` [m] (cart position, actuated by the force ``f`` [N]), base
    ``theta`` [rad] (pendulum angle, unactuated). Defaults are Section 4.1's:
    ``m = 1 kg, mp = 1 kg, l = 0.1 m, g = 9.8 m/s^2``; ``J_p = 4/3 mp l^2``.

    Parameters
    ----------
    **params : float
        Overrides of ``CARTPOLE_PARAMS`` (name -> value in its unit).

    Returns
    -------
    PDFModel
        The model.

    Raises
    ------
    ValueError
        Unknown parameter name, or a non-positive / non-finite value.
    """
    m, mp, l, g = p["m"], p["mp"], p["l"], p["g"]
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    th, dth = q[1], dq[1]
    Jp = 4.0 / 3.0 * mp * l**2
    c, s = ca.cos(th), ca.sin(th)
    M = ca.blockcat([[m + mp, -mp * l * c], [-mp * l * c, Jp]])
    h = ca.vertcat(mp * l * s * dth**2, mp * g * l * s)
    return build_model(
        "cartpole",
        _defaults(CARTPOLE_PARAMS),
        {k: v.unit for k, v in CARTPOLE_PARAMS.items()},
        *CARTPOLE_LABELS,
        q,
        dq,
        M,
        h,
        (1.0, 0.0),
        symbols=p,
    )


@parametric(BALLBOT_PARAMS)
def ballbot(p: Mapping[str, ca.SX]) -> PDFModel:
    """Planar ballbot of the paper's eqs. (45)-(46).

    Fiber ``phi`` [rad] (hoop angle), base ``theta`` [rad] (body angle), joint
    torque ``tau`` [N m] between hoop and body. Defaults are Section 4.2's:
    ``m = 2 kg, mp = 1 kg, R = 0.2 m, l = 0.3 m, g = 9.8 m/s^2``, with
    ``J_c = (kc m + mp) R^2`` (``kc = 4/3`` as printed) and ``J_p = 4/3 mp l^2``.

    Parameters
    ----------
    **params : float
        Overrides of ``BALLBOT_PARAMS`` (name -> value in its unit).

    Returns
    -------
    PDFModel
        The model.

    Raises
    ------
    ValueError
        Unknown parameter name, or a non-positive / non-finite value.
    """
    m, mp, R, l, g, kc = (p[k] for k in ("m", "mp", "R", "l", "g", "kc"))
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    th, dth = q[1], dq[1]
    Jc = (kc * m + mp) * R**2
    Jp = 4.0 / 3.0 * mp * l**2
    c, s = ca.cos(th), ca.sin(th)
    # Row 1 is eq. (45) exactly as printed (the sum of the hoop and body equations, in which
    # the joint torque cancels); row 2 is eq. (46). The joint torque acts as (-tau, tau) on
    # (phi, theta), so B_orig = (-1, 1) and E = [[1, 1], [0, 1]] gives the printed B = (0, 1);
    # an external generalised force d on (phi, theta) is summed the same way.
    M = ca.blockcat([[Jc - mp * R * l * c, Jp - mp * R * l * c], [-mp * R * l * c, Jp]])
    h = ca.vertcat(mp * l * s * (R * dth**2 + g), mp * g * l * s)
    return build_model(
        "ballbot",
        _defaults(BALLBOT_PARAMS),
        {k: v.unit for k, v in BALLBOT_PARAMS.items()},
        *WHEEL_LABELS,
        q,
        dq,
        M,
        h,
        (-1.0, 1.0),
        symbols=p,
        E=((1.0, 1.0), (0.0, 1.0)),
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


@parametric(HOOP_PENDULUM_PARAMS)
def hoop_pendulum(p: Mapping[str, ca.SX]) -> PDFModel:
    """Hoop-pendulum: a ring spinning on a fixed horizontal axle, a pendulum hung from
    the axle and driven by a motor between ring and pendulum.

    Fiber ``phi`` [rad] (ring angle), base ``theta`` [rad] (pendulum angle from the
    downward vertical), motor torque ``tau`` [N m]: generalised forces ``(-tau, tau)``.
    Defaults: a 1 kg, 0.3 m ring and a 0.5 kg, 0.4 m rod, g = 9.81 m/s^2, loosely a desk-
    top demonstrator. Derived from its Lagrangian by :func:`from_lagrangian`.

    Parameters
    ----------
    **params : float
        Overrides of ``HOOP_PENDULUM_PARAMS`` (name -> value in its unit).

    Returns
    -------
    PDFModel
        The model.
    """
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
        params=_defaults(HOOP_PENDULUM_PARAMS),
        param_units={k: v.unit for k, v in HOOP_PENDULUM_PARAMS.items()},
        **WHEEL_LABELS._asdict(),
        symbols=p,
    )


@parametric(SEGWAY_PARAMS)
def segway(p: Mapping[str, ca.SX]) -> PDFModel:
    """Planar wheeled inverted pendulum (segway).

    Fiber ``phi`` [rad] (wheel angle; the axle moves by R phi), base ``theta`` [rad] (body
    pitch from the upward vertical, unstable), motor torque ``tau`` [N m] between wheel
    and body: generalised forces ``(-tau, tau)``. Wheels roll without slipping. Defaults:
    1 kg of wheels of radius 0.1 m, a 10 kg body with its centre 0.3 m above the axle,
    g = 9.81 m/s^2, roughly a personal-transporter scale model.

    Parameters
    ----------
    **params : float
        Overrides of ``SEGWAY_PARAMS`` (name -> value in its unit).

    Returns
    -------
    PDFModel
        The model.
    """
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
        params=_defaults(SEGWAY_PARAMS),
        param_units={k: v.unit for k, v in SEGWAY_PARAMS.items()},
        **WHEEL_LABELS._asdict(),
        symbols=p,
    )


@parametric(CARTPOLE_PARAMS)
def inverted_cartpole(p: Mapping[str, ca.SX]) -> PDFModel:
    """The inverted pendulum on a cart: the physical system the paper's text describes.

    Geometry: the cart moves along a horizontal track, position ``s`` [m] (fiber), pushed by
    the force ``f`` [N] along ``s``. A uniform beam of length ``2l`` and mass ``mp`` is
    pinned at one end to the cart; its centre of mass is at ``l`` from the pivot, *above*
    it, at ``(s + l sin(theta), l cos(theta))``; ``theta`` [rad] (base) is the beam's angle
    from the upward vertical, positive towards +s. ``J_p = 4/3 mp l^2`` about the pivot.
    Upright (``theta = 0``) is an unstable equilibrium. The printed eqs. (43)-(44)
    (:func:`cartpole`) are the same system with the beam hanging below the pivot. Same
    parameters and defaults as :func:`cartpole`; derived by :func:`from_lagrangian`.

    Parameters
    ----------
    **params : float
        ``m``, ``mp``, ``l``, ``g`` (see ``CARTPOLE_PARAMS``).

    Returns
    -------
    PDFModel
        The model (singular where cos(theta) = 0).
    """
    m, mp, l, g = p["m"], p["mp"], p["l"], p["g"]
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    th = q[1]
    # Centre of mass of the beam and its velocity.
    xc, yc = q[0] + l * ca.sin(th), l * ca.cos(th)
    vx, vy = ca.jtimes(xc, q, dq), ca.jtimes(yc, q, dq)
    J_own = mp * l**2 / 3.0  # uniform beam of length 2l about its centre
    T_kin = 0.5 * m * dq[0] ** 2 + 0.5 * mp * (vx**2 + vy**2) + 0.5 * J_own * dq[1] ** 2
    V = mp * g * yc
    return from_lagrangian(
        "inverted_cartpole",
        T_kin,
        V,
        q,
        dq,
        (1.0, 0.0),
        params=_defaults(CARTPOLE_PARAMS),
        param_units={k: v.unit for k, v in CARTPOLE_PARAMS.items()},
        **CARTPOLE_LABELS._asdict(),
        symbols=p,
    )


@parametric(BALLBOT_PARAMS)
def upright_ballbot(p: Mapping[str, ca.SX]) -> PDFModel:
    """The balancing planar ballbot: the physical system the paper's text describes.

    Geometry: a hoop (ball) of radius ``R`` and mass ``m`` rolls without slipping on the
    ground; ``phi`` [rad] (fiber) is its absolute rotation, so its centre moves by
    ``R phi``. Its inertia about the contact point is ``kc m R^2`` (``kc = 4/3`` as
    printed, ``5/3`` a thin spherical shell). A body, a uniform beam of length ``2l`` and
    mass ``mp``, is pinned at the ball's centre; its centre of mass is at ``l`` *above* the
    pivot, at ``(R phi + l sin(theta), R + l cos(theta))``; ``theta`` [rad] (base) is the
    body's absolute angle from the upward vertical. A motor between ball and body applies
    ``tau`` [N m] to the body and ``-tau`` to the ball: generalised forces ``(-tau, tau)``.
    ``theta = 0`` is an unstable equilibrium. The printed eqs. (45)-(46) (:func:`ballbot`)
    are the same system with the body hanging below the ball's centre. Same parameters and
    defaults as :func:`ballbot`; derived by :func:`from_lagrangian`.

    Parameters
    ----------
    **params : float
        ``m``, ``mp``, ``R``, ``l``, ``g``, ``kc`` (see ``BALLBOT_PARAMS``).

    Returns
    -------
    PDFModel
        The model.
    """
    m, mp, R, l, g, kc = (p[k] for k in ("m", "mp", "R", "l", "g", "kc"))
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    th = q[1]
    xc, yc = R * q[0] + l * ca.sin(th), R + l * ca.cos(th)
    vx, vy = ca.jtimes(xc, q, dq), ca.jtimes(yc, q, dq)
    # Ball: kc m R^2 about the contact point = translation m R^2 + its own (kc - 1) m R^2.
    T_ball = 0.5 * kc * m * R**2 * dq[0] ** 2
    T_body = 0.5 * mp * (vx**2 + vy**2) + 0.5 * (mp * l**2 / 3.0) * dq[1] ** 2
    V = mp * g * yc
    return from_lagrangian(
        "upright_ballbot",
        T_ball + T_body,
        V,
        q,
        dq,
        (-1.0, 1.0),
        params=_defaults(BALLBOT_PARAMS),
        param_units={k: v.unit for k, v in BALLBOT_PARAMS.items()},
        **WHEEL_LABELS._asdict(),
        symbols=p,
    )


#: Registry of built-in systems: name -> factory.
SYSTEMS: Mapping[str, Callable[..., PDFModel]] = MappingProxyType(
    {
        "cartpole": cartpole,
        "ballbot": ballbot,
        "hoop_pendulum": hoop_pendulum,
        "segway": segway,
        "inverted_cartpole": inverted_cartpole,
        "upright_ballbot": upright_ballbot,
    }
)

#: Parameter tables of the built-in systems.
PARAMS: Mapping[str, Mapping[str, ParamSpec]] = MappingProxyType(
    {
        "cartpole": CARTPOLE_PARAMS,
        "ballbot": BALLBOT_PARAMS,
        "hoop_pendulum": HOOP_PENDULUM_PARAMS,
        "segway": SEGWAY_PARAMS,
        "inverted_cartpole": CARTPOLE_PARAMS,
        "upright_ballbot": BALLBOT_PARAMS,
    }
)

#: Coordinates and input of the built-in systems, by name: their plots are labelled from
#: these without building a model (see :func:`labels`).
LABELS: Mapping[str, Labels] = MappingProxyType(
    {
        "cartpole": CARTPOLE_LABELS,
        "ballbot": WHEEL_LABELS,
        "hoop_pendulum": WHEEL_LABELS,
        "segway": WHEEL_LABELS,
        "inverted_cartpole": CARTPOLE_LABELS,
        "upright_ballbot": WHEEL_LABELS,
    }
)


#: Where :func:`make` looks system names up (the last entry); :mod:`pdfbench.plugins` adds
#: a view that also holds registered and installed systems.
SYSTEM_LOOKUP: list[Mapping[str, Callable[..., PDFModel]]] = [SYSTEMS]


def make(system: str, **params: float) -> PDFModel:
    """Build a registered system by name, e.g. ``make("cartpole", l=0.2)``.

    Parameters
    ----------
    system : str
        A key of :data:`SYSTEMS`, or a system registered through :mod:`pdfbench.plugins`.
    **params : float
        Parameter overrides.

    Returns
    -------
    PDFModel
        The model.

    Raises
    ------
    ValueError
        Unknown system or parameter.
    TypeError
        ``system`` is not a str (an :class:`~pdfbench.validation.InputTypeError`).
    """
    if not isinstance(system, str):
        raise InputTypeError(f"system must be a system's name (str), got {type(system).__name__}")
    return lookup(SYSTEM_LOOKUP[-1], system, "system")(**params)


def labels(system: str) -> Labels:
    """Names and units of a system's coordinates and input, by system name.

    A built-in system's are read from ``LABELS``, without building its model (reports
    label their axes with them); any other registered system is built once with its
    default parameters and asked.

    Parameters
    ----------
    system : str
        A key of :data:`SYSTEMS`, or a system registered through :mod:`pdfbench.plugins`.

    Returns
    -------
    Labels
        ``coords``, ``coord_units``, ``input_name``, ``input_unit`` and ``state_labels``.

    Raises
    ------
    ValueError
        Unknown system.
    """
    if isinstance(system, str) and system in LABELS:
        return LABELS[system]
    return make(system).labels
