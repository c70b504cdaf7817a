"""Render results/scaling.md from the ``scaling`` records: throughput per executor, the
cost of a new parameter set against a model derived afresh, and the large random study.

Every verdict compares a number of the records with a target of the records'
configuration (``config["parametric"]["targets"]``, issue 20's), at render time."""

from __future__ import annotations

import json
from collections.abc import Mapping

import pandas as pd

from ..harness.records import RecordSet
from .markdown import in_ms, ms, num, table, verdict, yes_no

__all__ = ["render", "overhead", "new_set_costs", "worker_memory"]


def overhead(s: pd.DataFrame) -> pd.DataFrame:
    """Per-case cost of the Dask path over local processes with as many workers.

    Parameters
    ----------
    s : pandas.DataFrame
        The ``scaling`` records of one study.

    Returns
    -------
    pandas.DataFrame
        ``workers``, ``processes_s``, ``dask_s`` (per case) and ``overhead_s`` (their
        difference), for each worker count measured on both.
    """
    per = s.pivot_table(index="workers", columns="kind", values="per_case_s")
    if not {"processes", "dask"} <= set(per.columns):
        return pd.DataFrame(columns=["workers", "processes_s", "dask_s", "overhead_s"])
    both = per.dropna(subset=["processes", "dask"])
    out = pd.DataFrame(
        {
            "workers": both.index,
            "processes_s": both["processes"].to_numpy(),
            "dask_s": both["dask"].to_numpy(),
        }
    )
    out["overhead_s"] = out["dask_s"] - out["processes_s"]
    return out


def _study_section(d: pd.DataFrame, study) -> list[str]:
    grid = study["grid"]
    names = {
        "kind": "executor",
        "workers": "workers",
        "wall_s": "wall [s]",
        "per_case_s": "per case [ms]",
        "throughput": "cases/s",
        "efficiency": "parallel efficiency",
        "client_cpu_s": "client process CPU [s]",
        "same_numbers": "same numbers",
    }
    if "client_cpu_s" not in d:  # records from before the column
        del names["client_cpu_s"]
    lines = [
        f"## `{study['name']}`: {study['system']}, planners {', '.join(grid['planners'])}, "
        f"shifts {grid['shift']}, T = {num(grid['T'], 'g')} s ({d['cases'].iloc[0]} cases)",
        "",
        table(
            d,
            names,
            {
                "workers": "g",
                "wall_s": ".3f",
                "per_case_s": ms,
                "throughput": ".3g",
                "efficiency": ".2f",
                "client_cpu_s": ".3f",
                "same_numbers": yes_no,
            },
        ),
        "",
    ]
    if "client_cpu_s" in d:
        lines += [
            "The client process column is the CPU time of the process that runs the study "
            "(its store, the Dask client and the LocalCluster's scheduler): with as many "
            "workers as cores, that time is taken from the workers.",
            "",
        ]
    ov = overhead(d)
    if len(ov):
        lines += [
            "The Dask path against local processes:",
            "",
            table(
                ov,
                {
                    "workers": "workers",
                    "processes_s": "local processes, per case [ms]",
                    "dask_s": "Dask, per case [ms]",
                    "overhead_s": "Dask overhead per case [ms]",
                },
                {"workers": "g", "processes_s": ms, "dask_s": ms, "overhead_s": ms},
            ),
            "",
        ]
    return lines


def new_set_costs(t: pd.DataFrame) -> pd.DataFrame:
    """Per system and planner: warm, new-set and freshly derived medians, and their ratios.

    Parameters
    ----------
    t : pandas.DataFrame
        The ``params_time`` records (``system``, ``planner``, ``way``, ``median_s``).

    Returns
    -------
    pandas.DataFrame
        ``system``, ``planner``, ``warm_s``, ``new_s``, ``baked_s``, ``new_over_warm``
        and ``baked_over_new``.
    """
    w = t.pivot_table(index=["system", "planner"], columns="way", values="median_s")
    out = pd.DataFrame(
        {"warm_s": w["warm"], "new_s": w["new set"], "baked_s": w["baked"]}
    ).reset_index()
    out["new_over_warm"] = out["new_s"] / out["warm_s"]
    out["baked_over_new"] = out["baked_s"] / out["new_s"]
    return out


def worker_memory(m: pd.DataFrame, workers: int, window: float) -> pd.DataFrame:
    """The ``workers`` largest processes of a run: peak memory and its growth.

    Parameters
    ----------
    m : pandas.DataFrame
        The ``large_memory`` samples (``t_s``, ``done``, ``pid``, ``rss_mb``).
    workers : int
        How many worker processes the run had.
    window : float
        The fraction of a process's samples at each end that ``first_mb`` and ``last_mb``
        summarise (e.g. a quarter).

    Returns
    -------
    pandas.DataFrame
        ``pid``, ``samples``, ``peak_mb``, ``first_mb`` and ``last_mb`` (the medians of
        its first and last ``window`` of samples) and ``growth`` (their ratio).
    """
    rows = []
    for pid, g in m.sort_values("t_s").groupby("pid"):
        q = max(1, int(len(g) * window))
        first, last = g["rss_mb"].iloc[:q].median(), g["rss_mb"].iloc[-q:].median()
        rows.append(
            {"pid": pid, "samples": len(g), "peak_mb": g["rss_mb"].max(), "first_mb": first,
             "last_mb": last, "growth": last / first}
        )  # fmt: skip
    out = pd.DataFrame(rows, columns=["pid", "samples", "peak_mb", "first_mb", "last_mb", "growth"])
    return out.nlargest(workers, "peak_mb").reset_index(drop=True)


def _params_section(records: RecordSet) -> list[str]:
    t, mem = records["params_time"], records["params_memory"]
    cfg = records.config["parametric"]
    goal = cfg["targets"]
    c = new_set_costs(t)
    beta = c[c["planner"] == "beta"]
    worst_mem = mem[mem["way"] == "shared"]["mb_per_set"].max()
    return [
        "## A new parameter set",
        "",
        "In one process, after the system's first plan: a plan on a warm model (median of "
        f"{num(cfg['warm_repeat'], 'd')} Beta plans), the first plan on each of "
        f"{num(cfg['new_sets'], 'd')} new parameter sets (``with_params``: the system's "
        f"functions and library are shared), and the first plan on {num(cfg['baked_sets'], 'd')}"
        " models derived afresh with their values baked into the expressions, as every "
        "parameter set was before parameters became inputs (own functions, own C library, "
        f"own NLP). Shift {num(cfg['shift'], '.4g')} rad, T = {num(cfg['T'], 'g')} s; medians.",
        "",
        table(
            c,
            {
                "system": "system",
                "planner": "planner",
                "warm_s": "warm [ms]",
                "new_s": "new set [ms]",
                "baked_s": "derived afresh (before) [ms]",
                "new_over_warm": "new / warm",
                "baked_over_new": "before / new",
            },
            {
                "warm_s": in_ms(".3g"),
                "new_s": in_ms(".3g"),
                "baked_s": in_ms(".4g"),
                "new_over_warm": ".3g",
                "baked_over_new": ".3g",
            },
        ),  # fmt: skip
        "",
        verdict(
            bool((c["new_over_warm"] <= goal["new_over_warm"]).all()),
            "Every first plan on a new parameter set costs at most "
            f"{num(goal['new_over_warm'], 'g')} times a warm plan.",
            f"Not every first plan on a new set is within {num(goal['new_over_warm'], 'g')} times "
            f"a warm plan: the largest ratio is {num(c['new_over_warm'].max(), '.3g')} "
            f"({c.loc[c['new_over_warm'].idxmax(), 'planner']}, "
            f"{c.loc[c['new_over_warm'].idxmax(), 'system']}).",
        ),
        verdict(
            bool((beta["new_s"] <= goal["beta_new_s"]).all()),
            "The first verified Beta plan on a new set takes at most "
            f"{ms(goal['beta_new_s'], 'g', unit=True)}.",
            "The first verified Beta plan on a new set takes "
            f"{ms(beta['new_s'].max(), '.3g', unit=True)} at most (median per system), more "
            f"than the {ms(goal['beta_new_s'], 'g', unit=True)} target.",
        ),
        "",
        "Memory each extra parameter set adds to a process that keeps its models, after a "
        "Beta and an OCP plan on each, and the compiled libraries each way left in a fresh "
        "cache folder:",
        "",
        table(
            _with_libraries(mem, t),
            {
                "system": "system",
                "way": "parameters",
                "sets": "sets",
                "mb_per_set": "MB per set",
                "libraries": "compiled libraries",
            },
            {"sets": "d", "mb_per_set": ".3g", "libraries": "g"},
        ),  # fmt: skip
        "",
        verdict(
            bool(worst_mem <= goal["mb_per_set"]),
            f"A shared parameter set costs at most {num(worst_mem, '.3g')} MB "
            f"(target {num(goal['mb_per_set'], 'g')} MB).",
            f"A shared parameter set costs up to {num(worst_mem, '.3g')} MB, more than the "
            f"{num(goal['mb_per_set'], 'g')} MB target.",
        ),
        "",
    ]


def _with_libraries(mem: pd.DataFrame, t: pd.DataFrame) -> pd.DataFrame:
    """The memory rows with the libraries their way left (new sets: shared; baked)."""
    way = {"new set": "shared", "baked": "baked"}
    libs = t[t["way"].isin(list(way))].assign(way=lambda d: d["way"].map(way))
    libs = libs.groupby(["system", "way"], as_index=False)["libraries"].max()
    return mem.merge(libs, on=["system", "way"], how="left")


def _large_section(records: RecordSet) -> list[str]:
    s, m = records["large_study"].iloc[0], records["large_memory"]
    goal = records.config["parametric"]["targets"]
    w = worker_memory(m, int(s["workers"]), goal["flat_window"])
    peak, growth = w["peak_mb"].max(), w["growth"].max()
    return [
        f"## A large random-parameter study: `{s['study']}`",
        "",
        f"{num(s['cases'], 'd')} cases ({num(s['solved'], 'd')} solved) on "
        f"{num(s['workers'], 'd')} local worker processes (`pdfbench study --workers "
        f"{num(s['workers'], 'd')}`): {num(s['wall_s'], '.4g')} s wall, "
        f"{num(s['cases'] / s['wall_s'], '.4g')} cases/s. Each worker's resident memory, "
        f"sampled every {num(records.config['parametric']['sample_s'], 'g')} s:",
        "",
        table(
            w,
            {
                "samples": "samples",
                "peak_mb": "peak [MB]",
                "first_mb": "first quarter [MB]",
                "last_mb": "last quarter [MB]",
                "growth": "last / first",
            },
            {
                "samples": "d",
                "peak_mb": ".4g",
                "first_mb": ".4g",
                "last_mb": ".4g",
                "growth": ".3g",
            },
        ),  # fmt: skip
        "",
        verdict(
            bool(s["wall_s"] <= goal["study_wall_s"]),
            f"Within the {num(goal['study_wall_s'], 'g')} s target.",
            f"Slower than the {num(goal['study_wall_s'], 'g')} s target.",
        ),
        verdict(
            bool(peak <= goal["worker_mb"] and growth <= goal["flat"]),
            f"Peak worker memory {num(peak, '.4g')} MB (target {num(goal['worker_mb'], 'g')} MB),"
            f" flat over the run (last over first quarter at most {num(growth, '.3g')}).",
            f"Worker memory misses its target: peak {num(peak, '.4g')} MB against "
            f"{num(goal['worker_mb'], 'g')} MB, growth {num(growth, '.3g')} against "
            f"{num(goal['flat'], 'g')}.",
        ),
        "",
    ]


def _efficiency_lines(s: pd.DataFrame, records: RecordSet) -> list[str]:
    """The target on the light study: parallel efficiency with 2 workers, both executors."""
    if "parametric" not in records.config:
        return []
    targets = records.config["parametric"]["targets"]
    goal, n = targets["efficiency"], targets["efficiency_workers"]
    light = records.config["studies"][0]["name"]
    d = s[(s["study"] == light) & (s["workers"] == n) & s["kind"].isin(["processes", "dask"])]
    if not len(d):
        return []
    worst = d.loc[d["efficiency"].idxmin()]
    return [
        verdict(
            bool((d["efficiency"] >= goal).all()),
            f"On `{light}` with {num(n, 'd')} workers both executors reach a parallel "
            "efficiency of at "
            f"least {num(goal, 'g')} (lowest: {worst['kind']}, {num(worst['efficiency'], '.2f')}).",
            f"On `{light}` with {num(n, 'd')} workers the parallel efficiency of "
            f"{worst['kind']} is {num(worst['efficiency'], '.2f')}, below the "
            f"{num(goal, 'g')} target.",
        ),
        "",
    ]


def _dask_settings(cfg: Mapping) -> list[str]:
    """The Dask settings of the study's LocalCluster, as configured (nothing if none)."""
    settings = cfg.get("dask_config") or {}
    if not settings:
        return []
    text = ", ".join(f"`{k}: {json.dumps(v, default=dict)}`" for k, v in settings.items())
    return [f"The Dask LocalCluster runs single-threaded workers with {text}.", ""]


def render(records: RecordSet) -> dict[str, str]:
    """results/scaling.md.

    Parameters
    ----------
    records : RecordSet
        The ``scaling`` records.

    Returns
    -------
    dict[str, str]
        ``{"scaling.md": text}``.
    """
    s, cfg, prov = records["scaling"], records.config, records.provenance
    same = bool(s["same_numbers"].all())
    lines = [
        "# Throughput of studies on each executor",
        "",
        "Each study runs on every executor, started and warmed up by one untimed run, then "
        f"timed over fresh in-memory stores (median of {cfg['repeat']} runs). Machine: "
        f"{prov.get('cpu', '?')}, {prov.get('cores', '?')} cores; versions in "
        "`manifest.json`, entry `scaling`. The executors of one kind are timed in "
        "alternating rounds, one run on each per round, in the reverse order of the round "
        "before. The parallel efficiency is the throughput with n workers over n times the "
        "throughput of the same executor kind with one worker in the same round: the "
        "median of those ratios.",
        "",
        *_dask_settings(cfg),
        "Every executor gave "
        + verdict(
            same,
            f"the same {', '.join(cfg['compare'])} for every case as the first run.",
            f"**different** {', '.join(cfg['compare'])} from the first run.",
        ),
        "",
    ]
    for study in cfg["studies"]:
        d = s[s["study"] == study["name"]]
        if len(d):
            lines += _study_section(d, study)
    lines += _efficiency_lines(s, records)
    if "params_time" in records.frames:
        lines += _params_section(records) + _large_section(records)
    return {"scaling.md": "\n".join(lines)}
