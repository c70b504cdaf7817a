"""Throughput of studies on each executor: this process, local processes, Dask.

Two planning studies (light OCP plans and heavy converged optima over a grid of shifts)
run on every executor of the configuration, each already started and warmed up by one
untimed run of the same cases (workers import pdfbench and compile their CasADi
functions once), then timed over fresh in-memory stores (the median of a few runs). The
executors of one kind run in alternating rounds (1, 2, 2, 1, 1, ... workers), each round
one run on each. From the wall times follow the throughput, the parallel efficiency
(throughput with n workers over n times that with one, per study and executor kind, the
median over the rounds of each round's ratio) and the per-case
overhead of the Dask path against local processes with as many workers. Every run's
numbers are compared with the serial run's: where a case runs must not change a number.

Needs ``dask[distributed]`` (``pip install "pdfbench[dask]"``); runs under
``nox -s bench``, not under ``pdfbench reproduce`` (it measures the machine, not the
method).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Mapping
from types import MappingProxyType

import pandas as pd

from ..harness.executors import DaskExecutor, SerialExecutor, process_pool
from ..harness.progress import progress
from ..validation import InputError
from . import space

__all__ = ["CONFIG", "compute"]

#: The studies that are timed, and the executors they are timed on.
CONFIG: Mapping = MappingProxyType(
    {
        # A light case (one OCP plan, milliseconds: the executor's per-case cost shows)
        # and a heavy one (the converged optimum, a few tenths of a second: the scaling).
        "studies": (
            MappingProxyType(
                {
                    "name": "ocp_plans",
                    "kind": "planning",
                    "system": "cartpole",
                    "grid": MappingProxyType(
                        {"T": 10.0, "shift": "pi:20pi:600", "planners": ("ocp",)}
                    ),
                }
            ),
            MappingProxyType(
                {
                    "name": "optima",
                    "kind": "planning",
                    "system": "cartpole",
                    "grid": MappingProxyType(
                        {"T": 10.0, "shift": "pi:20pi:16", "planners": ("optimum",)}
                    ),
                }
            ),
        ),
        # (kind, workers): "serial" runs in this process, "processes" is a local pool,
        # "dask" a LocalCluster of that many single-threaded worker processes.
        "executors": (("serial", 1), ("processes", 1), ("processes", 2), ("dask", 1), ("dask", 2)),
        "repeat": 5,  # timed runs per executor after the warm-up (median wall time)
        # The LocalCluster's Dask settings. Dask's defaults suit long interactive tasks:
        # a statistical profiler samples every worker thread every 10 ms and monitors poll
        # every 100-500 ms, which on two busy cores costs a tenth of the machine; a study
        # of many small chunks needs none of it (the settings a user of such a cluster
        # would choose, written out in the report).
        "dask_config": MappingProxyType(
            {
                "distributed.worker.profile.enabled": False,
                "distributed.scheduler.work-stealing": False,
                "distributed.admin.system-monitor.interval": "2s",
                "distributed.worker.memory.monitor-interval": "1s",
                "distributed.admin.tick.interval": "200ms",
                # Dask's default also sets MALLOC_TRIM_THRESHOLD_=65536 in every worker, so
                # glibc hands freed memory back to the system eagerly; with the many small
                # allocations of a CasADi solve that cost about 15 % per case here. The
                # single-thread settings of the default stay.
                "distributed.nanny.pre-spawn-environ": MappingProxyType(
                    {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1}
                ),
            }
        ),
        "compare": ("J", "success"),  # the columns that must not depend on the executor
    }
)

_KINDS = ("serial", "processes", "dask")


def _study(s: Mapping) -> dict:
    data = {
        "study": {"name": s["name"], "kind": s["kind"], "system": s["system"]},
        "grid": {k: list(v) if isinstance(v, tuple) else v for k, v in s["grid"].items()},
    }
    return space.config_of(data, s["name"])


def _start(kind: str, workers: int, dask_config: Mapping | None = None):
    if kind == "processes":  # a pool even of one: the cases run outside this process
        return process_pool(workers), None
    if kind == "dask":
        # Imported on use: dask is optional (pdfbench[dask]) and costs a second to import.
        import dask
        from dask.distributed import Client, LocalCluster

        settings = {
            k: dict(v) if isinstance(v, Mapping) else v for k, v in (dask_config or {}).items()
        }
        with dask.config.set(settings):  # the workers inherit it at start
            cluster = LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
            )
            return DaskExecutor(Client(cluster)), cluster
    return SerialExecutor(), None


def _timed(
    study: dict,
    kind: str,
    counts: tuple[int, ...],
    repeat: int,
    dask_config: Mapping | None = None,
) -> dict[int, tuple[pd.DataFrame, list[float], list[float]]]:
    """Time ``study`` on one executor of ``kind`` per worker count, in alternating runs.

    Every executor is started and warmed up first; then each round runs the study once on
    each of them, in the reverse order of the previous round, so that the runs a ratio
    compares are minutes apart at most (this machine's speed drifts by more than the
    effect measured, over minutes). The executor not being timed idles meanwhile (a Dask
    cluster's monitors tick, at the intervals of the configuration).

    Returns
    -------
    dict
        workers -> (the last run's cases, the wall time of each round [s], this process's
        CPU time of each round [s]).
    """
    started: dict = {}
    try:
        for n in counts:  # inside the try: one that fails to start stops those started
            started[n] = _start(kind, n, dask_config)
        out = {}
        for n, (ex, _) in started.items():
            space.run(study, executor=ex, progress=False)  # warm-up: imports, compilation
            out[n] = (None, [], [])
        order = list(counts)
        for _ in range(repeat):
            for n in order:
                c0, t0 = time.process_time(), time.perf_counter()
                df = space.run(study, executor=started[n][0], progress=False)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                out[n] = (df, [*out[n][1], wall], [*out[n][2], cpu])
            order.reverse()
        return out
    finally:
        for ex, cluster in started.values():
            ex.shutdown()
            if cluster is not None:
                cluster.close()


def _groups(executors) -> dict[str, tuple[int, ...]]:
    """Executor kind -> its worker counts, in the configuration's order."""
    groups: dict[str, tuple[int, ...]] = {}
    for kind, workers in executors:
        if kind not in _KINDS:
            raise InputError(f"unknown executor kind {kind!r} (known: {', '.join(_KINDS)})")
        if workers in groups.get(kind, ()):
            raise InputError(f"executor ({kind!r}, {workers}) is listed twice")
        groups[kind] = (*groups.get(kind, ()), workers)
    return groups


def _efficiency(kind: str, n: int, walls: Mapping[int, list[float]]) -> float:
    """The median over the rounds of ``T_1 / (n T_n)``: throughput with n workers over n
    times that with one, each round's pair measured side by side; NaN without a baseline."""
    if kind == "serial" or 1 not in walls:
        return float("nan")
    return statistics.median(a / (n * b) for a, b in zip(walls[1], walls[n], strict=True))


def compute(config: Mapping = CONFIG, show_progress: bool = True) -> dict[str, pd.DataFrame]:
    """Time the study on every executor of ``config``.

    Parameters
    ----------
    config : Mapping
        :data:`CONFIG` or a variant.
    show_progress : bool, default True
        Progress on stderr.

    Returns
    -------
    dict[str, pandas.DataFrame]
        ``{"scaling": one row per study and executor}``: ``study``, ``kind``,
        ``workers``, ``cases``,
        ``wall_s`` (median), ``per_case_s``, ``throughput`` [cases/s], ``efficiency`` (the
        median over alternating rounds of the throughput with n workers over n times that
        of the same kind with one worker in the same round; NaN for serial),
        ``client_cpu_s`` (median CPU time
        of this process per run, all its threads: the store, the client and, for Dask, the
        scheduler of the LocalCluster; on a machine with one core per worker it is taken
        from the workers), ``same_numbers`` (the compared columns equal the first run's).
    """
    groups = _groups(config["executors"])
    rows, first = [], {}
    jobs = [(s, kind) for s in config["studies"] for kind in groups]
    for s, kind in progress(jobs, "scaling", enabled=show_progress):
        runs = _timed(_study(s), kind, groups[kind], config["repeat"], config.get("dask_config"))
        walls = {n: r[1] for n, r in runs.items()}
        for workers, (df, wall_list, cpu_list) in runs.items():
            numbers = df[list(config["compare"])].reset_index(drop=True)
            first.setdefault(s["name"], numbers)
            wall = statistics.median(wall_list)
            rows.append(
                {
                    "study": s["name"],
                    "kind": kind,
                    "workers": workers,
                    "cases": len(df),
                    "wall_s": wall,
                    "per_case_s": wall / len(df),
                    "throughput": len(df) / wall,
                    "client_cpu_s": statistics.median(cpu_list),
                    "same_numbers": bool(numbers.equals(first[s["name"]])),
                    "efficiency": _efficiency(kind, workers, walls),
                }
            )
    return {"scaling": pd.DataFrame(rows)}
