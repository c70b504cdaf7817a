"""Render results/performance.md from the ``bench`` records."""

from __future__ import annotations

from collections.abc import Mapping

import pandas as pd

from ..harness.records import RecordSet
from .markdown import in_ms, in_us, ms, num, table, us, verdict, yes_no

__all__ = ["render", "target_table", "limit_table"]

_PC_COLL, _PC_SHOOT = "python-control collocation", "python-control shooting"


def _wide(b: pd.DataFrame) -> pd.DataFrame:
    """One row per (system, shift), one column per case (median seconds)."""
    per = b[b["shift_pi"].notna() & (b["case"] != "ocp_N")]
    return per.pivot_table(index=["system", "shift_pi"], columns="case", values="median_s")


def _batch(b: pd.DataFrame) -> pd.DataFrame:
    d = b[b["case"].isin(["batch", "loop"])]
    return d.pivot_table(index="system", columns="case", values="median_s")


def target_table(records: RecordSet) -> pd.DataFrame:
    """Every target of the configuration with its worst measured ratio and verdict.

    Parameters
    ----------
    records : RecordSet
        The ``bench`` records.

    Returns
    -------
    pandas.DataFrame
        ``target``, ``threshold``, ``kind``, ``worst`` (the worst ratio over the measured
        cases), ``met``.
    """
    b = records["bench"]
    wide, batch = _wide(b), _batch(b)
    rows = []
    for t in records.config["targets"]:
        src = batch if t["num"] in batch.columns and t["den"] in batch.columns else wide
        if t["num"] not in src.columns or t["den"] not in src.columns:
            worst = float("nan")
        else:
            r = src[t["num"]] / src[t["den"]]
            worst = float(r.min() if t["kind"] == "min" else r.max())
        met = worst >= t["threshold"] if t["kind"] == "min" else worst <= t["threshold"]
        rows.append(
            {
                "target": t["target"],
                "kind": t["kind"],
                "threshold": t["threshold"],
                "worst": worst,
                "met": bool(met),
            }
        )
    return pd.DataFrame(rows)


def limit_table(records: RecordSet) -> pd.DataFrame:
    """Every absolute time target of the configuration: its worst measured case and verdict.

    Parameters
    ----------
    records : RecordSet
        The ``bench`` records.

    Returns
    -------
    pandas.DataFrame
        ``target``, ``case``, ``threshold_s``, ``unit``, ``worst_s`` (the largest median,
        per plan for a batch, over the systems and shifts measured; NaN if not measured),
        ``where`` (its system and shift), ``cases`` (how many were measured), ``measured``,
        ``met``.
    """
    b = records["bench"]
    rows = []
    for t in records.config.get("limits", []):
        d = b[b["case"] == t["case"]]
        per = d["median_s"] / d["n"] if t["per_plan"] else d["median_s"]
        measured = bool(per.notna().any())
        worst = float(per.max()) if measured else float("nan")
        if measured:
            at = d.loc[per.idxmax()]
            where = " ".join(
                str(x)
                for x in (at.get("system"), _pi(at.get("shift_pi")))
                if x is not None and not (isinstance(x, float) and pd.isna(x))
            )
        else:
            where = ""
        rows.append(
            {
                "target": t["target"],
                "case": t["case"],
                "threshold_s": t["threshold_s"],
                "unit": t["unit"],
                "worst_s": worst,
                "where": where,
                "cases": int(per.notna().sum()),
                "measured": measured,
                "met": measured and worst <= t["threshold_s"],
            }
        )
    return pd.DataFrame(
        rows,
        columns=[
            "target",
            "case",
            "threshold_s",
            "unit",
            "worst_s",
            "where",
            "cases",
            "measured",
            "met",
        ],
    )


def bound_table(records: RecordSet) -> pd.DataFrame:
    """Every bound on a measured column: its worst case and verdict.

    Parameters
    ----------
    records : RecordSet
        The ``bench`` records.

    Returns
    -------
    pandas.DataFrame
        ``target``, ``threshold``, ``worst`` (the largest absolute value over the cases),
        ``cases``, ``measured``, ``met``.
    """
    b, rows = records["bench"], []
    for t in records.config.get("bounds", []):
        col = t["column"]
        vals = b.loc[b["case"] == t["case"], col].abs() if col in b else pd.Series(dtype=float)
        measured = bool(vals.notna().any())
        worst = float(vals.max()) if measured else float("nan")
        rows.append(
            {
                "target": t["target"],
                "threshold": t["threshold"],
                "worst": worst,
                "cases": int(vals.notna().sum()),
                "measured": measured,
                "met": measured and worst <= t["threshold"],
            }
        )
    return pd.DataFrame(rows, columns=["target", "threshold", "worst", "cases", "measured", "met"])


def _ocp_section(b: pd.DataFrame, cases) -> list[str]:
    d = b[b["case"].isin(cases)]
    if d.empty or "dev" not in d:
        return []
    order = {c: i for i, c in enumerate(cases)}
    d = d.assign(rank=d["case"].map(order)).sort_values(["system", "shift_pi", "rank"])
    sweep = b[b["case"] == "ocp_sweep"]
    lines = [
        "## The OCP: default, multiple shooting and a hand-written peer (same run)",
        "",
        "`ocp` is the default `plan_ocp` (Gauss-Legendre collocation), `ocp_shooting` the "
        "multiple-shooting form, `opti_by_hand` a `casadi.Opti` problem written as a user "
        "would (RK4, piecewise-constant u). Wall: the median end-to-end call (the check "
        "included where the planner has one); IPOPT: the solver's own time; dev: J "
        "relative to the continuous optimum (Richardson-extrapolated shooting).",
        "",
        table(
            d,
            {
                "system": "system",
                "shift_pi": "shift [pi]",
                "case": "case",
                "median_s": "wall [ms]",
                "solver_s": "IPOPT [ms]",
                "check_s": "check [ms]",
                "iterations": "iterations",
                "dev": "dev",
            },
            {
                "shift_pi": ".0f",
                "median_s": in_ms(".3g"),
                "solver_s": in_ms(".3g"),
                "check_s": in_ms(".3g"),
                "iterations": "g",
                "dev": "+.1e",
            },
        ),
        "",
    ]
    if len(sweep):
        lines += [
            f"A sweep of {num(sweep['n'].iloc[0], 'g')} shifts on one built solver:",
            "",
            table(
                sweep,
                {
                    "warm_start": "warm start",
                    "median_s": "sweep [ms]",
                    "per_plan_s": "per plan [ms]",
                    "iterations": "IPOPT iterations",
                    "solver_builds": "solvers built",
                },
                {
                    "warm_start": yes_no,
                    "median_s": in_ms(".4g"),
                    "per_plan_s": in_ms(".3g"),
                    "iterations": "g",
                    "solver_builds": "g",
                },
            ),
            "",
        ]
    return lines


def _pi(k) -> str | None:
    return None if k is None or pd.isna(k) else f"{num(k, '.0f')}pi"


def _time(seconds: float, unit: str) -> str:
    return us(seconds, ".1f") if unit == "us" else ms(seconds, ".1f")


def _limit_why(b: pd.DataFrame) -> list[str]:
    """The measured decomposition of the Beta plan's time: generated code, Python, the check."""
    med = b.groupby(["case", "system"])["median_s"].median()

    def get(case, system):
        return med.get((case, system), float("nan"))

    out = []
    for system in sorted(b.loc[b["case"] == "driver", "system"].dropna().unique()):
        drv, drv_u = get("driver", system), get("driver_unverified", system)
        full, unv = get("beta", system), get("beta_unverified", system)
        bv = b[(b["case"] == "batch_verified") & (b["system"] == system)]
        per = float((bv["median_s"] / bv["n"]).median()) if len(bv) else float("nan")
        out.append(
            f"- {system}: the generated functions alone (the root search and the check, "
            f"no Plan built) take {us(drv, '.1f', unit=True)} with the check and "
            f"{us(drv_u, '.1f', unit=True)} without (medians), so the independent check (the "
            f"RK4 simulation of the full model: mostly libm sincos, one call per stage) costs "
            f"about {us(drv - drv_u, '.1f', unit=True)} of arithmetic, and the Python around "
            f"them (argument checks, building the Plan) about "
            f"{us(unv - drv_u, '.1f', unit=True)} (plan_beta unverified "
            f"{us(unv, '.1f', unit=True)}); plan_beta with the check takes "
            f"{us(full, '.1f', unit=True)} in a loop, "
            f"{us(get('beta_after_numpy', system), '.1f', unit=True)} after a numpy operation "
            f"and {us(get('beta_after_ocp', system), '.1f', unit=True)} after an OCP solve "
            f"(caches refilled). The batch with the check costs {us(per, '.2f', unit=True)} "
            "per plan on the "
            "cores it has."
        )
    return out


def _why(b: pd.DataFrame, wide: pd.DataFrame) -> list[str]:
    """The measured decomposition behind a missed target (only what was measured)."""
    out = []
    ocp = b[b["case"] == "ocp"].set_index(["system", "shift_pi"])
    for (system, k), r in wide.iterrows():
        beta, unv, res = (
            r.get(c, float("nan")) for c in ("beta", "beta_unverified", "residual_eval")
        )
        ipopt = ocp.loc[(system, k), "solve_time_s"] if (system, k) in ocp.index else float("nan")
        parts = []
        if pd.notna(beta):
            parts.append(f"plan_beta {us(beta, '.0f', unit=True)} end to end")
            if pd.notna(unv):
                parts[-1] += (
                    f", of which its independent check {us(beta - unv, '.0f', unit=True)}; "
                    f"unverified {us(unv, '.0f', unit=True)}"
                )
        if pd.notna(res):
            parts.append(
                f"one call of the residual as a CasADi Function (the reference path) costs "
                f"{us(res, '.1f', unit=True)}"
            )
        if pd.notna(r.get("ocp")):
            parts.append(
                f"plan_ocp {ms(r.get('ocp'), '.1f', unit=True)} end to end (median), IPOPT's "
                f"own solve time {ms(ipopt, '.1f', unit=True)} in its last timed call (the rest "
                "is its independent check and set-up)"
            )
        if parts:
            out.append(f"- {system} {num(k, '.0f')}pi: " + "; ".join(parts) + ".")
    return out


#: The cases every (system, shift) row of the comparison table shows, measured or not.
_COMPARED_CASES = (
    "beta",
    "beta_unverified",
    "beta_casadi",
    "residual_eval",
    "ocp",
    "solve_bvp",
    _PC_COLL,
    _PC_SHOOT,
)

#: The comparison table: column -> header (the unit each case is written in).
_COMPARISON_COLUMNS = {
    "system": "system",
    "shift_pi": "shift [pi]",
    "beta": "beta [us]",
    "beta_unverified": "beta unverified [us]",
    "beta_casadi": "beta, CasADi path [us]",
    "residual_eval": "floor [us]",
    "ocp": "ocp [ms]",
    "solve_bvp": "solve_bvp [ms]",
    _PC_COLL: "pc collocation [s]",
    _PC_SHOOT: "pc shooting [s]",
    "ocp/beta": "ocp/beta",
    "ocp/beta unverified": "ocp/beta unverified",
    "beta/floor": "beta/floor",
    "casadi/beta": "CasADi path/beta",
    "bvp/beta": "bvp/beta",
    "pc-coll/beta": "pc-coll/beta",
    "J gap bvp": "J gap bvp",
    "J gap pc-coll": "J gap pc-coll",
}
_COMPARISON_FORMATS = {
    "shift_pi": ".0f",
    "beta": in_us(".0f"),
    "beta_unverified": in_us(".0f"),
    "beta_casadi": in_us(".0f"),
    "residual_eval": in_us(".1f"),
    "ocp": in_ms(".1f"),
    "solve_bvp": in_ms(".0f"),
    _PC_COLL: ".2f",
    _PC_SHOOT: ".1f",
    "ocp/beta": ".0f",
    "ocp/beta unverified": ".0f",
    "beta/floor": ".1f",
    "casadi/beta": ".1f",
    "bvp/beta": ".0f",
    "pc-coll/beta": ".0f",
    "J gap bvp": "+.1e",
    "J gap pc-coll": "+.1e",
}

_NOT_MEASURED = "not measured"


def _met(ok: bool, measured: bool = True) -> str:
    """A target's verdict cell: a miss is bold, and an unmeasured target is no verdict.

    Parameters
    ----------
    ok : bool
        The target is met.
    measured : bool, default True
        Any case of the target was measured.

    Returns
    -------
    str
        ``"yes"``, ``"**no**"`` or ``"not measured"``.
    """
    return verdict(ok, "yes", "**no**") if measured else _NOT_MEASURED


def _compared(b: pd.DataFrame) -> pd.DataFrame:
    """One row per (system, shift): every case's median time, their ratios and J gaps.

    Parameters
    ----------
    b : pandas.DataFrame
        The ``bench`` record.

    Returns
    -------
    pandas.DataFrame
        The columns of :data:`_COMPARISON_COLUMNS`; a case not measured is NaN.
    """
    wide = _wide(b).reset_index()
    Jb = b[b["case"] == "beta"].set_index(["system", "shift_pi"])["J"]

    def gap(case: str):
        # J relative to the Beta plan's at the same (system, shift), in the rows' order
        J = b[b["case"] == case].set_index(["system", "shift_pi"])["J"]
        return (
            (J / Jb - 1).reindex(pd.MultiIndex.from_frame(wide[["system", "shift_pi"]])).to_numpy()
        )

    for c in _COMPARED_CASES:
        # a tool missing from this machine leaves its column empty instead of dropping it
        if c not in wide:
            wide[c] = float("nan")
    wide["ocp/beta"] = wide["ocp"] / wide["beta"]
    wide["ocp/beta unverified"] = wide["ocp"] / wide["beta_unverified"]
    wide["beta/floor"] = wide["beta"] / wide["residual_eval"]
    wide["casadi/beta"] = wide["beta_casadi"] / wide["beta"]
    wide["bvp/beta"] = wide["solve_bvp"] / wide["beta"]
    wide["pc-coll/beta"] = wide[_PC_COLL] / wide["beta"]
    wide["J gap bvp"] = gap("solve_bvp")
    wide["J gap pc-coll"] = gap(_PC_COLL)
    return wide


def _intro(cfg: Mapping, prov: Mapping) -> list[str]:
    """Title, the machine and software the run measured, and what each case is.

    Parameters
    ----------
    cfg : Mapping
        The study configuration (the ``benchmark_*`` machine fields).
    prov : Mapping
        The records' provenance (versions, commit, source state).

    Returns
    -------
    list of str
        Markdown lines.
    """
    return [
        "# Performance: Beta planner versus optimal control and the usual tools",
        "",
        "Measured with pytest-benchmark in one run on one machine (`nox -s bench`), rendered "
        "from `results/records/bench.csv`. Medians; the ratios are what carries over between "
        "machines, which here are shared and noisy.",
        "",
        f"Machine: {cfg.get('benchmark_cpu')}, {cfg.get('benchmark_cores')} cores, Python "
        f"{cfg.get('benchmark_python')}; pdfbench {prov.get('pdfbench')} at commit "
        f"{prov.get('commit')} (computing sources "
        + verdict(prov.get("dirty") is False, "clean", "**modified**")
        + f", fingerprint {prov.get('source_fingerprint')}); casadi {prov.get('casadi')}, "
        f"IPOPT {prov.get('ipopt')}, numpy {prov.get('numpy')}, scipy {prov.get('scipy')}; "
        f"run {cfg.get('benchmark_datetime')}.",
        "",
        "Cases: `beta` = `plan_beta` end to end with its independent RK4 check; "
        "`beta unverified` = `verify=False`; `beta, CasADi path` = the same verified plan on "
        "the reference path without compiled code (`PDFBENCH_NO_COMPILE=1`); `floor` = one "
        "call of the residual through CasADi; "
        "`ocp` = `plan_ocp` end to end (IPOPT + the independent verifier); `solve_bvp` = the "
        "paper's formulation (17) + (22) with scipy.integrate.solve_bvp; `pc` = python-control's "
        "`solve_ocp`. J gaps are relative to the Beta plan's J at the same shift.",
        "",
    ]


def _comparison_section(b: pd.DataFrame) -> list[str]:
    """The table of every tool at every (system, shift), and python-control's successes.

    Parameters
    ----------
    b : pandas.DataFrame
        The ``bench`` record.

    Returns
    -------
    list of str
        Markdown lines.
    """
    shoot = b[b["case"] == _PC_SHOOT]
    return [
        table(_compared(b), _COMPARISON_COLUMNS, _COMPARISON_FORMATS),
        "",
        f"python-control's shooting method reported success in "
        f"{int(shoot['success'].fillna(False).astype(bool).sum())} of {len(shoot)} cases.",
        "",
    ]


def _batch_section(b: pd.DataFrame) -> list[str]:
    """Batch planning against a loop of single plans.

    Parameters
    ----------
    b : pandas.DataFrame
        The ``bench`` record.

    Returns
    -------
    list of str
        Markdown lines.
    """
    batch = _batch(b).reset_index()
    n_batch = b[b["case"] == "batch"]["n"].dropna()
    # the number of shifts comes from the record; without one the per-plan time is unknown
    n = n_batch.max() if len(n_batch) else None
    return [
        f"## Batch planning ({num(n, ',.0f')} shifts, verify=False)",
        "",
        table(
            batch.assign(
                per_plan=batch["batch"] / (float("nan") if n is None else n),
                ratio=batch["loop"] / batch["batch"],
            ),
            {
                "system": "system",
                "batch": "plan_beta_batch [s]",
                "loop": "loop of plan_beta [s]",
                "per_plan": "per plan, batch [us]",
                "ratio": "throughput ratio",
            },
            {"batch": ".3f", "loop": ".2f", "per_plan": in_us(".1f"), "ratio": ".1f"},
        ),
        "",
    ]


def _targets_section(tgt: pd.DataFrame) -> list[str]:
    """The ratio targets with their worst measured case.

    Parameters
    ----------
    tgt : pandas.DataFrame
        :func:`target_table`.

    Returns
    -------
    list of str
        Markdown lines.
    """
    rule = [
        ("at least " if k == "min" else "at most ") + num(t, "g") + "x"
        for k, t in zip(tgt["kind"], tgt["threshold"], strict=True)
    ]
    return [
        "## Targets (computed from the records)",
        "",
        table(
            tgt.assign(rule=rule, met=tgt["met"].map(_met)),
            {"target": "target", "rule": "required", "worst": "worst case measured", "met": "met"},
            {"worst": ".3g", "met": str, "rule": str},
        ),
        "",
    ]


def _limits_section(lim: pd.DataFrame) -> list[str]:
    """The absolute time targets with their worst measured case.

    Parameters
    ----------
    lim : pandas.DataFrame
        :func:`limit_table`.

    Returns
    -------
    list of str
        Markdown lines; none when the configuration sets no time target.
    """
    if not len(lim):
        return []
    # each target is written in its own unit (us for a plan, ms for a solve)
    cells = lim.assign(
        rule=[
            "at most " + _time(t, u) for t, u in zip(lim["threshold_s"], lim["unit"], strict=True)
        ],
        worst=[
            _time(w, u) if m else _NOT_MEASURED
            for w, u, m in zip(lim["worst_s"], lim["unit"], lim["measured"], strict=True)
        ],
        unit_=[f"[{u}]" for u in lim["unit"]],
        met=[_met(ok, m) for ok, m in zip(lim["met"], lim["measured"], strict=True)],
    )
    return [
        "## Time targets (computed from the records)",
        "",
        "The worst median over every system and shift measured (`beta`: every system "
        "at every shift; the batch per plan). The compiled fast path runs where a C "
        "compiler exists (`pdfbench.planning.beta.fast_backend`).",
        "",
        table(
            cells,
            {
                "target": "target",
                "rule": "required",
                "worst": "worst measured",
                "unit_": "unit",
                "where": "worst case",
                "cases": "cases",
                "met": "met",
            },
            {"rule": str, "worst": str, "unit_": str, "where": str, "cases": "d", "met": str},
        ),
        "",
    ]


def _cold_start(b: pd.DataFrame) -> list[str]:
    """The fresh process with and without pdfbench's bytecode, where both were measured.

    Parameters
    ----------
    b : pandas.DataFrame
        The ``bench`` record.

    Returns
    -------
    list of str
        Markdown lines; none unless both cases are in the record.
    """
    med = b.groupby("case")["median_s"].median()
    if not {"cold_cli", "cold_cli_sources"} <= set(med.index):
        return []
    cached, sources = med["cold_cli"], med["cold_cli_sources"]
    return [
        f"The fresh process (`cold_cli`) runs with its modules' bytecode compiled, as an "
        f"installed Python and `pip install .` leave it: {ms(cached, '.1f', unit=True)}. "
        f"Compiling pdfbench's own sources as it imports them (`cold_cli_sources`: an editable "
        f"install where `PYTHONDONTWRITEBYTECODE` is set) takes "
        f"{ms(sources, '.1f', unit=True)}, {num(sources / cached, '.2f')} times as long.",
        "",
    ]


def _bounds_section(bnd: pd.DataFrame) -> list[str]:
    """The accuracy and reuse bounds with their worst measured case.

    Parameters
    ----------
    bnd : pandas.DataFrame
        :func:`bound_table`.

    Returns
    -------
    list of str
        Markdown lines; none when the configuration sets no bound.
    """
    if not len(bnd):
        return []
    cells = bnd.assign(
        rule=["at most " + num(t, "g") for t in bnd["threshold"]],
        worst_=[
            num(w, ".2e") if m else _NOT_MEASURED
            for w, m in zip(bnd["worst"], bnd["measured"], strict=True)
        ],
        met=[_met(ok, m) for ok, m in zip(bnd["met"], bnd["measured"], strict=True)],
    )
    return [
        "## Accuracy and reuse targets (computed from the records)",
        "",
        table(
            cells,
            {
                "target": "target",
                "rule": "required",
                "worst_": "worst measured",
                "cases": "cases",
                "met": "met",
            },
            {"rule": str, "worst_": str, "cases": "d", "met": str},
        ),
        "",
    ]


def _where_time_goes(b: pd.DataFrame, lim: pd.DataFrame, tgt: pd.DataFrame) -> list[str]:
    """The measured decompositions, shown only where a target is missed.

    Parameters
    ----------
    b : pandas.DataFrame
        The ``bench`` record.
    lim : pandas.DataFrame
        :func:`limit_table`.
    tgt : pandas.DataFrame
        :func:`target_table`.

    Returns
    -------
    list of str
        Markdown lines; none when every target is met.
    """
    out = []
    missed = lim[lim["measured"] & ~lim["met"].astype(bool)]
    if len(missed):
        out += ["### Where the Beta planner's time goes (same run)", "", *_limit_why(b), ""]
    if not tgt["met"].all():
        out += ["## Where the time goes (measured in the same run)", "", *_why(b, _wide(b)), ""]
    return out


def _grid_section(b: pd.DataFrame) -> list[str]:
    """The OCP's runtime against its grid size.

    Parameters
    ----------
    b : pandas.DataFrame
        The ``bench`` record.

    Returns
    -------
    list of str
        Markdown lines; none when the run measured no grid sizes.
    """
    scal = b[b["case"] == "ocp_N"].sort_values("N")
    if not len(scal):
        return []
    return [
        "## OCP runtime versus grid size",
        "",
        table(
            scal,
            {"N": "N", "median_s": "time [ms]", "J": "J"},
            {"N": "d", "median_s": in_ms(".1f"), "J": ".10f"},
        ),
        "",
        "Plot: `results/figures/ocp_scaling.png`.",
        "",
    ]


def render(records: RecordSet) -> dict[str, str]:
    """The performance report.

    Parameters
    ----------
    records : RecordSet
        The ``bench`` records.

    Returns
    -------
    dict[str, str]
        ``{"performance.md": text}``.
    """
    b, cfg = records["bench"], records.config
    # every verdict is recomputed from the medians here, none is read from the record
    tgt, lim = target_table(records), limit_table(records)
    md = [
        *_intro(cfg, records.provenance),
        *_comparison_section(b),
        *_batch_section(b),
        *_targets_section(tgt),
        *_limits_section(lim),
        *_cold_start(b),
        *_bounds_section(bound_table(records)),
        *_ocp_section(b, cfg.get("ocp_cases", ())),
        *_where_time_goes(b, lim, tgt),
        *_grid_section(b),
    ]
    return {"performance.md": "\n".join(md)}
