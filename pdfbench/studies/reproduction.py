"""Evidence behind results/REPRODUCTION.md: parameter fits to the printed tables, the
linear-regime gain argument for Table II, and the rounding interval of the printed gaps."""

from __future__ import annotations

import ast
import inspect
import math
from collections.abc import Mapping
from decimal import Decimal
from types import MappingProxyType

import casadi as ca
import pandas as pd
from scipy.optimize import brentq

from .. import paper
from ..harness.progress import progress
from ..models import make
from ..models.core import build_model
from ..paper import PAPER_TABLES
from ..planning import largest_reachable_shift, plan_beta, plan_ocp

__all__ = [
    "CONFIG",
    "compute",
    "printed_half_unit",
    "printed_digits",
    "printed_literals",
    "compare_to_printed",
]

#: The study's configuration: which parameter is fitted to which printed rows, in what range.
CONFIG = MappingProxyType(
    {
        "fits": [
            {"system": "ballbot", "param": "kc", "lo": 1.0, "hi": 2.5, "shifts_pi": "all"},
            {
                "system": "cartpole",
                "param": "l",
                "lo": 0.03,
                "hi": 0.2,
                "shifts_pi": [8, 10, 12, 14, 16, 18, 20],
            },
        ],
        "linear_row_pi": 2,
        "point_mass": {"system": "cartpole", "param": "l", "factor": 0.75, "shift_pi": 20},
        "xtol": 1e-12,
        # Printed system -> its physical orientation (pendulum/body above the pivot).
        "orientations": {"cartpole": "inverted_cartpole", "ballbot": "upright_ballbot"},
        # Two columns' deviations count as "the same" within this relative tolerance.
        "same_deviation_rtol": 0.1,
        "worst_rows_quoted": 2,
        "T": 10.0,
        # Hypotheses for the residual discrepancies, each computed with both planners at
        # every printed shift. "jp_factor" is J_p / (m_p l^2) (4/3 as printed: a uniform
        # beam about its end), "g_sign" -1 flips gravity in the printed equations.
        "hypotheses": {
            "cartpole": [
                {"name": "as printed", "system": "cartpole"},
                {"name": "inverted orientation", "system": "inverted_cartpole"},
                {"name": "g flipped in eqs. (43)-(44)", "system": "cartpole", "g_sign": -1},
                {
                    "name": "point-mass pendulum (J_p = m_p l^2)",
                    "system": "cartpole",
                    "jp_factor": 1.0,
                },
                {
                    "name": "beam about its centre (J_p = m_p l^2 / 3)",
                    "system": "cartpole",
                    "jp_factor": 1 / 3,
                },
                {
                    "name": "coarse quadrature (Beta 8 nodes, OCP N = 10)",
                    "system": "cartpole",
                    "nodes": 8,
                    "N": 10,
                },
            ],
            "ballbot": [
                {"name": "shell hoop kc = 5/3", "system": "ballbot", "kc": 5 / 3},
                {"name": "upright orientation, kc = 5/3", "system": "upright_ballbot", "kc": 5 / 3},
                {
                    "name": "g flipped in eqs. (45)-(46), kc = 5/3",
                    "system": "ballbot",
                    "kc": 5 / 3,
                    "g_sign": -1,
                },
                {
                    "name": "point-mass body (J_p = m_p l^2), kc = 5/3",
                    "system": "ballbot",
                    "kc": 5 / 3,
                    "jp_factor": 1.0,
                },
                {
                    "name": "coarse quadrature (Beta 8 nodes, OCP N = 10), kc = 5/3",
                    "system": "ballbot",
                    "kc": 5 / 3,
                    "nodes": 8,
                    "N": 10,
                },
            ],
        },
        # Candidate hoop bodies for Table II (J_c = (kc m + m_p) R^2: kc = 1 + I/(m R^2)).
        "bodies": [
            {"body": "printed (kc = 4/3)", "kc": 4 / 3},
            {"body": "solid sphere", "kc": 7 / 5},
            {"body": "solid disk", "kc": 3 / 2},
            {"body": "thin spherical shell", "kc": 5 / 3},
            {"body": "thin ring / hoop", "kc": 2.0},
            {"body": "thin spherical shell, m fitted", "kc": 5 / 3, "fit_m": [1.0, 3.0]},
            {"body": "thin ring / hoop, m fitted", "kc": 2.0, "fit_m": [1.0, 3.0]},
        ],
        # m is fitted to this printed Beta row.
        "fit_m_row_pi": 2,
    }
)


def printed_literals() -> dict[str, dict[int, tuple[str, str]]]:
    """The printed tables' values as the literal text in ``pdfbench/paper.py``.

    A float forgets trailing zeros (0.0720210 reads back as 0.072021); the literal keeps
    the printed digits.

    Returns
    -------
    dict
        System -> shift in units of pi -> (J optimal control text, J Beta text).
    """
    src = inspect.getsource(paper)
    names = {id(t): s for s, t in PAPER_TABLES.items()}
    by_var = {v: names[id(getattr(paper, v))] for v in dir(paper) if id(getattr(paper, v)) in names}
    out: dict[str, dict[int, tuple[str, str]]] = {}
    for node in ast.walk(ast.parse(src)):
        if not (isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name)):
            continue
        system = by_var.get(node.targets[0].id)
        if system is None:
            continue
        d = next(n for n in ast.walk(node.value) if isinstance(n, ast.Dict))
        rows = {}
        for k, v in zip(d.keys, d.values, strict=True):
            rows[int(k.value)] = tuple(ast.get_source_segment(src, e) for e in v.elts)
        out[system] = rows
    for system, tab in PAPER_TABLES.items():  # the literals are the values
        for k, vals in tab.items():
            assert tuple(float(t) for t in out[system][k]) == tuple(vals)
    return out


def printed_digits(text: str) -> tuple[int, float]:
    """Significant digits and half a unit in the last digit of a printed decimal.

    Parameters
    ----------
    text : str
        The printed value as text, e.g. ``"0.0720210"``.

    Returns
    -------
    tuple[int, float]
        ``(6, 5e-08)`` for ``"0.0720210"``.
    """
    t = Decimal(text).as_tuple()
    digits = len(t.digits) - next((i for i, d in enumerate(t.digits) if d), len(t.digits))
    return digits, 0.5 * 10.0**t.exponent


def compare_to_printed(text: str, ours: float) -> dict:
    """Rounding-aware comparison of our value with a printed one.

    Parameters
    ----------
    text : str
        The printed value as text (its digits are what was printed).
    ours : float
        Our value.

    Returns
    -------
    dict
        ``sig_digits``, ``half_unit``, ``matches`` (ours rounds to the printed digits) and
        ``residual_units`` ((ours - printed) / half a unit in the last printed digit).
    """
    digits, half = printed_digits(text)
    exp = Decimal(text).as_tuple().exponent
    rounded = Decimal(repr(float(ours))).quantize(Decimal(1).scaleb(exp))
    return {
        "sig_digits": digits,
        "half_unit": half,
        "matches": rounded == Decimal(text),
        "residual_units": (float(ours) - float(text)) / half,
    }


def _variant(system: str, jp_factor: float | None = None, g_sign: int = 1, **params):
    """The printed model with J_p = jp_factor m_p l^2 and/or gravity flipped."""
    if jp_factor is None and g_sign == 1:
        return make(system, **params)
    model = make(system, **params)
    p = dict(model.params)
    mp, l, g = p["mp"], p["l"], g_sign * p["g"]
    jp = (4.0 / 3.0 if jp_factor is None else jp_factor) * mp * l**2
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    th, dth = q[1], dq[1]
    c, s = ca.cos(th), ca.sin(th)
    if system == "cartpole":
        M = ca.blockcat([[p["m"] + mp, -mp * l * c], [-mp * l * c, jp]])
        h = ca.vertcat(mp * l * s * dth**2, mp * g * l * s)
        B, names, units, inp = (1.0, 0.0), ("s", "theta"), ("m", "rad"), ("f", "N")
        E = None
    elif system == "ballbot":
        R = p["R"]
        Jc = (p["kc"] * p["m"] + mp) * R**2
        M = ca.blockcat([[Jc - mp * R * l * c, jp - mp * R * l * c], [-mp * R * l * c, jp]])
        h = ca.vertcat(mp * l * s * (R * dth**2 + g), mp * g * l * s)
        B, names, units, inp = (-1.0, 1.0), ("phi", "theta"), ("rad", "rad"), ("tau", "N m")
        E = ((1.0, 1.0), (0.0, 1.0))  # as in pdfbench.models.ballbot
    else:
        raise ValueError(f"no variant of {system}")
    return build_model(
        f"{system} variant",
        p,
        dict(model.param_units),
        names,
        units,
        inp[0],
        inp[1],
        q,
        dq,
        M,
        h,
        B,
        E=E,
    )


def _both(model, k, T, nodes=32, N=None):
    try:
        jb = plan_beta(model, k * math.pi, T, nodes=nodes).J
    except Exception:  # noqa: BLE001 - a hypothesis the planner cannot plan is recorded
        jb = float("nan")
    try:
        jo = plan_ocp(model, k * math.pi, T, N=N).J
    except Exception:  # noqa: BLE001
        jo = float("nan")
    return jo, jb


def printed_half_unit(value: float | str) -> float:
    """Half a unit in the last printed digit of a value kept verbatim from the paper.

    Parameters
    ----------
    value : float or str
        A printed value; pass the literal text (:func:`printed_literals`) where the printed
        value ends in zeros, which a float does not keep.

    Returns
    -------
    float
        E.g. 0.5e-7 for 0.0301211.
    """
    if isinstance(value, str):
        return printed_digits(value)[1]
    exp = Decimal(repr(value)).normalize().as_tuple().exponent
    return 0.5 * 10.0**exp


def _fit(system, param, lo, hi, k, target, T, xtol):
    def f(v):
        return plan_beta(make(system, **{param: v}), k * math.pi, T).J / target - 1

    return brentq(f, lo, hi, xtol=xtol)


def compute(config: Mapping = CONFIG, show_progress: bool = True) -> dict[str, pd.DataFrame]:
    """Fits, the linear-regime argument and the printed-gap intervals.

    Parameters
    ----------
    config : Mapping, default CONFIG
        The study configuration.
    show_progress : bool, default True
        Progress display on stderr.

    Returns
    -------
    dict[str, pandas.DataFrame]
        ``reproduction_fits`` (one row per fitted printed row: system, param, shift_pi,
        value), ``reproduction_linear`` (the ballbot's 2pi-row gain argument, one row),
        ``reproduction_point_mass`` (one row), ``reproduction_printed_gaps`` (per system
        and printed row: the gap the printed digits give, and the smallest and largest gap
        their rounding allows), ``reproduction_orientation`` (per printed system and its
        physical orientation: singular angle and the largest shift reachable in T).
    """
    T = config["T"]
    fits = _fits(config, T, show_progress)
    linear = _linear_regime(config, T)
    orient = _orientations(config, T)
    point_mass = _point_mass(config, T)
    lit = printed_literals()
    gaps = _printed_gaps(lit)
    printed = _printed_values(lit)
    hyp = _hypotheses(config, T, show_progress)
    bodies = _bodies(config, T, show_progress)
    return {
        "reproduction_printed": pd.DataFrame(printed),
        "reproduction_hypotheses": pd.DataFrame(hyp),
        "reproduction_bodies": pd.DataFrame(bodies),
        "reproduction_fits": pd.DataFrame(fits),
        "reproduction_linear": linear,
        "reproduction_point_mass": point_mass,
        "reproduction_printed_gaps": pd.DataFrame(gaps),
        "reproduction_orientation": pd.DataFrame(orient),
    }


def _fits(config: Mapping, T: float, show_progress: bool) -> list[dict]:
    """One row per fitted printed row: the parameter value whose Beta J matches it."""
    fits = []
    for spec in config["fits"]:
        tab = PAPER_TABLES[spec["system"]]
        ks = sorted(tab) if spec["shifts_pi"] == "all" else spec["shifts_pi"]
        for k in progress(ks, f"fit {spec['param']} ({spec['system']})", enabled=show_progress):
            v = _fit(
                spec["system"],
                spec["param"],
                spec["lo"],
                spec["hi"],
                k,
                tab[k][1],
                T,
                config["xtol"],
            )
            fits.append(
                {"system": spec["system"], "param": spec["param"], "shift_pi": k, "value": v}
            )
    return fits


def _linear_regime(config: Mapping, T: float) -> pd.DataFrame:
    """The ballbot's linear-regime gain argument on one printed row (one row)."""
    bb = make("ballbot")
    m, mp, R, l = (bb.params[k] for k in ("m", "mp", "R", "l"))
    kc = bb.params["kc"]
    k = config["linear_row_pi"]
    ratio = PAPER_TABLES["ballbot"][k][1] / plan_beta(bb, k * math.pi, T).J
    gain = (kc * m + mp) * R**2 - mp * R * l
    need = gain * math.sqrt(ratio)
    return pd.DataFrame(
        [
            {
                "shift_pi": k,
                "printed_over_computed": ratio,
                "Jc_minus_mpRl_printed_model": gain,
                "Jc_minus_mpRl_needed": need,
                "kc_m_needed": (need + mp * R * l) / R**2 - mp,
                "kc_m_printed_model": kc * m,
                "m": m,
                "kc_needed": ((need + mp * R * l) / R**2 - mp) / m,
                # The upright body enters the same linear gain as J_c + m_p R l: the kc
                # that the printed row would need in that orientation.
                "kc_needed_upright": ((need - mp * R * l) / R**2 - mp) / m,
            }
        ]
    )


def _orientations(config: Mapping, T: float) -> list[dict]:
    """Per printed system and its physical orientation: singular angle, reach in T."""
    orient = []
    for printed, physical in config["orientations"].items():
        for system in (printed, physical):
            model = make(system)
            orient.append(
                {
                    "printed": printed,
                    "system": system,
                    "orientation": "as printed" if system == printed else "physical",
                    "qb_singular": model.qb_singular,
                    "reach_T": largest_reachable_shift(model, T),
                    "T": T,
                }
            )
    return orient


def _point_mass(config: Mapping, T: float) -> pd.DataFrame:
    """The Beta J's deviation from the printed row with the parameter scaled (one row)."""
    pm = config["point_mass"]
    base = make(pm["system"])
    v = base.params[pm["param"]] * pm["factor"]
    J = plan_beta(make(pm["system"], **{pm["param"]: v}), pm["shift_pi"] * math.pi, T).J
    return pd.DataFrame(
        [
            {
                "system": pm["system"],
                "param": pm["param"],
                "value": v,
                "shift_pi": pm["shift_pi"],
                "dev_beta": J / PAPER_TABLES[pm["system"]][pm["shift_pi"]][1] - 1,
            }
        ]
    )


def _printed_gaps(lit: dict) -> list[dict]:
    """Per system and printed row: the printed gap and the range its rounding allows."""
    gaps = []
    for system, tab in PAPER_TABLES.items():
        for k, (Jo, Jb) in sorted(tab.items()):
            dO, dB = (printed_half_unit(t) for t in lit[system][k])
            gaps.append(
                {
                    "system": system,
                    "shift_pi": k,
                    "gap_printed": Jb / Jo - 1,
                    "gap_min": (Jb - dB) / (Jo + dO) - 1,
                    "gap_max": (Jb + dB) / (Jo - dO) - 1,
                    "rel_rounding": max(dO / Jo, dB / Jb),
                }
            )
    return gaps


def _printed_values(lit: dict) -> list[dict]:
    """Every printed value with its significant digits and half a unit in the last one."""
    printed = []
    for system, rows in lit.items():
        for k, texts in sorted(rows.items()):
            for col, text in zip(("ocp", "beta"), texts, strict=True):
                digits, half = printed_digits(text)
                printed.append(
                    {
                        "system": system,
                        "shift_pi": k,
                        "column": col,
                        "printed": float(text),
                        "sig_digits": digits,
                        "half_unit": half,
                    }
                )
    return printed


def _hypotheses(config: Mapping, T: float, show_progress: bool) -> list[dict]:
    """J of both planners at every printed shift, for each hypothesis of the config."""
    hyp = []
    for table, specs in config["hypotheses"].items():
        ks = sorted(PAPER_TABLES[table])
        for spec in progress(specs, f"hypotheses ({table})", enabled=show_progress):
            params = {k: spec[k] for k in ("kc", "m") if k in spec}
            model = _variant(spec["system"], spec.get("jp_factor"), spec.get("g_sign", 1), **params)
            for k in ks:
                jo, jb = _both(model, k, T, spec.get("nodes", 32), spec.get("N"))
                for col, J in (("ocp", jo), ("beta", jb)):
                    hyp.append(
                        {
                            "table": table,
                            "hypothesis": spec["name"],
                            "shift_pi": k,
                            "column": col,
                            "J": J,
                        }
                    )
    return hyp


def _bodies(config: Mapping, T: float, show_progress: bool) -> list[dict]:
    """J of both planners at every printed ballbot shift, for each candidate hoop body."""
    bodies = []
    kfit = config["fit_m_row_pi"]
    for spec in progress(config["bodies"], "hoop bodies", enabled=show_progress):
        kc = spec["kc"]
        if "fit_m" in spec:
            lo, hi = spec["fit_m"]
            m = brentq(
                lambda v, kc=kc: (
                    plan_beta(make("ballbot", kc=kc, m=v), kfit * math.pi, T).J
                    / PAPER_TABLES["ballbot"][kfit][1]
                    - 1
                ),
                lo,
                hi,
                xtol=config["xtol"],
            )
        else:
            m = make("ballbot").params["m"]
        model = make("ballbot", kc=kc, m=m)
        for k in sorted(PAPER_TABLES["ballbot"]):
            jo, jb = _both(model, k, T)
            for col, J in (("ocp", jo), ("beta", jb)):
                bodies.append(
                    {"body": spec["body"], "kc": kc, "m": m, "shift_pi": k, "column": col, "J": J}
                )
    return bodies
