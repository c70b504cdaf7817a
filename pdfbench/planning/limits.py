"""Limits every planner shares: argument checks and the working range of |q_b|."""

from __future__ import annotations

import math

import numpy as np

from ..models import PDFModel, pdf_model
from ..validation import InputError, InputTypeError, bounded, optional_positive, real

__all__ = [
    "bound_pair",
    "validate_problem",
    "working_limit",
    "SINGULAR_MARGIN",
    "MAX_SHIFT",
    "T_RANGE",
]

#: Largest |shift| a planner accepts [fiber unit]. Far beyond any reachable shift; past it
#: the relative check tolerance (1e-6 |shift|) and products such as shift * t stop meaning
#: anything in double precision.
MAX_SHIFT = 1e12

#: Durations a planner accepts [s]: a microsecond to a million seconds (11.6 days). Beyond,
#: powers of T in the Beta cost (T**3) and quadrature overflow or underflow.
T_RANGE = (1e-6, 1e6)


def validate_problem(shift: float, T: float) -> tuple[float, float]:
    """Check the common planner arguments; return them as floats.

    Parameters
    ----------
    shift : float
        Desired fiber displacement [fiber unit].
    T : float
        Duration [s].

    Returns
    -------
    shift, T : float
        As floats.

    Raises
    ------
    InputError
        ``|shift| > MAX_SHIFT`` or not finite, or T outside ``T_RANGE`` (ValueError).
    InputTypeError
        Not a real number (TypeError and ValueError).
    """
    return bounded(shift, "shift", -MAX_SHIFT, MAX_SHIFT), bounded(T, "T", *T_RANGE)


#: Default working range near a singular base angle: |q_b| <= SINGULAR_MARGIN * qb_singular.
#: For the cart-pole that is 1.492 rad, where 1/cos(theta) = 12.7 already amplifies the
#: required force more than tenfold; an explicit ``qb_bound`` may go closer.
SINGULAR_MARGIN = 0.95


def working_limit(model: PDFModel, qb_bound: float | None) -> tuple[float, str]:
    """Largest |q_b| [rad] a planner may use, and a phrase naming what sets it.

    The smallest of: pi; ``SINGULAR_MARGIN`` times the model's singular angle (or the
    singular angle itself when ``qb_bound`` is given); ``qb_bound``.

    Parameters
    ----------
    model : PDFModel
        The system.
    qb_bound : float or None
        A user bound on |q_b| [rad].

    Returns
    -------
    limit : float
        The working limit [rad].
    why : str
        What sets it, for messages.

    Raises
    ------
    InputError
        ``qb_bound`` not a positive finite number.
    InputTypeError
        ``model`` not a PDFModel, or ``qb_bound`` not a real number.
    """
    pdf_model(model)
    qb_bound = optional_positive(qb_bound, "qb_bound")
    qb = model.coords[1]
    lims = [(math.pi, f"|{qb}| <= pi")]
    if model.qb_singular is not None:
        lims.append(
            (
                SINGULAR_MARGIN * model.qb_singular,
                f"{SINGULAR_MARGIN:g} x the singularity of the partial feedback linearisation at "
                f"|{qb}| = {model.qb_singular:.6g} rad (a qb_bound, --qb-bound on the command "
                "line, goes closer)",
            )
        )
    if qb_bound is not None:
        lims = [lim for lim in lims if "singularity" not in lim[1]]
        if model.qb_singular is not None:
            lims.append(
                (model.qb_singular, f"the singularity at |{qb}| = {model.qb_singular:.6g} rad")
            )
        lims.append((float(qb_bound), f"the bound |{qb}| <= {qb_bound:g} rad"))
    return min(lims, key=lambda p: p[0])


def bound_pair(value: object, name: str) -> tuple[float, float]:
    """A bound ``(lo, hi)``: exactly two reals (an infinite side is no bound), ``lo < hi``.

    Parameters
    ----------
    value : object
        The argument: a tuple, list or array of two numbers.
    name : str
        Argument name, for the message.

    Returns
    -------
    (float, float)
        ``(lo, hi)``.

    Raises
    ------
    InputTypeError
        Not a sequence of two numbers (a set, a mapping, a string, a scalar).
    InputError
        Not two values, NaN, ``lo >= hi``, or a pair that admits no value.
    """
    if not isinstance(value, (tuple, list, np.ndarray)):
        raise InputTypeError(
            f"{name} must be a pair (lo, hi) of numbers, got {type(value).__name__} {value!r}"
        )
    if len(value) != 2:
        raise InputError(f"{name} must be a pair (lo, hi), got {len(value)} values")
    lo = real(value[0], f"{name} lower", finite=False)
    hi = real(value[1], f"{name} upper", finite=False)
    if math.isnan(lo) or math.isnan(hi):
        raise InputError(f"{name} must not hold NaN, got ({lo!r}, {hi!r})")
    if not lo < hi:
        raise InputError(f"{name} must have lo < hi, got ({lo:g}, {hi:g})")
    if lo == math.inf or hi == -math.inf:
        raise InputError(f"{name} admits no value: ({lo:g}, {hi:g})")
    return lo, hi


def rest_input_bounds(value: object, unit: str = "") -> tuple[float, float] | None:
    """``input_bounds`` of a rest-to-rest problem: a :func:`bound_pair` that contains 0.

    Parameters
    ----------
    value : object
        The argument, or None for no bound.
    unit : str, default ""
        The input's unit, for the message.

    Returns
    -------
    (float, float) or None

    Raises
    ------
    InputError
        As :func:`bound_pair`, or a pair without 0 (the input that holds the system at
        rest, where a rest-to-rest motion starts and ends).
    """
    if value is None:
        return None
    lo, hi = bound_pair(value, "input_bounds")
    if lo > 0 or hi < 0:
        raise InputError(
            f"input_bounds must contain 0 (the input that holds the system at rest), got "
            f"({lo:g}, {hi:g}) {unit}".rstrip()
        )
    return float(lo), float(hi)
