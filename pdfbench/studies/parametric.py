"""What a new parameter set costs, and a 20,000-case random-parameter study on 2 workers.

Parameters are inputs of one shared :class:`~pdfbench.models.System` per system, so a new
parameter set binds values to functions (and a compiled library) that already exist. This
study measures that, side by side with the way every parameter set was handled before:
a model derived afresh with its values baked into the expressions (its own CasADi
functions, its own C library, its own NLPs), which is what ``build_model`` without
``symbols`` still does.

Per system it times, in one process after the system's first plan:

- a verified Beta plan and an OCP plan on a warm model (the medians of many);
- the first Beta plan and the first OCP plan on each of several new parameter sets;
- the same first plans on freshly derived models with the values baked in (the former
  cost: derivation, C compilation and NLP construction included);

and it measures the resident memory each extra parameter set adds (after a Beta and an
OCP plan on it) and the compiled libraries each way leaves in a private cache folder.

It then runs a planning study of ``n`` random parameter sets (the shipped
``space_random`` study: 20,000 cases) on two local worker processes, sampling each
worker's resident memory while it runs.

Runs under ``nox -s bench`` (``benchmarks/scaling.py``), not under ``pdfbench reproduce``:
it measures the machine.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import threading
import time
from collections.abc import Callable, Mapping
from contextlib import contextmanager
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pandas as pd

from .. import cache
from ..models import PDFModel, build_model, make
from ..planning import plan_beta, plan_ocp
from . import space

__all__ = ["CONFIG", "compute", "baked"]

#: What is measured (see the module's documentation).
CONFIG: Mapping = MappingProxyType(
    {
        "systems": ("cartpole", "ballbot"),
        "shift": 6 * np.pi,
        "T": 10.0,
        "warm_repeat": 200,  # warm Beta plans timed (median); OCP plans: a tenth of it
        "new_sets": 20,  # new parameter sets, each timed on its first plans
        "baked_sets": 3,  # freshly derived models (each compiles C: seconds)
        "memory_sets": 200,  # parameter sets whose memory is measured
        "study": "space_random",  # the large study: a shipped study's name, or a TOML file
        "study_workers": 2,
        "sample_s": 0.5,  # interval of the worker memory samples [s]
        # The targets the report checks (issue 20), in the units of the records.
        "targets": MappingProxyType(
            {
                "beta_new_s": 50e-6,  # first verified Beta plan on a new parameter set
                "new_over_warm": 2.0,  # a new set's first plan against a warm plan
                "mb_per_set": 1.0,  # memory per extra parameter set
                "study_wall_s": 300.0,  # the 20,000-case study on 2 workers
                "worker_mb": 600.0,  # peak memory per worker
                "flat": 1.1,  # last-quarter over first-quarter worker memory
                "efficiency": 0.9,  # on the light study, either executor, with:
                "efficiency_workers": 2,
                "flat_window": 0.25,  # the fraction of samples "first" and "last" mean
            }
        ),
    }
)


def baked(model: PDFModel) -> PDFModel:
    """``model`` derived afresh with its parameter values baked into the expressions.

    Parameters
    ----------
    model : PDFModel
        Any model.

    Returns
    -------
    PDFModel
        The same equations and values, a new system of its own (no parameter inputs).
    """
    return build_model(
        model.name,
        dict(model.params),
        dict(model.param_units),
        model.coords,
        model.coord_units,
        model.input_name,
        model.input_unit,
        model.q,
        model.dq,
        model.M,
        model.h,
        model.B_orig,
        E=model.E,
    )


def _sets(model: PDFModel, n: int, start: int) -> list[PDFModel]:
    """``n`` new parameter sets: every parameter scaled by a factor of its own index."""
    return [
        model.with_params(**{k: v * (1.0 + 0.001 * (start + i)) for k, v in model.params.items()})
        for i in range(n)
    ]


def _first(plan: Callable, models: list[PDFModel], shift: float, T: float) -> list[float]:
    out = []
    for m in models:
        t0 = time.perf_counter()
        p = plan(m, shift, T)
        out.append(time.perf_counter() - t0)
        if not p.success:
            raise RuntimeError(f"{m.name}: {p.message}")
    return out


def _warm(plan: Callable, model: PDFModel, shift: float, T: float, n: int) -> list[float]:
    plan(model, shift, T)
    return _first(plan, [model] * n, shift, T)


def _rss_mb(pid: int | str = "self") -> float:
    """Resident memory of a process [MB] (Linux /proc), NaN where it cannot be read."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


@contextmanager
def _private_cache():
    """A fresh cache folder for compiled code, so each way builds what it needs."""
    old = os.environ.get("PDFBENCH_CACHE_DIR")
    with tempfile.TemporaryDirectory(prefix="pdfbench-params-") as tmp:
        os.environ["PDFBENCH_CACHE_DIR"] = tmp
        try:
            yield Path(tmp)
        finally:
            if old is None:
                os.environ.pop("PDFBENCH_CACHE_DIR", None)
            else:
                os.environ["PDFBENCH_CACHE_DIR"] = old


def _libraries(folder: Path) -> int:
    return len(list(folder.glob("*.so")))


def _timing_rows(system: str, cfg: Mapping) -> list[dict]:
    shift, T, n = cfg["shift"], cfg["T"], cfg["new_sets"]
    beta = lambda m, s, t: plan_beta(m, s, t)  # noqa: E731 - the planners side by side
    ocp = lambda m, s, t: plan_ocp(m, s, T=t)  # noqa: E731
    base = make(system)
    rows = []
    with _private_cache() as folder:
        cache.clear()
        spans = {
            ("beta", "warm"): _warm(beta, base, shift, T, cfg["warm_repeat"]),
            ("ocp", "warm"): _warm(ocp, base, shift, T, max(5, cfg["warm_repeat"] // 10)),
            ("beta", "new set"): _first(beta, _sets(base, n, 1), shift, T),
            ("ocp", "new set"): _first(ocp, _sets(base, n, n + 1), shift, T),
        }
        shared_libs = _libraries(folder)
    with _private_cache() as folder:
        fresh = [baked(m) for m in _sets(base, cfg["baked_sets"], 2 * n + 1)]
        spans[("beta", "baked")] = _first(beta, fresh, shift, T)
        spans[("ocp", "baked")] = _first(ocp, fresh, shift, T)
        baked_libs = _libraries(folder)
    for (planner, way), t in spans.items():
        rows.append(
            {
                "system": system,
                "planner": planner,
                "way": way,
                "n": len(t),
                "median_s": statistics.median(t),
                "max_s": max(t),
                "libraries": shared_libs if way != "baked" else baked_libs,
            }
        )
    return rows


def _memory_rows(system: str, cfg: Mapping) -> list[dict]:
    shift, T = cfg["shift"], cfg["T"]
    rows = []
    for way, n in (("shared", cfg["memory_sets"]), ("baked", cfg["baked_sets"])):
        with _private_cache():
            base = make(system)
            plan_beta(base, shift, T), plan_ocp(base, shift, T=T)
            keep = []
            before = _rss_mb()
            for m in _sets(base, n, 1 + 1000 * (way == "baked")):
                m = baked(m) if way == "baked" else m
                plan_beta(m, shift, T), plan_ocp(m, shift, T=T)
                keep.append(m)  # kept alive, as a study's worker keeps its models
            grown = _rss_mb() - before
        rows.append({"system": system, "way": way, "sets": n, "mb_per_set": grown / n})
        del keep
        cache.clear()
    return rows


def _children() -> list[int]:
    me, out = str(os.getpid()), []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[1] == me:
            out.append(int(stat.parent.name))
    return out


def _large_study(cfg: Mapping) -> tuple[pd.DataFrame, pd.DataFrame]:
    study = space.load_study(space.FILES.get(cfg["study"], cfg["study"]))
    done, samples, stop = [0], [], threading.Event()
    t0 = time.perf_counter()

    def sample():
        while not stop.wait(cfg["sample_s"]):
            for pid in _children():
                rss = _rss_mb(pid)
                if rss == rss:
                    samples.append((time.perf_counter() - t0, done[0], pid, rss))

    watcher = threading.Thread(target=sample, daemon=True)
    watcher.start()
    try:
        with tempfile.TemporaryDirectory(prefix="pdfbench-study-") as tmp:
            df = space.run(
                study,
                store=Path(tmp) / "store.sqlite",
                workers=cfg["study_workers"],
                progress=False,
                on_result=lambda k: done.__setitem__(0, k),
            )
    finally:
        stop.set()
        watcher.join()
    wall = time.perf_counter() - t0
    summary = pd.DataFrame(
        [
            {
                "study": cfg["study"],
                "cases": len(df),
                "solved": int(df["success"].sum()),
                "workers": cfg["study_workers"],
                "wall_s": wall,
            }
        ]
    )
    memory = pd.DataFrame(samples, columns=["t_s", "done", "pid", "rss_mb"])
    return summary, memory


def compute(config: Mapping = CONFIG, show_progress: bool = True) -> dict[str, pd.DataFrame]:
    """Measure a new parameter set's cost and run the large random-parameter study.

    Parameters
    ----------
    config : Mapping
        :data:`CONFIG` or a variant.
    show_progress : bool, default True
        Unused (the study is quiet); kept for the studies' signature.

    Returns
    -------
    dict[str, pandas.DataFrame]
        ``params_time`` (per system, planner and way: ``median_s``, ``max_s``, ``n``,
        ``libraries``), ``params_memory`` (per system and way: ``mb_per_set``),
        ``large_study`` (one row: cases, solved, workers, wall) and ``large_memory``
        (worker memory samples: ``t_s``, ``done``, ``pid``, ``rss_mb``).
    """
    times = [r for s in config["systems"] for r in _timing_rows(s, config)]
    memory = [r for s in config["systems"] for r in _memory_rows(s, config)]
    summary, samples = _large_study(config)
    return {
        "params_time": pd.DataFrame(times),
        "params_memory": pd.DataFrame(memory),
        "large_study": summary,
        "large_memory": samples,
    }
