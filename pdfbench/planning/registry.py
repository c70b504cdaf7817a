"""Registry of planners and the planner protocol.

The planner protocol
--------------------
A planner is a callable ``fn(model, shift, T, *, qb_bound, verbose) -> Plan``:

- ``model`` (:class:`~pdfbench.models.PDFModel`), ``shift`` (desired fiber displacement)
  and ``T`` (duration [s]) are passed positionally;
- ``qb_bound`` (bound on |q_b| [rad] or None) and ``verbose`` (show a solver log on
  stderr) are the options every planner shares (:data:`SHARED_OPTIONS`), passed by
  keyword; any further keyword-only options need defaults (a sweep records them, from the
  signature, as part of each case's key);
- it returns a :class:`~pdfbench.planning.Plan` whose ``trajectory`` can be sampled on
  ``[0, T]``. A failure is a Plan with ``success=False`` and a message, not an exception;
  bad arguments raise :class:`~pdfbench.validation.InputError`.

Every plan that :func:`~pdfbench.planning.run_planner` returns has passed the independent
check: a forward simulation of the full nonlinear model (6) under the plan's own input ``u(t)``. The
built-in planners run it themselves (:func:`~pdfbench.planning.check_final_state`)
and are registered with ``self_checked=True``; every other planner's plan is checked by
:func:`verify_plan`, and a plan that misses the target is reported with
``success=False`` and the residual in its message.

Registration: :func:`register_planner` in code, or the entry-point group
``pdfbench.planners`` of an installed package (name -> planner function), loaded once, on
the first lookup. A plugin that fails to load gives a one-line warning on stderr.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from importlib.metadata import entry_points

import casadi as ca
import numpy as np

from ..cache import compiled
from ..fingerprint import code_fingerprint
from ..models import PDFModel, pdf_model
from ..numerics import rk4_step
from ..validation import InputError, boolean, integer, lookup, positive, real
from .beta import plan_beta
from .ocp import plan_ocp
from .plan import Plan
from .transfer import transfer_planner

__all__ = [
    "PLANNERS",
    "SHARED_OPTIONS",
    "PLANNER_GROUP",
    "register_planner",
    "planner_source",
    "planner_code",
    "system_code",
    "run_planner",
    "verify_plan",
    "load_entry_points",
]

#: Keyword options every planner accepts.
SHARED_OPTIONS = ("qb_bound", "verbose")

#: Entry-point group of installed planner plugins.
PLANNER_GROUP = "pdfbench.planners"

#: Name rule of registered planners and systems (a CLI word, a column value, a file tag).
_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyz0123456789_-")


@dataclass(frozen=True)
class _Entry:
    fn: Callable[..., Plan]
    self_checked: bool
    source: str


_ENTRIES: dict[str, _Entry] = {}
_LOADED: set[str] = set()  # entry-point groups already loaded


def load_entry_points(group: str, register: Callable[[str, object, str], None]) -> None:
    """Load every entry point of ``group`` once, through ``register(name, obj, source)``.

    A plugin that cannot be imported, or that ``register`` refuses, gives a one-line
    warning on stderr naming it; it never stops the program.

    Parameters
    ----------
    group : str
        Entry-point group, e.g. ``"pdfbench.planners"``.
    register : callable
        ``register(name, obj, source)``; raises to refuse the object.

    Returns
    -------
    None
    """
    if group in _LOADED:
        return
    _LOADED.add(group)  # first, so that a plugin importing pdfbench cannot recurse
    for ep in entry_points(group=group):
        dist = getattr(ep.dist, "name", None) or "?"
        source = f"{dist} ({ep.value})"
        try:
            register(ep.name, ep.load(), source)
        except Exception as e:  # a broken plugin must not break pdfbench
            why = " ".join(str(e).split()) or type(e).__name__
            print(
                f"pdfbench: warning: ignoring {group} plugin {ep.name!r} from {source}: "
                f"{type(e).__name__}: {why}",
                file=sys.stderr,
            )


def _name(name: object, what: str) -> str:
    if not isinstance(name, str) or not name or not set(name) <= _NAME_CHARS:
        raise InputError(
            f"{what} name must be a non-empty string of a-z, 0-9, '_' and '-', got {name!r}"
        )
    return name


def _check_protocol(name: str, fn: object) -> None:
    if not callable(fn):
        raise InputError(f"planner {name!r} must be callable, got {type(fn).__name__}")
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        raise InputError(f"planner {name!r}: its signature cannot be inspected") from None
    try:
        sig.bind(None, 0.0, 1.0, qb_bound=None, verbose=False)
    except TypeError as e:
        raise InputError(
            f"planner {name!r} must accept (model, shift, T, *, qb_bound, verbose): {e}"
        ) from None


def register_planner(
    name: str,
    fn: Callable[..., Plan],
    *,
    replace: bool = False,
    self_checked: bool = False,
    source: str = "register_planner",
) -> None:
    """Register a planner under ``name`` (see the module docstring for the protocol).

    Parameters
    ----------
    name : str
        Planner name: lower-case letters, digits, ``_`` and ``-``.
    fn : callable
        ``fn(model, shift, T, *, qb_bound, verbose) -> Plan``.
    replace : bool, default False
        Replace a planner registered under the same name (a clash is refused otherwise).
    self_checked : bool, default False
        The planner runs the independent check
        (:func:`~pdfbench.planning.check_final_state`) itself and sets
        ``success`` from it, as the built-in planners do. Otherwise
        :func:`~pdfbench.planning.run_planner` checks every successful plan with
        :func:`verify_plan`.
    source : str, default "register_planner"
        Where the planner came from, for messages.

    Returns
    -------
    None

    Raises
    ------
    InputError
        Bad name, a name clash without ``replace``, a non-callable, or a function that does
        not accept ``(model, shift, T, *, qb_bound, verbose)``.
    """
    name = _name(name, "planner")
    replace = boolean(replace, "replace")
    self_checked = boolean(self_checked, "self_checked")
    _check_protocol(name, fn)
    if name in _ENTRIES and not replace:
        raise InputError(
            f"planner {name!r} is already registered (from {_ENTRIES[name].source}); "
            "pass replace=True to replace it"
        )
    _ENTRIES[name] = _Entry(fn, self_checked, str(source))


def _register_ep(name: str, obj: object, source: str) -> None:
    register_planner(name, obj, source=source)


def _entries() -> dict[str, _Entry]:
    load_entry_points(PLANNER_GROUP, _register_ep)
    return _ENTRIES


class _PlannerView(Mapping):
    """Read-only view of the registry: name -> planner function (plugins loaded on use)."""

    def __getitem__(self, name: str) -> Callable[..., Plan]:
        return _entries()[name].fn

    def __iter__(self) -> Iterator[str]:
        return iter(list(_entries()))

    def __len__(self) -> int:
        return len(_entries())

    def __contains__(self, name: object) -> bool:
        return name in _entries()

    def __repr__(self) -> str:
        return f"PLANNERS({', '.join(_entries())})"


#: Planner name -> planning function: the built-ins, then registered and installed plugins.
PLANNERS: Mapping[str, Callable[..., Plan]] = _PlannerView()

register_planner("beta", plan_beta, self_checked=True, source="pdfbench")
register_planner("ocp", plan_ocp, self_checked=True, source="pdfbench")
register_planner("transfer", transfer_planner, self_checked=True, source="pdfbench")


def planner_source(name: str) -> str:
    """Where a registered planner came from (``"pdfbench"`` for the built-ins).

    Parameters
    ----------
    name : str
        A key of :data:`PLANNERS`.

    Returns
    -------
    str
        ``"pdfbench"``, ``"register_planner"`` or ``"<distribution> (<module:attr>)"``.

    Raises
    ------
    InputError
        Unknown planner.
    """
    return lookup(_entries(), name, "planner").source


def planner_code(name: str) -> str:
    """What identifies a registered planner's code in a case key.

    Parameters
    ----------
    name : str
        A key of :data:`PLANNERS`.

    Returns
    -------
    str
        ``""`` for the built-ins (their code is in the package fingerprint), otherwise
        :func:`pdfbench.fingerprint.code_fingerprint` of the planner function: its
        distribution, version and source digest, so a changed plugin is a new case.

    Raises
    ------
    InputError
        Unknown planner.
    """
    entry = lookup(_entries(), name, "planner")
    return "" if entry.source == "pdfbench" else code_fingerprint(entry.fn)


def system_code(model: PDFModel) -> str:
    """What identifies a model's own code in a case key (``""`` for pdfbench's systems).

    Parameters
    ----------
    model : PDFModel
        The system.

    Returns
    -------
    str
        :func:`pdfbench.fingerprint.code_fingerprint` of its factory where that lives
        outside pdfbench, else ``""``.
    """
    fn = model.factory
    if fn is None or getattr(fn, "__module__", "").startswith("pdfbench."):
        return ""
    return code_fingerprint(fn)


def _build_step(model: PDFModel) -> ca.Function:
    """One RK4 step of the full model (6) with u given at the step's start, middle and end."""
    x, h = ca.SX.sym("x", 4), ca.SX.sym("h")
    u0, um, u1 = ca.SX.sym("u0"), ca.SX.sym("um"), ca.SX.sym("u1")

    def f(xx, s):  # u by the quadratic through the three samples: exact at RK4's stages
        u = u0 * (1 - s) * (1 - 2 * s) + um * 4 * s * (1 - s) + u1 * s * (2 * s - 1)
        return h * model.rhs(xx, u)

    step = ca.Function("step", [x, u0, um, u1, h], [rk4_step(f, x, 0.0, 1.0)])
    return step


def _build_sim(model: PDFModel, steps: int) -> ca.Function:
    step = compiled(model, _build_step)
    return step.mapaccum(steps)


def _simulate(model: PDFModel, plan: Plan, steps: int) -> tuple[np.ndarray, float]:
    t = np.linspace(0.0, plan.T, 2 * steps + 1)
    x, u = plan.sample(t)
    u = np.asarray(u, dtype=float).ravel()
    if u.shape != t.shape or not np.all(np.isfinite(u)):
        return np.full(4, math.nan), math.nan
    X = compiled(model, _build_sim, steps)(
        np.zeros(4), u[0:-1:2], u[1::2], u[2::2], np.full(steps, plan.T / steps)
    )
    w = np.ones(t.size)  # Simpson weights on the 2 * steps intervals
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    J = 0.5 * float(w @ u**2) * (t[1] - t[0]) / 3.0
    return X[:, -1].full().ravel(), J


def verify_plan(
    model: PDFModel,
    plan: Plan,
    *,
    steps: int = 250,
    shift: float | None = None,
    T: float | None = None,
    tol: float = 1e-6,
    cost_tol: float = 1e-6,
) -> Plan:
    """The independent check of a plan: re-simulate the full model (6) under its ``u(t)``.

    The plan's auxiliary input ``u = q_b''`` is sampled at the stages of classical RK4
    (start, middle and end of each of ``steps`` equal steps) and the full nonlinear model is
    integrated from rest, as the built-in planners' own check does; a failed check is
    repeated with 4x the steps, up to 4000, so that the check's own discretisation never
    fails a good plan. The cost is recomputed from the same samples (Simpson's rule).

    Parameters
    ----------
    model : PDFModel
        The system the plan is for.
    plan : Plan
        Any plan; one with ``success=False`` is returned unchanged.
    steps : int, default 250
        RK4 steps of the first attempt (10 .. 4000).
    shift : float, optional
        The requested shift (default the plan's own ``shift``): the target.
    T : float, optional
        The requested duration (default the plan's own ``T``).
    tol : float, default 1e-6
        Passed if ``max|x_sim(T) - (shift, 0, 0, 0)| <= tol * max(1, |shift|)``.
    cost_tol : float, default 1e-6
        Passed only if the plan's ``J`` agrees with the recomputed cost within
        ``cost_tol * max(J, 1e-12)``.

    Returns
    -------
    Plan
        The plan with ``residual`` from this simulation and ``check_time_s`` increased by
        the check's time; on a miss, ``success=False`` and a message with the residual.

    Raises
    ------
    InputError
        ``plan`` is not a Plan, or bad ``steps`` or tolerances.
    """
    pdf_model(model)
    if not isinstance(plan, Plan):
        raise InputError(f"plan must be a pdfbench Plan, got {type(plan).__name__}")
    steps = integer(steps, "steps", 10, 4000)
    shift = None if shift is None else real(shift, "shift")
    T = None if T is None else positive(T, "T")
    tol = positive(tol, "tol")
    cost_tol = positive(cost_tol, "cost_tol")
    if not plan.success:
        return plan
    t0 = time.perf_counter()
    why = None
    if plan.trajectory is None:
        why = "it claims success but has no trajectory"
    elif plan.system != model.name or dict(plan.params) != dict(model.params):
        why = f"it was computed for {plan.system} {dict(plan.params)}, not this model"
    residual = np.full(4, math.nan)
    if why is None:
        target = np.array([plan.shift if shift is None else shift, 0.0, 0.0, 0.0])
        lim = tol * max(1.0, abs(target[0]))
        while True:
            xT, J = _simulate(model, plan, steps)
            residual = xT - target
            miss = float(np.max(np.abs(residual)))
            hit = bool(np.all(np.isfinite(residual)) and miss <= lim)
            same = bool(abs(J - plan.J) <= cost_tol * max(abs(J), 1e-12))
            if (hit and same) or steps >= 4000:
                break
            steps = min(4 * steps, 4000)
        if not hit:
            why = f"the independent simulation misses the target by {miss:.3g} > {lim:.3g}"
        elif not same:
            why = f"its cost J = {plan.J:.10g} differs from the simulated input's {J:.10g}"
    if why is None and T is not None and not math.isclose(plan.T, T, rel_tol=1e-12):
        why = f"it lasts T = {plan.T:g} s, not the requested {T:g} s"
    dt = time.perf_counter() - t0
    if why is None:
        return dataclasses.replace(plan, residual=residual, check_time_s=plan.check_time_s + dt)
    return dataclasses.replace(
        plan,
        success=False,
        message=f"{plan.planner} plan fails the independent check: {why}",
        status="check failed",
        residual=residual,
        check_time_s=plan.check_time_s + dt,
    )


def run_planner(
    name: str,
    model: PDFModel,
    shift: float,
    T: float,
    *,
    qb_bound: float | None = None,
    verbose: bool = False,
) -> Plan:
    """Run a registered planner with the options every planner shares.

    Parameters
    ----------
    name : str
        A key of :data:`PLANNERS`.
    model : PDFModel
        The system.
    shift : float
        Desired fiber shift.
    T : float
        Duration [s].
    qb_bound : float, optional
        Bound on |q_b| [rad].
    verbose : bool, default False
        Show the solver's log (on stderr).

    Returns
    -------
    Plan
        The planner's plan, verified by the independent check (or a failed one). A planner
        that returns something other than a Plan gives a failed Plan saying so.

    Raises
    ------
    ValueError
        Unknown planner name, or bad arguments.
    """
    entry = lookup(_entries(), name, "planner")
    plan = entry.fn(model, shift, T, qb_bound=qb_bound, verbose=verbose)
    if not isinstance(plan, Plan):
        return Plan.failed(
            message=f"planner {name!r} returned {type(plan).__name__}, not a pdfbench Plan",
            status="not a plan",
            planner=name,
            model=model,
            shift=float(shift),
            T=float(T),
            q_max=None,
            solve_time_s=math.nan,
            iterations=0,
            n_grid=0,
            discretisation="",
        )
    if entry.self_checked:
        return plan
    return verify_plan(model, plan, shift=float(shift), T=float(T))
