"""The paper's Section 6 remedies for a shift the Beta shape cannot reach within a bound on
|q_b| (the cart-pole's cos(theta) = 0 singularity, or a user limit), compared with the
optimal control solution under the same bound.

- :func:`min_duration`: the smallest T that keeps the Beta plan within the bound.
- :func:`plan_segments`: the shift split into k consecutive rest-to-rest Beta segments.
  With ``T_segment = T`` the motion takes k T ("splitting the shift"); with
  ``T_segment = T / k`` it is one rest-to-rest motion of duration T whose base makes k
  oscillations ("a base shape with more than one oscillation").
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..models import pdf_model
from ..validation import bounded, integer
from .beta import plan_beta
from .limits import T_RANGE, validate_problem, working_limit
from .ocp import plan_ocp
from .plan import Plan, breakpoints
from .status import NO_ROOT

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["min_duration", "plan_segments", "compare_remedies", "REMEDIES"]


def min_duration(
    model, shift: float, qb_bound: float | None = None, *, T_max: float = 1000.0, rtol: float = 1e-6
) -> tuple[float, Plan]:
    """Smallest T [s] for which the Beta plan reaches ``shift`` with |q_b| within the bound.

    Bisection on T (the required amplitude falls as T grows: q_max ~ shift / T^2 in the
    linear regime). Returns ``(T_min, plan)`` with the plan computed at ``T_min``.

    Parameters
    ----------
    model : PDFModel
        The system.
    shift : float
        Desired fiber shift.
    qb_bound : float, optional
        Bound on |q_b| [rad].
    T_max : float, default 1000.0
        Longest duration tried [s] (at most ``T_RANGE[1]``).
    rtol : float, default 1e-6
        Relative width of the final bracket on T (1e-12 .. 0.5).

    Returns
    -------
    T_min : float
        The smallest feasible duration [s]; NaN when even ``T_max`` is too short.
    plan : Plan
        The Beta plan at ``T_min``; when the shift is not reachable within ``T_max``, the
        failed plan at ``T_max`` (``success=False``, status ``"no root"``), whose message
        says so.

    Raises
    ------
    InputError
        Bad arguments (a ValueError; InputTypeError for a wrong type).
    """
    pdf_model(model)
    shift, _ = validate_problem(shift, 1.0)
    working_limit(model, qb_bound)
    T_max = bounded(T_max, "T_max", 1.0, T_RANGE[1])
    rtol = bounded(rtol, "rtol", 1e-12, 0.5)

    def ok(T):
        return plan_beta(model, shift, T, qb_bound=qb_bound, verify=False).status != NO_ROOT

    lo, hi = 1e-3, 1.0
    while not ok(hi):
        lo, hi = hi, 2.0 * hi
        if hi > T_max:
            # not reachable is a numerical result, not bad input: the plan says why
            plan = plan_beta(model, shift, T_max, qb_bound=qb_bound)
            text = f"shift {shift:g} is not reachable within the bound even in T = {T_max:g} s"
            return math.nan, dataclasses.replace(plan, message=f"{text}: {plan.message}")
    if ok(lo):
        return lo, plan_beta(model, shift, lo, qb_bound=qb_bound)
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi, plan_beta(model, shift, hi, qb_bound=qb_bound)


@dataclass(frozen=True)
class _SegmentTrajectory:
    segment: Plan
    k: int
    step: float  # fiber shift per segment

    @property
    def model(self):
        return self.segment.trajectory.model

    @property
    def breakpoints(self) -> np.ndarray:
        """Every segment's breakpoints, shifted to its start [s]."""
        one = breakpoints(self.segment.trajectory, self.segment.T)
        return np.concatenate([one + i * self.segment.T for i in range(self.k)])

    def sample(self, t):
        Ts = self.segment.T
        i = np.minimum((t // Ts).astype(int), self.k - 1)
        x, u = self.segment.sample(t - i * Ts)
        x = x.copy()
        x[:, 0] += i * self.step
        return x, u


def plan_segments(
    model, shift: float, T_segment: float, k: int, *, qb_bound: float | None = None
) -> Plan:
    """k consecutive Beta segments of duration ``T_segment``, ``shift / k`` each.

    Because q_f'' does not depend on q_f (PDF), every segment is the same plan shifted
    along the fiber; it is planned and checked once. The composite residual is k times the
    segment's fiber error (errors add along the fiber) and the segment's final rates.

    Parameters
    ----------
    model : PDFModel
        The system.
    shift : float
        Total fiber shift.
    T_segment : float
        Duration of one segment [s].
    k : int
        Number of segments (1 .. 10000).
    qb_bound : float, optional
        Bound on |q_b| [rad].

    Returns
    -------
    Plan
        ``planner="beta-segments"``, duration ``k * T_segment``, ``J = k * J_segment``,
        ``q_max`` of the segment.

    Raises
    ------
    InputError
        Bad arguments (a ValueError; InputTypeError for a wrong type).
    """
    pdf_model(model)
    k = integer(k, "k", 1, 10_000)
    shift, T_segment = validate_problem(shift, T_segment)
    working_limit(model, qb_bound)
    seg = plan_beta(model, shift / k, T_segment, qb_bound=qb_bound)
    res = seg.residual.copy()
    res[0] *= k
    traj = _SegmentTrajectory(seg, k, shift / k) if seg.trajectory is not None else None
    return dataclasses.replace(
        seg,
        planner="beta-segments",
        shift=shift,
        T=k * T_segment,
        J=k * seg.J,
        residual=res,
        trajectory=traj,
        n_grid=seg.n_grid,
        message=f"{k} segments of {T_segment:g} s: {seg.message}",
        discretisation=f"{k} x ({seg.discretisation})",
    )


#: Remedy kinds of :func:`compare_remedies`, in order: key -> label.
REMEDIES = {
    "single": "single Beta shape",
    "longer_T": "longer T (smallest feasible)",
    "segments": "split into k segments of T each",
    "oscillations": "k oscillations within T",
}


def compare_remedies(
    model, shift: float, T: float = 10.0, qb_bound: float | None = None, k_max: int = 16
) -> pd.DataFrame:
    """Every remedy for one (shift, T, bound), each beside the OCP with the same bound.

    Parameters
    ----------
    model : PDFModel
        The system.
    shift : float
        Desired fiber shift.
    T : float, default 10.0
        Duration of the single Beta shape [s].
    qb_bound : float, optional
        Bound on |q_b| [rad] (default: the model's working limit).
    k_max : int, default 16
        Most segments or oscillations tried (2 .. 64).

    Returns
    -------
    pandas.DataFrame
        One row per remedy (see :data:`REMEDIES`): ``kind``, ``remedy``, ``k``,
        ``success``, ``T_total``, ``J``, ``qb_peak``, ``J_ocp`` (OCP with the same bound
        and total duration; NaN where it failed), ``ocp_status``, ``note``.

    Raises
    ------
    InputError
        Bad arguments (a ValueError; InputTypeError for a wrong type).
    """
    import pandas as pd  # lazily: pandas costs ~0.2 s of start-up the planners do not need

    pdf_model(model)
    shift, T = validate_problem(shift, T)
    k_max = integer(k_max, "k_max", 2, 64)
    qlim, why = working_limit(model, qb_bound)
    rows = []

    def ocp(Ttot):
        o = plan_ocp(
            model, shift, Ttot, qb_bound=qlim, method="shooting", N=max(100, int(10 * Ttot))
        )
        return (o.J if o.success else math.nan), o.status

    def add(kind, plan, note="", k=1):
        Jo, st = ocp(plan.T)
        rows.append(
            {
                "kind": kind,
                "remedy": REMEDIES[kind],
                "k": k,
                "success": plan.success,
                "T_total": plan.T,
                "J": plan.J,
                "qb_peak": plan.qb_peak,
                "J_ocp": Jo,
                "ocp_status": st,
                "note": note or plan.message,
            }
        )

    add("single", plan_beta(model, shift, T, qb_bound=qb_bound))
    Tmin, p = min_duration(model, shift, qb_bound)
    if p.success:
        add("longer_T", p, f"T_min = {Tmin:.6g} s")
    else:  # no duration to compare the OCP at
        row = {"kind": "longer_T", "remedy": REMEDIES["longer_T"], "success": False}
        rows.append({**row, "note": p.message})
    for kind, seg_T in (("segments", lambda k: T), ("oscillations", lambda k: T / k)):
        best = None
        for k in range(2, k_max + 1):
            p = plan_segments(model, shift, seg_T(k), k, qb_bound=qb_bound)
            if p.success:
                best = (k, p)
                break
        if best is None:
            p = plan_segments(model, shift, seg_T(k_max), k_max, qb_bound=qb_bound)
            rows.append(
                {
                    "kind": kind,
                    "remedy": REMEDIES[kind],
                    "k": k_max,
                    "success": False,
                    "T_total": p.T,
                    "note": f"no k <= {k_max} stays within {why}: {p.message}",
                }
            )
        else:
            add(kind, best[1], f"k = {best[0]}", best[0])
    return pd.DataFrame(rows)
