"""The one result type of every planner."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..models import PDFModel
from ..numerics import freeze, frozen

if TYPE_CHECKING:
    from .problem import Problem
from ..validation import InputError, instance, integer, vector
from .status import known_status

__all__ = [
    "NO_BOUNDS",
    "Plan",
    "Trajectory",
    "STATE_NAMES",
    "breakpoints",
    "successful_plan",
    "rest_target",
    "ZERO_STATE",
    "with_bounds",
]

#: Column names of the state x = (q_f, q_f', q_b, q_b').
STATE_NAMES = ("q_f", "dq_f", "q_b", "dq_b")


#: The bounds of a plan that states none.
NO_BOUNDS: Mapping[str, object] = MappingProxyType({})


class Trajectory(Protocol):
    """A planned motion that can be evaluated at any time in ``[0, T]``."""

    model: PDFModel

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The motion at times ``t``.

        Parameters
        ----------
        t : ndarray, shape (n,)
            Times in ``[0, T]`` [s].

        Returns
        -------
        x : ndarray, shape (n, 4)
            States.
        u : ndarray, shape (n,)
            Auxiliary input ``q_b''``.
        """
        ...


@dataclass(frozen=True, eq=False)
class Plan:
    """A plan from ``x(0) = x0`` to ``x(T) = xf``; rest-to-rest is ``x0 = 0``,
    ``xf = (shift, 0, 0, 0)``.

    Every planner returns this type with every field set; a field that does
    not apply holds None (``q_max`` for the OCP) and a failed plan holds NaN
    where no number was computed.

    Attributes
    ----------
    success : bool
        True only if the planner converged *and* the independent forward
        simulation of the full nonlinear model ends within ``check_tol``.
    message : str
        Human-readable outcome; on failure it says why.
    planner, system : str
        Planner (``"beta"``, ``"ocp"``) and system name.
    shift : float
        Fiber displacement ``xf[0] - x0[0]`` [fiber unit] (q_des of a rest-to-rest plan).
    T : float
        Duration [s].
    J : float
        Cost ``1/2 int_0^T u^2 dt`` [(rad/s^2)^2 s].
    q_max : float or None
        Amplitude of the Beta shape (eq. 15) [rad]; None for planners without one.
    solve_time_s : float
        Wall time of the solve, excluding the independent check [s].
    check_time_s : float
        Wall time of the independent check [s].
    residual : ndarray, shape (4,)
        ``x_sim(T) - xf`` from the independent simulation.
    status : str
        One of :data:`~pdfbench.planning.status.STATUSES` (``"converged"``, ``"no root"``,
        ``"check failed"``, an IPOPT return status, ...), where its meaning is written.
    iterations : int
        Newton or IPOPT iterations.
    n_grid : int
        Quadrature nodes (Beta) or shooting intervals (OCP).
    discretisation : str
        How the plan is represented.
    qb_peak : float
        max |q_b(t)| along the independent simulation [rad].
    input_peak : float
        max |physical input| along the independent simulation [N or N m].
    params : Mapping[str, float]
        Model parameters the plan was computed with.
    x0, xf : ndarray, shape (4,)
        Initial and final states ``(q_f, q_f', q_b, q_b')``; default (None) the rest-to-rest
        pair ``0`` and ``(shift, 0, 0, 0)``.
    cost : str, default "effort"
        What ``J`` integrates: ``"effort"`` ``1/2 int u^2 dt`` with ``u = q_b''``, or
        ``"input"`` ``1/2 int tau^2 dt`` on the physical input.
    bounds : Mapping[str, object], default empty
        The bounds of the problem the plan solves, as :class:`~pdfbench.planning.Problem`
        takes them (``qb_bound``, ``input_bounds``, ``position_bounds``; those given only).
        With the fields above they make :attr:`problem`.

    Plans pickle (the model is rebuilt by its factory from its parameters on loading), and
    :meth:`save` / :meth:`load` write and read them as one ``.npz`` file without pickle.
    """

    success: bool
    message: str
    planner: str
    system: str
    shift: float
    T: float
    J: float
    q_max: float | None
    solve_time_s: float
    check_time_s: float
    residual: np.ndarray
    status: str
    iterations: int
    n_grid: int
    discretisation: str
    qb_peak: float
    input_peak: float
    params: Mapping[str, float]
    trajectory: Trajectory | None = field(repr=False, default=None)
    x0: np.ndarray | None = field(repr=False, default=None)
    xf: np.ndarray | None = field(repr=False, default=None)
    cost: str = "effort"
    bounds: Mapping[str, object] = field(repr=False, default_factory=lambda: NO_BOUNDS)

    def __post_init__(self) -> None:
        known_status(self.status)
        if self.x0 is None:
            object.__setattr__(self, "x0", ZERO_STATE)
        if self.xf is None:
            object.__setattr__(self, "xf", rest_target(self.shift))
        freeze(self.__dict__, _ARRAYS)  # a frozen value: its arrays too
        read_only(self.trajectory)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["params"] = dict(self.params)
        state["bounds"] = dict(self.bounds)
        return state

    def __setstate__(self, state: dict) -> None:
        state = dict(state)
        state["params"] = MappingProxyType(dict(state["params"]))
        state["bounds"] = MappingProxyType(dict(state.get("bounds", {})))
        freeze(state, _ARRAYS, copy=False)  # unpickled arrays are new and writable
        self.__dict__.update(state)
        read_only(self.trajectory)

    @property
    def problem(self) -> Problem:
        """The problem the plan solves (or failed to): its model, T, x0, xf, cost and bounds.

        Built on first use from the plan's own fields. The model is the trajectory's; a plan
        without a trajectory rebuilds it, ``pdfbench.models.make(system, **params)``.

        Raises
        ------
        InputError
            A plan without a trajectory of a system :func:`pdfbench.models.make` does not
            know.
        """
        hit = self.__dict__.get("_problem")
        if hit is None:
            from ..models import make
            from .problem import Problem

            model = getattr(self.trajectory, "model", None) or make(self.system, **self.params)
            hit = Problem(model, self.T, x0=self.x0, xf=self.xf, cost=self.cost, **self.bounds)
            self.__dict__["_problem"] = hit
        return hit

    @classmethod
    def failed(
        cls,
        *,
        message: str,
        status: str,
        planner: str,
        model: PDFModel,
        shift: float,
        T: float,
        q_max: float | None,
        solve_time_s: float,
        iterations: int,
        n_grid: int,
        discretisation: str,
        x0: np.ndarray | None = None,
        xf: np.ndarray | None = None,
        cost: str = "effort",
        bounds: Mapping[str, object] = NO_BOUNDS,
    ) -> Plan:
        """A plan that produced no trajectory: every computed field NaN, no trajectory."""
        return cls(
            success=False,
            message=message,
            planner=planner,
            system=model.name,
            shift=shift,
            T=T,
            J=math.nan,
            q_max=q_max,
            solve_time_s=solve_time_s,
            check_time_s=0.0,
            residual=np.full(4, math.nan),
            status=status,
            iterations=iterations,
            n_grid=n_grid,
            discretisation=discretisation,
            qb_peak=math.nan,
            input_peak=math.nan,
            params=model.params,
            trajectory=None,
            x0=x0,
            xf=xf,
            cost=cost,
            bounds=bounds,
        )

    @property
    def residual_norm(self) -> float:
        """Infinity norm of :attr:`residual`."""
        return float(np.max(np.abs(self.residual)))

    def sample(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Evaluate the plan.

        Parameters
        ----------
        t : array_like, shape (n,)
            Times in ``[0, T]`` [s].

        Returns
        -------
        x : ndarray, shape (n, 4)
            ``(q_f, q_f', q_b, q_b')``.
        u : ndarray, shape (n,)
            Auxiliary input ``q_b''`` [rad/s^2].

        Raises
        ------
        InputError
            If the plan has no trajectory, ``t`` is empty, not 1-D, or a time lies outside
            ``[0, T]`` (a ValueError).
        InputTypeError
            ``t`` does not hold real numbers (a TypeError and a ValueError).
        """
        if self.trajectory is None:
            raise InputError(f"this {self.planner} plan has no trajectory: {self.message}")
        tt = vector(t, "t", allow_scalar=True)
        if tt.size > 10_000_000:
            raise InputError(f"t must hold at most 10000000 times, got {tt.size}")
        if tt.min() < -1e-12 * self.T or tt.max() > self.T * (1 + 1e-12):
            raise InputError(f"t must lie in [0, T] = [0, {self.T:g}] s")
        return self.trajectory.sample(np.clip(tt, 0.0, self.T))

    def physical_input(self, t: np.ndarray | float) -> np.ndarray:
        """Physical input (force [N] or torque [N m]) along the plan.

        Parameters
        ----------
        t : array_like, shape (n,)
            Times in ``[0, T]`` [s], as for :meth:`sample`.

        Returns
        -------
        ndarray, shape (n,)
            The input the plant needs at those times.

        Raises
        ------
        InputError
            As :meth:`sample`.
        """
        x, u = self.sample(t)
        fn = self.trajectory.model.physical_input.map(u.size)
        return fn(x.T, u.reshape(1, -1)).full().ravel()

    def to_frame(self, t: np.ndarray | None = None, n: int = 201):
        """The plan sampled on ``t`` (default: ``n`` uniform points) as a pandas DataFrame.

        Parameters
        ----------
        t : array_like, optional
            Times in ``[0, T]`` [s]; default ``n`` uniform points.
        n : int, default 201
            Number of points when ``t`` is not given (1 .. 10000000).

        Returns
        -------
        pandas.DataFrame
            Columns: ``t`` [s], ``q_f``, ``dq_f``, ``q_b``, ``dq_b``, ``u`` [rad/s^2] and
            ``input`` (the physical force or torque).

        Raises
        ------
        InputError
            As :meth:`sample`, or ``n`` out of range.
        """
        if t is None:
            tt = np.linspace(0.0, self.T, integer(n, "n", 1, 10_000_000))
        else:
            tt = vector(t, "t", allow_scalar=True)
        x, u = self.sample(tt)
        cols = {"t": tt}
        for i, nm in enumerate(STATE_NAMES):
            cols[nm] = x[:, i]
        cols["u"] = u
        cols["input"] = self.physical_input(tt)
        import pandas as pd  # lazily: pandas costs ~0.2 s of start-up the planners do not need

        return pd.DataFrame(cols)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the plan to one ``.npz`` file, a documented format read without pickle.

        The file holds every field as JSON metadata (format ``"pdfbench-plan"``,
        ``format_version`` 1) and the motion sampled at 8 points in each of at least 256
        segments that end at the planner's breakpoints: ``t``, ``x``, ``u`` and ``tau``
        (the docstring of ``pdfbench.planning.io`` describes the format).

        Parameters
        ----------
        path : str or os.PathLike
            The file to write (exactly this name; ``.npz`` is customary).

        Returns
        -------
        pathlib.Path
            The file written.

        Raises
        ------
        InputError
            The file cannot be written.
        """
        from .io import save_plan

        return save_plan(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Plan:
        """Read a plan written by :meth:`save`.

        The model is rebuilt by ``pdfbench.models.make(system, **params)`` (a plugin's
        system must be registered first). The loaded plan's :meth:`sample` interpolates the
        stored samples with a degree-7 polynomial per segment, the segments ending at the
        planner's breakpoints: for every built-in planner it reproduces the original's
        ``sample()`` between the samples to rounding, about 1e-14 relative to the state's
        size (measured on 300001 times: 1e-14 for a 1 m cart-pole Beta plan, 1e-15 for the
        OCP and transfer plans, 4e-13 for a 20 pi Beta plan) and ``u`` to 1e-14 [rad/s^2].
        A trajectory of another planner with kinks it does not declare (a ``breakpoints``
        attribute) is reproduced less well near them (1e-8 in x, 3e-5 in u for a transfer
        plan sampled as if it were smooth).

        Parameters
        ----------
        path : str or os.PathLike
            The file.

        Returns
        -------
        Plan
            Every field as saved (floats bit for bit); its trajectory a
            ``pdfbench.planning.io.SampledTrajectory`` (None for a failed plan).

        Raises
        ------
        InputError
            A missing file, not an ``.npz``, another format, a newer format version ("written
            by a newer pdfbench: format version 3 > 1"), a damaged file, or a system this
            installation does not know (a ValueError, in one line).
        """
        from .io import load_plan

        return load_plan(path, cls)

    def plot(self, ax: Sequence | None = None, n: int = 1001) -> np.ndarray:
        """Draw ``q_f``, ``q_b``, ``u`` and the physical input against time.

        Parameters
        ----------
        ax : sequence of 4 matplotlib Axes, optional
            Where to draw, top to bottom; default a new figure of 4 stacked axes.
        n : int, default 1001
            Uniform sample times on ``[0, T]`` (2 .. 1000000).

        Returns
        -------
        ndarray of 4 matplotlib.axes.Axes
            The axes drawn on, labelled with units (``u`` in [rad/s^2], the base
            coordinate's unit per s^2).

        Raises
        ------
        InputError
            A plan without a trajectory, ``ax`` not 4 Axes, or ``n`` out of range.
        """
        if self.trajectory is None:
            raise InputError(f"this {self.planner} plan has no trajectory: {self.message}")
        tt = np.linspace(0.0, self.T, integer(n, "n", 2, 1_000_000))
        x, u = self.sample(tt)
        m = self.trajectory.model
        axes = plot_axes(ax, 4)
        labels = plot_labels(m)
        tau = self.physical_input(tt)
        rows = ((x[:, 0], labels[0]), (x[:, 2], labels[2]), (u, labels[4]), (tau, labels[5]))
        for a, (y, label) in zip(axes, rows, strict=True):
            a.plot(tt, y)
            a.set_ylabel(label)
        axes[0].set_title(f"{self.system}, {self.planner}: shift {self.shift:g}, T = {self.T:g} s")
        axes[-1].set_xlabel("t [s]")
        return axes

    def summary(self) -> dict:
        """Scalar facts of the plan as a JSON-ready dict (no trajectory).

        Returns
        -------
        dict
            System, planner, shift, T, parameters, success, message, status, J, q_max,
            timings, residual, iterations, grid, discretisation and peaks (non-finite
            numbers as None).
        """
        return {
            "system": self.system,
            "planner": self.planner,
            "shift": self.shift,
            "x0": [_num(v) for v in self.x0],
            "xf": [_num(v) for v in self.xf],
            "cost": self.cost,
            "T": self.T,
            "params": dict(self.params),
            "success": self.success,
            "message": self.message,
            "status": self.status,
            "J": _num(self.J),
            "q_max": None if self.q_max is None else _num(self.q_max),
            "solve_time_s": self.solve_time_s,
            "check_time_s": self.check_time_s,
            "residual": [_num(r) for r in self.residual],
            "iterations": self.iterations,
            "n_grid": self.n_grid,
            "discretisation": self.discretisation,
            "qb_peak": _num(self.qb_peak),
            "input_peak": _num(self.input_peak),
        }


def read_only(obj: object) -> None:
    """Make the arrays ``obj`` holds as attributes read-only, in place (a trajectory: the
    plan that holds it is a frozen value).

    Parameters
    ----------
    obj : object
        Any object; one without attributes is left alone.

    Returns
    -------
    None
    """
    names = getattr(obj, "__dict__", None)
    names = list(names) if names is not None else list(getattr(type(obj), "__slots__", ()))
    for name in names:
        a = getattr(obj, name, None)
        if isinstance(a, np.ndarray):
            frozen(a, copy=False)


#: The rest state x = 0 (read-only, shared by every rest-to-rest plan).
ZERO_STATE = np.zeros(4)
#: Plan's array fields, read-only as the plan is frozen.
_ARRAYS = ("residual", "x0", "xf")
ZERO_STATE.flags.writeable = False


def with_bounds(plan: Plan, **bounds: object) -> Plan:
    """``plan`` with the bounds of its problem (the keywords of :class:`Problem` not None).

    Parameters
    ----------
    plan : Plan
        A planner's result.
    **bounds : object
        ``qb_bound``, ``input_bounds`` and ``position_bounds`` as validated (None or empty:
        not given).

    Returns
    -------
    Plan
    """
    given = {
        k: v for k, v in bounds.items() if v is not None and not (isinstance(v, dict) and not v)
    }
    if not given and not plan.bounds:
        return plan
    return dataclasses.replace(plan, bounds=MappingProxyType(given) if given else NO_BOUNDS)


def breakpoints(trajectory: object, T: float) -> np.ndarray:
    """Where a planner's motion may be non-smooth: the ends of its intervals.

    A trajectory says so itself through a ``breakpoints`` attribute (times [s]), as every
    built-in representation with intervals does (collocation, multiple shooting,
    Hermite-Simpson meshes, chained segments); one without is taken as smooth on ``[0, T]``.

    Parameters
    ----------
    trajectory : Trajectory
        A plan's trajectory.
    T : float
        Its duration [s].

    Returns
    -------
    ndarray, shape (k,)
        Sorted unique times in ``[0, T]``, ``0`` and ``T`` included [s].
    """
    own = getattr(trajectory, "breakpoints", None)
    inner = np.empty(0) if own is None else np.asarray(own, dtype=float).ravel()
    inner = inner[np.isfinite(inner) & (inner > 0.0) & (inner < T)]
    return np.unique(np.concatenate([[0.0], inner, [float(T)]]))


def rest_target(shift: float) -> np.ndarray:
    """The rest-to-rest target ``(shift, 0, 0, 0)``.

    Parameters
    ----------
    shift : float
        Fiber displacement.

    Returns
    -------
    ndarray, shape (4,)
        The final state.
    """
    out = np.array((float(shift), 0.0, 0.0, 0.0))
    out.flags.writeable = False
    return out


def _num(v: float) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def plot_labels(model: PDFModel | None) -> tuple[str, ...]:
    """Axis labels with units: the four states, ``u`` and the physical input.

    Parameters
    ----------
    model : PDFModel or None
        The system; None gives the coordinate-free names (``q_f``, ...) without units but
        for ``u`` [rad/s^2].

    Returns
    -------
    tuple of 6 str
        Labels of ``q_f``, ``q_f'``, ``q_b``, ``q_b'``, ``u`` and the physical input.
    """
    if model is None:
        return ("q_f", "dq_f/dt", "q_b", "dq_b/dt", "u = d2q_b/dt2 [rad/s^2]", "input")
    qb, ub = model.coords[1], model.coord_units[1]
    u = f"u = d2{qb}/dt2 [{ub}/s^2]"
    return (*model.state_labels, u, f"{model.input_name} [{model.input_unit}]")


def plot_axes(ax: Sequence | None, k: int) -> np.ndarray:
    """``ax`` as an array of ``k`` Axes, or ``k`` new stacked axes sharing their time axis.

    Parameters
    ----------
    ax : sequence of Axes or None
        Given axes, top to bottom.
    k : int
        How many.

    Returns
    -------
    ndarray of matplotlib.axes.Axes, shape (k,)
        The axes.

    Raises
    ------
    InputError
        ``ax`` is not a sequence of ``k`` Axes.
    """
    # Imported here: `import pdfbench` and the planners never need matplotlib (~0.3 s).
    from matplotlib.axes import Axes

    if ax is None:
        import matplotlib.pyplot as plt

        _fig, axes = plt.subplots(k, 1, sharex=True, figsize=(7.0, 1.8 * k), layout="constrained")
        return np.asarray(axes, dtype=object).reshape(k)
    try:
        axes = np.asarray(ax, dtype=object).ravel()
    except (TypeError, ValueError):
        raise InputError(f"ax must be a sequence of {k} matplotlib Axes") from None
    if axes.size != k or not all(isinstance(a, Axes) for a in axes):
        raise InputError(f"ax must be a sequence of {k} matplotlib Axes, got {axes.size} items")
    return axes


def successful_plan(value: object, name: str, model=None) -> Plan:
    """``value`` if it is a successful :class:`~pdfbench.planning.Plan` with a trajectory.

    Parameters
    ----------
    value : object
        The argument.
    name : str
        Argument name, for the message.
    model : PDFModel, optional
        If given, the plan must be of the same system.

    Returns
    -------
    Plan
        ``value``.

    Raises
    ------
    InputTypeError
        Not a Plan.
    InputError
        A failed plan, one without a trajectory, or one of another system.
    """
    instance(value, name, Plan, "a Plan")
    if not value.success or value.trajectory is None:
        raise InputError(f"{name} is a failed plan: {value.message}")
    if model is not None and value.system != model.name:
        raise InputError(f"{name} is a plan of the {value.system}, not of the {model.name}")
    return value
