"""Benchmark harness: sweep the desired shift, solve with each planner, tabulate J and runtime.

Every case (one planner, one shift, one configuration) lives in a transactional SQLite
store, :class:`~pdfbench.harness.store.Store`, one file per output folder
(``<folder>/pdfbench-store.sqlite``). A case is keyed by its whole configuration, so
changing T, the model parameters, the planners, their options or the shift grid
computes only what is missing and keeps everything computed before; ``resume=True``
is a query of that store. Finished cases are committed one by one (a killed sweep loses
only the cases it was computing), concurrent sweeps into one store share the work
through claims and never compute a case twice, and the CSV written at the end is a view
of the store, replaced atomically.

With ``folder=`` the CSV is named by the sweep's whole configuration,
``sweep_<system>_<hash>.csv`` (:func:`sweep_file`; the configuration itself is written
beside it as ``sweep_<system>_<hash>.json``): another sweep into the same folder (other
planners, grid, T, parameters, repeat or options) writes its own file and never replaces
this one, while the same configuration run again, resumed, or run by two processes at
once, writes the same file (the pdfbench version is not part of the name: after an
upgrade the same configuration rewrites its file with the recomputed rows).
"""

from __future__ import annotations

import concurrent.futures as cf
import functools
import inspect
import json
import math
import os
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pandas as pd

from ..models import PDFModel, make
from ..planning import PLANNERS, run_planner
from ..planning.registry import (
    error_message,
    planner_code,
    planner_exit_message,
    system_code,
)
from ..validation import InputError, InputTypeError, lookup
from .engine import InterruptFlag, compute_cases, slots, user_interrupt
from .executors import CaseTimeout, SerialExecutor, check_timeout
from .executors import executor as make_executor
from .files import write_atomic, write_csv
from .progress import counter
from .store import (
    MEASURED,
    STORE_NAME,
    Store,
    canonical_json,
    canonical_value,
    case_key,
    case_version,
    is_retried,
)

__all__ = [
    "sweep",
    "COLUMNS",
    "DEFAULT_REPEAT",
    "solve_row",
    "case_config",
    "planner_options",
    "sweep_config",
    "sweep_file",
    "CONFIG_DIGITS",
]

#: Timed repetitions per planner (the median is reported): cheap plans get more.
DEFAULT_REPEAT = MappingProxyType({"beta": 21, "ocp": 3})

#: Columns of a sweep table, in order.
COLUMNS = (
    "system",
    "planner",
    "shift",
    "T",
    "success",
    "message",
    "status",
    "J",
    "q_max",
    "solve_time_s",
    "total_time_s",
    "repeat",
    "iterations",
    "n_grid",
    "residual_norm",
    "qb_peak",
    "input_peak",
    "qb_diff_rad",
    "params",
)

#: Hexadecimal digits of the configuration hash in a sweep file's name (48 bits).
CONFIG_DIGITS = 12

#: Options left out of a case's key while they have these defaults: they leave the planner
#: as it was before they existed, so cases stored before then are still found.
_UNKEYED_DEFAULTS = MappingProxyType({"solver_options": None})

_SAMPLES = 1001  # time grid on which the planners' base motions are compared
_SHIFT_DIGITS = 12  # shifts equal to this many significant digits are the same case


def solve_row(
    model: PDFModel, shift: float, T: float, planners: Sequence[str], repeat, qb_bound=None
) -> list[dict]:
    """Solve one shift with every planner.

    Parameters
    ----------
    model : PDFModel
        The system.
    shift : float
        Desired fiber shift.
    T : float
        Duration [s].
    planners : sequence of str
        Names from :data:`pdfbench.PLANNERS`.
    repeat : Mapping[str, int]
        Timed solves per planner (1 if missing); the median time is reported and the
        first plan is kept for the other columns.
    qb_bound : float, optional
        Bound on |q_b| [rad] for every planner.

    Returns
    -------
    list of dict
        One row per planner, keys :data:`COLUMNS`. ``qb_diff_rad`` is the largest
        difference of q_b(t) on a 1001-point grid between the row's plan and the first
        planner's (on the first planner's row, the second's); NaN if either has no
        trajectory.
    """
    planners = tuple(planners)
    rows, samples = [], []
    for name in planners:
        row, qb = _solve_case(model, name, shift, T, int(repeat.get(name, 1)), qb_bound)
        rows.append(row)
        samples.append(qb)
    by_name = dict(zip(planners, samples, strict=True))
    for name, r in zip(planners, rows, strict=True):
        r["qb_diff_rad"] = _qb_diff(by_name[name], by_name.get(_compared_with(planners, name)))
    return rows


def _compared_with(planners: Sequence[str], name: str) -> str | None:
    """The planner whose q_b a row of ``name`` is compared with: the first planner, and
    for the first the second (None with one planner)."""
    if len(planners) < 2:
        return None
    return planners[1] if name == planners[0] else planners[0]


def _qb_diff(a: np.ndarray | None, b: np.ndarray | None) -> float:
    """``max|a - b|`` of two q_b samples, NaN if either plan has none."""
    if a is None or b is None:
        return math.nan
    return float(np.max(np.abs(a - b)))


def _check(stop: InterruptFlag | None) -> None:
    if stop is not None:  # the solve may have been cut short: keep nothing
        stop.check()


def _solve_case(model, name, shift, T, n, qb_bound, stop=None):
    """(row, q_b samples or None) of one planner on one shift; see :func:`solve_row`."""
    t0 = time.perf_counter()
    first = run_planner(name, model, shift, T, qb_bound=qb_bound)
    totals = [time.perf_counter() - t0]
    times = [first.solve_time_s]
    for _ in range(n - 1):
        _check(stop)  # Ctrl-C acts after the current solve, not after the whole case
        t0 = time.perf_counter()
        times.append(run_planner(name, model, shift, T, qb_bound=qb_bound).solve_time_s)
        totals.append(time.perf_counter() - t0)
    _check(stop)
    qb = None
    if first.trajectory is not None:
        qb = first.sample(np.linspace(0.0, T, _SAMPLES))[0][:, 2]
    row = _row(model, first, statistics.median(times), n)
    # End to end: the whole verified call, as a user pays it (the first includes any build).
    row["total_time_s"] = statistics.median(totals[1:] if n > 1 else totals)
    return row, qb


def _row(model: PDFModel, plan, median_time: float, repeat: int) -> dict:
    return {
        "system": model.name,
        "planner": plan.planner,
        "shift": plan.shift,
        "T": plan.T,
        "success": plan.success,
        "message": plan.message,
        "status": plan.status,
        "J": plan.J,
        "q_max": math.nan if plan.q_max is None else plan.q_max,
        "solve_time_s": median_time,
        "total_time_s": math.nan,
        "repeat": repeat,
        "iterations": plan.iterations,
        "n_grid": plan.n_grid,
        "residual_norm": plan.residual_norm,
        "qb_peak": plan.qb_peak,
        "input_peak": plan.input_peak,
        "qb_diff_rad": math.nan,
        "params": json.dumps(dict(model.params), sort_keys=True),
    }


def _safe_case(model, name, shift, T, n, qb_bound, stop=None):
    try:
        return _solve_case(model, name, shift, T, n, qb_bound, stop)
    except Exception as e:  # noqa: BLE001 - a sweep never stops on one case
        message = error_message(e)
    except SystemExit as e:  # a planner's exit is not the program's
        message = planner_exit_message(e)
    except KeyboardInterrupt:
        if user_interrupt():
            raise
        message = "planner raised KeyboardInterrupt"
    return _failed_row(model.name, dict(model.params), name, shift, T, n, message, "error")


def _failed_row(system, params, name, shift, T, n, message, status):
    """(row, None) of a case that has no plan: it raised, timed out or crashed."""
    row = {
        **dict.fromkeys(COLUMNS, math.nan),
        "system": system,
        "planner": name,
        "shift": shift,
        "T": T,
        "success": False,
        "message": message,
        "status": status,
        "repeat": n,
        "params": json.dumps(dict(params), sort_keys=True),
    }
    return row, None


def planner_options(name: str, qb_bound: float | None = None) -> dict:
    """Every option a sweep's planner runs with: part of each case's key.

    Parameters
    ----------
    name : str
        A key of :data:`pdfbench.PLANNERS`.
    qb_bound : float, optional
        The bound on |q_b| the sweep passes.

    Returns
    -------
    dict
        The planner function's keyword-only options with their defaults (grid sizes,
        tolerances, ...; ``verbose`` left out, and ``solver_options`` while it is None),
        ``qb_bound`` set to the sweep's.
    """
    opts = {}
    for p in inspect.signature(PLANNERS[name]).parameters.values():
        if p.name in _UNKEYED_DEFAULTS and p.default is _UNKEYED_DEFAULTS[p.name]:
            continue
        if p.kind is p.KEYWORD_ONLY and p.name != "verbose":
            opts[p.name] = canonical_value(p.default)
    opts["qb_bound"] = None if qb_bound is None else float(qb_bound)
    return opts


def case_config(
    model: PDFModel, planner: str, shift: float, T: float, repeat: int, qb_bound=None
) -> dict:
    """The whole configuration of one case, whose canonical JSON is its key.

    Parameters
    ----------
    model : PDFModel
        The system; its name and every parameter enter the key.
    planner : str
        Planner name.
    shift : float
        Desired fiber shift, rounded to 12 significant digits (so that equal points of
        two grids computed differently are one case).
    T : float
        Duration [s].
    repeat : int
        Timed solves of the case.
    qb_bound : float, optional
        Bound on |q_b| [rad].

    Returns
    -------
    dict
        Keys ``system``, ``params``, ``T``, ``planner``, ``options``
        (:func:`planner_options`), ``repeat``, ``shift``, ``version``
        (:func:`~pdfbench.harness.store.case_version`) and ``code`` (a plugin planner's
        and plugin system's code, :func:`~pdfbench.planning.registry.planner_code`).
    """
    return {
        "system": model.name,
        "params": {k: float(v) for k, v in model.params.items()},
        "T": float(T),
        "planner": planner,
        "options": planner_options(planner, qb_bound),
        "repeat": int(repeat),
        "shift": _rounded(shift),
        "version": case_version(),
        "code": {"planner": planner_code(planner), "system": system_code(model)},
    }


def _rounded(shift: float) -> float:
    """A shift as cases key it: 12 significant digits, no negative zero."""
    return float(f"{float(shift):.{_SHIFT_DIGITS}g}") + 0.0


def sweep_config(
    model: PDFModel,
    shifts: Sequence[float],
    *,
    T: float = 10.0,
    planners: Sequence[str] = ("beta", "ocp"),
    repeat: dict | None = None,
    qb_bound: float | None = None,
) -> dict:
    """The whole configuration of a sweep, whose hash names its CSV (:func:`sweep_file`).

    Parameters
    ----------
    model : PDFModel
        The system; its name and every parameter enter the configuration.
    shifts : sequence of float
        The grid; as a set of shifts rounded as cases round them (order and repeated
        values do not matter).
    T : float, default 10.0
        Duration [s].
    planners : sequence of str, default ("beta", "ocp")
        In order (``qb_diff_rad`` compares each with the first, the first with the second).
    repeat : dict, optional
        Timed repetitions per planner; defaults to :data:`DEFAULT_REPEAT` (1 if missing).
    qb_bound : float, optional
        Bound on |q_b| [rad].

    Returns
    -------
    dict
        Keys ``system``, ``params``, ``T``, ``planners``, ``shifts`` (sorted, distinct),
        ``repeat`` and ``options`` (per planner, :func:`planner_options`) and
        ``qb_bound``.
    """
    planners = [str(p) for p in planners]
    rep = dict(DEFAULT_REPEAT if repeat is None else repeat)
    return {
        "system": model.name,
        "params": {k: float(v) for k, v in model.params.items()},
        "T": float(T),
        "planners": planners,
        "shifts": sorted({_rounded(x) for x in shifts}),
        "repeat": {p: int(rep.get(p, 1)) for p in planners},
        "options": {p: planner_options(p, qb_bound) for p in planners},
        "qb_bound": None if qb_bound is None else float(qb_bound),
    }


def sweep_file(folder: str | os.PathLike, model: PDFModel, shifts: Sequence[float], **kw) -> Path:
    """``<folder>/sweep_<system>_<hash>.csv``, the CSV of one sweep configuration.

    Parameters
    ----------
    folder : path
        The output folder.
    model : PDFModel
        The system.
    shifts : sequence of float
        The grid.
    **kw
        ``T``, ``planners``, ``repeat``, ``qb_bound`` as :func:`sweep_config` takes them.

    Returns
    -------
    pathlib.Path
        The file; ``<hash>`` is the first :data:`CONFIG_DIGITS` hexadecimal digits of the
        SHA-256 of the configuration's canonical JSON.
    """
    return _config_file(folder, model.name, sweep_config(model, shifts, **kw))


def _config_file(folder: str | os.PathLike, system: str, config: dict) -> Path:
    return Path(folder) / f"sweep_{system}_{case_key(config)[:CONFIG_DIGITS]}.csv"


@dataclass(frozen=True)
class _Case:
    shift: float  # as requested
    planner: str
    repeat: int
    config: dict
    key: str


def _worker(args):
    system, params, planner, shift, T, n, qb_bound = args
    return _safe_case(_model_cache(system, params), planner, shift, T, n, qb_bound)


def _model_cache(system: str, params: dict) -> PDFModel:
    return _model_of(system, tuple(sorted(params.items())))


@functools.lru_cache(maxsize=256)
def _model_of(system: str, params: tuple) -> PDFModel:
    # Bounded: a model is a cheap binding of its system's shared functions.
    return make(system, **dict(params))


def sweep(
    model: PDFModel,
    shifts: Sequence[float],
    *,
    T: float = 10.0,
    planners: Sequence[str] = ("beta", "ocp"),
    repeat: dict | None = None,
    qb_bound: float | None = None,
    out: str | os.PathLike | None = None,
    resume: bool = False,
    workers: int = 1,
    scheduler: str | os.PathLike | None = None,
    executor: cf.Executor | None = None,
    progress: bool = True,
    store: str | os.PathLike | None = None,
    timeout: float | None = None,
    retry_failed: bool = False,
    folder: str | os.PathLike | None = None,
):
    """Solve every shift with every planner, through the store of the output folder.

    Parameters
    ----------
    model : PDFModel
        A registered system (workers rebuild it by name and parameters).
    shifts : sequence of float, shape (n,)
        Desired fiber shifts (repeated values are solved once).
    T : float
        Duration [s].
    planners : sequence of str
        Distinct names from :data:`pdfbench.PLANNERS`.
    repeat : dict, optional
        Timed repetitions per planner; defaults to :data:`DEFAULT_REPEAT`.
    qb_bound : float, optional
        Bound on |q_b| [rad] for every planner.
    out : path, optional
        CSV export of this sweep's rows, written at the end (atomically, through a
        temporary file of a unique name), whatever the configuration: a later sweep
        with the same ``out`` replaces it (use ``folder`` to keep one file per
        configuration). The store defaults to ``<folder of out>/pdfbench-store.sqlite``.
    resume : bool
        Take the cases already in the store as they are and compute only the missing
        ones. Otherwise every case of this configuration is computed again (replacing
        its stored row; other configurations are kept). Either way, a case that a
        concurrent sweep is computing is waited for, not computed twice. Resuming keeps
        failed rows too (errors, timeouts, crashes); see ``retry_failed``.
    workers : int
        Processes. Timings taken in parallel share the cores; use 1 for honest timing.
        Workers compute; this process claims the cases and writes the store. Ignored
        with ``scheduler`` or ``executor``.
    scheduler : str or path, optional
        A Dask scheduler address (``tcp://HOST:PORT``) or scheduler file: the cases run
        on that cluster (:func:`~pdfbench.harness.executors.executor`).
    executor : concurrent.futures.Executor, optional
        Run the cases on this executor (left running) instead of making one.
    progress : bool
        Show a progress bar on stderr (it appears only if the sweep takes over a second).
    store : path, optional
        The store file, instead of the one beside ``out``. Without ``out`` and
        ``store`` the sweep uses a store in memory and keeps nothing.
    timeout : float, optional
        Seconds each case (one planner at one shift, all its timed repetitions) may
        run. A case past it is killed and stored as failed, status ``"timeout"``,
        message ``"timed out after S s"``. With a limit the cases never run in this
        process: ``workers=1`` runs them in one spawned worker process
        (:class:`~pdfbench.harness.executors.IsolatedPool`), on Dask each runs in a
        child process of its worker. Not with ``executor`` (give it its own limit).
    retry_failed : bool, default False
        With ``resume``, compute again the stored cases whose status is an error, a
        timeout or a crash (:data:`~pdfbench.harness.store.FAILED_STATUSES`), e.g. after
        fixing a planner; the other stored cases are kept.
    folder : path, optional
        Output folder (created if missing; not with ``out``): the CSV is
        :func:`sweep_file`, ``<folder>/sweep_<system>_<hash>.csv``, keyed by the sweep's
        configuration (:func:`sweep_config`, written beside it as the ``.json`` of the
        same name), so a sweep of another configuration never replaces it, and the same
        configuration run again or resumed rewrites it with its rows. The store
        defaults to ``<folder>/pdfbench-store.sqlite``.

    Returns
    -------
    pandas.DataFrame
        One row per (planner, shift) of this configuration, columns :data:`COLUMNS`,
        sorted by planner and shift. ``qb_diff_rad`` compares each planner with the first
        (the first with the second).
        ``attrs["csv"]`` is the path of the CSV written (absent if none).
        A case whose worker process died (a segfault) is a failed row, status
        ``"crashed"``, message ``"worker died: SIGSEGV while computing planner P at
        shift S"``; the pool replaces the process and every other case is computed.

    Raises
    ------
    ValueError
        Bad arguments, or a store file that is damaged, not a pdfbench store or of
        another store format (one line naming the file).
    KeyboardInterrupt
        Ctrl-C: raised after the solve in progress (at most about a second later: a
        case still running is interrupted, a worker process killed); the interrupted
        case is not stored.
    ExecutorLost
        The Dask scheduler was lost (one line); the committed rows stay in the store.
    """
    planners = tuple(planners)
    _check_planners(planners)
    _check_running(workers, executor)
    timeout = check_timeout(timeout)
    if timeout is not None and executor is not None:
        raise InputError(
            "timeout applies to the executor the sweep makes; give your executor its own "
            "(pdfbench.harness.executors.executor(..., timeout=...))"
        )
    shifts = [float(s) for s in shifts]
    if not shifts or not all(math.isfinite(s) for s in shifts):
        raise InputError("shifts must be a non-empty sequence of finite numbers")
    rep = dict(DEFAULT_REPEAT if repeat is None else repeat)
    counts = {p: rep.get(p, 1) for p in planners}
    for p, n in counts.items():
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InputError(f"repeat of {p!r} must be a positive integer, got {n!r}")
    config = None
    if folder is not None:
        config = sweep_config(
            model, shifts, T=T, planners=planners, repeat=counts, qb_bound=qb_bound
        )
    out_path, store = _outputs(out, folder, store, resume, model, config)
    cases = _cases(model, shifts, planners, counts, T, qb_bound)
    with Store(store) as st:
        fresh_after = None if resume else time.time()
        retry_before = time.time() if retry_failed else None
        have = st.results(c.key for c in cases)
        todo = [c for c in cases if not _fresh(have.get(c.key), fresh_after, retry_before)]
        ex = executor
        if ex is None:  # one case runs here: a pool would only cost its start-up
            ex = make_executor(workers if len(todo) > 1 else 1, scheduler, timeout=timeout)
        bar = counter(len(todo), f"sweep {model.name}", enabled=progress and bool(todo))
        try:
            with InterruptFlag() as stop:
                _compute(st, ex, model, todo, T, qb_bound, (fresh_after, retry_before), stop, bar)
        finally:
            bar.close()
            if executor is None:
                ex.shutdown(wait=False, cancel_futures=True)
        results = st.results(c.key for c in cases)
    df = _frame(model, cases, results, planners, T)
    if out_path is not None:
        _write(out_path, df, config)
        df.attrs["csv"] = str(out_path)
    return df


def _check_planners(planners: tuple) -> None:
    if not planners:
        raise InputError("at least one planner is needed")
    for p in planners:
        lookup(PLANNERS, p, "planner")
    dup = [p for i, p in enumerate(planners) if p in planners[:i]]
    if dup:
        raise InputError(f"planner {dup[0]!r} is given twice")


def _check_running(workers, executor) -> None:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers must be a positive integer, got {workers!r}")
    if executor is not None and not isinstance(executor, cf.Executor):
        raise InputTypeError(
            f"executor must be a concurrent.futures.Executor, got {type(executor).__name__}"
        )


def _outputs(out, folder, store, resume, model, config) -> tuple[Path | None, object]:
    """(CSV path or None, store) from ``out`` / ``folder`` / ``store``, checked."""
    out_path = None
    if out is not None and folder is not None:
        raise InputError("give out (a CSV file) or folder (one file per configuration), not both")
    if folder is not None:
        if str(folder) == "" or Path(folder).is_file():
            raise InputError(f"folder must be a folder path, got {str(folder)!r}")
        out_path = _config_file(folder, model.name, config)
    elif out is not None:
        if str(out) == "":
            raise InputError("out must be a file path, got ''")
        out_path = Path(out)
        if out_path.is_dir():
            raise InputError(f"out must be a CSV file path, got the directory {out_path}")
    if store is None:
        store = out_path.parent / STORE_NAME if out_path is not None else ":memory:"
    elif str(store) == "":
        raise InputError("store must be a file path, got ''")
    if resume and out_path is not None:
        journal = out_path.with_suffix(".partial.csv")
        if journal.exists():
            raise InputError(
                f"{journal}: journal of an older pdfbench sweep, which cannot be resumed (its "
                "rows lack T, parameters and options); delete it or move it away"
            )
    return out_path, store


def _cases(model, shifts, planners, counts, T, qb_bound) -> list[_Case]:
    """One case per distinct (shift, planner), in the order given."""
    cases, seen = [], set()
    for s in shifts:
        for p in planners:
            config = case_config(model, p, s, T, int(counts[p]), qb_bound)
            key = case_key(config)
            if key not in seen:
                seen.add(key)
                cases.append(_Case(s, p, int(counts[p]), config, key))
    return cases


def _write(path: Path, df: pd.DataFrame, config: dict | None) -> None:
    """The CSV (and, for a configuration-keyed file, its configuration as JSON)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if config is not None:
        write_atomic(path.with_suffix(".json"), canonical_json(config) + "\n")
    write_csv(path, df)


def _fresh(result: dict | None, fresh_after: float | None, retry_before=None) -> bool:
    if result is None or is_retried(result["status"], result["finished_at"], retry_before):
        return False
    return fresh_after is None or result["finished_at"] >= fresh_after


def _compute(st: Store, ex, model, todo, T, qb_bound, when, stop, bar) -> None:
    """Claim, compute and store every case of ``todo`` (or see another process do it)."""
    fresh_after, retry_before = when

    def on_failure(c, e):  # the case timed out or its process died
        if isinstance(e, CaseTimeout):
            message, status = str(e), "timeout"
        else:
            message = f"{e} while computing planner {c.planner} at shift {c.shift:g}"
            status = "crashed"
        row = _failed_row(model.name, dict(model.params), c.planner, c.shift, T, c.repeat, "", "")
        row[0].update(message=message, status=status)
        return row

    if isinstance(ex, SerialExecutor):  # in-process: any model object; Ctrl-C between solves

        def submit(ex, c):
            return ex.submit(_safe_case, model, c.planner, c.shift, T, c.repeat, qb_bound, stop)
    else:  # workers rebuild the model from its name and parameters

        def submit(ex, c):
            args = (model.name, dict(model.params), c.planner, c.shift, T, c.repeat, qb_bound)
            return ex.submit(_worker, args)

    compute_cases(
        st,
        ex,
        todo,
        submit=submit,
        commit=lambda c, r: st.finish(c.key, c.config, *r),
        fresh_after=fresh_after,
        in_flight=slots(ex, 1),  # one case per worker: queued cases would share its timing
        bar=bar,
        stop=stop,
        on_failure=on_failure,
        retry_before=retry_before,
    )


def _frame(model, cases, results, planners, T) -> pd.DataFrame:
    rows, samples = [], {}
    for c in cases:
        r = results.get(c.key)
        if r is None:  # every case was claimed, waited for or computed
            raise RuntimeError(f"case {c.planner} shift {c.shift!r} is missing from the store")
        rows.append(
            {
                "system": model.name,
                "planner": c.planner,
                "shift": c.shift,
                "T": float(T),
                **{k: r[k] for k in MEASURED},
                "qb_diff_rad": math.nan,
            }
        )
        samples[(c.shift, c.planner)] = r["qb_samples"]
    for row in rows:
        ref = _compared_with(planners, row["planner"])
        other = None if ref is None else samples[(row["shift"], ref)]
        row["qb_diff_rad"] = _qb_diff(samples[(row["shift"], row["planner"])], other)
    df = pd.DataFrame(rows, columns=list(COLUMNS))
    return df.sort_values(["planner", "shift"], kind="stable").reset_index(drop=True)
