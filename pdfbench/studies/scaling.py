"""Throughput of studies on each executor: this process, local processes, Dask.

Two planning studies (light OCP plans and heavy converged optima over a grid of shifts)
run on every executor of the configuration, each already started and warmed up by one
untimed run of the same cases (workers import pdfbench and compile their CasADi
functions once), then timed over fresh in-memory stores (the median of a few runs).
From the wall times follow the throughput, the parallel efficiency (throughput with n
workers over n times that with one, per study and executor kind) and the per-case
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
    study: dict, kind: str, workers: int, repeat: int, dask_config: Mapping | None = None
) -> tuple[pd.DataFrame, float, float]:
    ex, cluster = _start(kind, workers, dask_config)
    try:
        space.run(study, executor=ex, progress=False)  # warm-up: imports, compilation
        walls, cpus = [], []
        for _ in range(repeat):
            c0, t0 = time.process_time(), time.perf_counter()
            df = space.run(study, executor=ex, progress=False)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
    finally:
        ex.shutdown()
        if cluster is not None:
            cluster.close()
    return df, statistics.median(walls), statistics.median(cpus)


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
        ``wall_s`` (median), ``per_case_s``, ``throughput`` [cases/s], ``efficiency`` (against
        the same kind with one worker; NaN for serial), ``client_cpu_s`` (median CPU time
        of this process per run, all its threads: the store, the client and, for Dask, the
        scheduler of the LocalCluster; on a machine with one core per worker it is taken
        from the workers), ``same_numbers`` (the compared columns equal the first run's).
    """
    for kind, _ in config["executors"]:
        if kind not in _KINDS:
            raise InputError(f"unknown executor kind {kind!r} (known: {', '.join(_KINDS)})")
    rows, first = [], {}
    jobs = [(s, e) for s in config["studies"] for e in config["executors"]]
    for s, (kind, workers) in progress(jobs, "scaling", enabled=show_progress):
        df, wall, cpu = _timed(
            _study(s), kind, workers, config["repeat"], config.get("dask_config")
        )
        numbers = df[list(config["compare"])].reset_index(drop=True)
        first.setdefault(s["name"], numbers)
        rows.append(
            {
                "study": s["name"],
                "kind": kind,
                "workers": workers,
                "cases": len(df),
                "wall_s": wall,
                "per_case_s": wall / len(df),
                "throughput": len(df) / wall,
                "client_cpu_s": cpu,
                "same_numbers": bool(numbers.equals(first[s["name"]])),
            }
        )
    out = pd.DataFrame(rows)
    one = out[out["workers"] == 1].drop_duplicates(["study", "kind"])
    one = one.set_index(["study", "kind"])["throughput"]
    base = [one.get((st, k), float("nan")) for st, k in zip(out["study"], out["kind"], strict=True)]
    out["efficiency"] = out["throughput"] / (out["workers"] * pd.Series(base, index=out.index))
    out.loc[out["kind"] == "serial", "efficiency"] = float("nan")
    return {"scaling": out}
