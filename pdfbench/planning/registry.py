"""Registry of planners and the planner protocol.

The planner protocol
--------------------
A planner is a :class:`~pdfbench.planning.core.Method` (registered as a
:class:`MethodPlanner`: its plans are those of :func:`~pdfbench.planning.core.solve`) or
a callable ``fn(model, shift, T, *, qb_bound, verbose) -> Plan``:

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
check. The built-in planners run their own and are registered with ``self_checked=True``;
every other planner's plan is checked by :func:`pdfbench.planning.verifier.verify`, the
one verifier of :func:`~pdfbench.planning.core.solve`: the full nonlinear model (6)
replayed segment by segment under the plan's ``u(t)``, its ends, its cost, and the
``qb_bound`` it was given on a dense grid. A plan that fails is reported with
``success=False`` and the reason in its message.

Registration: :func:`register_planner` in code, or the entry-point group
``pdfbench.planners`` of an installed package (name -> planner function), loaded once, on
the first lookup. A plugin that fails to load is ignored; one warning line on stderr
names it (and why) only when it is asked for by name or the registry is listed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import math
import operator
import pickle
import sys
import threading
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from importlib.metadata import entry_points

import numpy as np

from ..fingerprint import code_fingerprint
from ..models import PDFModel, pdf_model
from ..validation import InputError, InputTypeError, boolean, lookup, positive, real
from .beta import plan_beta
from .core import Method, checked_safely, failed_plan, malformed, raised, solve
from .ocp import plan_ocp
from .plan import Plan, with_bounds
from .problem import Problem
from .status import NOT_A_PLAN
from .transfer import transfer_planner
from .verifier import Check, judged, verify

__all__ = [
    "PLANNERS",
    "MethodPlanner",
    "SHARED_OPTIONS",
    "PLANNER_GROUP",
    "register_planner",
    "planner_source",
    "planner_code",
    "system_code",
    "run_planner",
    "PlannerError",
    "error_message",
    "planner_exit_message",
    "verify_plan",
    "load_entry_points",
    "broken_plugins",
    "warn_broken",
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


_DONE: set[str] = set()  # entry-point groups whose loading has finished
_LOAD_LOCK = threading.RLock()  # threads (a Dask worker's) wait for the first load
_BROKEN: dict[str, dict[str, str]] = {}  # group -> plugin name -> why it was ignored
_WARNED: set[tuple[str, str]] = set()  # (group, name) already warned about


def load_entry_points(group: str, register: Callable[[str, object, str], None]) -> None:
    """Load every entry point of ``group`` once, through ``register(name, obj, source)``.

    A plugin that cannot be imported, or that ``register`` refuses, is ignored and
    remembered (:func:`broken_plugins`); it never stops the program and adds nothing to
    stderr until it is used: :func:`warn_broken` prints one line for it when a command
    asks for that plugin by name or lists the registry.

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
    if group in _DONE:
        return
    with _LOAD_LOCK:  # another thread may be loading: wait for it, never see half
        if group in _LOADED:  # loaded, or being loaded by this thread (a plugin's import)
            return
        _LOADED.add(group)  # first, so that a plugin importing pdfbench cannot recurse
        try:
            _load(group, register)
        finally:
            _DONE.add(group)


def _load(group: str, register: Callable[[str, object, str], None]) -> None:
    for ep in entry_points(group=group):
        dist = getattr(ep.dist, "name", None) or "?"
        source = f"{dist} ({ep.value})"
        try:
            register(ep.name, ep.load(), source)
        except Exception as e:  # a broken plugin must not break pdfbench
            why = " ".join(str(e).split()) or type(e).__name__
            broken = _BROKEN.setdefault(group, {})
            broken[ep.name] = f"{ep.name!r} from {source}: {type(e).__name__}: {why}"


def broken_plugins(group: str) -> dict[str, str]:
    """The plugins of ``group`` that failed to load, and why.

    Parameters
    ----------
    group : str
        Entry-point group (loaded already, or nothing is known yet).

    Returns
    -------
    dict
        Plugin name -> ``"'name' from dist (module:attr): Error: why"``.
    """
    return dict(_BROKEN.get(group, {}))


def warn_broken(group: str, name: str | None = None) -> None:
    """Print one warning line on stderr about broken plugins of ``group``, once each.

    Parameters
    ----------
    group : str
        Entry-point group.
    name : str, optional
        Only this plugin (a command asked for it); None: every broken one (the registry
        is listed), all in one line.

    Returns
    -------
    None
    """
    broken = _BROKEN.get(group, {})
    names = [n for n in broken if name is None or n == name]
    names = [n for n in names if (group, n) not in _WARNED]
    if not names:
        return
    _WARNED.update((group, n) for n in names)
    what = "plugin" if len(names) == 1 else "plugins"
    print(
        f"pdfbench: warning: ignoring broken {group} {what}: "
        + "; ".join(broken[n] for n in names),
        file=sys.stderr,
    )


def _name(name: object, what: str) -> str:
    if not isinstance(name, str) or not name or not set(name) <= _NAME_CHARS:
        raise InputError(
            f"{what} name must be a non-empty string of a-z, 0-9, '_' and '-', got {name!r}"
        )
    return name


class MethodPlanner:
    """A :class:`~pdfbench.planning.core.Method` as a registered planner function.

    ``planner(model, shift, T, qb_bound=..., verbose=...)`` is
    ``solve(Problem(model, T, shift=shift, qb_bound=qb_bound), method)``: the method's plan,
    verified by the one verifier, carrying the registered name. ``verbose`` is accepted
    as every planner's shared option; a method has no log of its own to show.

    Parameters
    ----------
    name : str
        The registered name.
    method : Method
        The method (``name``, ``supports(problem)`` and ``solve(problem)``).
    """

    def __init__(self, name: str, method: Method) -> None:
        self.name, self.method = name, method

    def __call__(
        self, model: PDFModel, shift: float, T: float, *, qb_bound=None, verbose=False
    ) -> Plan:
        boolean(verbose, "verbose")
        plan = solve(Problem(model, T, shift=shift, qb_bound=qb_bound), self.method)
        return plan if plan.planner == self.name else dataclasses.replace(plan, planner=self.name)

    def code(self) -> str:
        """The method's code and configuration, for case keys.

        Returns
        -------
        str
            ``code_fingerprint`` of the method's class, and the SHA-256 of the pickled
            method (its configuration; a ShapeBasis pickles its shapes as a CasADi
            Function), or of its ``repr`` where it does not pickle.
        """
        try:
            blob = pickle.dumps(self.method, protocol=4)
        except Exception:  # noqa: BLE001 - any unpicklable method: its repr identifies it
            blob = repr(self.method).encode()
        return f"{code_fingerprint(type(self.method))}:{hashlib.sha256(blob).hexdigest()[:16]}"


def _check_protocol(name: str, fn: object) -> None:
    if not callable(fn):
        raise InputError(
            f"planner {name!r} must be a Method (supports() and solve()) or a callable "
            f"fn(model, shift, T, *, qb_bound, verbose), got {type(fn).__name__}"
        )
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
    fn : callable or Method
        ``fn(model, shift, T, *, qb_bound, verbose) -> Plan``, or a
        :class:`~pdfbench.planning.core.Method` (such as a
        :class:`~pdfbench.planning.methods.ShapeBasis`): its rest-to-rest plans are
        ``solve(Problem(model, T, shift=shift, qb_bound=qb_bound), fn)``, verified there
        (:class:`~pdfbench.planning.registry.MethodPlanner`).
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
    if isinstance(fn, Method) and not callable(fn):  # solve() verifies its plans
        fn, self_checked = MethodPlanner(name, fn), True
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


def _entry(name: object) -> _Entry:
    entries = _entries()
    if isinstance(name, str) and name not in entries:
        warn_broken(PLANNER_GROUP, name)  # asked for a plugin that failed to load
    return lookup(entries, name, "planner")


class RegistryView(Mapping):
    """Read-only, live view of a registry: name -> value (plugins loaded on use).

    Parameters
    ----------
    entries : callable
        Returns the registry's dict (loading the plugins of ``group`` first).
    group : str
        The entry-point group; a name asked for but missing warns about its broken plugins.
    label : str
        The view's name in its repr.
    value : callable
        An entry -> the value the view gives for it.
    """

    def __init__(self, entries: Callable[[], dict], group: str, label: str, value) -> None:
        self._entries, self._group, self._label, self._value = entries, group, label, value

    def __getitem__(self, name: str):
        entries = self._entries()
        if isinstance(name, str) and name not in entries:
            warn_broken(self._group, name)
        return self._value(entries[name])

    def __iter__(self) -> Iterator[str]:
        entries = self._entries()
        warn_broken(self._group)  # a listing: say what is missing from it
        return iter(list(entries))

    def __len__(self) -> int:
        return len(self._entries())

    def __contains__(self, name: object) -> bool:
        entries = self._entries()
        if isinstance(name, str) and name not in entries:
            warn_broken(self._group, name)
        return name in entries

    def __repr__(self) -> str:
        entries = self._entries()
        warn_broken(self._group)
        return f"{self._label}({', '.join(entries)})"


def _not_a_plan(name: str, plan: object, model, shift, T, qb_bound) -> Plan:
    """The failed Plan of a planner that returned ``plan``, not a Plan.

    A self-checked planner's arguments were never validated here: numbers the Problem
    refuses (NaN, a negative bound) still give the failed Plan; what is not a number or
    not a model at all is the caller's error, raised as the Problem raises it.
    """
    what = f"planner {name!r} returned {type(plan).__name__}, not a pdfbench Plan"
    try:
        problem = Problem(model, T, shift=shift, qb_bound=qb_bound)
    except InputError as refused:
        try:
            numbers = float(shift), float(T), None if qb_bound is None else float(qb_bound)
            model = pdf_model(model)
        except (TypeError, ValueError):
            raise refused from None
        failed = Plan.failed(
            message=what, status=NOT_A_PLAN, planner=name, model=model, shift=numbers[0],
            T=numbers[1], q_max=None, solve_time_s=math.nan, iterations=0, n_grid=0,
            discretisation="",
        )  # fmt: skip
        return with_bounds(failed, qb_bound=numbers[2])
    return failed_plan(problem, name, NOT_A_PLAN, what, solve_time_s=math.nan)


#: Planner name -> planning function: the built-ins, then registered and installed plugins.
PLANNERS: Mapping[str, Callable[..., Plan]] = RegistryView(
    _entries, PLANNER_GROUP, "PLANNERS", operator.attrgetter("fn")
)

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
    return _entry(name).source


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
        ``pdfbench.fingerprint.code_fingerprint`` of the planner function: its
        distribution, version and source digest, so a changed plugin is a new case.

    Raises
    ------
    InputError
        Unknown planner.
    """
    entry = _entry(name)
    if entry.source == "pdfbench":
        return ""
    return entry.fn.code() if isinstance(entry.fn, MethodPlanner) else code_fingerprint(entry.fn)


def system_code(model: PDFModel) -> str:
    """What identifies a model's own code in a case key (``""`` for pdfbench's systems).

    Parameters
    ----------
    model : PDFModel
        The system.

    Returns
    -------
    str
        ``pdfbench.fingerprint.code_fingerprint`` of its factory where that lives
        outside pdfbench, else ``""``.
    """
    fn = model.factory
    if fn is None or getattr(fn, "__module__", "").startswith("pdfbench."):
        return ""
    return code_fingerprint(fn)


def verify_plan(
    model: PDFModel,
    plan: Plan,
    *,
    shift: float | None = None,
    T: float | None = None,
    qb_bound: float | None = None,
    tol: float = 1e-6,
) -> Plan:
    """The independent check of any plan (:func:`pdfbench.planning.verifier.verify`).

    The problem checked is the rest-to-rest one of ``shift`` (default the plan's own), or
    the plan's own transfer ``x0 -> xf`` when it is one and no ``shift`` is given: the full
    model (6) replayed segment by segment under the plan's ``u(t)``, its ends, its cost and
    every bound on a dense grid.

    Parameters
    ----------
    model : PDFModel
        The system the plan is for.
    plan : Plan
        Any plan; one with ``success=False`` is returned unchanged.
    shift : float, optional
        The requested shift (default the plan's own ``shift``): the target.
    T : float, optional
        The requested duration (default the plan's own ``T``).
    qb_bound : float, optional
        The bound on |q_b| [rad] the plan was asked to respect.
    tol : float, default 1e-6
        Tolerance on the states (relative to ``max(1, |xf - x0|)``) and on the cost.

    Returns
    -------
    Plan
        The plan with the check's ``residual``, peaks and ``check_time_s``; on a miss,
        ``success=False``, status ``"check failed"`` and the reason.

    Raises
    ------
    InputTypeError
        ``plan`` is not a Plan.
    InputError
        Bad ``shift``, ``T``, ``qb_bound`` or ``tol``.
    """
    pdf_model(model)
    if not isinstance(plan, Plan):
        raise InputTypeError(f"plan must be a pdfbench Plan, got {type(plan).__name__}")
    T = plan.T if T is None else positive(T, "T")
    tol = positive(tol, "tol")
    if shift is None and (np.any(plan.x0) or np.any(plan.xf[1:])):
        problem = Problem(model, T, x0=plan.x0, xf=plan.xf, cost=plan.cost, qb_bound=qb_bound)
    else:
        s = plan.shift if shift is None else real(shift, "shift")
        problem = Problem(model, T, shift=s, cost=plan.cost, qb_bound=qb_bound)
    if not plan.success:
        return plan
    return verify(problem, plan, tol=tol)


class PlannerError(RuntimeError):
    """A planner that is not pdfbench's raised (its message names the planner and the
    exception; ``__cause__`` is the exception): the planner's fault, not the caller's
    input and not pdfbench's. A sweep records it as an error row (``--retry-failed``
    computes it again); ``pdfbench plan`` reports the case as failed."""


def error_message(exc: Exception) -> str:
    """The failure message of a case whose computation raised ``exc`` (a sweep's or a
    study's error row): ``"error: "``, then the exception's type and text (a
    :class:`PlannerError` names the planner and its exception itself).

    Parameters
    ----------
    exc : Exception
        What the case raised.

    Returns
    -------
    str
    """
    return (
        f"error: {exc}" if isinstance(exc, PlannerError) else f"error: {type(exc).__name__}: {exc}"
    )


def planner_exit_message(exc: SystemExit) -> str:
    """The failure message of a case whose planner called ``sys.exit``.

    A planner's exit is not the program's: a sweep and ``pdfbench plan`` catch it and
    report the case as failed with this message.

    Parameters
    ----------
    exc : SystemExit
        What the planner raised.

    Returns
    -------
    str
        ``"planner called sys.exit(<code>)"``, the code as its ``repr``.
    """
    return f"planner called sys.exit({exc.code!r})"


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
    PlannerError
        A planner that is not pdfbench's (a function planner) raised, whatever it raised.
    """
    entry = _entry(name)
    # The built-ins validate and check themselves (on their microsecond paths); any other
    # planner's arguments are validated here, before it runs, and its plan checked after.
    if entry.self_checked:
        plan = entry.fn(model, shift, T, qb_bound=qb_bound, verbose=verbose)
        return (
            plan if isinstance(plan, Plan) else _not_a_plan(name, plan, model, shift, T, qb_bound)
        )
    problem = Problem(model, T, shift=shift, qb_bound=qb_bound)
    verbose = boolean(verbose, "verbose")
    try:
        plan = entry.fn(model, shift, T, qb_bound=qb_bound, verbose=verbose)
    except Exception as e:  # an InputError too: the arguments were valid, the planner failed
        raise PlannerError(raised(name, "solve", e)) from e
    if not isinstance(plan, Plan):
        return _not_a_plan(name, plan, model, shift, T, qb_bound)
    bad = malformed(plan)
    if bad:
        return with_bounds(
            failed_plan(problem, name, NOT_A_PLAN, f"{name}'s plan: {bad}"), **problem.bounds
        )
    plan = dataclasses.replace(plan, success=bool(plan.success), planner=name)
    if plan.success:
        found = checked_safely(problem, plan, 1e-6)
        plan = judged(plan, found) if isinstance(found, Check) else found
    return with_bounds(plan, **problem.bounds)
