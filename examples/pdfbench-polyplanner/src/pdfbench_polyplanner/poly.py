"""A rest-to-rest polynomial base with ``k`` free coefficients (the Beta shape is k = 1).

``q_b(t) = sum_{j=1..k} c_j phi_j(t / T)`` with
``phi_j(s) = 25 sqrt(5) s^2 (s - 1)^2 L_{2j-1}(2 s - 1)`` (``L_n`` Legendre): each mode has
``q_b = q_b' = 0`` at both ends and is antisymmetric about ``s = 1/2``, so the symmetry
condition (19) keeps ``q_f'(T) = 0``. ``phi_1`` is the Beta shape ``P(s)`` of eq. (15).

Everything else is pdfbench's planning core: :class:`pdfbench.ShapeBasis` finds the
coefficients of least effort that reach the shift (the first mode's root, then Newton on
the KKT system), and :func:`pdfbench.solve` verifies the plan.
"""

from __future__ import annotations

import math
from functools import partial

import pdfbench
from pdfbench import Problem, ShapeBasis

__all__ = ["plan_poly", "basis", "phi", "poly1", "poly2", "poly3", "poly5", "poly8"]


def phi(j: int):
    """Mode ``phi_j`` as a function of a CasADi scalar ``s`` (j = 1 is the Beta shape).

    Parameters
    ----------
    j : int
        Mode number, 1 or more.

    Returns
    -------
    callable
        ``s -> 25 sqrt(5) s^2 (s - 1)^2 L_{2j-1}(2 s - 1)``.
    """

    def mode(s):
        x, prev, cur = 2 * s - 1, 1, 2 * s - 1  # Legendre recurrence for L_{2j-1}(x)
        for n in range(1, 2 * j - 1):
            prev, cur = cur, ((2 * n + 1) * x * cur - n * prev) / (n + 1)
        return 25 * math.sqrt(5) * s**2 * (s - 1) ** 2 * cur

    return mode


def basis(k: int) -> ShapeBasis:
    """The k-mode polynomial basis as a pdfbench method, named ``poly<k>``.

    Parameters
    ----------
    k : int
        Number of modes.

    Returns
    -------
    pdfbench.ShapeBasis
        The method.
    """
    return ShapeBasis([phi(j) for j in range(1, k + 1)], f"poly{k}")


_BASES: dict[int, ShapeBasis] = {}


def plan_poly(model, shift, T=10.0, *, qb_bound=None, verbose=False, k: int = 3):
    """The plan of least effort in the k-mode polynomial family (a pdfbench planner).

    Parameters
    ----------
    model : pdfbench.models.PDFModel
        The system.
    shift : float
        Fiber displacement.
    T : float, default 10.0
        Duration [s].
    qb_bound : float, optional
        Bound on |q_b| [rad].
    verbose : bool, default False
        Unused (nothing iterates with a log).
    k : int, default 3
        Number of modes.

    Returns
    -------
    pdfbench.Plan
        Verified by :func:`pdfbench.solve`.
    """
    method = _BASES.get(k) or _BASES.setdefault(k, basis(k))
    return pdfbench.solve(Problem(model, T, shift=shift, qb_bound=qb_bound), method)


#: The registered planners (entry points of the ``pdfbench.planners`` group).
poly1 = partial(plan_poly, k=1)
poly2 = partial(plan_poly, k=2)
poly3 = partial(plan_poly, k=3)
poly5 = partial(plan_poly, k=5)
poly8 = partial(plan_poly, k=8)
