"""Control studies: Figs. 6 and 10, G* designs, bases, robust terms, model mismatch and plan
tracking, each with the adaptation switched on and off where that is the question."""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np
import pandas as pd

from ..control import DEFAULT_Q, DEFAULT_R, TOL, SimResult, fat_controller, simulate
from ..harness.progress import progress
from ..models import make
from ..planning import plan_beta

__all__ = ["CONFIG", "FIG_CASES", "EXTRA_CASES", "CONTROL_DEFAULTS", "MISMATCH", "compute"]

#: The paper's two control examples: figure -> (system, K diagonal, x0, t_end [s]).
FIG_CASES = MappingProxyType(
    {
        6: ("cartpole", (5.0, 5.0, 5.0, 5.0), (2.0, 0.0, 0.0, 0.0), 15.0),
        10: ("ballbot", (1.0, 25.0, 5.0, 5.0), (2 * math.pi, 0.0, 0.0, 0.0), 10.0),
    }
)

#: The controller on the systems the paper does not show: system -> (K, x0, t_end). The
#: inverted cart-pole and the upright ballbot get the paper's Figs. 6 and 10 cases.
EXTRA_CASES = MappingProxyType(
    {
        "hoop_pendulum": ((1.0, 5.0, 5.0, 5.0), (math.pi, 0.0, 0.0, 0.0), 15.0),
        "segway": ((1.0, 5.0, 5.0, 5.0), (10.0, 0.0, 0.0, 0.0), 15.0),
        "inverted_cartpole": FIG_CASES[6][1:],
        # Fig. 10's K = diag(1, 25, 5, 5) is too slow on the upright ballbot (see the
        # "Fig. 10 gains" case of CONFIG["figures"]); diag(5, 5, 5, 5) from Fig. 10's state.
        "upright_ballbot": ((5.0, 5.0, 5.0, 5.0), *FIG_CASES[10][2:]),
    }
)

#: Default (K, x0, t_end) of ``pdfbench control`` per system.
CONTROL_DEFAULTS = MappingProxyType({**{v[0]: v[1:] for v in FIG_CASES.values()}, **EXTRA_CASES})

_CARTPOLE_MISMATCH = {"friction": (0.5, 0.005), "disturbance": 0.5, "mass_factors": (0.7, 1.3)}
_BALLBOT_MISMATCH = {"friction": (0.05, 0.05), "disturbance": 0.1, "mass_factors": (0.7, 1.3)}

#: Plant perturbations of the mismatch study: viscous friction on (q_f, q_b), a constant
#: disturbance on the input and the mass factors on mp, per system.
MISMATCH = MappingProxyType(
    {
        "cartpole": _CARTPOLE_MISMATCH,
        "ballbot": _BALLBOT_MISMATCH,
        "inverted_cartpole": _CARTPOLE_MISMATCH,
        "upright_ballbot": _BALLBOT_MISMATCH,
    }
)


def _case(system, K, x0, t_end, file):
    return {"system": system, "K": list(K), "x0": list(x0), "t_end": t_end, "file": file}


#: The study's configuration.
CONFIG = MappingProxyType(
    {
        # Closed loops of the default controller; the first two are the paper's own.
        "figures": {
            **{f"Fig. {k}": _case(*v, f"fig{k}_{v[0]}_fat") for k, v in FIG_CASES.items()},
            **{s: _case(s, *v, f"control_{s}_fat") for s, v in EXTRA_CASES.items()},
            "upright_ballbot, Fig. 10 gains": _case(
                "upright_ballbot", *FIG_CASES[10][1:], "control_upright_ballbot_fig10_gains_fat"
            ),
        },
        # The mismatch study runs on these cases of "figures", the design study on those
        # and the other two systems.
        "studied": ["Fig. 6", "Fig. 10", "inverted_cartpole", "upright_ballbot"],
        "design_cases": [
            "Fig. 6",
            "Fig. 10",
            "inverted_cartpole",
            "upright_ballbot",
            "hoop_pendulum",
            "segway",
        ],
        "default_Q": list(DEFAULT_Q),
        "default_R": DEFAULT_R,
        "designs": {
            "lqr (default Q, R)": {"gstar": "lqr"},
            "lqr Q=I, R=1": {"gstar": "lqr", "Q": [1, 1, 1, 1], "R": 1.0},
            "pinv (A5), W=I": {"gstar": "pinv"},
        },
        "bases": ["poly", "npoly", "chebyshev", "fourier"],
        "basis_N": [0, 1, 2, 3],
        "robust": {
            "no robust term (41)": {},
            "sgn (38)": {"delta": [0.05] * 4},
            "sat (boundary layer)": {"delta": [0.05] * 4, "boundary_layer": 0.01},
        },
        "mismatch": {
            k: {kk: list(vv) if isinstance(vv, tuple) else vv for kk, vv in v.items()}
            for k, v in MISMATCH.items()
        },
        "tracking": [
            {"system": s, "shift_pi": 6, "K": list(CONTROL_DEFAULTS[s][0])}
            for s in ("cartpole", "ballbot", "inverted_cartpole", "upright_ballbot")
        ],
        "tracking_T": 10.0,
        "tracking_settle_s": 5.0,
        "tracking_mass_factor": 1.3,
        "simulation": "CVODES rtol 1e-8 (fixed 1 ms RK4 for the discontinuous sgn law)",
        "converged_tol": list(TOL),
    }
)


def end_facts(res: SimResult, t_end: float) -> dict:
    """The primary facts a convergence verdict is computed from at render time."""
    return {
        "t_final": float(res.t[-1]),
        "t_end": float(t_end),
        **{f"error_{j}": float(e) for j, e in enumerate(res.final_error)},
    }


def _row(case: str, res: SimResult, ctrl, t_end: float) -> dict:
    return {
        "case": case,
        "success": res.success,
        "converged": res.converged,
        **end_facts(res, t_end),
        "final_norm": res.final_norm,
        "peak_state_max": float(np.max(res.peak_state)),
        "peak_input": res.peak_input,
        "dhat_peak": res.dhat_peak,
        "input_variation": float(np.sum(np.abs(np.diff(res.input)))),
        "max_re_eig": math.nan if ctrl is None else float(np.max(ctrl.eigs.real)),
    }


def _trajectory(res: SimResult, **tags) -> pd.DataFrame:
    df = res.to_frame()[["t", "q_f", "dq_f", "q_b", "dq_b", "q_f_ref", "q_b_ref", "input"]]
    for k, v in reversed(tags.items()):
        df.insert(0, k, v)
    return df


def _figures(config):
    rows, trajs = [], []
    for label, c in config["figures"].items():
        model = make(c["system"])
        ctrl = fat_controller(model, c["K"], t_scale=c["t_end"])
        res = simulate(model, ctrl, c["x0"], c["t_end"])
        eigs = "; ".join(f"{e.real:.3f}{e.imag:+.3f}j" for e in ctrl.eigs)
        row = {"figure": label, "system": c["system"], "file": c["file"]}
        rows.append({**row, **_row(label, res, ctrl, c["t_end"]), "eigs": eigs})
        trajs.append(_trajectory(res, figure=label, system=c["system"]))
    return pd.DataFrame(rows), pd.concat(trajs, ignore_index=True)


def _studied(config, key="studied"):
    for label in config[key]:
        c = config["figures"][label]
        yield c["system"], c["K"], c["x0"], c["t_end"]


def _design(config):
    rows = []
    for system, K, x0, t_end in _studied(config, "design_cases"):
        model = make(system)
        variants = [("G*", n, kw) for n, kw in config["designs"].items()]
        variants += [
            ("basis", f"{b} N={n}", {"basis": b, "N": n})
            for b in config["bases"]
            for n in config["basis_N"]
        ]
        variants += [("robust", n, kw) for n, kw in config["robust"].items()]
        for study, name, kw in variants:
            c = fat_controller(model, K, t_scale=t_end, **kw)
            res = simulate(model, c, x0, t_end)
            row = {"study": study, "system": system, "variant": name}
            rows.append({**row, **_row(name, res, c, t_end)})
    return pd.DataFrame(rows)


def _mismatch(config):
    rows = []
    for system, K, x0, t_end in _studied(config):
        model = make(system)
        mm = config["mismatch"][system]
        mp = model.params["mp"]
        lo, hi = mm["mass_factors"]
        fr, dist = tuple(mm["friction"]), mm["disturbance"]
        plants = {
            "nominal": (model, (0.0, 0.0), 0.0),
            f"mp x{lo:g}": (model.with_params(mp=lo * mp), (0.0, 0.0), 0.0),
            f"mp x{hi:g}": (model.with_params(mp=hi * mp), (0.0, 0.0), 0.0),
            "friction": (model, fr, 0.0),
            "disturbance": (model, (0.0, 0.0), dist),
            f"all (mp x{hi:g} + friction + disturbance)": (
                model.with_params(mp=hi * mp),
                fr,
                dist,
            ),
        }
        for pname, (plant, f, d) in plants.items():
            for adapt in (True, False):
                c = fat_controller(model, K, t_scale=t_end, gamma=1.0 if adapt else 0.0)
                res = simulate(model, c, x0, t_end, plant=plant, friction=f, disturbance=d)
                rows.append(
                    {
                        "system": system,
                        "plant": pname,
                        "controller": "FAT" if adapt else "adaptation off",
                        **_row(pname, res, c, t_end),
                    }
                )
    return pd.DataFrame(rows)


def _tracking(config):
    rows, trajs = [], []
    for case in config["tracking"]:
        system, K = case["system"], case["K"]
        model = make(system)
        plan = plan_beta(model, case["shift_pi"] * math.pi, config["tracking_T"])
        mm = config["mismatch"][system]
        plant = model.with_params(mp=config["tracking_mass_factor"] * model.params["mp"])
        t_end = plan.T + config["tracking_settle_s"]
        target = np.array([plan.shift, 0.0, 0.0, 0.0])
        for name, ctrl in (
            ("open loop (planned input)", None),
            ("FAT tracking", fat_controller(model, K, t_scale=t_end)),
            ("tracking, adaptation off", fat_controller(model, K, t_scale=t_end, gamma=0.0)),
        ):
            res = simulate(
                model,
                ctrl,
                (0, 0, 0, 0),
                t_end,
                plant=plant,
                reference=plan,
                friction=tuple(mm["friction"]),
                disturbance=mm["disturbance"],
            )
            iT = int(np.argmin(np.abs(res.t - plan.T)))
            err_T = res.x[iT] - target
            rows.append(
                {
                    "system": system,
                    "shift_pi": case["shift_pi"],
                    "method": name,
                    "success": res.success,
                    "converged": res.converged,
                    **end_facts(res, t_end),
                    "final_error_at_T": float(np.linalg.norm(err_T)),
                    "fiber_error_at_T": float(err_T[0]),
                    "final_error_after_settling": res.final_norm,
                    "peak_tracking_error": float(np.max(res.peak_state)),
                    "peak_input": res.peak_input,
                }
            )
            trajs.append(_trajectory(res, system=system, method=name))
    return pd.DataFrame(rows), pd.concat(trajs, ignore_index=True)


def compute(config: Mapping = CONFIG, show_progress: bool = True) -> dict[str, pd.DataFrame]:
    """Every control record.

    Parameters
    ----------
    config : Mapping, default CONFIG
        The study configuration.
    show_progress : bool, default True
        Progress display on stderr.

    Returns
    -------
    dict[str, pandas.DataFrame]
        ``control_figs`` (one row per closed loop of Figs. 6, 10 and the other systems),
        ``control_figs_traj`` (their trajectories), ``control_design``,
        ``control_mismatch``, ``control_tracking`` and ``control_tracking_traj``.
    """
    out = {}
    stages = ["figures", "design", "mismatch", "tracking"]
    for stage in progress(stages, "control studies", enabled=show_progress):
        if stage == "figures":
            out["control_figs"], out["control_figs_traj"] = _figures(config)
        elif stage == "design":
            out["control_design"] = _design(config)
        elif stage == "mismatch":
            out["control_mismatch"] = _mismatch(config)
        else:
            out["control_tracking"], out["control_tracking_traj"] = _tracking(config)
    return out
