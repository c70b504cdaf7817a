"""Render results/pareto.md from the ``pareto`` records (runtime against gap)."""

from __future__ import annotations

import pandas as pd

from ..harness.records import RecordSet
from .markdown import in_ms, num, table, verdict, yes_no

__all__ = ["render", "front", "qualifying"]


def front(d: pd.DataFrame) -> pd.Series:
    """Which rows of one system are on the Pareto front (no planner faster and closer).

    Parameters
    ----------
    d : pandas.DataFrame
        One system's ``pareto`` rows.

    Returns
    -------
    pandas.Series of bool
        True where no other successful row has both a smaller ``median_s`` and a smaller
        ``|gap|``.
    """
    ok = d[d["success"].astype(bool)]
    gap, t = ok["gap"].abs(), ok["median_s"]
    on = {i: not ((t < t[i]) & (gap < gap[i])).any() for i in ok.index}
    return pd.Series([on.get(i, False) for i in d.index], index=d.index)


def qualifying(p: pd.DataFrame, cfg) -> pd.DataFrame:
    """Rows (other than the reference) within ``gap_target`` at ``speedup_target`` or more.

    Parameters
    ----------
    p : pandas.DataFrame
        The ``pareto`` records.
    cfg : Mapping
        The study's configuration.

    Returns
    -------
    pandas.DataFrame
        The successful rows meeting both targets.
    """
    close = p["gap"].abs() <= cfg["gap_target"]
    fast = p["speedup"] >= cfg["speedup_target"]
    other = p["planner"] != cfg["reference"]
    return p[close & fast & other & p["success"].astype(bool)]


def _findings(p: pd.DataFrame, cfg) -> list[str]:
    out = []
    for system, d in p.groupby("system", sort=False):
        cand = d[(d["planner"] != cfg["reference"]) & d["success"].astype(bool)]
        close = cand[cand["gap"].abs() <= cfg["gap_target"]]
        fastest_close = close.loc[close["speedup"].idxmax()] if len(close) else None
        best = cand.loc[cand["gap"].abs().idxmin()]
        text = f"- {system}: closest non-reference planner {best['planner']} (gap "
        text += f"{num(best['gap'], '.2e')}, {num(best['speedup'], '.3g')}x faster than "
        text += f"{cfg['reference']}); "
        if fastest_close is None:
            text += f"no planner is within {num(cfg['gap_target'], 'g')} of the optimum."
        else:
            text += (
                f"the fastest within {num(cfg['gap_target'], 'g')} is "
                f"{fastest_close['planner']} at {num(fastest_close['speedup'], '.3g')}x, "
                + verdict(
                    fastest_close["speedup"] >= cfg["speedup_target"],
                    "which meets",
                    "which misses",
                )
                + f" the {num(cfg['speedup_target'], 'g')}x target."
            )
        out.append(text)
    return out


def render(records: RecordSet) -> dict[str, str]:
    """results/pareto.md.

    Parameters
    ----------
    records : RecordSet
        The ``pareto`` records.

    Returns
    -------
    dict[str, str]
        ``{"pareto.md": text}``.
    """
    p, cfg = records["pareto"].copy(), records.config
    p["front"] = pd.concat([front(d) for _, d in p.groupby("system", sort=False)])
    found = qualifying(p, cfg)
    lines = [
        "# Planners' Pareto front: runtime against the gap to the optimum",
        "",
        f"Every planner at {num(cfg['shift_pi'], 'g')}pi, T = {num(cfg['T'], 'g')} s, "
        "timed side by side in one process (median `solve_time_s`: the solve only, "
        f"compilation and the independent check excluded; {cfg['repeat']} calls, "
        f"{cfg['repeat_reference']} for {cfg['reference']}). The gap is J / J* - 1 with "
        "J* the OCP's converged optimum (Richardson extrapolation); a negative gap is "
        "a plan below the extrapolated optimum, within its error. Figure: "
        "`figures/pareto.png`.",
        "",
        "## The question",
        "",
        f"Is any planner within {num(cfg['gap_target'], 'g')} of the optimum and at least "
        f"{num(cfg['speedup_target'], 'g')} times faster than {cfg['reference']}? "
        + verdict(
            len(found) > 0,
            "**Yes**: " + ", ".join(f"{r.planner} on {r.system}" for r in found.itertuples()),
            "**No**, on no system.",
        ),
        "",
        *_findings(p, cfg),
        "",
        "## Every planner",
        "",
        table(
            p,
            {
                "system": "system",
                "planner": "planner",
                "success": "verified",
                "J": "J",
                "gap": "gap",
                "median_s": "median [ms]",
                "speedup": f"x faster than {cfg['reference']}",
                "iterations": "iterations",
                "front": "on the front",
            },
            {
                "success": yes_no,
                "J": ".10g",
                "gap": ".2e",
                "median_s": in_ms(".3g"),
                "speedup": ".3g",
                "iterations": "g",
                "front": yes_no,
            },
        ),
        "",
        "Machine and versions: `manifest.json`, entry `pareto`.",
    ]
    return {"pareto.md": "\n".join(lines) + "\n"}
