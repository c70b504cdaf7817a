"""The README's own system, a pendulum hanging from the axle of a rolling wheel, with its
drawing. Installed (``pip install examples/pdfbench-rollingpendulum``), it is the system
``rolling_pendulum``: ``pdfbench animate --system rolling_pendulum --shift 4pi --T 8
--planner beta,ocp --out rolling_pendulum.gif``. Without installing, name this file and
its factory: ``--system path/to/rolling_pendulum.py:rolling_pendulum``."""

import casadi as ca
import numpy as np

from pdfbench import models

DEFAULTS = {"mw": 3.0, "R": 0.25, "mb": 1.5, "l": 0.2, "g": 9.81}


def rolling_pendulum(**params):
    """The README's reaction-wheel-driven pendulum on a rolling disk.

    Parameters
    ----------
    **params : float
        Overrides of ``mw, R, mb, l, g``.

    Returns
    -------
    PDFModel
        The model, built from its Lagrangian.
    """
    p = {**DEFAULTS, **params}
    mw, R, mb, l, g = (p[k] for k in ("mw", "R", "mb", "l", "g"))
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)  # (wheel angle phi, body angle theta)
    c = ca.cos(q[1])
    T_kin = (
        0.5 * (1.5 * mw + mb) * R**2 * dq[0] ** 2  # rolling disk + carried body
        - mb * R * l * c * dq[0] * dq[1]
        + 0.5 * (4 / 3 * mb * l**2) * dq[1] ** 2
    )
    V = -mb * g * l * c  # body hangs below the axle
    return models.from_lagrangian(
        "rolling_pendulum",
        T_kin,
        V,
        q,
        dq,
        B=(-1.0, 1.0),  # motor between wheel and body
        params=p,
        coords=("phi", "theta"),
        factory=rolling_pendulum,
    )


@models.register_geometry("rolling_pendulum")
def draw(model, x):
    """Wheel rolling on y = 0 (axle at (R phi, R)), body hanging from the axle.

    The cross term ``-mb R l cos(theta) phi' theta'`` of the kinetic energy puts the body's
    centre at ``(R phi - l sin theta, R - l cos theta)``.

    Parameters
    ----------
    model : PDFModel
        The rolling pendulum (``R``, ``l`` from ``model.params``).
    x : array_like, shape (4,)
        State ``(phi, phi', theta, theta')``.

    Returns
    -------
    dict of str to ndarray
        Named polylines in metres.
    """
    R, l = model.params["R"], model.params["l"]
    phi, th = x[0], x[2]
    c = np.array([R * phi, R])
    a = np.linspace(0, 2 * np.pi, 49)
    d = np.array([-np.sin(th), -np.cos(th)])
    return {
        "ground": np.array([[c[0] - 1, 0.0], [c[0] + 1, 0.0]]),
        "wheel": np.column_stack([c[0] + R * np.cos(a), R + R * np.sin(a)]),
        "spoke": np.array([c, c + R * np.array([-np.sin(phi), -np.cos(phi)])]),
        "body": np.array([c, c + 2 * l * d]),
        "body_centre": (c + l * d).reshape(1, 2),
    }
