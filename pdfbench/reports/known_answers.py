"""Render results/known_answers.md from the ``known_answers`` records."""

from __future__ import annotations

import math

import pandas as pd

from ..harness.records import RecordSet
from ..planning.transfer import TRANSFER_ORDER
from .markdown import headed, in_ms, num, table, verdict, yes_no

__all__ = ["render"]


def _closer(row, cfg) -> str:
    """Which of the published value and pdfbench's finest grid is nearer the estimate."""
    est = row["estimate"]
    unc = max(row["estimate_uncertainty"], cfg["noise_rtol"] * abs(est))
    d_pub = abs(row["published"] - est)
    d_pdf = abs(row["finest_cost"] - est)
    if not (math.isfinite(est) and math.isfinite(unc)):
        return "no converged estimate, so no ranking."
    if row["published_exact"]:
        off = abs(row["finest_cost"] - row["published"])
        return (
            f"the published value is the exact optimum; pdfbench's finest grid "
            f"(N = {num(row['finest_N'], 'd')}) is {num(off, '.1e')} from it."
        )
    if d_pub <= unc:
        return (
            f"the published value is within the estimate's uncertainty or solver noise "
            f"({num(d_pub, '.2e')} <= {num(unc, '.2e')}): refinement cannot rank them."
        )
    return verdict(
        d_pdf + unc < d_pub,
        f"pdfbench's finest grid (N = {num(row['finest_N'], 'd')}) is closer to the "
        f"continuous optimum than the published value: {num(d_pdf, '.2e')} against "
        f"{num(d_pub, '.2e')} from the estimate {num(est, '.10g')} (uncertain to "
        f"{num(unc, '.1e')}).",
        f"the published value is **closer** to the continuous optimum than pdfbench's "
        f"finest grid: {num(d_pub, '.2e')} against {num(d_pdf, '.2e')} from the estimate "
        f"{num(est, '.10g')} (uncertain to {num(unc, '.1e')}).",
    )


def _order(row) -> str:
    o = row["order"]
    if row["estimate_method"] == "richardson":
        return f"observed order {num(o, '.3f')} on the finest grids"
    return (
        "no order observable (the grids' J differ by solver noise or not monotonically), "
        "so the estimate is the finest grid"
    )


def derived(ka):
    """The comparisons recomputed from the costs they compare (never read from the record).

    Parameters
    ----------
    ka : pandas.DataFrame
        The ``known_answers`` record.

    Returns
    -------
    pandas.DataFrame
        A copy with ``plan_vs_published``, ``estimate_vs_published`` and
        ``plan_vs_estimate`` recomputed from ``plan_cost``, ``published`` and ``estimate``.
    """
    ka = ka.copy()
    ka["plan_vs_published"] = (ka["plan_cost"] - ka["published"]) / ka["published"]
    ka["estimate_vs_published"] = (ka["estimate"] - ka["published"]) / ka["published"]
    ka["plan_vs_estimate"] = (ka["plan_cost"] - ka["estimate"]) / ka["estimate"]
    return ka


def _findings(ka, cfg) -> list[str]:
    ka = derived(ka)
    out = []
    for _, r in ka.iterrows():
        pub_ok = abs(r["plan_vs_published"]) <= r["compare_rtol"]
        what = verdict(r["published_exact"], "exact value", "stated precision")
        own_ok = abs(r["plan_vs_estimate"]) <= cfg["agree_rtol"]
        line = (
            f"- **{r['problem']}**: "
            + verdict(
                r["plan_success"],
                f"verified plan (N = {num(r['plan_N'], 'd')}, final-state error "
                f"{num(r['plan_residual'], '.1e')})",
                "the plan **failed**: " + str(r["plan_message"]),
            )
            + "; "
            + verdict(
                pub_ok,
                f"agrees with the published {num(r['published'], '.10g')} (its {what}) to "
                f"{num(r['plan_vs_published'], '+.2e')} relative, within "
                f"{num(r['compare_rtol'], 'g')}",
                f"does **not** agree with the published {num(r['published'], '.10g')} "
                f"(its {what}): {num(r['plan_vs_published'], '+.2e')} relative, beyond "
                f"{num(r['compare_rtol'], 'g')}",
            )
            + "; "
            + verdict(
                own_ok,
                f"agrees with pdfbench's refined estimate to {num(r['plan_vs_estimate'], '+.1e')} "
                f"(within {num(cfg['agree_rtol'], 'g')})",
                f"differs from pdfbench's refined estimate by "
                f"{num(r['plan_vs_estimate'], '+.1e')} (beyond {num(cfg['agree_rtol'], 'g')})",
            )
            + f"; {_order(r)}; "
            + _closer(r, cfg)
        )
        twin = r["same_optimum_as"]
        if isinstance(twin, str) and twin:
            other = ka.set_index("problem").loc[twin]
            gap = abs(r["estimate"] - other["estimate"])
            tol = r["estimate_uncertainty"] + other["estimate_uncertainty"]
            line += " " + verdict(
                gap <= tol,
                f"Its converged estimate equals {twin}'s to {num(gap, '.1e')} (within their "
                f"uncertainties, {num(tol, '.1e')}): the extra condition leaves the "
                "continuous optimum unchanged and only slows the convergence (observed order "
                f"{num(r['order'], '.3f')}).",
                f"Its converged estimate differs from {twin}'s by {num(gap, '.1e')}, beyond "
                f"their uncertainties ({num(tol, '.1e')}).",
            )
        if math.isfinite(r["qb_singular"]):
            line += " " + verdict(
                r["plan_qb_peak"] > r["qb_singular"],
                f"The motion passes |q_b| = {num(r['qb_singular'], '.6g')} rad, where the "
                f"PFL form (6) is singular (max |q_b| = {num(r['plan_qb_peak'], '.6g')} rad "
                "on the verifier's dense grid).",
                f"The motion stays below |q_b| = {num(r['qb_singular'], '.6g')} rad, where "
                "form (6) is singular.",
            )
        out.append(line)
    return out


def _active_section(act, cfg) -> list[str]:
    if act is None or act.empty:
        return []
    spec = cfg["active_limit"]
    lo, hi = spec["input_bounds"]
    last = act.groupby("mesh", sort=False).tail(1).set_index("mesh")
    uni, ali = last.loc["uniform"], last.loc["switch-aligned"]
    est = ali["J_extrapolated"]
    gain = abs(uni["J"] - est) > abs(ali["J"] - est)
    return [
        f"## An active motor limit (no published value): {spec['name']}",
        "",
        f"The swing-up above with the input limited to [{num(lo, 'g')}, {num(hi, 'g')}], "
        "which binds: the optimal input runs along the limit on an arc and has a kink at "
        "each end of it. Refined on uniform meshes, and on meshes with a node on each "
        f"switching time (`switch_mesh`, re-solved {num(spec['align_switches'], 'd')} "
        "times per grid).",
        "",
        table(
            act,
            headed(_ACTIVE_COLUMNS, bound_excess="bound excess"),
            {
                "N": "d",
                "J": ".12g",
                "success": yes_no,
                "residual": ".1e",
                "bound_excess": ".1e",
                "order": ".3f",
                "J_extrapolated": ".12g",
            },
        ),
        "",
        *_active_verdicts(act, lo, hi),
        f"- Observed order on the finest grids: {num(uni['order'], '.3f')} on uniform "
        f"meshes, {num(ali['order'], '.3f')} with nodes on the switches (Hermite-Simpson's "
        f"order on a smooth solution is {num(TRANSFER_ORDER, 'g')}). "
        + verdict(
            gain,
            f"At N = {num(ali['N'], 'd')} the aligned mesh is "
            f"{num(abs(ali['J'] - est), '.1e')} from its extrapolated optimum "
            f"{num(est, '.12g')}, the uniform one {num(abs(uni['J'] - est), '.1e')}.",
            f"Aligning the mesh does **not** help at N = {num(ali['N'], 'd')}: "
            f"{num(abs(ali['J'] - est), '.1e')} against {num(abs(uni['J'] - est), '.1e')} "
            "for the uniform mesh.",
        ),
        "",
    ]


#: The active-limit table's columns.
_ACTIVE_COLUMNS = (
    "mesh",
    "N",
    "J",
    "success",
    "residual",
    "bound_excess",
    "order",
    "J_extrapolated",
)


def _active_verdicts(act: pd.DataFrame, lo: float, hi: float) -> list[str]:
    """Per mesh kind: which grids are verified, and by how much the others exceed the limit."""
    out = []
    for mesh, rows in act.groupby("mesh", sort=False):
        ok = rows[rows["success"].astype(bool)]
        over = rows[rows["bound_excess"] > 0]
        text = f"- {mesh} meshes: verified on " + (
            ", ".join(f"N = {num(n, 'd')}" for n in ok["N"]) if len(ok) else "no grid"
        )
        if len(over):
            text += (
                f"; between the collocation points the piecewise-quadratic input exceeds "
                f"[{num(lo, 'g')}, {num(hi, 'g')}] by up to "
                f"{num(over['bound_excess'].max(), '.1e')} (relative) on "
                + ", ".join(f"N = {num(n, 'd')}" for n in over["N"])
            )
        out.append(text + ".")
    return out


#: The summary table: record column -> header (the headers name what the cell compares).
_SUMMARY_COLUMNS = {
    "problem": "problem",
    "published_cost": "published cost",
    "published": "published",
    "plan_cost": "plan",
    "plan_N": "plan N",
    "plan_success": "verified",
    "plan_vs_published": "plan vs published",
    "estimate": "estimate",
    "estimate_uncertainty": "uncertainty",
    "estimate_method": "estimate from",
    "order": "order",
    "estimate_vs_published": "estimate vs published",
    "plan_vs_estimate": "plan vs estimate",
}
_SUMMARY_FORMATS = {
    "published": ".10g",
    "plan_cost": ".10g",
    "plan_N": "d",
    "plan_success": yes_no,
    "plan_vs_published": "+.2e",
    "estimate": ".10g",
    "estimate_uncertainty": ".1e",
    "order": ".3f",
    "estimate_vs_published": "+.2e",
    "plan_vs_estimate": "+.1e",
}
_REFINEMENT_COLUMNS = (
    "problem",
    "N",
    "J",
    "success",
    "residual",
    "bound_excess",
    "error_estimate",
    "iterations",
    "solve_time_s",
    "order",
    "J_extrapolated",
)
_REFINEMENT_FORMATS = {
    "N": "d",
    "J": ".12g",
    "success": yes_no,
    "residual": ".1e",
    "bound_excess": ".1e",
    "error_estimate": ".1e",
    "iterations": "d",
    "solve_time_s": in_ms(".1f"),
    "order": ".3f",
    "J_extrapolated": ".12g",
}


def _summary_section(ka: pd.DataFrame) -> list[str]:
    """Title, how plans and estimates are made, and the table of every problem.

    Parameters
    ----------
    ka : pandas.DataFrame
        The ``known_answers`` record with its comparisons recomputed (:func:`derived`).

    Returns
    -------
    list of str
        Markdown lines.
    """
    return [
        "# Known answers: literature problems solved by `plan_transfer`",
        "",
        "Regenerated by `pdfbench reproduce --only known_answers`. Each model is built with "
        "`pdfbench.models.from_lagrangian` and solved on its full dynamics "
        "(Hermite-Simpson collocation, IPOPT); every plan is judged by pdfbench's one "
        "verifier: the full dynamics replayed segment by segment from the plan's own states "
        "under its own input, its ends, its cost, and every bound on a dense grid between "
        "the nodes. Costs are in each source's convention (`published cost`). `plan` is "
        "`plan_transfer` with its default accuracy discipline (while the check fails the "
        "mesh is bisected, or a bound exceeded between the nodes moved inward); `estimate` "
        "is pdfbench's converged value from the refinement below "
        "(Richardson with the observed order, or the finest grid where no order can be "
        "read off), `uncertainty` the change of that estimate between the two finest "
        "triples of grids.",
        "",
        table(ka, _SUMMARY_COLUMNS, _SUMMARY_FORMATS),
        "",
    ]


def _sources_section(ka: pd.DataFrame) -> list[str]:
    """Each problem's source, its published value and how precisely it is stated.

    Parameters
    ----------
    ka : pandas.DataFrame
        The ``known_answers`` record.

    Returns
    -------
    list of str
        Markdown lines.
    """
    return [
        "## Problems and sources",
        "",
        *[
            f"- **{r['problem']}** ({r['title']}): published {num(r['published'], '.10g')} "
            f"as {r['published_cost']}, {r['published_conditions']}; "
            + verdict(
                r["published_exact"],
                f"exact (compared to {num(r['compare_rtol'], 'g')} relative)",
                f"stated precision {num(r['compare_rtol'], 'g')} relative",
            )
            + f". Source: {r['source']}."
            for _, r in ka.iterrows()
        ],
        "",
    ]


def _refinement_section(ref: pd.DataFrame) -> list[str]:
    """The grid refinement every estimate is read from.

    Parameters
    ----------
    ref : pandas.DataFrame
        The ``known_answers_refinement`` record.

    Returns
    -------
    list of str
        Markdown lines.
    """
    return [
        "## Refinement (J = 1/2 int tau^2 dt, pdfbench's convention)",
        "",
        "Each grid is solved once (no retries). `residual` is the verifier's final-state "
        "miss, `bound excess` the largest relative excess of a bound between the nodes on "
        "its dense grid (a plan that exceeds one is not verified), `error_estimate` the "
        "collocation defect integrated over the plan (an a-posteriori estimate of the state "
        "error; shown for verified plans), `order` the order observed on this and the two "
        "coarser grids, `J_extrapolated` the Richardson limit with that order.",
        "",
        table(
            ref,
            headed(_REFINEMENT_COLUMNS, solve_time_s="solve [ms]", bound_excess="bound excess"),
            _REFINEMENT_FORMATS,
        ),
        "",
    ]


def render(records: RecordSet) -> dict[str, str]:
    """The known-answers report.

    Parameters
    ----------
    records : RecordSet
        The ``known_answers`` records.

    Returns
    -------
    dict[str, str]
        ``{"known_answers.md": text}``.
    """
    cfg = records.config
    # The comparisons are recomputed from the costs, so no stored ratio can disagree with them.
    ka, ref = derived(records["known_answers"]), records["known_answers_refinement"]
    md = [
        *_summary_section(ka),
        "## Findings (computed from the tables)",
        "",
        *_findings(ka, cfg),
        "",
        *_sources_section(ka),
        *_active_section(records.frames.get("known_answers_active"), cfg),
        *_refinement_section(ref),
    ]
    return {"known_answers.md": "\n".join(md)}
