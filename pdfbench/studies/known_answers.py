"""Known answers from outside: literature problems with published optimal costs, solved by
:func:`~pdfbench.planning.plan_transfer` on models built with
:func:`~pdfbench.models.from_lagrangian`.

Each problem's configuration (parameters, boundary states, limits, the published value, its
convention, its stated precision and its source) lives in :data:`CONFIG`, so the manifest
records exactly what was compared with what.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType

import casadi as ca
import numpy as np
import pandas as pd

from ..harness.progress import progress
from ..models import PDFModel, from_lagrangian
from ..planning.transfer import plan_transfer, transfer_refinement

__all__ = ["CONFIG", "compute", "kelly_cartpole", "slider_on_cart", "MODELS", "problem_model"]


def kelly_cartpole(m1: float = 1.0, m2: float = 0.3, l: float = 0.5, g: float = 9.81) -> PDFModel:
    """Kelly's (2017) cart-pole: cart ``m1`` on a track, point mass ``m2`` on a massless rod.

    Fiber ``s`` [m] (cart), base ``theta`` [rad] (pendulum, 0 hanging down), force ``f``
    [N] on the cart. The PFL form (6) is singular at ``cos(theta) = 0``.

    Parameters
    ----------
    m1, m2 : float
        Cart and pendulum masses [kg].
    l : float
        Rod length [m].
    g : float
        Gravity [m/s^2].

    Returns
    -------
    PDFModel
    """
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    th = q[1]
    vx = dq[0] + l * ca.cos(th) * dq[1]
    vy = l * ca.sin(th) * dq[1]
    T_kin = 0.5 * m1 * dq[0] ** 2 + 0.5 * m2 * (vx**2 + vy**2)
    V = -m2 * g * l * ca.cos(th)
    return from_lagrangian(
        "kelly_cartpole",
        T_kin,
        V,
        q,
        dq,
        (1.0, 0.0),
        params={"m1": m1, "m2": m2, "l": l, "g": g},
        param_units={"m1": "kg", "m2": "kg", "l": "m", "g": "m/s^2"},
        coords=("s", "theta"),
        coord_units=("m", "rad"),
        input_name="f",
        input_unit="N",
        factory=kelly_cartpole,
    )


def slider_on_cart(M: float = 2.0, m: float = 2.0) -> PDFModel:
    """A block ``m`` sliding on a free cart ``M``, pushed by a force ``F`` between the two.

    Fiber ``s`` [m] (cart position), base ``y`` [m] (block position on the cart). The cart
    equation is unactuated: ``(M + m) s'' + m y'' = 0``, so ``F = mu y''`` with the reduced
    mass ``mu = m M / (M + m)``; with ``M = m = 2`` kg, ``mu = 1`` kg and ``y`` is exactly
    the double integrator ``y'' = F`` of the block-move and Bryson-Denham problems.

    Parameters
    ----------
    M, m : float
        Cart and block masses [kg].

    Returns
    -------
    PDFModel
    """
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    T_kin = 0.5 * M * dq[0] ** 2 + 0.5 * m * (dq[0] + dq[1]) ** 2
    V = 0 * q[0]
    return from_lagrangian(
        "slider_on_cart",
        T_kin,
        V,
        q,
        dq,
        (0.0, 1.0),
        params={"M": M, "m": m},
        param_units={"M": "kg", "m": "kg"},
        coords=("s", "y"),
        coord_units=("m", "m"),
        input_name="F",
        input_unit="N",
        factory=slider_on_cart,
    )


#: Model builders the problems name.
MODELS = MappingProxyType({"kelly_cartpole": kelly_cartpole, "slider_on_cart": slider_on_cart})

_DYMOS = (
    "OpenMDAO/dymos, dymos/examples/cart_pole/test/test_cartpole_opt.py (Kelly's cart-pole: "
    "m_cart = 1 kg, m_pole = 0.3 kg, l = 0.5 m, T = 2 s, x(T) = 1 m, |f| <= 20 N, "
    "|x| <= 2 m, f(T) = 0; Gauss-Lobatto, 40 segments, order 3, SNOPT): "
    "assert_near_equal(int f^2 dt, 58.83924863, tolerance=1e-3)"
)
_KELLY_PAPER = (
    "M. Kelly, An introduction to trajectory optimization: how to do your own direct "
    "collocation, SIAM Review 59(4):849-904, 2017"
)
_KELLY = _KELLY_PAPER + ", Sec. 6 (cart-pole swing-up) and the OptimTraj demo/cartPole"

#: The study's configuration: every number compared with and where it comes from.
CONFIG = MappingProxyType(
    {
        "agree_rtol": 1e-6,
        # Differences of J between grids below this (relative) are solver noise (IPOPT's
        # tol is 1e-12): no order is read off them and the finest grid is the estimate.
        "noise_rtol": 1e-10,
        # A Richardson limit is used only with an observed order in this range.
        "order_range": [0.5, 8.0],
        # A closed-form value is exact: the plan must match it to this (IPOPT's tol 1e-12
        # and the mesh limit what can be asked).
        "exact_rtol": 1e-8,
        # Beyond the published problems: the same swing-up with a motor limit that binds,
        # no published value; refined on uniform meshes and on meshes with nodes on the
        # switching times (re-solved align_switches times), to report the observed orders.
        "active_limit": {
            "name": "cartpole_swingup_12N",
            "model": "kelly_cartpole",
            "params": {"m1": 1.0, "m2": 0.3, "l": 0.5, "g": 9.81},
            "x0": [0.0, 0.0, 0.0, 0.0],
            "xf": [1.0, 0.0, math.pi, 0.0],
            "T": 2.0,
            "cost": "input",
            "input_bounds": [-12.0, 12.0],
            "position_bounds": {"s": [-2.0, 2.0]},
            "input_at_ends": None,
            "grids": [100, 200, 400, 800],
            "align_switches": 4,
        },
        "problems": [
            {
                "name": "cartpole_swingup",
                "plan_N": 100,
                "title": "Cart-pole swing-up, Kelly (2017) Sec. 6",
                "model": "kelly_cartpole",
                "params": {"m1": 1.0, "m2": 0.3, "l": 0.5, "g": 9.81},
                "x0": [0.0, 0.0, 0.0, 0.0],
                "xf": [1.0, 0.0, math.pi, 0.0],
                "T": 2.0,
                "cost": "input",
                "input_bounds": [-20.0, 20.0],
                "position_bounds": {"s": [-2.0, 2.0]},
                "input_at_ends": None,
                "grids": [100, 200, 400, 800, 1600],
                "published": 58.83924863,
                "published_cost": "int f^2 dt",
                "published_scale": 2.0,
                "published_rtol": 1e-3,
                "published_conditions": "posed with the extra end condition f(T) = 0",
                "source": _DYMOS + "; problem from " + _KELLY,
            },
            {
                "name": "cartpole_swingup_f_T_0",
                "plan_N": 100,
                "title": "The same swing-up posed as dymos poses it, with f(T) = 0",
                "model": "kelly_cartpole",
                "params": {"m1": 1.0, "m2": 0.3, "l": 0.5, "g": 9.81},
                "x0": [0.0, 0.0, 0.0, 0.0],
                "xf": [1.0, 0.0, math.pi, 0.0],
                "T": 2.0,
                "cost": "input",
                "input_bounds": [-20.0, 20.0],
                "position_bounds": {"s": [-2.0, 2.0]},
                "input_at_ends": [None, 0.0],
                "grids": [200, 400, 800, 1600, 3200],  # O(h) here: one more grid
                "published": 58.83924863,
                "published_cost": "int f^2 dt",
                "published_scale": 2.0,
                "published_rtol": 1e-3,
                "published_conditions": "the same conditions",
                "source": _DYMOS,
                # f(T) = 0 fixes the input at one instant, which an L2-optimal input can meet
                # at no cost in the limit: the continuous optimum is that of the free end.
                "same_optimum_as": "cartpole_swingup",
            },
            {
                "name": "block_move",
                "plan_N": 100,
                "title": "Kelly's block move (2017, Sec. 2) on a free cart (reduced mass 1 kg)",
                "model": "slider_on_cart",
                "params": {"M": 2.0, "m": 2.0},
                "x0": [0.0, 0.0, 0.0, 0.0],
                "xf": [-0.5, 0.0, 1.0, 0.0],
                "T": 1.0,
                "cost": "input",
                "input_bounds": None,
                "position_bounds": {},
                "input_at_ends": None,
                "grids": [25, 50, 100, 200],
                "published": 12.0,
                "published_cost": "int u^2 dt",
                "published_scale": 2.0,
                "published_rtol": None,
                "published_conditions": "closed form: the published optimum u*(t) = 6 - 12 t "
                "integrates to int u^2 dt = 12 (the number itself is not printed)",
                "source": _KELLY_PAPER + ", Sec. 2 (block move, analytic solution)",
            },
            {
                "name": "bryson_denham",
                "plan_N": 96,
                "title": "Bryson-Denham, state limit l = 1/9, mesh nodes on the junctions",
                "model": "slider_on_cart",
                "params": {"M": 2.0, "m": 2.0},
                "x0": [0.0, -0.5, 0.0, 1.0],
                "xf": [0.0, 0.5, 0.0, -1.0],
                "T": 1.0,
                "cost": "input",
                "input_bounds": None,
                "position_bounds": {"y": [None, 1.0 / 9.0]},
                "input_at_ends": None,
                "grids": [24, 48, 96, 192],
                "published": 4.0,
                "published_cost": "1/2 int u^2 dt = 4/(9 l)",
                "published_scale": 1.0,
                "published_rtol": None,
                "published_conditions": "closed form for l <= 1/6 (boundary arc on "
                "[3l, 1 - 3l]; these meshes have nodes at t = 1/3 and 2/3)",
                "source": "A. E. Bryson, W. F. Denham, S. E. Dreyfus, Optimal programming "
                "problems with inequality constraints I, AIAA J. 1(11):2544-2550, 1963; "
                "A. E. Bryson, Y.-C. Ho, Applied Optimal Control, 1975, Sec. 3.11",
            },
            {
                "name": "bryson_denham_unaligned",
                "plan_N": 100,
                "title": "Bryson-Denham on meshes that miss the junctions",
                "model": "slider_on_cart",
                "params": {"M": 2.0, "m": 2.0},
                "x0": [0.0, -0.5, 0.0, 1.0],
                "xf": [0.0, 0.5, 0.0, -1.0],
                "T": 1.0,
                "cost": "input",
                "input_bounds": None,
                "position_bounds": {"y": [None, 1.0 / 9.0]},
                "input_at_ends": None,
                "grids": [25, 50, 100, 200],
                "published": 4.0,
                "published_cost": "1/2 int u^2 dt = 4/(9 l)",
                "published_scale": 1.0,
                "published_rtol": None,
                "published_conditions": "the same closed form",
                "source": "as above",
            },
        ],
    }
)


def problem_model(problem: Mapping) -> PDFModel:
    """The model a problem of :data:`CONFIG` names, with its parameters.

    Parameters
    ----------
    problem : Mapping
        One entry of ``CONFIG["problems"]``.

    Returns
    -------
    PDFModel
    """
    return MODELS[problem["model"]](**problem["params"])


def _options(problem: Mapping) -> dict:
    ib = problem["input_bounds"]
    ends = problem["input_at_ends"]
    return dict(
        cost=problem["cost"],
        input_bounds=None if ib is None else tuple(ib),
        position_bounds={
            k: (-math.inf if lo is None else lo, math.inf if hi is None else hi)
            for k, (lo, hi) in problem["position_bounds"].items()
        },
        input_at_ends=None if ends is None else tuple(ends),
    )


def _estimate(ref: pd.DataFrame, noise_rtol: float, order_range) -> tuple[float, float, str]:
    """pdfbench's converged estimate of J from a refinement, its uncertainty and how.

    Richardson's limit of the finest three grids with their observed order, if the
    differences shrink monotonically (at an order within ``order_range``) and stand above
    solver noise; its uncertainty is the
    change from the previous triple's limit (or the step to the finest J). Otherwise the
    finest grid, with the change from the grid before as its uncertainty.
    """
    J = ref["J"].to_numpy()
    extra = ref["J_extrapolated"].to_numpy()
    order = float(ref["order"].iloc[-1])
    above_noise = abs(J[-2] - J[-1]) > noise_rtol * abs(J[-1])
    lo, hi = order_range
    if math.isfinite(extra[-1]) and lo <= order <= hi and above_noise:
        prev = extra[-2] if math.isfinite(extra[-2]) else J[-1]
        return float(extra[-1]), float(abs(extra[-1] - prev)), "richardson"
    return float(J[-1]), float(abs(J[-1] - J[-2])), "finest grid"


def compute(config: Mapping = CONFIG, show_progress: bool = True) -> dict[str, pd.DataFrame]:
    """Solve every problem: one verified plan and a refinement study each.

    Parameters
    ----------
    config : Mapping, default CONFIG
        The study configuration.
    show_progress : bool, default True
        Progress display on stderr.

    Returns
    -------
    dict[str, pandas.DataFrame]
        ``known_answers``: one row per problem with the published value (in the source's
        convention), pdfbench's verified plan (default mesh, refined until the independent
        simulation reaches xf), the refinement's converged estimate with its uncertainty
        (the change of the Richardson limit between the two finest triples) and the
        observed order, all in the source's convention; ``known_answers_refinement``: the
        refinement rows (J in pdfbench's convention, 1/2 int tau^2 dt);
        ``known_answers_active``: the active-limit problem refined on uniform and on
        switch-aligned meshes (empty without ``active_limit``).
    """
    rows, frames = [], []
    for pr in progress(config["problems"], "known answers", enabled=show_progress):
        model = problem_model(pr)
        opts = _options(pr)
        x0, xf, T = np.array(pr["x0"]), np.array(pr["xf"]), float(pr["T"])
        plan = plan_transfer(model, x0, xf, T, N=int(pr["plan_N"]), **opts)
        ref = transfer_refinement(model, x0, xf, T, tuple(pr["grids"]), **opts)
        ref.insert(0, "problem", pr["name"])
        frames.append(ref)
        scale = float(pr["published_scale"])
        est, unc, method = _estimate(ref, float(config["noise_rtol"]), config["order_range"])
        exact = pr["published_rtol"] is None
        finest = float(ref["J"].iloc[-1])
        rows.append(
            {
                "problem": pr["name"],
                "title": pr["title"],
                "published": float(pr["published"]),
                "published_cost": pr["published_cost"],
                "published_exact": exact,
                "compare_rtol": float(config["exact_rtol"] if exact else pr["published_rtol"]),
                "published_conditions": pr["published_conditions"],
                "source": pr["source"],
                "plan_success": plan.success,
                "plan_message": plan.message,
                "plan_N": plan.n_grid,
                "plan_cost": scale * plan.J,
                "plan_residual": plan.residual_norm,
                "plan_input_peak": plan.input_peak,
                "plan_qb_peak": plan.qb_peak,
                "qb_singular": math.nan if model.qb_singular is None else model.qb_singular,
                "input_unit": model.input_unit,
                "plan_solve_time_s": plan.solve_time_s,
                "finest_N": int(ref["N"].iloc[-1]),
                "finest_cost": scale * finest,
                "estimate": scale * est,
                "estimate_uncertainty": scale * unc,
                "estimate_method": method,
                "order": float(ref["order"].iloc[-1]) if method == "richardson" else math.nan,
                "same_optimum_as": pr.get("same_optimum_as", ""),
                "all_converged": bool(ref["success"].all()),
            }
        )
    active = config.get("active_limit")
    if active is not None:
        model = problem_model(active)
        opts = _options(active)
        args = (model, np.array(active["x0"]), np.array(active["xf"]), float(active["T"]))
        grids = tuple(active["grids"])
        parts = []
        for mesh, align in (("uniform", 0), ("switch-aligned", int(active["align_switches"]))):
            r = transfer_refinement(*args, grids, align_switches=align, **opts)
            r.insert(0, "mesh", mesh)
            r.insert(0, "problem", active["name"])
            parts.append(r)
        active_df = pd.concat(parts, ignore_index=True)
    else:
        active_df = pd.DataFrame()
    df = pd.DataFrame(rows)
    df["plan_vs_published"] = (df["plan_cost"] - df["published"]) / df["published"]
    df["estimate_vs_published"] = (df["estimate"] - df["published"]) / df["published"]
    df["plan_vs_estimate"] = (df["plan_cost"] - df["estimate"]) / df["estimate"]
    return {
        "known_answers": df,
        "known_answers_refinement": pd.concat(frames, ignore_index=True),
        "known_answers_active": active_df,
    }
