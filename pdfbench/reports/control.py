"""Render results/control.md from the ``control`` records."""

from __future__ import annotations

import inspect
from collections.abc import Mapping

import numpy as np
import pandas as pd

from ..control import fat_controller
from ..harness.records import RecordSet
from .markdown import num, table, verdict, yes_no

#: The default controller's settings, as the study ran it (``fat_controller``'s own).
_DEFAULTS = inspect.signature(fat_controller).parameters

__all__ = ["render", "converged", "tolerance_text"]

_G = ".3g"
_FORMATS = {
    "success": yes_no,
    "converged": yes_no,
    "final_norm": _G,
    "peak_state_max": _G,
    "peak_input": _G,
    "dhat_peak": _G,
    "input_variation": _G,
    "max_re_eig": _G,
    "final_error_at_T": _G,
    "fiber_error_at_T": _G,
    "final_error_after_settling": _G,
    "peak_tracking_error": _G,
    "shift_pi": "d",
}


#: How each state's tolerance is written, in the order (q_f, q_f', q_b, q_b').
_TOL_UNITS = ("|q_f| {} m (or rad)", "|q_f'| {} m/s (or rad/s)", "|q_b| {} rad", "|q_b'| {} rad/s")


def tolerance_text(cfg) -> str:
    """What "converged" means for a control study, each state's tolerance in its units.

    Parameters
    ----------
    cfg : Mapping
        The study configuration (``converged_tol``, one absolute tolerance per state).

    Returns
    -------
    str
        One sentence, without its final full stop.
    """
    parts = [
        u.format(f"<= {num(t, 'g')}") for u, t in zip(_TOL_UNITS, cfg["converged_tol"], strict=True)
    ]
    return (
        "converged means the run reached t_end and every state ended within its absolute "
        "tolerance of the target: " + ", ".join(parts) + " (errors from the target)"
    )


def converged(d: pd.DataFrame, cfg) -> pd.DataFrame:
    """``d`` with ``converged`` recomputed from the final errors and the stated tolerance.

    Parameters
    ----------
    d : pandas.DataFrame
        A control record with ``error_0`` .. ``error_3``, ``t_final`` and ``t_end``.
    cfg : Mapping
        The study configuration (``converged_tol``, one absolute tolerance per state).

    Returns
    -------
    pandas.DataFrame
        A copy; ``converged`` never read from the record.
    """
    d = d.copy()
    tol = cfg["converged_tol"]
    within = pd.concat([d[f"error_{j}"].abs() <= tol[j] for j in range(len(tol))], axis=1)
    reached = (d["t_final"] >= d["t_end"]) | np.isclose(d["t_final"], d["t_end"])
    d["converged"] = within.all(axis=1) & reached
    return d


def _names(d: pd.DataFrame, col: str) -> str:
    return ", ".join(str(v) for v in d[col]) or "none"


def _figs_findings(figs: pd.DataFrame) -> list[str]:
    out = []
    for r in figs.itertuples():
        out.append(
            f"- {r.figure} ({r.system}): "
            + verdict(r.converged, "converges", "**does not converge**")
            + f", final error {num(r.final_norm, '.3g')}, max |dhat| {num(r.dhat_peak, '.3g')}; "
            f"largest real part of an eigenvalue of A - B G* K: {num(r.max_re_eig, '.3g')} ("
            + verdict(r.max_re_eig < 0, "Hurwitz", "**not Hurwitz**")
            + ")."
        )
    return out


def _design_findings(design: pd.DataFrame, robust) -> list[str]:
    """``robust``: the configured robust-term variants (name -> controller options)."""
    out = []
    for system, d in design.groupby("system", sort=False):
        g = d[d["study"] == "G*"]
        for r in g.itertuples():
            out.append(
                f"- {system}, G* {r.variant}: max Re(eig(A - B G* K)) = "
                f"{num(r.max_re_eig, '.3g')}, so the linearised loop is "
                + verdict(r.max_re_eig < 0, "stable", "**unstable**")
                + "; the nonlinear loop "
                + verdict(r.converged, "converges", "**does not converge**")
                + f" (final error {num(r.final_norm, '.3g')})."
            )
        b = d[d["study"] == "basis"]
        bad = b[~b["converged"].astype(bool)]
        out.append(
            f"- {system}, bases: {len(b) - len(bad)} of {len(b)} basis choices converge; "
            + verdict(bad.empty, "none fails.", f"these do not: {_names(bad, 'variant')}.")
        )
        rob = d[d["study"] == "robust"].set_index("variant")["input_variation"]
        kinds = {
            ("boundary_layer" in kw) + ("delta" in kw): name for name, kw in robust.items()
        }  # 0: no robust term, 1: sign law, 2: boundary layer
        if set(kinds.values()) <= set(rob.index) and len(kinds) == len(robust):
            none, sgn, sat = (rob[kinds[k]] for k in sorted(kinds))
            out.append(
                f"- {system}, robust term: input variation {num(sgn, '.3g')} with sgn, "
                f"{num(sat, '.3g')} with the boundary layer, {num(none, '.3g')} without a "
                "robust term: "
                + verdict(
                    sgn > sat,
                    "the sign law chatters and the boundary layer removes most of it.",
                    "the sign law does not chatter more than the boundary layer here.",
                )
            )
    return out


def _mismatch_findings(mism: pd.DataFrame) -> list[str]:
    out = []
    for system, d in mism.groupby("system", sort=False):
        on = d[d["controller"] == "FAT"].set_index("plant")
        off = d[d["controller"] == "adaptation off"].set_index("plant")
        better = [p for p in on.index if on.loc[p, "final_norm"] < off.loc[p, "final_norm"]]
        worse = [p for p in on.index if p not in better]
        both = [p for p in worse if on.loc[p, "converged"] and off.loc[p, "converged"]]
        out.append(
            f"- {system}: FAT ends closer to the target than the same law without adaptation "
            f"for {', '.join(better) or 'no case'}; it does **not** for "
            f"{', '.join(worse) or 'no case'}"
            + verdict(
                bool(worse) and len(both) == len(worse),
                " (in each of those both loops converge: the adaptive state only slows the "
                "final approach).",
                f" (of those, both loops converge in: {', '.join(both) or 'none'})."
                if worse
                else ".",
            )
        )
    return out


def _tracking_findings(track: pd.DataFrame) -> list[str]:
    out = []
    for system, d in track.groupby("system", sort=False):
        r = d.set_index("method")
        ol, fat, off = (
            r.loc[m]
            for m in ("open loop (planned input)", "FAT tracking", "tracking, adaptation off")
        )
        out.append(
            f"- {system}: open-loop playback misses the target by "
            f"{num(ol['final_error_at_T'], '.3g')} at T; FAT tracking by "
            f"{num(fat['final_error_at_T'], '.3g')} at T and "
            f"{num(fat['final_error_after_settling'], '.3g')} after settling; without "
            f"adaptation {num(off['final_error_at_T'], '.3g')} and "
            f"{num(off['final_error_after_settling'], '.3g')}. At T FAT is "
            + verdict(fat["final_error_at_T"] < off["final_error_at_T"], "better", "**worse**")
            + " than the law without adaptation; after settling it is "
            + verdict(
                fat["final_error_after_settling"] < off["final_error_after_settling"],
                "better",
                "**worse**",
            )
            + "."
        )
    return out


#: Columns of each section's table, in order (the formats are :data:`_FORMATS`).
_FIGS_COLUMNS = (
    "figure",
    "system",
    "converged",
    "final_norm",
    "peak_state_max",
    "peak_input",
    "dhat_peak",
    "max_re_eig",
    "eigs",
)
_DESIGN_COLUMNS = (
    "study",
    "system",
    "variant",
    "converged",
    "final_norm",
    "peak_input",
    "dhat_peak",
    "input_variation",
    "max_re_eig",
)
_MISMATCH_COLUMNS = (
    "system",
    "plant",
    "controller",
    "converged",
    "final_norm",
    "peak_state_max",
    "peak_input",
    "dhat_peak",
)
_TRACKING_COLUMNS = (
    "system",
    "shift_pi",
    "method",
    "final_error_at_T",
    "fiber_error_at_T",
    "final_error_after_settling",
    "peak_tracking_error",
    "peak_input",
)


def _intro(cfg: Mapping) -> list[str]:
    """Title and provenance: where the records come from and what converged means.

    Parameters
    ----------
    cfg : Mapping
        The study configuration (``simulation``, ``converged_tol``).

    Returns
    -------
    list of str
        Markdown lines.
    """
    return [
        "# FAT adaptive control: Figs. 6 and 10, design choices, robustness, tracking",
        "",
        "Regenerated by `pdfbench reproduce --only control`; every number and verdict below "
        f"is computed from the records in `results/records/control_*.csv`. Simulations: "
        f"{cfg['simulation']}, on the full nonlinear plant. {tolerance_text(cfg).capitalize()}.",
        "",
    ]


def _figs_section(figs: pd.DataFrame, cfg: Mapping) -> list[str]:
    """Figs. 6 and 10 (and the other systems) with the default controller.

    Parameters
    ----------
    figs : pandas.DataFrame
        The ``control_figs`` record, ``converged`` recomputed.
    cfg : Mapping
        The study configuration (``default_Q``, ``default_R``).

    Returns
    -------
    list of str
        Markdown lines.
    """
    q = ", ".join(num(v, "g") for v in cfg["default_Q"])
    return [
        "## Figs. 6 and 10, and the other systems (default controller)",
        "",
        f"Default controller: G* by method (A2), `G* = K_lqr K^-1`, with LQR weights "
        f"Q = diag({q}), R = {num(cfg['default_R'], 'g')} on the linearisation (7); the "
        f"paper's basis psi_i = t^i with N = {num(_DEFAULTS['N'].default, 'd')}; adaptation "
        f"gain {num(_DEFAULTS['gamma'].default, 'g')}; no robust term.",
        "",
        table(figs, _FIGS_COLUMNS, _FORMATS),
        "",
        *_figs_findings(figs),
        "",
    ]


def _design_section(design: pd.DataFrame, cfg: Mapping) -> list[str]:
    """The design study: G*, basis functions and robust term.

    Parameters
    ----------
    design : pandas.DataFrame
        The ``control_design`` record, ``converged`` recomputed.
    cfg : Mapping
        The study configuration (``robust``: the robust-term variants).

    Returns
    -------
    list of str
        Markdown lines.
    """
    return [
        "## Design study: G*, basis functions, robust term",
        "",
        table(design, _DESIGN_COLUMNS, _FORMATS),
        "",
        "`input_variation` is the sum of |change of the input| over the output samples.",
        "",
        *_design_findings(design, cfg["robust"]),
        "",
    ]


def _mismatch_section(mism: pd.DataFrame, cfg: Mapping) -> list[str]:
    """FAT against the same law with adaptation off, on mismatched plants.

    Parameters
    ----------
    mism : pandas.DataFrame
        The ``control_mismatch`` record, ``converged`` recomputed.
    cfg : Mapping
        The study configuration (``mismatch``: friction and disturbance per system).

    Returns
    -------
    list of str
        Markdown lines.
    """
    # The mismatch is stated from the configuration the runs used, not restated by hand.
    plants = [
        f"- {s}: friction {', '.join(num(v, 'g') for v in m['friction'])} on (q_f, q_b); "
        f"disturbance {num(m['disturbance'], 'g')} on the input."
        for s, m in cfg["mismatch"].items()
    ]
    return [
        "## Model mismatch: FAT versus the same law with adaptation off",
        "",
        "Controller designed on the nominal model; the plant's pendulum/body mass is scaled, "
        "or viscous friction or a constant input disturbance is added:",
        "",
        *plants,
        "",
        table(mism, _MISMATCH_COLUMNS, _FORMATS),
        "",
        *_mismatch_findings(mism),
        "",
    ]


def _tracking_section(track: pd.DataFrame, cfg: Mapping) -> list[str]:
    """Open-loop playback and FAT tracking of a Beta plan on the mismatched plant.

    Parameters
    ----------
    track : pandas.DataFrame
        The ``control_tracking`` record.
    cfg : Mapping
        The study configuration (``tracking_T``, ``tracking_mass_factor``,
        ``tracking_settle_s``).

    Returns
    -------
    list of str
        Markdown lines.
    """
    return [
        "## Tracking a Beta plan on the mismatched plant",
        "",
        f"Plan: Beta, T = {num(cfg['tracking_T'], 'g')} s. Plant: mp x"
        f"{num(cfg['tracking_mass_factor'], 'g')}, friction and disturbance as above. Open "
        "loop plays the plan's physical input (zero after T); tracking uses u = u_ref + "
        "G*(-K e - dhat psi) on e = x - x_ref (reference held at rest after T). Errors are "
        f"||x - (shift, 0, 0, 0)|| at T and {num(cfg['tracking_settle_s'], 'g')} s later.",
        "",
        table(track, _TRACKING_COLUMNS, _FORMATS),
        "",
        *_tracking_findings(track),
        "",
    ]


def render(records: RecordSet) -> dict[str, str]:
    """The control report.

    Parameters
    ----------
    records : RecordSet
        The ``control`` records.

    Returns
    -------
    dict[str, str]
        ``{"control.md": text}``.
    """
    cfg = records.config
    # Every verdict reads ``converged`` recomputed from the final errors, never the stored flag.
    figs, design, mism, track = (
        converged(records[n], cfg)
        for n in ("control_figs", "control_design", "control_mismatch", "control_tracking")
    )
    md = [
        *_intro(cfg),
        *_figs_section(figs, cfg),
        *_design_section(design, cfg),
        *_mismatch_section(mism, cfg),
        *_tracking_section(track, cfg),
    ]
    return {"control.md": "\n".join(md)}
