"""How each system is drawn: one state turned into named polylines, in metres.

A *geometry function* ``fn(model, x) -> {part: points}`` maps one state
``x = (q_f, q_f', q_b, q_b')`` of ``model`` to named polylines in metres (an array of
shape (k, 2) per part; one point is drawn as a marker, a part named ``"ground"`` as the
floor line). :data:`GEOMETRY` holds one per built-in system beside its factory, keyed by
the model's name; a system of your own (:func:`pdfbench.models.from_lagrangian`) is drawn
by :func:`register_geometry` or by passing ``geometry=`` to the animation
(:func:`pdfbench.animate`). :func:`geometry` evaluates and checks the parts;
:mod:`pdfbench.reports.animate` draws them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..validation import InputError, InputTypeError

if TYPE_CHECKING:
    from .core import PDFModel

__all__ = [
    "GEOMETRY",
    "cartpole_geometry",
    "ballbot_geometry",
    "hoop_pendulum_geometry",
    "segway_geometry",
    "inverted_cartpole_geometry",
    "upright_ballbot_geometry",
    "find_geometry",
    "geometry",
    "register_geometry",
]

Geometry = Callable[..., Mapping[str, np.ndarray]]

#: Circles are drawn as closed polylines of this many segments.
_CIRCLE = 48


def _circle(cx: float, cy: float, r: float) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, _CIRCLE + 1)
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)])


def _pts(*points: ArrayLike) -> np.ndarray:
    return np.array(points, dtype=float).reshape(-1, 2)


def cartpole_geometry(model: PDFModel, x: ArrayLike) -> dict[str, np.ndarray]:
    """Cart and pole of the cart-pole at state ``x``.

    The printed eqs. (43)-(44) have the pole hanging below the pivot: the cart's centre
    (the pivot) is at ``(s, 0)``, the pole's centre of mass at ``(s - l sin theta,
    -l cos theta)`` and its tip at twice that distance. The cart's size is not a parameter
    of the model; it is drawn ``2l`` wide and ``l`` high.

    Parameters
    ----------
    model : PDFModel
        A cart-pole (parameter ``l`` [m] is read from ``model.params``).
    x : array_like, shape (4,)
        State ``(s, s', theta, theta')``.

    Returns
    -------
    dict of str to ndarray
        ``cart`` (closed rectangle), ``pole`` (pivot to tip), ``pivot``, ``pole_centre``
        and ``ground`` (the rail, y = 0), in metres.
    """
    s, th = float(x[0]), float(x[2])
    l = float(model.params["l"])
    w, h = l, 0.5 * l  # half width, half height
    d = np.array([-math.sin(th), -math.cos(th)])
    pivot = np.array([s, 0.0])
    return {
        "ground": _pts((s - 1.0, 0.0), (s + 1.0, 0.0)),
        "cart": _pts((s - w, -h), (s + w, -h), (s + w, h), (s - w, h), (s - w, -h)),
        "pole": _pts(pivot, pivot + 2.0 * l * d),
        "pivot": _pts(pivot),
        "pole_centre": _pts(pivot + l * d),
    }


def _rolling(phi: float, R: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Hoop or wheel of radius R rolling on y = 0 without slipping, turned by phi."""
    c = np.array([R * phi, R])
    rim = c + R * np.array([-math.sin(phi), -math.cos(phi)])  # the point at the contact at 0
    parts = {
        "ground": _pts((c[0] - 1.0, 0.0), (c[0] + 1.0, 0.0)),
        "wheel": _circle(c[0], c[1], R),
        "spoke": _pts(c, rim),
        "contact": _pts((c[0], 0.0)),
    }
    return c, parts


def ballbot_geometry(model: PDFModel, x: ArrayLike) -> dict[str, np.ndarray]:
    """Hoop and body of the planar ballbot at state ``x``.

    The hoop rolls on y = 0 without slipping: its centre is at ``(R phi, R)``. In the
    printed eqs. (45)-(46) the body's centre of mass is at ``(R phi - l sin theta,
    R - l cos theta)`` (gravity acts as ``+mp g l sin theta``, so theta = 0 hangs below
    the hoop's centre); the body is a uniform beam of length ``2l`` from the centre.

    Parameters
    ----------
    model : PDFModel
        A ballbot (``R``, ``l`` [m] from ``model.params``).
    x : array_like, shape (4,)
        State ``(phi, phi', theta, theta')``.

    Returns
    -------
    dict of str to ndarray
        ``wheel`` (the hoop), ``spoke`` (centre to the rim point that touched the floor at
        phi = 0), ``contact``, ``body`` (centre to end), ``body_centre``, ``ground``.
    """
    return _wheel_and_body(model, x, -1.0)


def segway_geometry(model: PDFModel, x: ArrayLike) -> dict[str, np.ndarray]:
    """Wheel and body of the segway at state ``x``.

    The wheel rolls on y = 0: axle at ``(R phi, R)``; the body's centre is ``l`` above the
    axle along the pitch, ``(R phi + l sin theta, R + l cos theta)`` (the Lagrangian of
    :func:`pdfbench.models.segway`), a uniform rod of length ``2l`` from the axle.

    Parameters
    ----------
    model : PDFModel
        A segway (``R``, ``l`` [m] from ``model.params``).
    x : array_like, shape (4,)
        State ``(phi, phi', theta, theta')``.

    Returns
    -------
    dict of str to ndarray
        ``wheel``, ``spoke``, ``contact``, ``body``, ``body_centre``, ``ground``.
    """
    return _wheel_and_body(model, x, 1.0)


def _wheel_and_body(model: PDFModel, x: ArrayLike, up: float) -> dict[str, np.ndarray]:
    """A rolling wheel and a uniform rod of length ``2l`` from its centre, pitched by
    ``x[2]`` from straight up (``up = 1``) or straight down (``up = -1``)."""
    R, l = float(model.params["R"]), float(model.params["l"])
    th = float(x[2])
    c, parts = _rolling(float(x[0]), R)
    d = np.array([up * math.sin(th), up * math.cos(th)])
    parts["body"] = _pts(c, c + 2.0 * l * d)
    parts["body_centre"] = _pts(c + l * d)
    return parts


def hoop_pendulum_geometry(model: PDFModel, x: ArrayLike) -> dict[str, np.ndarray]:
    """Ring and pendulum of the hoop-pendulum at state ``x``.

    The ring turns on a fixed axle at the origin; the pendulum hangs from the axle at the
    angle theta from the downward vertical: centre ``(l sin theta, -l cos theta)``, a
    uniform rod of length ``2l``. The ring's angle phi is shown by a spoke at the same
    convention, ``R (sin phi, -cos phi)``.

    Parameters
    ----------
    model : PDFModel
        A hoop-pendulum (``R``, ``l`` [m] from ``model.params``).
    x : array_like, shape (4,)
        State ``(phi, phi', theta, theta')``.

    Returns
    -------
    dict of str to ndarray
        ``wheel`` (the ring), ``spoke``, ``axle``, ``body`` (the pendulum), ``body_centre``.
    """
    R, l = float(model.params["R"]), float(model.params["l"])
    phi, th = float(x[0]), float(x[2])
    d = np.array([math.sin(th), -math.cos(th)])
    o = np.zeros(2)
    return {
        "wheel": _circle(0.0, 0.0, R),
        "spoke": _pts(o, R * np.array([math.sin(phi), -math.cos(phi)])),
        "axle": _pts(o),
        "body": _pts(o, 2.0 * l * d),
        "body_centre": _pts(l * d),
    }


def inverted_cartpole_geometry(model: PDFModel, x: ArrayLike) -> dict[str, np.ndarray]:
    """Cart and pole of the inverted cart-pole: the pole stands above the pivot.

    The pole's centre of mass is at ``(s + l sin theta, l cos theta)`` (see
    :func:`pdfbench.models.inverted_cartpole`); otherwise as :func:`cartpole_geometry`.

    Parameters
    ----------
    model : PDFModel
        An inverted cart-pole.
    x : array_like, shape (4,)
        State ``(s, s', theta, theta')``.

    Returns
    -------
    dict of str to ndarray
        As :func:`cartpole_geometry`.
    """
    parts = cartpole_geometry(model, (x[0], 0.0, 0.0, 0.0))
    th, l = float(x[2]), float(model.params["l"])
    pivot = parts["pivot"][0]
    d = np.array([math.sin(th), math.cos(th)])
    parts["pole"] = _pts(pivot, pivot + 2.0 * l * d)
    parts["pole_centre"] = _pts(pivot + l * d)
    return parts


def upright_ballbot_geometry(model: PDFModel, x: ArrayLike) -> dict[str, np.ndarray]:
    """Ball and body of the balancing ballbot: the body stands above the ball's centre.

    The body's centre of mass is at ``(R phi + l sin theta, R + l cos theta)`` (see
    :func:`pdfbench.models.upright_ballbot`); otherwise as :func:`ballbot_geometry`.

    Parameters
    ----------
    model : PDFModel
        An upright ballbot.
    x : array_like, shape (4,)
        State ``(phi, phi', theta, theta')``.

    Returns
    -------
    dict of str to ndarray
        As :func:`ballbot_geometry`.
    """
    R, l = float(model.params["R"]), float(model.params["l"])
    th = float(x[2])
    c, parts = _rolling(float(x[0]), R)
    d = np.array([math.sin(th), math.cos(th)])
    parts["body"] = _pts(c, c + 2.0 * l * d)
    parts["body_centre"] = _pts(c + l * d)
    return parts


#: Geometry functions by model name, one per built-in system (see :func:`register_geometry`
#: for your own systems).
GEOMETRY: dict[str, Geometry] = {
    "cartpole": cartpole_geometry,
    "ballbot": ballbot_geometry,
    "inverted_cartpole": inverted_cartpole_geometry,
    "upright_ballbot": upright_ballbot_geometry,
    "hoop_pendulum": hoop_pendulum_geometry,
    "segway": segway_geometry,
}


def register_geometry(
    name: str, fn: Geometry | None = None
) -> Geometry | Callable[[Geometry], Geometry]:
    """Register how to draw the system called ``name`` (a model's ``name``).

    Parameters
    ----------
    name : str
        The model name, as given to :func:`pdfbench.models.from_lagrangian`.
    fn : callable, optional
        ``fn(model, x) -> {part: points}``: named polylines in metres, each an array of
        shape (k, 2); a single point is drawn as a marker, ``"ground"`` as the floor.
        Without it, ``register_geometry(name)`` is a decorator.

    Returns
    -------
    callable
        ``fn`` (or, without ``fn``, a decorator that registers and returns its function).

    Raises
    ------
    InputError
        ``name`` is not a non-empty string or ``fn`` is not callable.
    """
    if not isinstance(name, str) or not name:
        raise InputTypeError(f"name must be a non-empty string, got {name!r}")
    if fn is None:
        return lambda f: register_geometry(name, f)
    if not callable(fn):
        raise InputTypeError(f"fn must be callable, got {type(fn).__name__}")
    GEOMETRY[name] = fn
    return fn


def find_geometry(system: str, fn: Geometry | None = None) -> Geometry:
    """The geometry function that draws the system called ``system``.

    Parameters
    ----------
    system : str
        A model's ``name``.
    fn : callable, optional
        A geometry function to use instead of the registered one (it is only checked).

    Returns
    -------
    callable
        ``fn`` if given, else ``GEOMETRY[system]``.

    Raises
    ------
    InputError
        No geometry registered under ``system`` (InputTypeError: ``fn`` not callable).
    """
    if fn is not None:
        if not callable(fn):
            raise InputTypeError(f"geometry must be callable, got {type(fn).__name__}")
        return fn
    if system not in GEOMETRY:
        raise InputError(
            f"no drawing for the system {system!r} (known: {', '.join(GEOMETRY)}): pass "
            "geometry=fn(model, x) or register one with register_geometry"
        )
    return GEOMETRY[system]


def geometry(model: PDFModel, x: ArrayLike, fn: Geometry | None = None) -> dict[str, np.ndarray]:
    """The drawn parts of ``model`` at state ``x``, in metres.

    Parameters
    ----------
    model : PDFModel
        The system.
    x : array_like, shape (4,)
        State ``(q_f, q_f', q_b, q_b')``.
    fn : callable, optional
        Geometry function; default ``GEOMETRY[model.name]``.

    Returns
    -------
    dict of str to ndarray
        Part name -> points, shape (k, 2).

    Raises
    ------
    InputError
        No geometry for this system, or a part that is not an array of finite 2-D points.
    """
    parts = find_geometry(model.name, fn)(model, np.asarray(x, dtype=float))
    out = {}
    for name, pts in dict(parts).items():
        a = np.asarray(pts, dtype=float)
        if a.ndim == 1 and a.size == 2:
            a = a.reshape(1, 2)
        if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 1 or not np.all(np.isfinite(a)):
            raise InputError(f"geometry part {name!r} must be finite points of shape (k, 2)")
        out[str(name)] = a
    return out
