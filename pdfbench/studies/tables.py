"""Tables I and II (and the same table for every other built-in system): both planners at
the paper's ten shifts, beside the printed values."""

from __future__ import annotations

import inspect
import json
import math
from collections.abc import Mapping, Sequence
from types import MappingProxyType

import pandas as pd

from ..cache import clear
from ..harness.progress import progress
from ..harness.sweep import DEFAULT_REPEAT, solve_row
from ..models import make
from ..paper import CLAIMS, PAPER_TABLES
from ..planning import PLANNERS, converged_cost
from ..planning.ocp import DEFAULT_N, DEGREE

__all__ = [
    "VARIANTS",
    "TABLE_FILES",
    "CONFIG",
    "EXTRA_REPEAT",
    "paper_table",
    "planner_defaults",
    "compute",
]

#: Model variants tabulated per system: name -> parameter overrides. "as-printed" is the
#: paper's own parameters; others are corrections established in results/REPRODUCTION.md.
VARIANTS: Mapping[str, Mapping[str, Mapping[str, float]]] = MappingProxyType(
    {
        "cartpole": {"as-printed": {}},
        "ballbot": {"as-printed": {}, "shell-hoop kc=5/3": {"kc": 5.0 / 3.0}},
        "hoop_pendulum": {"default": {}},
        "segway": {"default": {}},
        # "as-printed": the printed parameters, in the physical orientation.
        "inverted_cartpole": {"as-printed": {}},
        "upright_ballbot": {"as-printed": {}, "shell-hoop kc=5/3": {"kc": 5.0 / 3.0}},
    }
)

#: System -> the paper's system whose printed table it is compared with: the physical
#: (inverted, upright) systems sit beside the printed tables too, to test which
#: orientation the paper computed with.
COMPARED_WITH = MappingProxyType(
    {
        "cartpole": "cartpole",
        "ballbot": "ballbot",
        "inverted_cartpole": "cartpole",
        "upright_ballbot": "ballbot",
    }
)

#: System -> record (and report) name.
TABLE_FILES = MappingProxyType(
    {
        "cartpole": "table1",
        "ballbot": "table2",
        "hoop_pendulum": "table_hoop_pendulum",
        "segway": "table_segway",
        "inverted_cartpole": "table_inverted_cartpole",
        "upright_ballbot": "table_upright_ballbot",
    }
)

#: The planners a table compares (its columns are theirs); the recorded defaults are theirs
#: only, so that an installed plugin never changes the table's configuration.
TABLE_PLANNERS = ("beta", "ocp")

#: Timed repetitions of a planner added with ``pdfbench tables --planners beta,ocp,NAME``.
EXTRA_REPEAT = 5


def planner_defaults(fn) -> dict:
    """A planner's keyword defaults (recorded: they are part of what a table measured).

    Parameters
    ----------
    fn : callable
        A registered planner.

    Returns
    -------
    dict
        Option name -> default value.
    """
    return {
        k: p.default
        for k, p in inspect.signature(fn).parameters.items()
        if p.default is not inspect.Parameter.empty
    }


#: The study's configuration; every constant a report quotes is here, so it is recorded.
CONFIG = MappingProxyType(
    {
        "systems": list(TABLE_FILES),
        "variants": {s: dict(v) for s, v in VARIANTS.items()},
        "records": dict(TABLE_FILES),
        "compared_with": dict(COMPARED_WITH),
        "shifts_pi": [2, 4, 6, 8, 10, 12, 14, 16, 18, 20],
        "T": 10.0,
        "repeat": dict(DEFAULT_REPEAT),
        "fidelity_tol": 2e-4,
        "claims": {s: dict(CLAIMS[p]) for s, p in COMPARED_WITH.items()},
        "optimum_grids": [200, 400],
        "timed_ocp_grid": DEFAULT_N["collocation"],
        "timed_ocp_degree": DEGREE,
        "crosscheck_tol": 1e-9,  # issue 12: the plan within 1e-9 of the optimum
        "extra_planners": [],  # `pdfbench tables --planners beta,ocp,NAME` adds NAME
        "planner_defaults": {n: planner_defaults(PLANNERS[n]) for n in TABLE_PLANNERS},
    }
)


def paper_table(
    system: str,
    T: float = 10.0,
    repeat: Mapping[str, int] | None = None,
    shifts_pi=CONFIG["shifts_pi"],
    show_progress: bool = True,
    compared_with: str | None = None,
    extra_planners: Sequence[str] = (),
    variants: Mapping[str, Mapping[str, float]] | None = None,
) -> pd.DataFrame:
    """Both planners at the paper's shifts, for every variant of ``system``.

    Parameters
    ----------
    system : str
        A key of :data:`VARIANTS`.
    T : float, default 10.0
        Duration [s].
    repeat : Mapping[str, int], optional
        Timed repetitions per planner (default :data:`~pdfbench.harness.sweep.DEFAULT_REPEAT`).
    shifts_pi : sequence of int
        Shifts in multiples of pi.
    show_progress : bool, default True
        Progress display on stderr.
    compared_with : str, optional
        The paper's system whose printed table the rows sit beside (default
        :data:`COMPARED_WITH`; none for a system not in the paper).
    extra_planners : sequence of str
        Registered planners (a plugin's, say) tabulated beside the two: each adds the
        columns ``J_<name>``, ``gap_<name>`` (over the optimum), ``time_<name>_s`` and
        ``success_<name>``.
    variants : Mapping, optional
        Variant name -> parameter overrides (default ``VARIANTS[system]``, or the
        system's defaults alone for a system without variants, e.g. a plugin's).

    Returns
    -------
    pandas.DataFrame
        One row per (variant, shift): ``system``, ``variant``, ``shift_pi``, ``shift``,
        ``T``, ``J_ocp`` (the default OCP plan's own J: Gauss-Legendre collocation, within
        about 1e-11 of the continuous optimum), ``J_ocp_richardson`` (the cross-check:
        multiple shooting on ``optimum_grids``, Richardson-extrapolated), ``crosscheck``
        (``J_ocp / J_ocp_richardson - 1``), ``J_beta``, ``J_ocp_paper``, ``J_beta_paper`` (NaN for a
        system not in the paper), ``dev_ocp``, ``dev_beta`` (relative deviations from the
        printed values), ``gap`` (relative excess cost of the Beta plan over the
        optimum), ``gap_paper``, ``time_ocp_s``, ``time_beta_s`` (medians of the whole
        verified call, end to end), ``solve_ocp_s``, ``solve_beta_s`` (medians of the solve
        alone), ``speedup`` (``time_ocp_s / time_beta_s``),
        ``qb_diff_rad``, ``success``, ``params``.
    """
    printed = PAPER_TABLES.get(compared_with or COMPARED_WITH.get(system, ""), {})
    rep = dict(DEFAULT_REPEAT if repeat is None else repeat)
    rows = []
    # One model per variant: compiled planner functions are cached per model object.
    if variants is None:
        variants = VARIANTS.get(system, {"default": {}})
    built = {v: make(system, **kw) for v, kw in variants.items()}
    jobs = [(v, k) for v in variants for k in shifts_pi]
    for variant, k in progress(jobs, f"table {system}", enabled=show_progress):
        model = built[variant]
        shift = k * math.pi
        rb, ro = solve_row(model, shift, T, TABLE_PLANNERS, rep)
        J_star, ok = converged_cost(model, shift, T)
        Jo_p, Jb_p = printed.get(k, (math.nan, math.nan))
        rows.append(
            {
                "system": system,
                "variant": variant,
                "shift_pi": k,
                "shift": shift,
                "T": T,
                "J_ocp": ro["J"],
                "J_ocp_richardson": J_star,
                "crosscheck": ro["J"] / J_star - 1.0,
                "J_beta": rb["J"],
                "J_ocp_paper": Jo_p,
                "J_beta_paper": Jb_p,
                "dev_ocp": ro["J"] / Jo_p - 1.0,
                "dev_beta": rb["J"] / Jb_p - 1.0,
                "gap": rb["J"] / ro["J"] - 1.0,
                "gap_paper": Jb_p / Jo_p - 1.0,
                "time_ocp_s": ro["total_time_s"],
                "time_beta_s": rb["total_time_s"],
                "solve_ocp_s": ro["solve_time_s"],
                "solve_beta_s": rb["solve_time_s"],
                "speedup": ro["total_time_s"] / rb["total_time_s"],
                "qb_diff_rad": rb["qb_diff_rad"],
                "residual_beta": rb["residual_norm"],
                "residual_ocp": ro["residual_norm"],
                "success": bool(rb["success"] and ro["success"] and ok),
                "params": rb["params"],
            }
        )
        extra = solve_row(model, shift, T, extra_planners, rep) if extra_planners else []
        for p, r in zip(extra_planners, extra, strict=True):
            rows[-1] |= {
                f"J_{p}": r["J"],
                f"gap_{p}": r["J"] / J_star - 1.0,
                f"time_{p}_s": r["total_time_s"],
                f"success_{p}": bool(r["success"]),
            }
    return pd.DataFrame(rows)


def compute(config: Mapping = CONFIG, show_progress: bool = True) -> dict[str, pd.DataFrame]:
    """Every system's table.

    Parameters
    ----------
    config : Mapping, default CONFIG
        ``systems``, ``records``, ``shifts_pi``, ``T``, ``repeat``.
    show_progress : bool, default True
        Progress display on stderr.

    Returns
    -------
    dict[str, pandas.DataFrame]
        Record name (``table1``, ...) -> :func:`paper_table` of that system.
    """
    out = {}
    for s in config["systems"]:
        out[config["records"][s]] = paper_table(
            s,
            config["T"],
            config["repeat"],
            config["shifts_pi"],
            show_progress,
            config["compared_with"].get(s),
            config["extra_planners"],
            config["variants"].get(s),
        )
        # no system shares another's solvers (hundreds of MB for the upright ballbot):
        # dropped here, the process holds one system's at a time, not all six
        clear()
    return out


def recompute(record: str, row: Mapping, config: Mapping) -> dict[str, float]:
    """One stored row's deterministic numbers, computed again from its configuration.

    Parameters
    ----------
    record : str
        Record name (``table1``, ...).
    row : Mapping
        The stored row (its ``system``, ``params``, ``shift``, ``T``).
    config : Mapping
        The study's recorded configuration.

    Returns
    -------
    dict[str, float]
        ``J_ocp``, ``J_beta`` and ``J_ocp_richardson`` as the study computes them (timings
        are not deterministic; ``qb_diff_rad``, a difference of nearly equal numbers, is
        not reproducible to relative precision).
    """
    model = make(row["system"], **json.loads(row["params"]))
    shift, T = float(row["shift"]), float(row["T"])
    rb, ro = solve_row(model, shift, T, TABLE_PLANNERS, dict.fromkeys(TABLE_PLANNERS, 1))
    return {
        "J_ocp": ro["J"],
        "J_beta": rb["J"],
        "J_ocp_richardson": converged_cost(model, shift, T)[0],
    }
