"""Render results/ocp_refinement.md from the ``ocp`` records."""

from __future__ import annotations

from collections.abc import Mapping

import pandas as pd

from ..harness.records import RecordSet
from .markdown import headed, in_ms, num, table, verdict, yes_no

__all__ = ["render"]


def _colloc_findings(col, cfg) -> list[str]:
    out = []
    N0, d0 = cfg["collocation_default"]
    target = cfg["collocation_target_rtol"]
    for system, d in col.groupby("system", sort=False):
        row = d[(d["N"] == N0) & (d["degree"] == d0)]
        err = float(row["rel_err"].abs().iloc[0]) if len(row) else float("nan")
        orders = []
        for deg, dd in d.groupby("degree", sort=False):
            # the order where both errors stand above the floor of the reference
            e = dd["rel_err"].abs()
            ok = dd[(e > cfg["reference_floor"]) & (e.shift(1) > cfg["reference_floor"])]
            lo, hi = float(ok["order"].min()), float(ok["order"].max())
            top = f"{num(lo, '.1f')}-{num(hi, '.1f')}" if len(ok) else "n/a"
            asym = cfg["asymptotic_order_per_degree"] * deg
            orders.append(f"degree {deg}: {top} (asymptotically {asym})")
        out.append(
            f"- {system}: observed order " + ", ".join(orders) + "; at the default "
            f"N = {N0}, degree {d0}: "
            + verdict(
                err <= target,
                f"|J / J* - 1| = {num(err, '.1e')} <= {num(target, 'g')}",
                f"|J / J* - 1| = {num(err, '.1e')} > {num(target, 'g')} (target **missed**)",
            )
            + "."
        )
    return out


def _findings(ref, gs, cfg) -> list[str]:
    out = []
    for system, d in ref.groupby("system", sort=False):
        last = d.iloc[-1]
        at_default = d[d["N"] == cfg["default_N"]]
        err = float(at_default["rel_err"].abs().iloc[0]) if len(at_default) else float("nan")
        out.append(
            f"- {system}: observed order {num(last['order'], '.3f')} on the finest grids "
            f"(expected {num(cfg['expected_order'], 'g')}); at the default N = "
            f"{cfg['default_N']} J is {num(err, '.2e')} (relative) above the extrapolated "
            "optimum."
        )
    for system, d in gs.groupby("system", sort=False):
        spread = d["J"].max() / d["J"].min() - 1
        same = bool(d["success"].all()) and spread <= cfg["same_optimum_rtol"]
        by = d.set_index("guess")["iterations"]
        beta_fewest = "beta" in by and by["beta"] <= by.drop("beta").min()
        out.append(
            f"- {system}, initial guess: "
            + verdict(
                same,
                f"all {len(d)} guesses reach the same optimum (J spread "
                f"{num(spread, '.1e')} <= {num(cfg['same_optimum_rtol'], 'g')})",
                f"the guesses do **not** all reach the same optimum (J spread "
                f"{num(spread, '.1e')}, or a failed solve)",
            )
            + "; "
            + verdict(
                beta_fewest,
                f"the Beta guess needs the fewest IPOPT iterations ({by.get('beta')}).",
                f"the Beta guess does **not** save iterations ({by.get('beta')} against "
                f"{by.drop('beta', errors='ignore').min()}).",
            )
        )
    return out


#: Every table writes the solve time in milliseconds under this header.
_SOLVE_MS = {"solve_time_s": "solve [ms]"}

_REFINEMENT_COLUMNS = (
    "system",
    "N",
    "J",
    "success",
    "iterations",
    "solve_time_s",
    "order",
    "J_extrapolated",
    "rel_err",
)
_REFINEMENT_FORMATS = {
    "N": "d",
    "J": ".12g",
    "success": yes_no,
    "iterations": "d",
    "solve_time_s": in_ms(".1f"),
    "order": ".3f",
    "J_extrapolated": ".12g",
    "rel_err": "+.2e",
}
_GUESS_COLUMNS = ("system", "guess", "success", "iterations", "solve_time_s", "J")
_GUESS_FORMATS = {
    "success": yes_no,
    "iterations": "d",
    "solve_time_s": in_ms(".1f"),
    "J": ".12g",
}
_COLLOCATION_COLUMNS = (
    "system",
    "degree",
    "N",
    "J",
    "success",
    "iterations",
    "solve_time_s",
    "order",
    "rel_err",
    "est_rel_err",
)
_COLLOCATION_FORMATS = {
    "degree": "d",
    "N": "d",
    # two more digits than the shooting table: high-degree collocation converges past what
    # 12 significant digits of J resolve
    "J": ".14g",
    "success": yes_no,
    "iterations": "d",
    "solve_time_s": in_ms(".1f"),
    "order": ".1f",
    "rel_err": "+.2e",
    "est_rel_err": "+.1e",
}


def _refinement_section(ref: pd.DataFrame, cfg: Mapping) -> list[str]:
    """Title, the problem solved and the multiple-shooting refinement table.

    Parameters
    ----------
    ref : pandas.DataFrame
        The ``ocp_refinement`` record.
    cfg : Mapping
        The study configuration (``shift_pi``, ``T``, ``substeps``).

    Returns
    -------
    list of str
        Markdown lines.
    """
    return [
        f"# Minimum-effort OCP: grid refinement and initial guess "
        f"(shift {cfg['shift_pi']}pi, T = {num(cfg['T'], 'g')} s)",
        "",
        "Regenerated by `pdfbench reproduce --only ocp`. Multiple shooting, piecewise-linear "
        f"u, RK4 with {cfg['substeps']} substeps. `order` is the convergence order observed "
        "on this and the two coarser grids, `J_extrapolated` the Richardson limit with that "
        "order, `rel_err` the error against the limit from the finest grids.",
        "",
        table(ref, headed(_REFINEMENT_COLUMNS, **_SOLVE_MS), _REFINEMENT_FORMATS),
        "",
    ]


def _guess_section(gs: pd.DataFrame, cfg: Mapping) -> list[str]:
    """The initial-guess table.

    Parameters
    ----------
    gs : pandas.DataFrame
        The ``ocp_guesses`` record.
    cfg : Mapping
        The study configuration (``guess_repeat``).

    Returns
    -------
    list of str
        Markdown lines.
    """
    return [
        f"## Initial guess (default plan_ocp; median of {cfg['guess_repeat']} solves)",
        "",
        table(gs, headed(_GUESS_COLUMNS, **_SOLVE_MS), _GUESS_FORMATS),
        "",
    ]


def _collocation_section(col: pd.DataFrame | None, cfg: Mapping) -> list[str]:
    """Gauss-Legendre collocation against the shooting reference, with its findings.

    Parameters
    ----------
    col : pandas.DataFrame or None
        The ``ocp_collocation`` record; records of an older run may not have it.
    cfg : Mapping
        The study configuration (``reference_floor`` and the collocation targets).

    Returns
    -------
    list of str
        Markdown lines; none when there is no collocation record.
    """
    if col is None or not len(col):
        return []
    return [
        "## Gauss-Legendre collocation (the default discretisation)",
        "",
        "`rel_err` is J against the Richardson limit of multiple shooting "
        "(`J_extrapolated`, from `converged_cost`: an independent reference good to "
        f"about {num(cfg['reference_floor'], 'g')}), `order` the order observed from the "
        "errors on this and the coarser grid, `est_rel_err` the plan's own a-posteriori "
        "estimate (the adjoint-weighted miss of a CVODES simulation, whose accuracy is "
        "its floor).",
        "",
        table(col, headed(_COLLOCATION_COLUMNS, **_SOLVE_MS), _COLLOCATION_FORMATS),
        "",
        "### Findings (computed from the table above)",
        "",
        *_colloc_findings(col, cfg),
        "",
    ]


def render(records: RecordSet) -> dict[str, str]:
    """The OCP refinement report.

    Parameters
    ----------
    records : RecordSet
        The ``ocp`` records.

    Returns
    -------
    dict[str, str]
        ``{"ocp_refinement.md": text}``.
    """
    cfg = records.config
    ref, gs = records["ocp_refinement"], records["ocp_guesses"]
    md = [
        *_refinement_section(ref, cfg),
        *_guess_section(gs, cfg),
        "## Findings (computed from the tables above)",
        "",
        *_findings(ref, gs, cfg),
        "",
        *_collocation_section(records.frames.get("ocp_collocation"), cfg),
    ]
    return {"ocp_refinement.md": "\n".join(md)}
