"""Render results/REPRODUCTION.md from the tables, OCP, reproduction and control records.

The narrative is fixed text; every number in it is formatted from a record and every
verdict is chosen by a condition on the records.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from ..harness.records import RecordSet
from .control import converged
from .markdown import num, pct, percent, verdict

__all__ = ["render", "NEEDS", "residual_units"]

#: The record sets this report is rendered from.
NEEDS = ("tables", "ocp", "reproduction", "control")


def residual_units(d: pd.DataFrame, printed: pd.DataFrame, system: str) -> pd.DataFrame:
    """Our values beside the printed digits, rounding-aware.

    Parameters
    ----------
    d : pandas.DataFrame
        Rows with ``shift_pi``, ``column`` (``ocp``/``beta``) and ``J`` (ours).
    printed : pandas.DataFrame
        The ``reproduction_printed`` record (printed value and half a unit in its last
        printed digit per row and column).
    system : str
        The printed table's system.

    Returns
    -------
    pandas.DataFrame
        ``d`` with ``printed``, ``half_unit``, ``units`` ((ours - printed) / half unit) and
        ``matches`` (ours rounds to the printed digits: |units| <= 1).
    """
    p = printed[printed["system"] == system][["shift_pi", "column", "printed", "half_unit"]]
    out = d.merge(p, on=["shift_pi", "column"], how="left")
    out["units"] = (out["J"] - out["printed"]) / out["half_unit"]
    out["matches"] = out["units"].abs() <= 1
    return out


def _long(d: pd.DataFrame) -> pd.DataFrame:
    """A tables record (J_ocp, J_beta per row) as rows per column."""
    return pd.concat(
        [
            pd.DataFrame({"shift_pi": d["shift_pi"], "column": c, "J": d[f"J_{c}"]})
            for c in ("ocp", "beta")
        ],
        ignore_index=True,
    )


def _summary(r: pd.DataFrame, col: str) -> str:
    c = r[r["column"] == col].sort_values("shift_pi")
    u = c["units"]
    rel = (c["J"] / c["printed"] - 1).abs()
    sign = _side(u)
    return (
        f"{int(c['matches'].sum())} of {len(c)} rows match to the printed digits; "
        f"|residual| {num(u.abs().min(), '.3g')} to {num(u.abs().max(), '.3g')} rounding "
        f"units, {sign} the printed value ({_units_at(c)}); the relative deviation "
        + verdict(
            bool(rel.is_monotonic_increasing),
            "grows monotonically with the shift",
            "is not monotonic in the shift",
        )
        + f" ({_e(rel.iloc[0], '.1e')} to {_e(rel.iloc[-1], '.1e')}; the rounding unit "
        "changes with the printed decade, so the units are not monotonic even where the "
        "relative deviation is)"
    )


def _units_at(c: pd.DataFrame) -> str:
    return ", ".join(
        f"{int(k)}pi {num(u, '+.3g')}" for k, u in zip(c["shift_pi"], c["units"], strict=True)
    )


def _side(units: pd.Series, of: str = "") -> str:
    """Where residuals lie against the printed value: all above, all below or both.

    Parameters
    ----------
    units : pandas.Series
        Residuals in rounding units (ours - printed).
    of : str, default ""
        Appended to "all above" / "all below", e.g. ``" the printed value"``.

    Returns
    -------
    str
        The phrase.
    """
    return verdict(
        bool((units > 0).all()),
        "all above" + of,
        verdict(bool((units < 0).all()), "all below" + of, "of both signs"),
    )


def _last_variant_residuals(
    tab: RecordSet, rep: RecordSet
) -> tuple[list[str], dict[str, pd.DataFrame]]:
    """Each hypothesised table's tabulated (last) variant against the printed digits.

    Parameters
    ----------
    tab : RecordSet
        The ``tables`` records.
    rep : RecordSet
        The ``reproduction`` records.

    Returns
    -------
    lines : list of str
        One finding per table and column.
    units : dict[str, pandas.DataFrame]
        Table -> residuals in rounding units, one row per shift, one column per planner.
    """
    printed = rep["reproduction_printed"]
    out, units = [], {}
    for system in rep.config["hypotheses"]:
        d = tab[tab.config["records"][system]]
        variant = list(dict.fromkeys(d["variant"]))[-1]
        r = residual_units(_long(d[d["variant"] == variant]), printed, system)
        out.append(f"- {system} ({variant}), OCP column: {_summary(r, 'ocp')}.")
        out.append(f"- {system} ({variant}), Beta column: {_summary(r, 'beta')}.")
        units[system] = r.pivot(index="shift_pi", columns="column", values="units")
    return out, units


def _shared_pipeline(units: Mapping[str, pd.DataFrame], rtol: float) -> list[str]:
    """Whether the two columns err alike, row by row, and what that says.

    Parameters
    ----------
    units : Mapping[str, pandas.DataFrame]
        Table -> residuals in rounding units per shift and planner
        (:func:`_last_variant_residuals`).
    rtol : float
        How close (relative to the largest residual) counts as alike.

    Returns
    -------
    list of str
        Markdown lines.
    """
    out = [
        "**A shared pipeline?** If the paper's two columns came out of one integration (the "
        "same simulator evaluating both planned motions), that pipeline's error would appear "
        "identically in both columns. Row by row, OCP-column residual minus Beta-column "
        "residual:",
        "",
    ]
    alike: list[bool] = []
    for system, w in units.items():
        diff = (w["ocp"] - w["beta"]).abs()
        top = w.abs().max().max()
        same = bool(diff.max() <= rtol * top)
        alike.append(same)
        out.append(
            f"- {system}: |difference| {num(diff.min(), '.3g')} to {num(diff.max(), '.3g')} "
            f"rounding units against residuals up to {num(top, '.3g')}: "
            + verdict(
                same,
                f"the two columns err alike (within {pct(rtol, 'g')} % of the largest residual)",
                "the two columns err differently",
            )
            + f"; {int((diff <= 1).sum())} of {len(diff)} rows agree within one rounding "
            "unit."
        )
    # A planner-specific error would show in one column only; equal residuals exclude it.
    return [
        *out,
        "",
        verdict(
            all(alike),
            "Equal residuals in both columns say the discrepancy is in something both "
            "columns share: the model (parameters or nonlinear terms) or the pipeline that "
            "evaluated both. The data cannot tell these two apart; they do rule out a "
            "planner-specific error (a solver tolerance, a Beta-planner approximation), "
            "which would differ between the columns.",
            "Where the columns err differently, part of the discrepancy is specific to one "
            "planner (a solver tolerance, a Beta-planner approximation), not a shared model "
            "or pipeline.",
        ),
        "",
    ]


def _hypotheses_table(rep: RecordSet) -> tuple[list[str], dict, dict]:
    """Every hypothesis tried, scored against the printed digits.

    Parameters
    ----------
    rep : RecordSet
        The ``reproduction`` records.

    Returns
    -------
    lines : list of str
        The Markdown table's rows (header included).
    best : dict
        Table -> [(max |residual|, hypothesis)] in the order tried.
    changes : dict
        (table, hypothesis) -> (largest change of any residual from the table's first
        hypothesis, max |residual|).
    """
    printed, hyp = rep["reproduction_printed"], rep["reproduction_hypotheses"]
    out = [
        "| table | hypothesis | rows matching | max abs residual [units] | Beta residual at "
        "the largest shift [units] | max change from the first row of its table [units] |",
        "|---|---|---|---|---|---|",
    ]
    best, changes = {}, {}
    for system in rep.config["hypotheses"]:
        base = None
        for name, d in hyp[hyp["table"] == system].groupby("hypothesis", sort=False):
            r = residual_units(d, printed, system).sort_values(["shift_pi", "column"])
            # the first hypothesis of a table is the baseline the others are measured from
            base = r["units"].to_numpy() if base is None else base
            change = np.nanmax(np.abs(r["units"].to_numpy() - base))
            top = r[(r["column"] == "beta") & (r["shift_pi"] == r["shift_pi"].max())]
            mx = r["units"].abs().max()
            best.setdefault(system, []).append((mx, name))
            changes[(system, name)] = (change, mx)
            out.append(
                f"| {system} | {name} | {int(r['matches'].sum())} of {len(r)} | "
                + (num(mx, ".3g") if r["units"].notna().all() else "planner failed")
                + f" | {num(top['units'].iloc[0], '+.3g')} | {num(change, '.3g')} |"
            )
    return out, best, changes


def _closest_hypothesis(best: Mapping[str, list]) -> list[str]:
    """The hypothesis with the smallest largest residual, per table.

    Parameters
    ----------
    best : Mapping[str, list]
        Table -> [(max |residual|, hypothesis)] (:func:`_hypotheses_table`).

    Returns
    -------
    list of str
        One sentence per table.
    """
    out = []
    for system, lst in best.items():
        # a failed planner leaves NaN (NaN != NaN), which must not win the minimum
        mx, name = min(x for x in lst if x[0] == x[0])
        out.append(
            f"For {system} the closest hypothesis is **{name}** (max |residual| "
            f"{num(mx, '.3g')} rounding units): "
            + verdict(
                mx <= 1,
                "it reproduces every printed digit.",
                "none reproduces the printed digits; the residual stays unexplained.",
            )
        )
    return out


def _digits(tab: RecordSet, rep: RecordSet) -> list[str]:
    """Rows matching to the printed digits, residuals in rounding units, hypotheses.

    Parameters
    ----------
    tab : RecordSet
        The ``tables`` records.
    rep : RecordSet
        The ``reproduction`` records.

    Returns
    -------
    list of str
        Markdown lines.
    """
    rows, units = _last_variant_residuals(tab, rep)
    hypotheses, best, changes = _hypotheses_table(rep)
    return [
        "## To the printed digits",
        "",
        "A printed value with k significant digits stands for an interval of half a unit in "
        "its last digit either side (the digits are read from the literals in "
        "`pdfbench/paper.py`, trailing zeros included). A row *matches* if our value rounds "
        "to the printed digits; a residual is `(ours - printed) / (half a unit in the last "
        "printed digit)`, so |residual| <= 1 is a match and 10 is ten times the rounding.",
        "",
        *rows,
        "",
        *_shared_pipeline(units, rep.config["same_deviation_rtol"]),
        "Hypotheses tried for the remaining discrepancy, each computed with both planners at "
        "every printed shift (rows matching to the printed digits out of all entries of both "
        "columns; the largest |residual| in rounding units; the signed residual of the Beta "
        "column at the largest shift):",
        "",
        *hypotheses,
        "",
        *_closest_hypothesis(best),
        *_integration(rep, changes),
        "",
        "An integration error in the paper's own pipeline would have to be of the "
        "residual's size and sign, grow with the shift and be equal in both columns; the "
        "shared-pipeline comparison above is consistent with that, and equally with a small "
        "model difference common to both columns: the printed tables cannot separate the two.",
        "",
    ]


def _integration(rep: RecordSet, changes) -> list[str]:
    """How far a cruder integration of our own moves the numbers, against the residual."""
    out = []
    for system, specs in rep.config["hypotheses"].items():
        if not specs:
            continue
        base = changes[(system, specs[0]["name"])][1]
        for spec in specs:
            if "nodes" not in spec and "N" not in spec:
                continue
            change = changes[(system, spec["name"])][0]
            out.append(
                f"- Integration error, {system}: {spec['name']} moves our numbers by at most "
                f"{num(change, '.2g')} rounding units against a residual of up to "
                f"{num(base, '.3g')}: "
                + verdict(
                    change < base * rep.config["same_deviation_rtol"],
                    "our quadrature and collocation error cannot cause the discrepancy.",
                    "our integration error is of the residual's order.",
                )
            )
    return out


def _bodies(rep: RecordSet) -> list[str]:
    """Which hoop body (kc, m) the printed Table II was computed with."""
    printed = rep["reproduction_printed"]
    b = rep["reproduction_bodies"]
    rows, scores = [], []
    for body, d in b.groupby("body", sort=False):
        r = residual_units(d, printed, "ballbot")
        rel = (r["J"] / r["printed"] - 1).abs().max()
        mx = r["units"].abs().max()
        kc, m = d["kc"].iloc[0], d["m"].iloc[0]
        scores.append((mx, body, kc * m))
        rows.append(
            f"| {body} | {num(kc, '.5f')} | {num(m, '.5f')} | {num(kc * m, '.5f')} | "
            f"{int(r['matches'].sum())} of {len(r)} | {num(rel, '.2e')} | {num(mx, '.3g')} |"
        )
    scores.sort()
    (m1, b1, p1), (m2, b2, p2) = scores[0], scores[1]
    tie = abs(m1 - m2) <= 1
    kcs = {body: d["kc"].iloc[0] for body, d in b.groupby("body", sort=False)}
    tie_bodies = kcs[b1] != kcs[b2]
    return [
        "## Table II: which hoop body?",
        "",
        "`J_c = (kc m + m_p) R^2` in this model, so `kc = 1 + I_hoop / (m R^2)` about the "
        "contact point. Each candidate, with both planners at every printed shift:",
        "",
        "| body | kc | m [kg] | kc m [kg] | rows matching printed digits | max abs relative "
        "deviation | max abs residual [rounding units] |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"The closest is **{b1}** (max |residual| {num(m1, '.3g')} units); next {b2} "
        f"({num(m2, '.3g')}). "
        + verdict(
            tie,
            f"They are within one rounding unit of each other (kc m = {num(p1, '.5f')} and "
            f"{num(p2, '.5f')} kg)"
            + verdict(
                tie_bodies,
                ": different bodies with the same product kc m, which is all the tables "
                "identify, so the printed digits cannot distinguish a body from a mass. "
                "Choosing between them rests on physics, not on the data; we keep the "
                "thin spherical shell with m as printed (kc = 5/3), which needs a "
                "one-character typo (4/3 for 5/3) rather than a wrong mass.",
                ".",
            ),
            f"The data distinguish them by more than one rounding unit (kc m = "
            f"{num(p1, '.5f')} against {num(p2, '.5f')} kg).",
        )
        + f" Every body with kc m away from {num(p1, '.4f')} kg is off by orders of "
        "magnitude more. The best: "
        + verdict(
            m1 <= 1,
            "it matches every printed digit.",
            f"still misses rows by up to {num(m1, '.3g')} rounding units.",
        ),
        "",
    ]


def _fat(ctl: RecordSet) -> list[str]:
    """The paper's FAT claims against the control records."""
    mism = _conv(ctl["control_mismatch"], ctl.config)
    design = _conv(ctl["control_design"], ctl.config)
    out = [
        "## The paper's FAT claims",
        "",
        'The paper claims the FAT controller is model-free, "can reject the effect of the '
        'system uncertainties or external disturbances", and that x converges to 0 (Sections '
        "3 and 5). Computed from `results/records/control_*.csv`:",
        "",
    ]
    for system, d in mism.groupby("system", sort=False):
        on = d[d["controller"] == "FAT"].set_index("plant")
        off = d[d["controller"] == "adaptation off"].set_index("plant")
        cases = [p for p in on.index if p in off.index]
        worse = [p for p in cases if on.loc[p, "final_norm"] >= off.loc[p, "final_norm"]]
        nconv = int(on.loc[cases, "converged"].astype(bool).sum())
        out.append(
            f"- {system}: adaptation ends no closer to the target than adaptation off in "
            f"{len(worse)} of {len(cases)} plants (nominal and mismatched: "
            f"{', '.join(worse) or 'none'}); FAT converges in {nconv} "
            f"of {len(cases)}. The rejection claim "
            + verdict(not worse and nconv == len(cases), "holds here.", "**does not hold** here.")
        )
    basis = design[(design["study"] == "basis") & design["variant"].str.startswith("poly ")]
    for system, d in basis.groupby("system", sort=False):
        n = d["variant"].str.extract(r"N=(\d+)")[0].astype(int)
        hi = d[n >= 1]
        bad = hi[~hi["converged"].astype(bool)]
        out.append(
            f"- {system}: the paper's basis psi_i = t^i with N >= 1 converges in "
            f"{len(hi) - len(bad)} of {len(hi)} cases"
            + verdict(
                bad.empty,
                ".",
                f" (final errors {', '.join(num(v, '.3g') for v in bad['final_norm'])}).",
            )
        )
    out.append("")
    return out


def _conv(d: pd.DataFrame, cfg) -> pd.DataFrame:
    """Convergence from the final errors where the records carry them."""
    if "converged_tol" in cfg and "error_0" in d.columns:
        return converged(d, cfg)
    return d


def _complexity(tab: RecordSet) -> list[str]:
    sp = pd.concat([tab[tab.config["records"][s]]["speedup"] for s in tab.config["systems"]])
    return [
        "## The complexity claim: out of scope",
        "",
        "The paper states the optimal control formulation has time complexity O(4(m+n)), "
        "because it solves 4(m+n) first-order ODEs, and the Beta method O(2m+n). We do not "
        "assess this as a complexity claim: for a given system m and n are fixed, both counts "
        "are constants and O(4(m+n)) = O(m+n) = O(2m+n) asymptotically, so no asymptotic "
        "separation is stated; the cost of either method is governed by the grid size, the "
        "quadrature nodes and the iterations, which the count does not contain. What can be "
        "measured is runtime: in the tables' runs the OCP/Beta time ratio is "
        f"{num(sp.min(), '.3g')} to {num(sp.max(), '.3g')} (median {num(sp.median(), '.3g')}), "
        "see `results/performance.md`.",
        "",
    ]


def _e(v, spec=".2e") -> str:
    return num(v, spec)


def _how(tab: RecordSet, ocp: RecordSet) -> list[str]:
    beta = tab.config["planner_defaults"]["beta"]
    ref = ocp["ocp_refinement"]
    cp = ref[ref["system"] == "cartpole"]
    obs = cp.dropna(subset=["order"])
    orders = ", ".join(
        f"{num(o, '.3f')} (N = {int(n)})" for n, o in zip(obs["N"], obs["order"], strict=True)
    )
    all_rows = pd.concat([tab[tab.config["records"][s]] for s in tab.config["systems"]])
    top = all_rows[all_rows["shift_pi"] == all_rows["shift_pi"].max()]
    g = tab.config["optimum_grids"]
    return [
        "How our numbers are made, so that disagreements can be placed:",
        "",
        f"- **Beta planner.** `q_f(T; q_max) = int_0^T (T - t) h dt` by {beta['nodes']}-node "
        "Gauss-Legendre quadrature, Newton on `q_max`, and `J = q_max^2 * 6250 / (7 T^3)` in "
        "closed form. Every plan is re-simulated on the full model (6) by an independent "
        f"RK4 ({beta['check_steps']} steps); the final-state errors at the largest shift are "
        f"at most {_e(top['residual_beta'].max())} (tolerance {num(beta['check_tol'], 'g')} x "
        "max(1, shift)).",
        f"- **OCP.** The tables' `J_ocp` is the default plan's own cost (Gauss-Legendre "
        "collocation); it is cross-checked against multiple shooting (piecewise-linear `u`, "
        f"RK4; observed orders {orders} on the cart-pole at {ocp.config['shift_pi']}pi, "
        f"`results/ocp_refinement.md`) on N = {g[0]} and {g[-1]}, Richardson-extrapolated, "
        "so `J_ocp` is the continuous optimum, not a grid artefact.",
        "",
    ]


def _dev_at(d: pd.DataFrame, col: str, ks) -> str:
    s = d.set_index("shift_pi")[col]
    return ", ".join(f"{_e(abs(s[k]), '.1e')} at {k}pi" for k in ks if k in s.index)


def _worst_dev(d: pd.DataFrame) -> pd.Series:
    """Per row, the larger relative deviation from the printed value of the two columns.

    Parameters
    ----------
    d : pandas.DataFrame
        A tables record (``dev_ocp``, ``dev_beta``).

    Returns
    -------
    pandas.Series
        ``max(|dev_ocp|, |dev_beta|)``; NaN where either is (a failed solve is no match).
    """
    return np.maximum(d["dev_ocp"].abs(), d["dev_beta"].abs())


def _entries_dev(d: pd.DataFrame) -> pd.Series:
    """Every entry's signed relative deviation from the printed value, OCP column first.

    Parameters
    ----------
    d : pandas.DataFrame
        A tables record (``dev_ocp``, ``dev_beta``).

    Returns
    -------
    pandas.Series
        Both columns, one after the other.
    """
    return pd.concat([d["dev_ocp"], d["dev_beta"]])


def _within(dev: pd.Series, tol: float) -> bool:
    """Every deviation is within the tolerance (a NaN, a failed solve, is not).

    Parameters
    ----------
    dev : pandas.Series
        Relative deviations (signed or not).
    tol : float
        The fidelity tolerance.

    Returns
    -------
    bool
        ``all(|dev| <= tol)``.
    """
    return bool((dev.abs() <= tol).all())


def _table1(tab: RecordSet, rep: RecordSet) -> list[str]:
    d = tab[tab.config["records"]["cartpole"]]
    tol = tab.config["fidelity_tol"]
    dev = _worst_dev(d)
    ok = _within(dev, tol)
    ks = [d["shift_pi"].min(), int(d["shift_pi"].median()), d["shift_pi"].max()]
    ks = sorted({int(k) for k in ks})
    fits = rep["reproduction_fits"]
    lf = fits[(fits["system"] == "cartpole") & (fits["param"] == "l")]["value"]
    pm = rep["reproduction_point_mass"].iloc[0]
    l0 = tab[tab.config["records"]["cartpole"]]["params"].iloc[0]
    grows = bool(d["dev_beta"].abs().is_monotonic_increasing)
    rtol = rep.config["same_deviation_rtol"]
    same = bool(np.allclose(d["dev_beta"], d["dev_ocp"], rtol=rtol, atol=rtol * tol))
    r1 = residual_units(_long(d), rep["reproduction_printed"], "cartpole")
    digits = bool(r1["matches"].all())
    head = verdict(
        ok,
        "reproduced as printed"
        + verdict(
            digits,
            " to the printed digits",
            f" within {num(tol, 'g')}, but **not** to the printed digits",
        ),
        "**not** reproduced as printed",
    )
    return [
        f"## Table I (cart-pole): {head}",
        "",
        f"With the printed parameters (`{l0}`, T = {num(d['T'].iloc[0], 'g')} s) "
        + verdict(
            ok,
            f"every row of both columns agrees within {num(tol, 'g')}",
            f"**{int((dev > tol).sum())} rows deviate by more than {num(tol, 'g')}**",
        )
        + f" (largest deviation {_e(d['dev_ocp'].abs().max())} in the OCP column, "
        f"{_e(d['dev_beta'].abs().max())} in the Beta column).",
        "",
        "The deviation "
        + verdict(grows, "grows with the shift", "does not grow monotonically with the shift")
        + f" (Beta column: {_dev_at(d, 'dev_beta', ks)}; OCP column: "
        f"{_dev_at(d, 'dev_ocp', ks)}) and is "
        + verdict(
            same,
            "**the same in both columns**. Two different solvers would not err identically, "
            "so the difference lies in something both columns share: the model's nonlinear "
            "terms (not its linear gain), or the pipeline that evaluated both columns (see "
            '"To the printed digits")',
            "different in the two columns, so it is not one model difference",
        )
        + f". Fitting the half-length `l` to the printed Beta rows ({lf.size} rows from "
        f"{int(fits.loc[lf.index, 'shift_pi'].min())}pi) gives "
        f"{num(lf.min(), '.4f')}-{num(lf.max(), '.4f')} m (mean {num(lf.mean(), '.4f')} m); a "
        f"point-mass pendulum (J_p = m_p l^2, i.e. l = {num(pm['value'], 'g')} m in eq. (44)) "
        f"leaves {_e(pm['dev_beta'], '+.1e')} at {int(pm['shift_pi'])}pi. Neither is a "
        "physical reading we can defend, so Table I keeps the as-printed rows and reports the "
        "residual deviation.",
        "",
    ]


def _table2_as_printed(printed: pd.DataFrame, dev: pd.Series, tol: float, variant: str) -> str:
    """How far the as-printed model's Table II is from the printed one.

    Parameters
    ----------
    printed : pandas.DataFrame
        The rows of the as-printed variant.
    dev : pandas.Series
        Their signed relative deviations, both columns (:func:`_entries_dev`).
    tol : float
        The fidelity tolerance.
    variant : str
        That variant's name.

    Returns
    -------
    str
        One paragraph.
    """
    # a one-sided offset is stated as a range of percent, anything else as a count
    missed = (
        f"**every row of both columns is {pct(-dev.max(), '.1f')}-"
        f"{pct(-dev.min(), '.1f')} % below the printed value**"
        if (dev < 0).all()
        else f"**{int((dev.abs() > tol).sum())} entries deviate by more than {num(tol, 'g')}**"
    )
    return (
        f"With eqs. (45)-(46) and the printed parameters (`{printed['params'].iloc[0]}`) "
        + verdict(_within(dev, tol), f"every row agrees within {num(tol, 'g')}.", missed)
        + f" (variant `{variant}` in `results/table2.md`, kept there as the paper states "
        "it)."
    )


def _linear_evidence(lin: pd.Series) -> str:
    """Evidence 1: the nearly linear row fixes the hoop inertia the printed table needs.

    Parameters
    ----------
    lin : pandas.Series
        The ``reproduction_linear`` row.

    Returns
    -------
    str
        The numbered item.
    """
    return (
        f"1. In the linear regime the Beta cost is `J ~ q_max^2`, and because a rest-to-rest "
        "base motion has `int_0^T (T - t) u dt = 0`, the fiber displacement is "
        "`phi(T) = -m_p g l / (J_c - m_p R l) * int_0^T (T - t) theta dt`: the printed "
        f"{int(lin['shift_pi'])}pi row fixes `(J_c - m_p R l) / (m_p g l)` alone. The "
        f"printed/computed J ratio there is {num(lin['printed_over_computed'], '.5f')}, so "
        f"`J_c - m_p R l` must be {num(lin['Jc_minus_mpRl_needed'], '.5f')} kg m^2 instead of "
        f"the printed model's {num(lin['Jc_minus_mpRl_printed_model'], '.5f')} kg m^2, i.e. "
        f"`kc * m = {num(lin['kc_m_needed'], '.4f')} kg` in `J_c = (kc m + m_p) R^2`, not "
        f"{num(lin['kc_m_printed_model'], '.4f')} kg."
    )


def _kc_fit_evidence(
    rep: RecordSet, d: pd.DataFrame, printed: pd.DataFrame, fixed: pd.DataFrame, kc: float
) -> str:
    """Evidence 2: kc fitted row by row is one number, and it explains the nonlinear growth.

    Parameters
    ----------
    rep : RecordSet
        The ``reproduction`` records (``reproduction_fits``).
    d : pandas.DataFrame
        The Table II record, every variant.
    printed, fixed : pandas.DataFrame
        Its as-printed and corrected variants.
    kc : float
        The corrected variant's kc.

    Returns
    -------
    str
        The numbered item.
    """
    fits = rep["reproduction_fits"]
    fit = fits[(fits["system"] == "ballbot") & (fits["param"] == "kc")]["value"]
    lo_k, hi_k = int(d["shift_pi"].min()), int(d["shift_pi"].max())

    def ratio(col: str, dd: pd.DataFrame) -> str:
        # the largest shift's cost over the smallest's: how the cost grows past linear
        s = dd.set_index("shift_pi")[col]
        return num(s[hi_k] / s[lo_k], ".2f")

    return (
        f"2. Fitting `kc` to each printed Beta row separately gives "
        f"{num(fit.min(), '.5f')} to {num(fit.max(), '.5f')} for all {fit.size} rows (spread "
        f"{num(fit.max() - fit.min(), '.1e')}); the variant tabulated beside the printed one "
        f"uses kc = {num(kc, '.5f')}, and it explains the nonlinear growth too: the "
        f"{hi_k}pi/{lo_k}pi cost ratio is {ratio('J_beta_paper', printed)} printed, "
        f"{ratio('J_beta', printed)} as printed, {ratio('J_beta', fixed)} with "
        f"kc = {num(kc, '.5f')}."
    )


def _corrected_evidence(
    fixed: pd.DataFrame, tol: float, kc: float, variant: str, quoted: int
) -> str:
    """Evidence 3: the corrected kc against every printed row, and its worst rows.

    Parameters
    ----------
    fixed : pandas.DataFrame
        The corrected variant's rows.
    tol : float
        The fidelity tolerance.
    kc : float
        The corrected kc.
    variant : str
        The corrected variant's name.
    quoted : int
        How many of the worst rows to name.

    Returns
    -------
    str
        The numbered item.
    """
    dev = _worst_dev(fixed)
    worst = fixed.assign(dev=dev).sort_values("dev", ascending=False).head(quoted)
    return (
        f"3. With kc = {num(kc, '.5f')} (variant `{variant}`) "
        + verdict(
            _within(dev, tol),
            f"every row of both columns agrees within {num(dev.max(), '.1e')} with the "
            "printed values",
            f"**{int((dev > tol).sum())} rows still deviate by more than {num(tol, 'g')}**",
        )
        + "; the largest deviations are at "
        + ", ".join(f"{int(r.shift_pi)}pi ({num(r.dev, '.1e')})" for r in worst.itertuples())
        + "."
    )


def _table2(tab: RecordSet, rep: RecordSet) -> list[str]:
    """Table II: the as-printed model against the printed table, and the hoop-inertia fix.

    Parameters
    ----------
    tab : RecordSet
        The ``tables`` records.
    rep : RecordSet
        The ``reproduction`` records.

    Returns
    -------
    list of str
        Markdown lines.
    """
    d = tab[tab.config["records"]["ballbot"]]
    tol = tab.config["fidelity_tol"]
    # the first variant is the model as printed, the last the corrected one
    variants = list(dict.fromkeys(d["variant"]))
    printed, fixed = (d[d["variant"] == v] for v in (variants[0], variants[-1]))
    lin = rep["reproduction_linear"].iloc[0]
    kc = tab.config["variants"]["ballbot"][variants[-1]]["kc"]
    dev_p = _entries_dev(printed)
    ok_printed, ok_fixed = _within(dev_p, tol), _within(_worst_dev(fixed), tol)
    return [
        "## Table II (planar ballbot): "
        + verdict(ok_printed, "reproduced as printed", "not reproduced as printed")
        + "; "
        + verdict(ok_fixed, "one factor explains it", "no single factor found"),
        "",
        _table2_as_printed(printed, dev_p, tol, variants[0]),
        "",
        "Evidence that the cause is the hoop inertia J_c, and what it must be:",
        "",
        _linear_evidence(lin),
        _kc_fit_evidence(rep, d, printed, fixed, kc),
        _corrected_evidence(fixed, tol, kc, variants[-1], rep.config["worst_rows_quoted"]),
        _digits_sentence(tab, rep, fixed, kc),
        "4. Physical reading: `J_c` is the hoop's inertia about the contact point, "
        "`m R^2 + I_hoop + m_p R^2`. The printed `kc = 4/3` means `I_hoop = m R^2 / 3`, "
        "which is no standard body (thin ring: kc = 2; disk: 3/2; solid sphere: 7/5). "
        "`kc = 5/3` is a **thin spherical shell**, `I = 2/3 m R^2`, a natural model of a "
        "ballbot's ball.",
        "",
        "How sure: the tables identify only the product `kc * m` (with m_p, R, l, g as "
        "printed), so they cannot distinguish a different kc from a different hoop mass. "
        "The fitted value is one number across every row, so Table II was computed with "
        f"`kc * m = {num(lin['kc_m_needed'], '.4f')} kg`; we consider the spherical-shell "
        "inertia the more likely intended model, because it is physical and needs one typo "
        "(4/3 for 5/3) rather than a wrong mass. Both variants are computed by the same code; "
        "`pdfbench.models.ballbot(kc=5/3)` selects the corrected one.",
        "",
    ]


def _digits_sentence(tab: RecordSet, rep: RecordSet, fixed: pd.DataFrame, kc: float) -> str:
    """Table II with the corrected kc to the printed digits, against Table I's sign."""
    printed = rep["reproduction_printed"]
    r2 = residual_units(_long(fixed), printed, "ballbot")
    r1 = residual_units(_long(tab[tab.config["records"]["cartpole"]]), printed, "cartpole")
    miss = r2[~r2["matches"]]
    opposite = bool(np.sign(r2["units"]).sum() * np.sign(r1["units"]).sum() < 0)
    return (
        f"   To the printed digits, though, {int(r2['matches'].sum())} of {len(r2)} entries "
        f"match; the others are {num(miss['units'].abs().min(), '.3g')} to "
        f"{num(miss['units'].abs().max(), '.3g')} times the rounding beyond it, "
        + _side(r2["units"], " the printed value")
        + ", and "
        + verdict(
            opposite,
            "of the opposite sign to Table I's residual",
            "of the same sign as Table I's residual",
        )
        + f' (see "To the printed digits" below): kc = {num(kc, ".5f")} explains the '
        "as-printed model's offset, not the last digits."
    )


def _claims(tab: RecordSet, rep: RecordSet) -> list[str]:
    rows = []
    gaps = rep["reproduction_printed_gaps"]
    notes = []
    for system in tab.config["systems"]:
        name = tab.config["records"][system]
        claim = tab.config["claims"].get(system)
        if claim is None:
            continue
        d = tab[name]
        for variant, dv in d.groupby("variant", sort=False):
            gmax = dv["gap"].max()
            at = int(dv.loc[dv["gap"].idxmax(), "shift_pi"])
            qd = dv["qb_diff_rad"].max()
            holds_gap = percent(gmax) <= claim["gap_pct"]
            rows.append(
                f"| {system} ({variant}): Beta costs at most {num(claim['gap_pct'], 'g')} % "
                f"more than the optimum | max gap {pct(gmax)} % ({at}pi); the paper's own rows "
                f"give {pct(dv['gap_paper'].max())} % | "
                + verdict(holds_gap, "holds", "**does not hold**")
                + " |"
            )
            rows.append(
                f"| {system} ({variant}): base motions differ by less than "
                f"{num(claim['qb_diff_rad'], 'g')} rad | max over t and the shifts "
                f"{num(qd, '.2e')} rad | "
                + verdict(qd < claim["qb_diff_rad"], "holds", "**does not hold**")
                + " |"
            )
            if not holds_gap:
                paper = tab.config["compared_with"][system]
                g = gaps[(gaps["system"] == paper) & (gaps["shift_pi"] == at)].iloc[0]
                inside = percent(g["gap_min"]) <= percent(gmax) <= percent(g["gap_max"])
                rounding = num(g["rel_rounding"], ".1e")
                notes.append(
                    f"For {system} ({variant}), the claim of {num(claim['gap_pct'], 'g')} % "
                    f"is at the limit of what the printed digits resolve: the printed {at}pi "
                    f"entries carry a rounding error of up to {rounding} relative, so they "
                    f"are consistent with any gap from {pct(g['gap_min'])} % to "
                    f"{pct(g['gap_max'])} %. Our gap there is {pct(gmax)} %: "
                    + verdict(
                        inside,
                        "above the stated value but inside the interval the printed rows "
                        "allow, so the paper's own numbers do not contradict it; its "
                        "substance holds, its last digit does not.",
                        "outside the interval the printed rows allow.",
                    )
                )
    return [
        "## The paper's quantitative claims",
        "",
        "| claim (paper, Section 4) | measured (ours) | verdict |",
        "|---|---|---|",
        *rows,
        "",
        *notes,
        "",
        "The paper's speed claim is measured side by side in `results/performance.md`; the "
        "`speedup` columns of the tables compare the two solves in the same run.",
        "",
    ]


def _orientation_rows(tab: RecordSet, rep: RecordSet) -> tuple[list[str], dict[str, float]]:
    """Each printed table against its as-printed and its physical (inverted) system.

    Parameters
    ----------
    tab : RecordSet
        The ``tables`` records.
    rep : RecordSet
        The ``reproduction`` records (``orientations``: printed -> physical system).

    Returns
    -------
    lines : list of str
        One finding per printed table and variant.
    ratios : dict[str, float]
        Printed table -> the physical system's largest deviation over the printed one's
        (first variant).
    """
    out: list[str] = []
    ratios: dict[str, float] = {}
    for printed, physical in rep.config["orientations"].items():
        if printed not in tab.config["systems"] or physical not in tab.config["systems"]:
            continue
        a = tab[tab.config["records"][printed]]
        b = tab[tab.config["records"][physical]]
        for variant in dict.fromkeys(a["variant"]):
            da, db = a[a["variant"] == variant], b[b["variant"] == variant]
            if db.empty:
                continue
            ea, eb = _worst_dev(da), _worst_dev(db)
            # the smallest shift is the nearly linear row, where only the linear gain counts
            lo = int(da["shift_pi"].min())
            la = float(ea[da["shift_pi"] == lo].iloc[0])
            lb = float(eb[db["shift_pi"] == lo].iloc[0])
            closer = printed if ea.max() < eb.max() else physical
            ratios.setdefault(printed, float(eb.max() / ea.max()))
            out.append(
                f"- {printed} ({variant}): largest deviation from the printed table "
                f"{num(ea.max(), '.2e')} as printed against {num(eb.max(), '.2e')} for "
                f"{physical}; in the nearly linear {lo}pi row {num(la, '.1e')} against "
                f"{num(lb, '.1e')}. The printed table is "
                + verdict(
                    closer == printed,
                    "**the printed orientation's**",
                    "**the physical orientation's**",
                )
                + "."
            )
    return out, ratios


def _orientation_gain(lin: pd.Series, ratios: Mapping[str, float]) -> str:
    """What the linear gain says about each system's orientation.

    Parameters
    ----------
    lin : pandas.Series
        The ``reproduction_linear`` row (the kc each orientation needs).
    ratios : Mapping[str, float]
        From :func:`_orientation_rows`.

    Returns
    -------
    str
        One paragraph.
    """
    # a ball's inertia about its contact point is at least m R^2, i.e. kc >= 1
    ok = lin["kc_needed_upright"] >= 1.0
    return (
        "For the cart-pole the two orientations share the linear gain `g`, so mainly the "
        "nonlinear rows tell them apart: the inverted cart-pole's largest deviation is "
        f"{num(ratios.get('cartpole'), '.3g')} times the printed one's. For the ballbot the "
        "orientation enters the linear gain: the "
        "body couples as `J_c - m_p R l` hanging and `J_c + m_p R l` upright. The printed "
        f"{int(lin['shift_pi'])}pi row needs `kc = {num(lin['kc_needed'], '.4f')}` hanging "
        f"and `kc = {num(lin['kc_needed_upright'], '.4f')}` upright; "
        + verdict(
            ok,
            "both are physically possible, so the linear regime alone does not decide.",
            "a ball's inertia about its contact point is at least `m R^2` (kc >= 1), so no "
            "upright ballbot with the printed m_p, R, l can produce the printed Table II.",
        )
    )


def _reach(ori: pd.DataFrame) -> list[str]:
    """Where each orientation's form (6) is singular and how far the Beta planner reaches.

    Parameters
    ----------
    ori : pandas.DataFrame
        The ``reproduction_orientation`` record.

    Returns
    -------
    list of str
        Markdown lines.
    """
    return [
        "Singularity and reach (largest shift the Beta planner reaches in T = "
        f"{num(ori['T'].iloc[0], 'g')} s within its working limit):",
        "",
        *[
            f"- {r.system} ({r.orientation}): "
            + verdict(
                r.qb_singular == r.qb_singular,  # NaN: no singular angle
                f"singular at |q_b| = {num(r.qb_singular, '.4f')} rad",
                "never singular",
            )
            + f"; reach {num(r.reach_T, '.6g')}."
            for r in ori.itertuples()
        ],
        "",
    ]


def _orientation(tab: RecordSet, rep: RecordSet) -> list[str]:
    """Which orientation the printed tables were computed with.

    Parameters
    ----------
    tab : RecordSet
        The ``tables`` records.
    rep : RecordSet
        The ``reproduction`` records.

    Returns
    -------
    list of str
        Markdown lines.
    """
    rows, ratios = _orientation_rows(tab, rep)
    return [
        "## Which orientation did the paper compute with?",
        "",
        "The printed eqs. (43)-(46) are consistent Lagrangian systems with the pendulum "
        "(body) *below* its pivot: open-loop stable, while the paper's text means the "
        "inverted pendulum on a cart and a balancing ballbot. pdfbench builds both "
        "physical systems from their Lagrangians (`inverted_cartpole`, `upright_ballbot`) "
        "with the same parameters, and tabulates them beside the printed tables "
        "(`results/table_inverted_cartpole.md`, `results/table_upright_ballbot.md`). "
        "What the orientation can change: in the linear regime a rest-to-rest base motion "
        "has `int_0^T (T - t) q_b'' dt = 0`, so the fiber displacement depends on the "
        "gravity term and the linear inertia coupling only.",
        "",
        *rows,
        "",
        _orientation_gain(rep["reproduction_linear"].iloc[0], ratios),
        "",
        *_reach(rep["reproduction_orientation"]),
        "The as-printed systems stay the reproduction default; for benchmarking new "
        "planners and controllers the physical systems are the meaningful ones.",
        "",
    ]


def _control(ctl: RecordSet) -> list[str]:
    figs, design = (_conv(ctl[n], ctl.config) for n in ("control_figs", "control_design"))
    paper = figs[figs["figure"].str.startswith("Fig.")]
    lines = []
    for r in paper.itertuples():
        lines.append(
            f"{r.figure} ({r.system}): final error {num(r.final_norm, '.2g')}, max |dhat| "
            f"{num(r.dhat_peak, '.2g')}, " + verdict(r.converged, "converged", "**not converged**")
        )
    pinv = design[design["variant"].str.startswith("pinv")]
    basis = design[(design["study"] == "basis") & ~design["converged"].astype(bool)]
    fails = "; ".join(
        f"{s}: {', '.join(d['variant'])}" for s, d in basis.groupby("system", sort=False)
    )
    return [
        "## Figs. 6 and 10 (FAT control): what the paper leaves open",
        "",
        "The paper gives K, x0 and the basis family (psi_i = t^i) but neither G* nor the "
        "number of basis functions. `results/control.md` documents our choice (G* = K_lqr "
        "K^-1 from an LQR design on the linearisation, method A2, and N = 0) and the study "
        "behind it. With that controller: " + "; ".join(lines) + ".",
        "",
        "Basis choices that do not converge: " + (fails or "none") + ". The pseudo-inverse "
        "design (A5) with W = I: "
        + "; ".join(
            f"{r.system}, max Re(eig(A - B G* K)) = {num(r.max_re_eig, '.3g')} ("
            + verdict(r.max_re_eig < 0, "stable", "**unstable**")
            + ", "
            + verdict(r.converged, "converges", "does not converge")
            + ")"
            for r in pinv.itertuples()
        )
        + ".",
        "",
    ]


def render(records: Mapping[str, RecordSet]) -> dict[str, str]:
    """The reproduction report.

    Parameters
    ----------
    records : Mapping[str, RecordSet]
        The record sets named in :data:`NEEDS`.

    Returns
    -------
    dict[str, str]
        ``{"REPRODUCTION.md": text}``.
    """
    tab, ocp, rep, ctl = (records[n] for n in NEEDS)
    md = [
        "# Reproducing the paper: what agrees, what does not, and why",
        "",
        "Rendered by `pdfbench report` from the records in `results/records/` (made by "
        "`pdfbench reproduce`); every number and verdict below is computed from them. The "
        "paper's printed values are kept verbatim in `pdfbench/paper.py` and sit beside ours "
        "in `results/table1.md` and `results/table2.md`.",
        "",
        *_how(tab, ocp),
        *_table1(tab, rep),
        *_table2(tab, rep),
        *_claims(tab, rep),
        *_orientation(tab, rep),
        *_digits(tab, rep),
        *_bodies(rep),
        *_control(ctl),
        *_fat(ctl),
        *_complexity(tab),
    ]
    return {"REPRODUCTION.md": "\n".join(md)}
