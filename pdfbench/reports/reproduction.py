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

__all__ = ["render", "NEEDS"]

#: The record sets this report is rendered from.
NEEDS = ("tables", "ocp", "reproduction", "control")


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


def _table1(tab: RecordSet, rep: RecordSet) -> list[str]:
    d = tab[tab.config["records"]["cartpole"]]
    tol = tab.config["fidelity_tol"]
    dev = np.maximum(d["dev_ocp"].abs(), d["dev_beta"].abs())
    ok = bool((dev <= tol).all())
    ks = [d["shift_pi"].min(), int(d["shift_pi"].median()), d["shift_pi"].max()]
    ks = sorted({int(k) for k in ks})
    fits = rep["reproduction_fits"]
    lf = fits[(fits["system"] == "cartpole") & (fits["param"] == "l")]["value"]
    pm = rep["reproduction_point_mass"].iloc[0]
    l0 = tab[tab.config["records"]["cartpole"]]["params"].iloc[0]
    grows = bool(d["dev_beta"].abs().is_monotonic_increasing)
    rtol = rep.config["same_deviation_rtol"]
    same = bool(np.allclose(d["dev_beta"], d["dev_ocp"], rtol=rtol, atol=rtol * tol))
    head = verdict(ok, "reproduced as printed", "**not** reproduced as printed")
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
            "so the paper's model probably differs slightly from ours in its nonlinear "
            "terms, not in its linear gain",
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


def _table2(tab: RecordSet, rep: RecordSet) -> list[str]:
    d = tab[tab.config["records"]["ballbot"]]
    tol = tab.config["fidelity_tol"]
    variants = list(dict.fromkeys(d["variant"]))
    printed, fixed = (d[d["variant"] == v] for v in (variants[0], variants[-1]))
    dev_p = pd.concat([printed["dev_ocp"], printed["dev_beta"]])
    dev_f = np.maximum(fixed["dev_ocp"].abs(), fixed["dev_beta"].abs())
    lin = rep["reproduction_linear"].iloc[0]
    fits = rep["reproduction_fits"]
    kc = fits[(fits["system"] == "ballbot") & (fits["param"] == "kc")]["value"]
    kc_cfg = tab.config["variants"]["ballbot"][variants[-1]]["kc"]
    ok_fixed = bool((dev_f <= tol).all())
    ok_printed = bool((dev_p.abs() <= tol).all())
    lo_k, hi_k = int(d["shift_pi"].min()), int(d["shift_pi"].max())

    def ratio(col, dd):
        s = dd.set_index("shift_pi")[col]
        return num(s[hi_k] / s[lo_k], ".2f")

    worst = fixed.assign(dev=dev_f).sort_values("dev", ascending=False)
    worst = worst.head(rep.config["worst_rows_quoted"])
    return [
        "## Table II (planar ballbot): "
        + verdict(ok_printed, "reproduced as printed", "not reproduced as printed")
        + "; "
        + verdict(ok_fixed, "one factor explains it", "no single factor found"),
        "",
        f"With eqs. (45)-(46) and the printed parameters (`{printed['params'].iloc[0]}`) "
        + verdict(
            ok_printed,
            f"every row agrees within {num(tol, 'g')}.",
            f"**every row of both columns is {pct(-dev_p.max(), '.1f')}-"
            f"{pct(-dev_p.min(), '.1f')} % below the printed value**"
            if (dev_p < 0).all()
            else f"**{int((dev_p.abs() > tol).sum())} entries deviate by more than "
            f"{num(tol, 'g')}**",
        )
        + f" (variant `{variants[0]}` in `results/table2.md`, kept there as the paper states "
        "it).",
        "",
        "Evidence that the cause is the hoop inertia J_c, and what it must be:",
        "",
        f"1. In the linear regime the Beta cost is `J ~ q_max^2`, and because a rest-to-rest "
        "base motion has `int_0^T (T - t) u dt = 0`, the fiber displacement is "
        "`phi(T) = -m_p g l / (J_c - m_p R l) * int_0^T (T - t) theta dt`: the printed "
        f"{int(lin['shift_pi'])}pi row fixes `(J_c - m_p R l) / (m_p g l)` alone. The "
        f"printed/computed J ratio there is {num(lin['printed_over_computed'], '.5f')}, so "
        f"`J_c - m_p R l` must be {num(lin['Jc_minus_mpRl_needed'], '.5f')} kg m^2 instead of "
        f"the printed model's {num(lin['Jc_minus_mpRl_printed_model'], '.5f')} kg m^2, i.e. "
        f"`kc * m = {num(lin['kc_m_needed'], '.4f')} kg` in `J_c = (kc m + m_p) R^2`, not "
        f"{num(lin['kc_m_printed_model'], '.4f')} kg.",
        f"2. Fitting `kc` to each printed Beta row separately gives "
        f"{num(kc.min(), '.5f')} to {num(kc.max(), '.5f')} for all {kc.size} rows (spread "
        f"{num(kc.max() - kc.min(), '.1e')}); the variant tabulated beside the printed one "
        f"uses kc = {num(kc_cfg, '.5f')}, and it explains the nonlinear growth too: the "
        f"{hi_k}pi/{lo_k}pi cost ratio is {ratio('J_beta_paper', printed)} printed, "
        f"{ratio('J_beta', printed)} as printed, {ratio('J_beta', fixed)} with "
        f"kc = {num(kc_cfg, '.5f')}.",
        f"3. With kc = {num(kc_cfg, '.5f')} (variant `{variants[-1]}`) "
        + verdict(
            ok_fixed,
            f"every row of both columns agrees within {num(dev_f.max(), '.1e')} with the "
            "printed values",
            f"**{int((dev_f > tol).sum())} rows still deviate by more than {num(tol, 'g')}**",
        )
        + "; the largest deviations are at "
        + ", ".join(f"{int(r.shift_pi)}pi ({num(r.dev, '.1e')})" for r in worst.itertuples())
        + ".",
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


def _orientation(tab: RecordSet, rep: RecordSet) -> list[str]:
    """Which orientation the printed tables were computed with."""
    lin = rep["reproduction_linear"].iloc[0]
    ori = rep["reproduction_orientation"]
    out = [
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
    ]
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
            ea = np.maximum(da["dev_ocp"].abs(), da["dev_beta"].abs())
            eb = np.maximum(db["dev_ocp"].abs(), db["dev_beta"].abs())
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
    ok = lin["kc_needed_upright"] >= 1.0
    out += [
        "",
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
        ),
        "",
        "Singularity and reach (largest shift the Beta planner reaches in T = "
        f"{num(ori['T'].iloc[0], 'g')} s within its working limit):",
        "",
        *[
            f"- {r.system} ({r.orientation}): "
            + verdict(
                r.qb_singular == r.qb_singular,
                f"singular at |q_b| = {num(r.qb_singular, '.4f')} rad",
                "never singular",
            )
            + f"; reach {num(r.reach_T, '.6g')}."
            for r in ori.itertuples()
        ],
        "",
        "The as-printed systems stay the reproduction default; for benchmarking new "
        "planners and controllers the physical systems are the meaningful ones.",
        "",
    ]
    return out


def _control(ctl: RecordSet) -> list[str]:
    figs, design = (converged(ctl[n], ctl.config) for n in ("control_figs", "control_design"))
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
        *_control(ctl),
    ]
    return {"REPRODUCTION.md": "\n".join(md)}
