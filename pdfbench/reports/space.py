"""Render a parameter-space study (``pdfbench study``) into Markdown and figures.

A planning study of any planners gets each planner's success rate and the relative gap of
its cost to the best successful planner's on each case (median and largest), with a
figure; a study of exactly ``beta`` and the ``optimum`` gets, instead, the Beta planner's
gap to the optimum over (model parameter, shift) and its heatmap (and a study of more
planners, both). A control study gets the distribution of the final tracking error per
controller (with and without adaptation).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..harness.records import RecordSet
from ..models import labels
from ..validation import InputError
from . import figures as _fig
from .control import converged, tolerance_text
from .markdown import QUANTILES, num, pct, percent, table, verdict

__all__ = [
    "render",
    "space_figures",
    "gap_frame",
    "best_gap_frame",
    "planner_summary",
    "sample_summary",
    "error_summary",
]

_G = ".3g"
_BETA, _OPTIMUM = "beta", "optimum"
_ON, _OFF = "FAT", "adaptation off"


def _frame(records: RecordSet) -> pd.DataFrame:
    return records[records.config["name"]]


def _varied(df: pd.DataFrame) -> list[str]:
    return [c for c in df.columns if c.startswith("params.") and df[c].nunique() > 1]


def gap_frame(df: pd.DataFrame) -> pd.DataFrame:
    """The Beta planner's relative gap to the optimum, one row per (parameters, T, shift).

    Parameters
    ----------
    df : pandas.DataFrame
        A planning study's records (``planner`` in ``beta``, ``optimum``).

    Returns
    -------
    pandas.DataFrame
        The configuration columns, ``J_beta``, ``J_opt``, ``ok`` (both solved) and
        ``gap`` = J_beta / J_opt - 1 (NaN where the optimum is not positive).
    """
    keys = [c for c in df.columns if c.startswith("params.")] + ["T", "shift"]
    b = df[df["planner"] == _BETA].set_index(keys)
    o = df[df["planner"] == _OPTIMUM].set_index(keys)
    out = pd.DataFrame({"J_beta": b["J"], "J_opt": o["J"]}).dropna(how="all")
    ok = b["success"].reindex(out.index).fillna(False).astype(bool)
    ok &= o["success"].reindex(out.index).fillna(False).astype(bool)
    out["ok"] = ok
    out["gap"] = (out["J_beta"] / out["J_opt"].where(out["J_opt"] > 0)) - 1
    return out.reset_index()


def _shift_label(df: pd.DataFrame) -> str:
    """``"shift [UNIT]"`` with the unit of the study's fiber coordinate (m for a cart)."""
    systems = df["system"].dropna().unique() if "system" in df else []
    try:
        units = {labels(str(name)).coord_units[0] for name in systems}
    except InputError:  # a plugin system this process does not have: no unit to name
        units = set()
    return f"shift [{units.pop()}]" if len(units) == 1 else "shift [fiber unit]"


def _case_keys(df: pd.DataFrame) -> list[str]:
    """The columns that identify a planning case apart from its planner."""
    keys = [c for c in df.columns if c.startswith("params.")] + ["T", "shift"]
    return (["sample"] if "sample" in df.columns else []) + keys


def best_gap_frame(df: pd.DataFrame) -> pd.DataFrame:
    """Each record's relative gap to the best successful planner's J on its case.

    Parameters
    ----------
    df : pandas.DataFrame
        A planning study's records (any planners).

    Returns
    -------
    pandas.DataFrame
        The case columns, ``planner``, ``success``, ``J``, ``J_best`` (the smallest J of
        the planners that solved the case, NaN if none did) and ``gap`` =
        J / J_best - 1 (NaN where the planner failed or J_best is not positive).
    """
    keys = _case_keys(df)
    out = df[[*keys, "planner", "success", "J"]].copy()
    out["success"] = out["success"].fillna(False).astype(bool)
    solved = out["J"].where(out["success"] & np.isfinite(out["J"]))
    out["J_best"] = solved.groupby([out[k] for k in keys], dropna=False).transform("min")
    gap = out["J"] / out["J_best"].where(out["J_best"] > 0) - 1
    out["gap"] = gap.where(out["success"])
    return out


def planner_summary(df: pd.DataFrame, gaps: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per planner: cases, solved, success rate and the gap to the best per case.

    Parameters
    ----------
    df : pandas.DataFrame
        A planning study's records (any planners).
    gaps : pandas.DataFrame, optional
        ``best_gap_frame(df)``, when the caller has it already (computed if omitted).

    Returns
    -------
    pandas.DataFrame
        One row per planner, in the records' order: ``planner``, ``cases``, ``invalid``
        (cases of a drawn parameter set out of range, status ``"invalid"``), ``solved``,
        ``rate`` (solved / valid cases), ``compared`` (solved cases with a positive best J),
        ``best`` (cases where its J is the best), ``median`` and ``max`` of the gap to
        the best successful planner's J, and ``argmax`` (the shift of the largest; NaN
        where no gap is positive).
    """
    if gaps is None:
        gaps = best_gap_frame(df)
    status = df["status"].reindex(gaps.index) if "status" in df else None
    rows = []
    for name, g in gaps.groupby("planner", sort=False):
        d = g.dropna(subset=["gap"])
        # no positive gap (the best J everywhere): no shift to name
        top = d.loc[d["gap"].idxmax(), "shift"] if len(d) and d["gap"].max() > 0 else np.nan
        valid = g["success"] if status is None else g.loc[status[g.index] != "invalid", "success"]
        rows.append(
            {
                "planner": name,
                "cases": len(g),
                "invalid": len(g) - len(valid),
                "solved": int(g["success"].sum()),
                "rate": float(valid.mean()) if len(valid) else np.nan,
                "compared": len(d),
                "best": int((d["gap"] <= 0).sum()),
                "median": d["gap"].median() if len(d) else np.nan,
                "max": d["gap"].max() if len(d) else np.nan,
                "argmax": top,
            }
        )
    return pd.DataFrame(rows)


def error_summary(df: pd.DataFrame) -> pd.DataFrame:
    """Final tracking error per controller of a control study.

    Parameters
    ----------
    df : pandas.DataFrame
        A control study's records.

    Returns
    -------
    pandas.DataFrame
        Per ``planner`` (controller): ``n``, ``converged`` (fraction), ``median``,
        ``mean`` and ``max`` of ``final_norm``.
    """
    g = df.groupby("planner", sort=False)
    return pd.DataFrame(
        {
            "n": g.size(),
            "converged": g["converged"].mean(),
            "median": g["final_norm"].median(),
            "mean": g["final_norm"].mean(),
            "max": g["final_norm"].max(),
        }
    ).reset_index()


def _only_beta_and_optimum(df: pd.DataFrame) -> bool:
    """The study of the Beta planner against the optimum, whose report is specialised."""
    return set(df["planner"]) == {_BETA, _OPTIMUM}


def _planning(records: RecordSet) -> str:
    cfg, df = records.config, _frame(records)
    lines = [
        f"# {cfg['name']}: planning over the parameter space ({cfg['system']})",
        "",
        f"{num(len(df), 'd')} cases, {num(int(df['success'].sum()), 'd')} solved; "
        f"planners {', '.join(dict.fromkeys(df['planner']))}.",
        "",
    ]
    planners, sample = not _only_beta_and_optimum(df), "sample" in df.columns
    gaps = best_gap_frame(df) if planners or sample else None  # once for both sections
    if planners:
        lines += _planners_lines(df, gaps)
    if sample:
        lines += _sample_lines(df, gaps)
    if {_BETA, _OPTIMUM} <= set(df["planner"]):
        lines += _beta_lines(df, cfg.get("gap_resolution"))  # older records: no flat verdict
    return "\n".join(lines)


def _qname(q: float) -> str:
    return f"q{percent(q):g}"


def sample_summary(df: pd.DataFrame, gaps: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per planner, over a sampled study: parameter sets, invalid draws, gap quantiles.

    Parameters
    ----------
    df : pandas.DataFrame
        A planning study's records with a ``sample`` column (its ``[sample]`` points).
    gaps : pandas.DataFrame, optional
        ``best_gap_frame(df)``, when the caller has it already (computed if omitted).

    Returns
    -------
    pandas.DataFrame
        One row per planner: ``sets`` (parameter sets drawn), ``invalid`` (the sets
        whose drawn values were out of range), ``rate`` (solved / valid cases), ``q50``,
        ``q90``, ``q99`` and ``max`` of the gap to the best successful planner's J, and
        ``worst``: the sample index of the largest gap.
    """
    if gaps is None:
        gaps = best_gap_frame(df)
    status = df["status"].reindex(gaps.index)
    rows = []
    for name, g in gaps.groupby("planner", sort=False):
        valid = status[g.index] != "invalid"
        d = g.dropna(subset=["gap"])
        row = {"planner": name, "sets": g["sample"].nunique()}
        row["invalid"] = int(g.loc[~valid, "sample"].nunique())
        row["rate"] = float(g.loc[valid, "success"].mean()) if valid.any() else np.nan
        for q in QUANTILES:
            row[_qname(q)] = d["gap"].quantile(q) if len(d) else np.nan
        row["max"] = d["gap"].max() if len(d) else np.nan
        row["worst"] = d.loc[d["gap"].idxmax(), "sample"] if len(d) else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def _sample_lines(df: pd.DataFrame, gaps: pd.DataFrame) -> list[str]:
    """The distribution of the gap and the success rate over the drawn parameter sets."""
    s = sample_summary(df, gaps)
    worst = s.loc[s["max"].idxmax()] if s["max"].notna().any() else None
    lines = [
        f"Over the sample ({num(s['sets'].max(), 'd')} parameter sets drawn for "
        f"{', '.join(c.split('.', 1)[1] for c in _varied(df))}): the success rate over the "
        "cases whose drawn parameters are valid, and quantiles of the gap to the best "
        "planner [%]:",
        "",
        table(
            s,
            {
                "planner": "planner",
                "sets": "sets",
                "invalid": "invalid draws",
                "rate": "success [%]",
                **{_qname(q): f"gap, {percent(q):g} % quantile [%]" for q in QUANTILES},
                "max": "max gap [%]",
            },
            {
                "sets": "d",
                "invalid": "d",
                "rate": lambda v: pct(v, _G),
                **{k: (lambda v: pct(v, _G)) for k in [*map(_qname, QUANTILES), "max"]},
            },
        ),  # fmt: skip
        "",
    ]
    if worst is not None:
        at = df[df["sample"] == worst["worst"]].iloc[0]
        vals = ", ".join(f"{c.split('.', 1)[1]} = {num(at[c], _G)}" for c in _varied(df))
        lines += [
            f"The largest gap, {pct(worst['max'], _G)} % ({worst['planner']}), is at sample "
            f"{num(worst['worst'], 'd')}: {vals}.",
            "",
        ]
    return lines


def _planners_lines(df: pd.DataFrame, gaps: pd.DataFrame) -> list[str]:
    """Success rate and gap to the best successful planner, for any planners."""
    s = planner_summary(df, gaps)
    per_case = gaps.groupby(_case_keys(df), dropna=False)["J_best"].first()
    n_cases, n_solved = len(per_case), int(per_case.notna().sum())
    top = s.loc[s["best"].idxmax()]
    drawn_out = bool(s["invalid"].any())  # rates over the cases whose draws are valid
    cases = "valid cases" if drawn_out else "cases"
    if s["rate"].notna().any():
        steady = s.loc[s["rate"].idxmax()]
        rates = verdict(
            s["rate"].nunique() == 1,
            f"Every planner solved {pct(steady['rate'], _G)} % of its {cases}.",
            f"Highest success rate: {steady['planner']}, {pct(steady['rate'], _G)} %.",
        )
    else:
        rates = "No case is valid: every drawn parameter set is out of range."
    return [
        "Success of each planner, and the relative gap of its cost to the best successful "
        "planner's on the same case, J / J_best - 1 [%], over the cases it solved:",
        "",
        table(
            s,
            {
                "planner": "planner",
                "cases": "cases",
                **({"invalid": "invalid (drawn out of range)"} if drawn_out else {}),
                "solved": "solved",
                "rate": "success over valid cases [%]" if drawn_out else "success [%]",
                "best": "best on",
                "median": "median gap [%]",
                "max": "max gap [%]",
                "argmax": f"at {_shift_label(df)}",
            },
            {
                "cases": "d",
                "invalid": "d",
                "solved": "d",
                "rate": lambda v: pct(v, _G),
                "best": "d",
                "median": lambda v: pct(v, _G),
                "max": lambda v: pct(v, _G),
                "argmax": _G,
            },
        ),
        "",
        f"At least one planner solved {num(n_solved, 'd')} of the {num(n_cases, 'd')} "
        f"cases; {top['planner']} has the best cost on {num(top['best'], 'd')} of them.",
        rates,
        "",
    ]


def _beta_lines(df: pd.DataFrame, resolution: float | None = None) -> list[str]:
    """The Beta planner's gap to the optimum over the varied parameter."""
    gaps = gap_frame(df)
    by = _varied(df)[:1] or ["T"]
    g = gaps[gaps["ok"]].groupby(by[0])["gap"]
    summary = pd.DataFrame({"median": g.median(), "max": g.max(), "n": g.size()})
    at = gaps[gaps["ok"]].loc[g.idxmax(), "shift"].to_numpy()
    summary["argmax"] = np.where(summary["max"].to_numpy() > 0, at, np.nan)  # no gap: no shift
    summary = summary.reset_index()
    trend = summary["max"].to_numpy()
    rising, falling = bool(np.all(np.diff(trend) >= 0)), bool(np.all(np.diff(trend) <= 0))
    spread = float(np.ptp(trend)) if trend.size else 0.0
    shape = verdict(
        rising,
        f"The largest gap grows with {by[0]} over the studied values.",
        verdict(
            falling,
            f"The largest gap falls as {by[0]} grows over the studied values.",
            f"The largest gap is not monotone in {by[0]}.",
        ),
    )
    if resolution is not None and trend.size > 1 and spread <= resolution:
        shape = (
            f"The largest gap does not change with {by[0]} over the studied values (its "
            f"spread, {num(spread, '.2g')}, is below the {num(resolution, 'g')} the optima "
            "are told apart by)."
        )
    return [
        "Relative gap of the Beta planner to the converged optimum, "
        "J_beta / J_opt - 1 [%], over the shifts where both solved:",
        "",
        table(
            summary,
            {
                by[0]: by[0],
                "n": "cases",
                "median": "median gap [%]",
                "max": "max gap [%]",
                "argmax": f"at {_shift_label(df)}",
            },
            {"median": pct, "max": pct, "n": "d", "argmax": _G},
        ),
        "",
        shape,
        f"Overall largest gap: {pct(gaps.loc[gaps['ok'], 'gap'].max())} %; both planners solved "
        f"{num(int(gaps['ok'].sum()), 'd')} of {num(len(gaps), 'd')} points.",
        "",
    ]


def _control(records: RecordSet) -> str:
    cfg = records.config
    df = converged(_frame(records), cfg)
    s = error_summary(df)
    lines = [
        f"# {cfg['name']}: closed loop under plant mismatch ({cfg['system']})",
        "",
        f"{num(len(df), 'd')} closed-loop runs; final error ||x(t_end) - target||; "
        f"{tolerance_text(cfg)}:",
        "",
        table(
            s,
            {
                "planner": "controller",
                "n": "runs",
                "converged": "converged [%]",
                "median": "median",
                "mean": "mean",
                "max": "max",
            },
            {"n": "d", "converged": lambda v: pct(v, ".0f"), "median": _G, "mean": _G, "max": _G},
        ),
        "",
    ]
    if {_ON, _OFF} <= set(s["planner"]):
        med = s.set_index("planner")["median"]
        lines.append(
            verdict(
                med[_ON] < med[_OFF],
                "FAT's median final tracking error is lower than with adaptation off.",
                "FAT's median final tracking error is not lower than with adaptation off.",
            )
        )
        if "sample" in df.columns:
            p = df.pivot_table(index="sample", columns="planner", values="final_norm")
            better = float((p[_ON] < p[_OFF]).mean())
            lines.append(
                f"On {pct(better, '.0f')} % of the sampled plants FAT ends closer to the "
                "target than the same controller with adaptation off."
            )
        lines.append("")
    return "\n".join(lines)


def render(records: RecordSet) -> dict[str, str]:
    """The Markdown report of a study.

    Parameters
    ----------
    records : RecordSet
        The study's records (its config says its kind and name).

    Returns
    -------
    dict[str, str]
        ``{"<name>.md": Markdown}``.
    """
    cfg = records.config
    text = _planning(records) if cfg["kind"] == "planning" else _control(records)
    return {f"{cfg['name']}.md": text}


def _heatmap(gaps: pd.DataFrame, param: str, path: Path, xlabel: str) -> Path:
    plt = _fig._plt()
    grid = gaps.pivot_table(index=param, columns="shift", values="gap").map(percent)
    fig, ax = plt.subplots()
    shifts, values = grid.columns.to_numpy(), grid.index.to_numpy()
    im = ax.imshow(grid.to_numpy(), aspect="auto", origin="lower", interpolation="nearest")
    ax.set_xticks(np.arange(len(shifts)), [num(v, _G) for v in shifts])
    ax.set_yticks(np.arange(len(values)), [num(v, _G) for v in values])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(param)
    ax.set_title("Beta planner: J_beta / J_opt - 1 [%]")
    fig.colorbar(im, ax=ax)
    return _fig.save(fig, path)


def _planners_figure(df: pd.DataFrame, gaps: pd.DataFrame, path: Path) -> Path:
    """Success rate per planner, and each planner's gap to the best over the shift."""
    plt = _fig._plt()
    s = planner_summary(df, gaps)
    fig, (a, b) = plt.subplots(1, len(("rate", "gap")))
    a.bar(s["planner"], s["rate"].map(percent))
    a.set_ylabel("valid cases solved [%]" if s["invalid"].any() else "cases solved [%]")
    a.set_title("success rate")
    for name in s["planner"]:
        g = gaps[gaps["planner"] == name].groupby("shift")["gap"].max().dropna()
        b.plot(g.index, g.map(percent), marker="o", label=name)
    b.set_xlabel(_shift_label(df))
    b.set_ylabel("J / J_best - 1 [%]")
    b.set_title("gap to the best\n(largest per shift)")
    return _fig.save(fig, path, b)


def _sample_figure(df: pd.DataFrame, gaps: pd.DataFrame, path: Path) -> Path:
    """Each planner's gap to the best against every drawn parameter (log scale)."""
    plt = _fig._plt()
    params = _varied(df)
    fig, axes = plt.subplots(1, len(params), sharey=True, squeeze=False)
    for ax, col in zip(axes[0], params, strict=True):
        for name, g in gaps.groupby("planner", sort=False):
            d = g.dropna(subset=["gap"])
            d = d[d["gap"] > 0]  # the best planner's own zeros have no logarithm
            if len(d):  # a planner with no point on the log axis gets no legend entry
                ax.scatter(d[col], d["gap"].map(percent), label=name, **_fig.SCATTER)
        ax.set_xscale("linear")
        ax.set_yscale("log")
        ax.set_xlabel(col.split(".", 1)[1])
    axes[0][0].set_ylabel("J / J_best - 1 [%]")
    return _fig.save(fig, path, *axes[0])


def _errors(df: pd.DataFrame, path: Path) -> Path:
    plt = _fig._plt()
    fig, (a, b) = plt.subplots(1, len((_ON, _OFF)))
    names = list(dict.fromkeys(df["planner"]))
    data = [df.loc[df["planner"] == n, "final_norm"].dropna().to_numpy() for n in names]
    a.boxplot(data, tick_labels=names)
    a.set_yscale("log")
    a.set_ylabel("final error ||x(t_end) - target||")
    edges = np.histogram_bin_edges(np.log10(np.concatenate(data)), bins="auto")
    for n, d in zip(names, data, strict=True):
        b.hist(np.log10(d), bins=edges, alpha=1 / len(names), label=n)
    b.set_xlabel("log10 final error")
    b.set_ylabel("runs")
    return _fig.save(fig, path, a, b)


def space_figures(records: RecordSet, out: str | os.PathLike) -> list[Path]:
    """Figures of a study: planners' success and gaps, the Beta gap heatmap, or errors.

    A planning study gets the success rate and gap to the best of each planner, except a
    study of exactly ``beta`` and the ``optimum``, which gets the heatmap of the Beta
    planner's gap instead (and a study of more planners, both); a control study gets the
    distributions of the final error.

    Parameters
    ----------
    records : RecordSet
        The study's records.
    out : path
        Figure folder (created if needed).

    Returns
    -------
    list of Path
        The PNGs written.
    """
    cfg, df = records.config, _frame(records)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    name = cfg["name"]
    if cfg["kind"] == "planning":
        paths = []
        planners = not _only_beta_and_optimum(df)
        sample = "sample" in df.columns and bool(_varied(df))
        gaps = best_gap_frame(df) if planners or sample else None  # once for both figures
        if planners:
            paths.append(_planners_figure(df, gaps, folder / f"{name}_planners.png"))
        if sample:
            paths.append(_sample_figure(df, gaps, folder / f"{name}_sample.png"))
        gap = gap_frame(df) if {_BETA, _OPTIMUM} <= set(df["planner"]) else None
        if gap is not None and gap["gap"].notna().any():  # no gap at all: nothing to draw
            param = (_varied(df) or ["T"])[0]
            paths.append(_heatmap(gap, param, folder / f"{name}_gap.png", _shift_label(df)))
        return paths
    return [_errors(df, folder / f"{name}_final_error.png")]
