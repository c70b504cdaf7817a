"""The planning problem every method solves: a model, a duration, two states, a cost, bounds."""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from ..models import PDFModel, pdf_model
from ..numerics import frozen
from ..validation import InputError, InputTypeError, bounded, lookup, optional_positive, vector
from .limits import MAX_SHIFT, T_RANGE, bound_pair
from .plan import ZERO_STATE, Plan, rest_target
from .status import CONVERGED

__all__ = ["Problem", "COSTS", "candidate"]

#: The costs a problem may state: name -> what J integrates.
COSTS = MappingProxyType(
    {
        "effort": "1/2 int u^2 dt, u = q_b'' (the paper's cost)",
        "input": "1/2 int tau^2 dt on the physical force or torque",
    }
)

#: Largest |state| a problem accepts: the largest shift (a rest-to-rest plan's xf is one).
_MAX_STATE = MAX_SHIFT


class Problem:
    """A motion to plan: ``x(0) = x0`` to ``x(T) = xf`` on ``model``, with a cost and bounds.

    Rest-to-rest is the case ``x0 = 0``, ``xf = (shift, 0, 0, 0)``: give ``shift`` alone.
    A transfer gives ``x0`` and ``xf``. Everything is validated here, once; a Problem is
    immutable and picklable.

    Parameters
    ----------
    model : PDFModel
        The system.
    T : float
        Duration [s], in ``T_RANGE``.
    shift : float, optional
        Fiber displacement of a rest-to-rest motion [fiber unit]; excludes ``x0``/``xf``.
    x0, xf : sequence of 4 floats, optional
        Initial and final states ``(q_f, q_f', q_b, q_b')``; ``x0`` defaults to rest at 0.
    cost : {"effort", "input"}, default "effort"
        ``"effort"``: ``J = 1/2 int u^2 dt`` with u the base acceleration (the paper's);
        ``"input"``: ``J = 1/2 int tau^2 dt`` on the physical input.
    input_bounds : (lo, hi), optional
        Bounds on the physical input [N or N m], an infinite side is no bound.
    position_bounds : mapping, optional
        ``{coordinate name: (lo, hi)}`` with names from ``model.coords``.
    qb_bound : float, optional
        Bound on ``|q_b|`` [rad].

    Raises
    ------
    InputError
        A bad value (a ValueError): T out of range, both ``shift`` and ``xf``, neither,
        an unknown cost or coordinate, a bound with ``lo >= hi``, a boundary state outside
        a position bound or ``qb_bound``.
    InputTypeError
        A value of the wrong type (a TypeError and a ValueError).
    """

    __slots__ = ("model", "T", "x0", "xf", "cost", "input_bounds", "position_bounds", "qb_bound")

    def __init__(
        self,
        model: PDFModel,
        T: float,
        shift: float | None = None,
        *,
        x0=None,
        xf=None,
        cost: str = "effort",
        input_bounds=None,
        position_bounds: Mapping[str, tuple[float, float]] | None = None,
        qb_bound: float | None = None,
    ) -> None:
        model = pdf_model(model)
        x0, xf = _states(shift, x0, xf)
        if not isinstance(cost, str):
            raise InputTypeError(f"cost must be a string, got {type(cost).__name__}")
        lookup(COSTS, cost, "cost")
        ib = None if input_bounds is None else bound_pair(input_bounds, "input_bounds")
        pb = _position_bounds(model, position_bounds)
        qb = optional_positive(qb_bound, "qb_bound")
        _inside(model, x0, xf, pb, qb)
        for name, value in (
            ("model", model),
            ("T", bounded(T, "T", *T_RANGE)),
            ("x0", x0),
            ("xf", xf),
            ("cost", cost),
            ("input_bounds", ib),
            ("position_bounds", MappingProxyType(pb)),
            ("qb_bound", qb),
        ):
            object.__setattr__(self, name, value)

    def __setattr__(self, name, value):
        raise AttributeError("a Problem is immutable")

    def __reduce__(self):
        return (_problem, (self.model, self.T, self.x0, self.xf, self.options()))

    def __repr__(self) -> str:
        what = f"shift={self.shift:g}" if self.rest_to_rest else f"x0={self.x0}, xf={self.xf}"
        bounds = "".join(f", {k}={v!r}" for k, v in self.bounds.items())
        return f"Problem({self.model.name}, T={self.T:g}, {what}, cost={self.cost!r}{bounds})"

    @property
    def shift(self) -> float:
        """Fiber displacement ``xf[0] - x0[0]``."""
        return float(self.xf[0] - self.x0[0])

    @property
    def rest_to_rest(self) -> bool:
        """True when ``x0 = 0`` and ``xf = (shift, 0, 0, 0)``, the paper's problem."""
        return not np.any(self.x0) and not np.any(self.xf[1:])

    @property
    def bounded(self) -> bool:
        """True when the problem states any bound."""
        return bool(self.input_bounds or self.position_bounds or self.qb_bound is not None)

    @property
    def scale(self) -> float:
        """``max(1, max|xf - x0|)``: the scale of relative tolerances on the states."""
        return max(1.0, float(np.max(np.abs(self.xf - self.x0))))

    @property
    def bounds(self) -> Mapping[str, object]:
        """The bounds given, as keyword arguments of :class:`Problem` (for ``Plan.bounds``)."""
        given = {"qb_bound": self.qb_bound, "input_bounds": self.input_bounds}
        given["position_bounds"] = dict(self.position_bounds) or None
        return MappingProxyType({k: v for k, v in given.items() if v is not None})

    def options(self) -> dict:
        """The cost and bounds as keyword arguments of :class:`Problem`.

        Returns
        -------
        dict
            ``cost``, ``input_bounds``, ``position_bounds`` (a dict or None), ``qb_bound``.
        """
        return {
            "cost": self.cost,
            "input_bounds": self.input_bounds,
            "position_bounds": dict(self.position_bounds) or None,
            "qb_bound": self.qb_bound,
        }


def _problem(model, T, x0, xf, options) -> Problem:
    return Problem(model, T, x0=x0, xf=xf, **options)


def _states(shift, x0, xf) -> tuple[np.ndarray, np.ndarray]:
    if shift is not None:
        if x0 is not None or xf is not None:
            raise InputError("give shift (rest-to-rest) or x0 and xf (a transfer), not both")
        s = bounded(shift, "shift", -MAX_SHIFT, MAX_SHIFT)
        return ZERO_STATE, rest_target(s)
    if xf is None:
        raise InputError("give shift (rest-to-rest) or xf (a transfer, from x0 = 0 by default)")
    start = (
        ZERO_STATE if x0 is None else frozen(vector(x0, "x0", 4, max_abs=_MAX_STATE), copy=False)
    )
    return start, frozen(vector(xf, "xf", 4, max_abs=_MAX_STATE), copy=False)


def _position_bounds(model: PDFModel, value) -> dict[str, tuple[float, float]]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise InputTypeError(
            "position_bounds must be a mapping {coordinate name: (lo, hi)}, got "
            f"{type(value).__name__}"
        )
    out = {}
    for name, pair in value.items():
        if name not in model.coords:
            raise InputError(
                f"position_bounds: {name!r} is not a coordinate of the {model.name} "
                f"(coordinates: {', '.join(model.coords)})"
            )
        out[name] = bound_pair(pair, f"position_bounds[{name!r}]")
    return out


def _inside(model, x0, xf, pb, qb) -> None:
    for name, (lo, hi) in pb.items():
        j = 2 * model.coords.index(name)
        for label, x in (("x0", x0), ("xf", xf)):
            if not lo <= x[j] <= hi:
                raise InputError(
                    f"{label} has {name} = {x[j]:g}, outside position_bounds[{name!r}] = "
                    f"({lo:g}, {hi:g})"
                )
    if qb is not None:
        for label, x in (("x0", x0), ("xf", xf)):
            if abs(x[2]) > qb:
                raise InputError(f"{label} has |q_b| = {abs(x[2]):g} > qb_bound = {qb:g}")
    if not math.isfinite(float(np.max(np.abs(xf - x0)))):
        raise InputError("x0 and xf must be finite")


def candidate(problem: Problem, planner: str, trajectory, J: float, **fields) -> Plan:
    """A converged, unverified plan of ``problem``: what a method's ``solve`` returns.

    Parameters
    ----------
    problem : Problem
        The problem solved.
    planner : str
        The method's name.
    trajectory : Trajectory
        The motion (``sample(t) -> (x (n, 4), u (n,))``).
    J : float
        Its cost, as ``problem.cost`` defines it.
    **fields
        Any other :class:`Plan` field (``q_max``, ``iterations``, ``n_grid``,
        ``discretisation``, ``message``, ``status``, ``solve_time_s``).

    Returns
    -------
    Plan
        ``success=True``, the check's fields NaN until
        :func:`~pdfbench.planning.core.solve` runs it.
    """
    base = {
        "success": True,
        "message": "converged",
        "planner": planner,
        "system": problem.model.name,
        "shift": problem.shift,
        "T": problem.T,
        "J": float(J),
        "q_max": None,
        "solve_time_s": math.nan,
        "check_time_s": 0.0,
        "residual": np.full(4, math.nan),
        "status": CONVERGED,
        "iterations": 0,
        "n_grid": 0,
        "discretisation": planner,
        "qb_peak": math.nan,
        "input_peak": math.nan,
        "params": problem.model.params,
        "trajectory": trajectory,
        "x0": problem.x0,
        "xf": problem.xf,
        "cost": problem.cost,
        "bounds": problem.bounds,
    }
    return Plan(**{**base, **fields})
