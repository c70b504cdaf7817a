"""Benchmark records: the pytest-benchmark suite's raw JSON reduced to one row per case.

The raw JSON (megabytes of per-round timings) stays out of the repository; these records
and the machine facts in the manifest are what results/performance.md is rendered from.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from types import MappingProxyType

import pandas as pd

__all__ = ["CONFIG", "records_from_json"]

#: Targets of the speed claims: (name, numerator case, denominator case, kind, threshold).
#: ``kind`` "min" means the worst (smallest) ratio over the shifts must reach the threshold;
#: "max" means the worst (largest) must stay below it.
CONFIG = MappingProxyType(
    {
        "targets": [
            {
                "target": "plan_beta faster than plan_ocp, both end to end and verified",
                "num": "ocp",
                "den": "beta",
                "kind": "min",
                "threshold": 1000.0,
            },
            {
                "target": "plan_beta (unverified) faster than plan_ocp end to end",
                "num": "ocp",
                "den": "beta_unverified",
                "kind": "min",
                "threshold": 1000.0,
            },
            {
                "target": "plan_beta within this factor of the cost floor (one residual call)",
                "num": "beta",
                "den": "residual_eval",
                "kind": "max",
                "threshold": 20.0,
            },
            {
                "target": "plan_beta faster than solve_bvp (the paper's BVP route)",
                "num": "solve_bvp",
                "den": "beta",
                "kind": "min",
                "threshold": 100.0,
            },
            {
                "target": "plan_beta faster than python-control collocation",
                "num": "python-control collocation",
                "den": "beta",
                "kind": "min",
                "threshold": 100.0,
            },
            {
                "target": "batch throughput over the plan_beta loop",
                "num": "loop",
                "den": "batch",
                "kind": "min",
                "threshold": 10.0,
            },
        ],
        # Issue 12's absolute targets: the worst median of ``case`` over the systems and
        # shifts measured must be at most ``threshold_s`` (per plan: divided by the batch
        # size ``n``); ``unit`` is how the report writes the times.
        "limits": [
            {
                "target": "plan_beta with its check, in a loop (every system and shift)",
                "case": "beta",
                "per_plan": False,
                "threshold_s": 20e-6,
                "unit": "us",
            },
            {
                "target": "plan_beta with its check, each call after a 10 MB numpy operation",
                "case": "beta_after_numpy",
                "per_plan": False,
                "threshold_s": 40e-6,
                "unit": "us",
            },
            {
                "target": "plan_beta with its check, each call after an OCP solve",
                "case": "beta_after_ocp",
                "per_plan": False,
                "threshold_s": 40e-6,
                "unit": "us",
            },
            {
                "target": "plan_beta without the check (verify=False), in a loop",
                "case": "beta_unverified",
                "per_plan": False,
                "threshold_s": 5e-6,
                "unit": "us",
            },
            {
                "target": "plan_beta_batch with the check on 100,000 shifts, per plan",
                "case": "batch_verified",
                "per_plan": True,
                "threshold_s": 1e-6,
                "unit": "us",
            },
            {
                "target": "first plan of a model in a process, its compiled library cached",
                "case": "first_plan",
                "per_plan": False,
                "threshold_s": 50e-3,
                "unit": "ms",
            },
            {
                "target": "`pdfbench plan --system cartpole --shift 6pi`, a fresh process "
                "(bytecode compiled, as an install leaves it)",
                "case": "cold_cli",
                "per_plan": False,
                "threshold_s": 0.5,
                "unit": "ms",
            },
            {
                "target": "plan_ocp end to end with its check (every system and shift)",
                "case": "ocp",
                "per_plan": False,
                "threshold_s": 10e-3,
                "unit": "ms",
            },
            {
                "target": "MultipleShooting (plan_shooting) end to end, cart-pole and ballbot, "
                "the tables' shifts",
                "case": "plan_shooting",
                "per_plan": False,
                "threshold_s": 20e-3,
                "unit": "ms",
            },
        ],
        # Issue 12's bounds on other measured columns: the largest |column| of ``case``
        # must be at most ``threshold``.
        "bounds": [
            {
                "target": "plan_ocp's J relative to the continuous optimum (every system, shift)",
                "case": "ocp",
                "column": "dev",
                "threshold": 1e-9,
            },
            {
                "target": "plan_shooting's J relative to the continuous optimum (cart-pole, "
                "ballbot, the tables' shifts)",
                "case": "plan_shooting",
                "column": "dev",
                "threshold": 1e-9,
            },
            {
                "target": "solvers built during a sweep of 41 shifts (one reused solver)",
                "case": "ocp_sweep",
                "column": "solver_builds",
                "threshold": 0,
            },
        ],
        # The OCP cases compared side by side, in the report's order.
        "ocp_cases": ("ocp", "ocp_shooting", "opti_by_hand"),
    }
)

_EXTRA = (
    "system",
    "shift_pi",
    "case",
    "J",
    "success",
    "N",
    "n",
    "solve_time_s",
    "final_error",
    "dev",
    "solve_s",
    "solver_s",
    "check_s",
    "build_s",
    "iterations",
    "solver_builds",
    "warm_start",
    "per_plan_s",
)


def records_from_json(path: str | os.PathLike) -> tuple[dict[str, pd.DataFrame], dict]:
    """One row per benchmark case, and the machine facts pytest-benchmark recorded.

    Parameters
    ----------
    path : path
        The ``--benchmark-json`` output.

    Returns
    -------
    frames : dict[str, pandas.DataFrame]
        ``{"bench": df}``: ``name``, ``group``, the case tags (``system``, ``shift_pi``,
        ``case``, ``J``, ``success``, ``N``, ``n``, ``solve_time_s``, ``final_error``
        where recorded), ``median_s``, ``min_s``, ``iqr_s``, ``rounds``.
    facts : dict
        Machine, Python and run facts of the benchmark run (to go into the configuration).
    """
    data = json.loads(Path(path).read_text())
    rows = []
    for b in data["benchmarks"]:
        e = b.get("extra_info", {})
        st = b["stats"]
        rows.append(
            {
                "name": b["name"],
                "group": b.get("group"),
                **{k: e.get(k) for k in _EXTRA},
                "median_s": st["median"],
                "min_s": st["min"],
                "iqr_s": st["iqr"],
                "rounds": st["rounds"],
            }
        )
    mi = data.get("machine_info", {})
    facts = {
        "benchmark_datetime": data.get("datetime"),
        "benchmark_cpu": mi.get("cpu", {}).get("brand_raw", mi.get("processor")),
        "benchmark_cores": mi.get("cpu", {}).get("count"),
        "benchmark_python": mi.get("python_version"),
        "pytest_benchmark": data.get("version"),
    }
    return {"bench": pd.DataFrame(rows)}, facts
