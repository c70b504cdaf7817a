"""Render Tables I and II (and the other systems' tables) from the ``tables`` records."""

from __future__ import annotations

import pandas as pd

from ..harness.records import RecordSet
from ..paper import CLAIMS
from ..validation import InputError
from .markdown import in_ms, in_us, num, pct, percent, table, verdict, yes_no

__all__ = ["render", "render_table", "derived"]

_PAPER_NUMBERS = {"cartpole": "I", "ballbot": "II"}
_ORIENTATION = {
    "inverted_cartpole": "the inverted pendulum on a cart, the physical system the paper's "
    "text describes (its printed eqs. (43)-(44) have the pendulum hanging)",
    "upright_ballbot": "the balancing ballbot, the physical system the paper's text "
    "describes (its printed eqs. (45)-(46) have the body hanging)",
}

_COLUMNS = {
    "shift_pi": "shift [pi]",
    "J_ocp": "J_ocp",
    "J_ocp_paper": "J_ocp paper",
    "dev_ocp": "dev",
    "J_beta": "J_beta",
    "J_beta_paper": "J_beta paper",
    "dev_beta": "dev",
    "gap": "gap %",
    "gap_paper": "gap % paper",
    "time_ocp_s": "t_ocp [ms]",
    "time_beta_s": "t_beta [us]",
    "speedup": "speedup",
    "qb_diff_rad": "max abs(q_b,beta - q_b,ocp) [rad]",
    "success": "ok",
}
_NEW_SYSTEM_COLUMNS = [
    c for c in _COLUMNS if c not in ("J_ocp_paper", "dev_ocp", "J_beta_paper", "dev_beta")
]
_COLUMNS_NEW = {c: _COLUMNS[c] for c in _NEW_SYSTEM_COLUMNS if c != "gap_paper"}
_FORMATS = {
    "shift_pi": ".0f",
    "dev_ocp": "+.1e",
    "dev_beta": "+.1e",
    "gap": lambda v: pct(v + 0.0, ".5f").replace("-0.00000", "0.00000"),
    "gap_paper": lambda v: pct(v + 0.0, ".5f").replace("-0.00000", "0.00000"),
    "time_ocp_s": in_ms(".3g"),
    "time_beta_s": in_us(".3g"),
    "speedup": ".0f",
    "qb_diff_rad": ".2e",
    "success": yes_no,
}


def derived(df: pd.DataFrame) -> pd.DataFrame:
    """The table's summary columns recomputed from its primary quantities (J and times).

    A report never trusts a stored ratio: ``gap``, ``gap_paper``, ``dev_*``, ``crosscheck``
    and ``speedup`` are computed here from ``J_ocp``, ``J_beta``, the printed values, the
    Richardson reference and the times, so an edited summary column cannot make the
    report disagree with its numbers.

    Parameters
    ----------
    df : pandas.DataFrame
        A ``tables`` record.

    Returns
    -------
    pandas.DataFrame
        A copy with those columns recomputed.
    """
    d = df.copy()
    d["gap"] = d["J_beta"] / d["J_ocp"] - 1
    d["gap_paper"] = d["J_beta_paper"] / d["J_ocp_paper"] - 1
    d["dev_ocp"] = d["J_ocp"] / d["J_ocp_paper"] - 1
    d["dev_beta"] = d["J_beta"] / d["J_beta_paper"] - 1
    d["crosscheck"] = d["J_ocp"] / d["J_ocp_richardson"] - 1
    d["speedup"] = d["time_ocp_s"] / d["time_beta_s"]
    return d


def _quoted_claims(config) -> dict:
    """The claims as the paper states them; a record set that quotes others is refused."""
    for system, claim in config["claims"].items():
        paper = config["compared_with"].get(system)
        if paper in CLAIMS and dict(claim) != dict(CLAIMS[paper]):
            raise InputError(
                f"the tables records quote the paper's claim for {system} as {dict(claim)}, "
                f"but the paper states {dict(CLAIMS[paper])}: recompute with `pdfbench tables`"
            )
    return config["claims"]


def _consistent(d: pd.DataFrame) -> list[str]:
    """A Beta plan can never cost less than the optimum: say so if the records claim it."""
    below = d[d["J_beta"] < d["J_ocp"] * (1 - d["crosscheck_tol"])]
    if below.empty:
        return []
    shifts = ", ".join(f"{num(k, '.0f')}pi" for k in below["shift_pi"])
    return [
        f"**Inconsistent records: J_beta is below the optimum J_ocp at {shifts}**, which no "
        "correct optimum allows; these rows cannot be trusted."
    ]


def _intro(d: pd.DataFrame, config) -> list[str]:
    grids = config["optimum_grids"]
    worst = d["crosscheck"].abs().max()
    return [
        "`J_ocp` is the default OCP plan's own cost (Gauss-Legendre collocation, N = "
        f"{config['timed_ocp_grid']} intervals of degree {config['timed_ocp_degree']}), the "
        "plan that is timed. Cross-check: multiple shooting on N = "
        f"{grids[0]} and {grids[-1]} intervals, Richardson-extrapolated, agrees with it to "
        f"{num(worst, '.2e')} (relative) in this table, "
        + verdict(
            worst <= config["crosscheck_tol"],
            f"within the {num(config['crosscheck_tol'], 'g')} target.",
            f"**outside** the {num(config['crosscheck_tol'], 'g')} target.",
        )
        + f" Times are medians of repeated calls in the same run (Beta: "
        f"{config['repeat']['beta']}, OCP: {config['repeat']['ocp']} calls), each the whole "
        "verified call end to end (the solve and its independent check, as `pdfbench."
        "run_planner` returns them); `speedup` = t_ocp / t_beta. `gap %` is how much more "
        "the Beta plan costs than the OCP plan.",
        "",
    ]


def _claims(system: str, d: pd.DataFrame, config) -> list[str]:
    claim = _quoted_claims(config).get(system)
    if claim is None:
        return []
    gap = percent(d["gap"].max())
    qdiff = d["qb_diff_rad"].max()
    return [
        f"Claim, Beta costs at most {num(claim['gap_pct'], 'g')} % more than the optimum: "
        f"measured max gap {pct(d['gap'].max())} % (the paper's own rows: "
        f"{pct(d['gap_paper'].max())} %): "
        + verdict(gap <= claim["gap_pct"], "**holds**.", "**does not hold**."),
        f"Claim, the base motions differ by less than {num(claim['qb_diff_rad'], 'g')} rad: "
        f"measured max |q_b,beta - q_b,ocp| = {num(qdiff, '.3e')} rad: "
        + verdict(qdiff < claim["qb_diff_rad"], "**holds**.", "**does not hold**."),
    ]


def _fidelity(d: pd.DataFrame, tol: float) -> str:
    dev = pd.concat([d["dev_ocp"].abs(), d["dev_beta"].abs()], axis=1).max(axis=1)
    bad = d[dev > tol]
    worst = num(dev.max(), ".2e")
    if bad.empty:
        return (
            f"Fidelity: every row within {num(tol, 'g')} of the printed values "
            f"(largest deviation {worst})."
        )
    shifts = ", ".join(f"{num(k, '.0f')}pi" for k in bad["shift_pi"])
    return (
        f"Fidelity: **{len(bad)} of {len(d)} rows deviate by more than {num(tol, 'g')}** "
        f"({shifts}; largest {worst}). Why: see results/REPRODUCTION.md."
    )


def render_table(system: str, df: pd.DataFrame, config) -> str:
    """The Markdown report of one system's table.

    Parameters
    ----------
    system : str
        System name.
    df : pandas.DataFrame
        Its ``tables`` record.
    config : Mapping
        The study configuration.

    Returns
    -------
    str
        The report.
    """
    df = derived(df)
    df["crosscheck_tol"] = config["crosscheck_tol"]
    T = num(df["T"].iloc[0], "g")
    paper = config["compared_with"].get(system)
    number = _PAPER_NUMBERS.get(paper)
    if number and paper != system:
        title = f"# Table {number} beside {system}, J = 1/2 int u^2 dt, T = {T} s"
        lead = (
            f"Regenerated by `pdfbench tables`: {_ORIENTATION.get(system, system)}, with the "
            f"same parameters, beside the paper's printed Table {number}, to test which "
            "orientation the paper computed with (results/REPRODUCTION.md). The fidelity "
            f"target is {num(config['fidelity_tol'], 'g')}."
        )
    elif number:
        title = f"# Table {number}: {system}, J = 1/2 int u^2 dt, T = {T} s"
        lead = (
            "Regenerated by `pdfbench tables`; the paper's printed values sit beside ours. "
            "`dev` columns are relative deviations from the printed values; the fidelity "
            f"target is {num(config['fidelity_tol'], 'g')}."
        )
    else:
        title = f"# {system}: both planners at the paper's shifts, T = {T} s"
        lead = (
            "Not in the paper; built from its Lagrangian by `pdfbench.models.from_lagrangian` "
            "and run through the same planners and harness unchanged. Regenerated by "
            "`pdfbench tables`."
        )
    out = [title, "", lead, ""] + _intro(df, config)
    for variant, d in df.groupby("variant", sort=False):
        out += [f"## Variant `{variant}`", "", f"Parameters: `{d['params'].iloc[0]}`", ""]
        cols = _COLUMNS if number else _COLUMNS_NEW
        out += [table(d, cols, _FORMATS), ""]
        out += _consistent(d)
        if number:
            out.append(_fidelity(d, config["fidelity_tol"]))
            out += _claims(system, d, config)
        else:
            out.append(
                f"Max gap {pct(d['gap'].max())} %; max base-motion difference "
                f"{num(d['qb_diff_rad'].max(), '.3e')} rad."
            )
        out.append(
            f"Speed: OCP/Beta time ratio from {num(d['speedup'].min(), '.0f')} to "
            f"{num(d['speedup'].max(), '.0f')} (median {num(d['speedup'].median(), '.0f')})."
        )
        out.append(
            verdict(
                d["success"].all(),
                "Every plan in this table passed its independent check.",
                f"**{int((~d['success'].astype(bool)).sum())} rows failed** (solver or check).",
            )
        )
        out.append("")
        out += _other_planners(d, config.get("extra_planners", []))
    return "\n".join(out)


def _other_planners(d: pd.DataFrame, names) -> list[str]:
    """The planners added beside the two (``pdfbench tables --planners beta,ocp,NAME``)."""
    if not names:
        return []
    long = pd.concat(
        [
            pd.DataFrame(
                {
                    "shift_pi": d["shift_pi"],
                    "planner": p,
                    "J": d[f"J_{p}"],
                    "gap": d[f"gap_{p}"],
                    "speedup": d["time_ocp_s"] / d[f"time_{p}_s"],
                    "success": d[f"success_{p}"],
                }
            )
            for p in names
        ]
    )
    failed = int((~long["success"].astype(bool)).sum())
    return [
        f"### Other planners: {', '.join(names)}",
        "",
        "Registered planners run through the same harness and independent check; `gap` "
        "is J / J* - 1 against the same extrapolated optimum, `speedup` is t_ocp over the "
        "planner's median time.",
        "",
        table(
            long,
            {
                "planner": "planner",
                "shift_pi": "shift / pi",
                "J": "J",
                "gap": "gap",
                "speedup": "speedup",
                "success": "verified",
            },
            {"shift_pi": "g", "J": ".10g", "gap": ".3e", "speedup": ".3g", "success": yes_no},
        ),
        "",
        verdict(
            failed == 0,
            "Every plan of these planners passed the independent check.",
            f"**{failed} plans failed** (solver or independent check).",
        ),
        "",
    ]


def render(records: RecordSet) -> dict[str, str]:
    """Every table report.

    Parameters
    ----------
    records : RecordSet
        The ``tables`` records.

    Returns
    -------
    dict[str, str]
        File name (``table1.md``, ...) -> Markdown.
    """
    cfg = records.config
    return {
        f"{cfg['records'][s]}.md": render_table(s, records[cfg["records"][s]], cfg)
        for s in cfg["systems"]
    }
