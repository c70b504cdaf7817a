"""Many Beta plans for one model and duration, solved in one vectorised pass."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..models import PDFModel, pdf_model
from ..numerics import freeze
from ..validation import InputError, boolean, integer, positive, vector
from . import native
from .beta import (
    _TABLE_POINTS,
    _scan_fn,
    _whole_table,
    fast_path,
    plan_beta,
    response_table,
    root_function,
    verdict,
)
from .limits import MAX_SHIFT, validate_problem, working_limit
from .shape import beta_cost

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["BetaBatch", "plan_beta_batch"]


@dataclass(frozen=True, eq=False)
class BetaBatch:
    """Many Beta plans for one model and duration, solved in one vectorised pass.

    Attributes
    ----------
    success : ndarray of bool, shape (n,)
    message : tuple of str, length n
    shift, q_max, J : ndarray, shape (n,)
        As in :class:`~pdfbench.plan.Plan` (NaN where no root was found).
    residual : ndarray, shape (n, 4)
        Independent-simulation error (NaN without ``verify``).
    T : float
    solve_time_s : float
        Wall time of the whole batch (excluding the independent check).
    check_time_s : float
    """

    success: np.ndarray
    message: tuple[str, ...]
    shift: np.ndarray
    q_max: np.ndarray
    J: np.ndarray
    residual: np.ndarray
    T: float
    solve_time_s: float
    check_time_s: float

    def __post_init__(self) -> None:
        freeze(self.__dict__)  # a frozen value: its arrays too

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        freeze(self.__dict__, copy=False)  # unpickled arrays are new and writable

    def to_frame(self) -> pd.DataFrame:
        """One row per shift.

        Returns
        -------
        pandas.DataFrame
            Columns ``shift``, ``success``, ``q_max``, ``J``, ``residual_norm``, ``message``.
        """
        import pandas as pd  # lazily: pandas costs ~0.2 s of start-up the planners do not need

        return pd.DataFrame(
            {
                "shift": self.shift,
                "success": self.success,
                "q_max": self.q_max,
                "J": self.J,
                "residual_norm": np.max(np.abs(self.residual), axis=1),
                "message": self.message,
            }
        )


def plan_beta_batch(
    model: PDFModel,
    shifts,
    T: float = 10.0,
    *,
    qb_bound: float | None = None,
    nodes: int = 32,
    verify: bool = False,
    check_steps: int = 250,
    check_tol: float = 1e-6,
) -> BetaBatch:
    """Solve the Beta planner for many shifts at once (same model and T).

    With the default ``nodes`` (and ``check_steps`` when verifying) and a C compiler, every
    shift runs through plan_beta's compiled driver in one C loop (two threads for large
    batches), and the shifts it hands back (unreachable, a failed check) are planned by
    :func:`plan_beta` itself: every entry is then the single plan's result, with the batch
    messages ``"converged"`` / ``"converged (unverified)"`` for the plans that succeed.
    Otherwise: the same root selection as :func:`plan_beta` (brackets from the cached
    response table), one mapped CasADi Newton call per iteration for all shifts and one
    mapped check.

    Parameters
    ----------
    model : PDFModel
        The system.
    shifts : array_like, shape (n,)
        Desired fiber shifts.
    T : float, default 10.0
        Duration of every plan [s].
    qb_bound : float, optional
        Upper bound on |q_b| [rad], as in :func:`plan_beta`.
    nodes : int, default 32
        Gauss-Legendre nodes of the quadrature.
    verify : bool, default False
        Also run the independent RK4 simulation for every plan (one mapped call).
    check_steps : int, default 250
        RK4 steps of that simulation.
    check_tol : float, default 1e-6
        A plan passes if ``max|x_sim(T) - x_target| <= check_tol * max(1, |shift|)``.

    Returns
    -------
    BetaBatch
        One entry per shift, in the order given.

    Raises
    ------
    InputError
        Bad arguments (a ValueError): no shifts, a non-finite or huge shift, T outside
        ``T_RANGE``, bad bound or counts.
    InputTypeError
        An argument of the wrong type (a TypeError and a ValueError).
    """
    pdf_model(model)
    s = vector(shifts, "shifts", max_abs=MAX_SHIFT, allow_scalar=True)
    if s.size > 1_000_000:
        raise InputError(f"shifts must hold at most 1000000 values, got {s.size}")
    _, T = validate_problem(0.0, T)
    qlim, why = working_limit(model, qb_bound)
    nodes = integer(nodes, "nodes", 8, 1024)
    verify = boolean(verify, "verify")
    check_steps = integer(check_steps, "check_steps", 10, 4000)
    check_tol = positive(check_tol, "check_tol")
    if nodes == native.FAST_NODES and (not verify or check_steps == native.FAST_STEPS):
        fast = fast_path(model)
        if not isinstance(fast, str):
            opts = dict(
                qb_bound=qb_bound,
                nodes=nodes,
                verify=verify,
                check_steps=check_steps,
                check_tol=check_tol,
            )
            return _fast_batch(fast, model, s, T, qlim, opts)
    root = root_function(model, nodes, _TABLE_POINTS + 1, s.size)  # every shift in one call
    _scan_fn(model, nodes, 2 * _TABLE_POINTS + 1)
    t0 = time.perf_counter()
    tab = response_table(model, nodes, T, qlim)
    flag, q, _, _, _ = (v.full().ravel() for v in root(s.reshape(1, -1), T, tab.packed_dm))
    ok = flag == 0.0
    msgs = ["converged"] * s.size
    for i in np.flatnonzero(~ok):  # the single planner's message (and Brent's method)
        p = plan_beta(model, float(s[i]), T, qb_bound=qb_bound, nodes=nodes, verify=False)
        ok[i], msgs[i], q[i] = p.success, p.message, p.q_max
    q[~ok] = np.nan
    solve_time = time.perf_counter() - t0
    resid = np.full((s.size, 4), np.nan)
    check_time = 0.0
    if verify:  # a plan that misses is planned again: J is the cost of the final q_max
        opts = dict(qb_bound=qb_bound, nodes=nodes, check_steps=check_steps, check_tol=check_tol)
        ok, resid, check_time = _verify(model, s, q, T, ok, msgs, opts)
    else:
        msgs = [m if m != "converged" else "converged (unverified)" for m in msgs]
    return BetaBatch(ok, tuple(msgs), s, q, beta_cost(q, T), resid, T, solve_time, check_time)


def _verify(model, s, q, T, ok, msgs, opts):
    """The check of every plan: the verdict the compiled path runs, mapped over the shifts.

    A plan that misses is planned again by plan_beta, whose failed checks are repeated with
    finer steps and quadratures, so that every entry is the single plan's result.

    Returns
    -------
    ok : ndarray of bool
        Converged and verified.
    resid : ndarray, shape (n, 4)
        ``x_sim(T) - x_target`` (NaN where no root was found).
    check_time : float
        Seconds of the check (compiling excluded).
    """
    vm = verdict(model, opts["check_steps"]).map(s.size, "thread", 2)
    t1 = time.perf_counter()
    good, resid, _, _ = vm(np.nan_to_num(q).reshape(1, -1), T, s.reshape(1, -1), opts["check_tol"])
    check_time = time.perf_counter() - t1
    good, resid = good.full().ravel() == 1.0, resid.full().T
    for i in np.flatnonzero(ok & ~good):
        p = plan_beta(model, float(s[i]), T, **opts)
        ok[i], msgs[i], q[i], resid[i] = p.success, p.message, p.q_max, p.residual
    resid[np.isnan(q)] = np.nan
    return ok, resid, check_time


def _fast_batch(fast, model: PDFModel, s: np.ndarray, T: float, qlim: float, opts) -> BetaBatch:
    """Every shift through plan_beta's generated functions (chunks on two threads); the
    shifts they do not finish are planned one by one by plan_beta, so every entry is the
    single plan's result."""
    verify = opts["verify"]
    t0 = time.perf_counter()
    packed = _whole_table(fast, T, qlim)[2]
    out = fast.batch(s, T, packed, verify, opts["check_tol"])
    wall = time.perf_counter() - t0
    back = out[:, 0] != 0.0
    ok = ~back
    q = out[:, 1].copy()
    q[back] = np.nan
    resid = out[:, 3:7].copy() if verify else np.full((s.size, 4), np.nan)
    resid[back] = np.nan
    msgs = ["converged" if verify else "converged (unverified)"] * s.size
    t1 = time.perf_counter()
    for i in np.flatnonzero(back):
        p = plan_beta(model, float(s[i]), T, **opts)
        ok[i], msgs[i], q[i] = p.success, p.message, p.q_max
        if verify:
            resid[i] = p.residual
    # the chunks' own clocks split the wall time between solving and checking
    solve, check = float(out[:, 9].sum()), float(out[:, 10].sum())
    share = check / (solve + check) if solve + check > 0.0 else 0.0
    solve_time = wall * (1.0 - share) + (time.perf_counter() - t1)
    return BetaBatch(ok, tuple(msgs), s, q, beta_cost(q, T), resid, T, solve_time, wall * share)
