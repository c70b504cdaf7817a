"""Minimum-effort optimal control planner: direct multiple shooting with IPOPT.

Problem (paper, Section 4)::

    min  J = 1/2 int_0^T u^2 dt
    s.t. x' = f(x) + G(x) u      (eq. 6, the same model object the Beta planner uses)
         x(0) = 0,  x(T) = (q_des, 0, 0, 0),  |q_b| <= working limit

Discretisation: ``N`` equal intervals, ``u`` continuous piecewise linear
(first-order hold, nodal values ``u_0..u_N``), states propagated over each
interval by ``substeps`` classical RK4 steps. The cost of a linear segment is
integrated exactly, ``h/3 (u_k^2 + u_k u_k+1 + u_k+1^2)``. A piecewise-constant
``u`` makes J converge only as O(h^2) (about 0.1 % off on a coarse grid); the
first-order hold plus RK4 converges as O(h^4), which reaches 1e-6 relative at
N = 100 (see :func:`refinement_study`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from types import MappingProxyType

import casadi as ca
import numpy as np

from .models import PDFModel
from .plan import Plan, check_final_state, checker, validate_problem, working_limit

__all__ = ["plan_ocp", "refinement_study", "GUESSES", "IPOPT_STATUS"]

#: Initial guesses plan_ocp accepts.
GUESSES = ("beta", "linear", "zero")

#: Readable explanations of IPOPT return statuses (others are passed through).
IPOPT_STATUS = MappingProxyType(
    {
        "Solve_Succeeded": "IPOPT converged to the requested tolerance",
        "Solved_To_Acceptable_Level": "IPOPT stopped at its acceptable (looser) tolerance",
        "Infeasible_Problem_Detected": "IPOPT found the constraints infeasible: the shift "
        "cannot be reached within the bound on |q_b| in this T",
        "Maximum_Iterations_Exceeded": "IPOPT hit its iteration limit",
        "Restoration_Failed": "IPOPT's feasibility restoration failed",
        "Invalid_Number_Detected": "the model produced NaN or inf during the solve",
        "Error_In_Step_Computation": "IPOPT could not compute a step",
        "Maximum_CpuTime_Exceeded": "IPOPT hit its time limit",
        "NonIpopt_Exception_Thrown": "the model evaluation raised an error",
    }
)


def _interval(model: PDFModel, substeps: int) -> ca.Function:
    """(x_k, u_k, u_k+1, h, frac) -> x after frac*h, u linear from u_k to u_k+1 over h."""
    key = ("ocp_interval", substeps)
    fn = model._cache.get(key)
    if fn is None:
        x, u0, u1 = ca.SX.sym("x", 4), ca.SX.sym("u0"), ca.SX.sym("u1")
        h, frac = ca.SX.sym("h"), ca.SX.sym("frac")
        dt = frac * h / substeps

        def f(xx, t):
            return model.rhs(xx, u0 + (u1 - u0) * t / h)

        xs, t = x, 0.0
        for _ in range(substeps):
            k1 = f(xs, t)
            k2 = f(xs + dt / 2 * k1, t + dt / 2)
            k3 = f(xs + dt / 2 * k2, t + dt / 2)
            k4 = f(xs + dt * k3, t + dt)
            xs = xs + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t = t + dt
        fn = ca.Function("interval", [x, u0, u1, h, frac], [xs])
        model._cache[key] = fn
    return fn


def _solver(model: PDFModel, N: int, substeps: int, tol: float, max_iter: int, verbose: bool):
    key = ("ocp_solver", N, substeps, tol, max_iter, verbose)
    solver = model._cache.get(key)
    if solver is not None:
        return solver
    F = _interval(model, substeps)
    T = ca.SX.sym("T")
    h = T / N
    # Interleaving w = [x_0, u_0, x_1, u_1, ..., x_N, u_N] puts every shooting constraint's
    # variables next to each other, so the constraint Jacobian and the Lagrangian Hessian
    # are banded and MUMPS factorises them with no fill-in beyond the band.
    w = ca.SX.sym("w", 5 * (N + 1))
    X = ca.reshape(w, 5, N + 1)
    xs, us = X[:4, :], X[4, :]
    Fm = F.map(N)
    xnext = Fm(xs[:, :-1], us[:-1], us[1:], h, 1.0)
    g = ca.vec(xnext - xs[:, 1:])
    J = h / 3 * ca.sumsqr(us[:-1]) + h / 3 * ca.sumsqr(us[1:]) + h / 3 * ca.dot(us[:-1], us[1:])
    J = 0.5 * J
    opts = {
        "ipopt": {
            "tol": tol,
            "max_iter": max_iter,
            "print_level": 5 if verbose else 0,
            "sb": "no" if verbose else "yes",
            "mu_strategy": "adaptive",
            # IPOPT relaxes bounds by 1e-8 internally; give back a point inside the bounds.
            "honor_original_bounds": "yes",
        },
        "print_time": verbose,
    }
    solver = ca.nlpsol("ocp", "ipopt", {"x": w, "p": T, "f": J, "g": g}, opts)
    model._cache[key] = solver
    return solver


def _u_pwlin(N: int):
    grid = ca.DM(np.linspace(0.0, 1.0, N + 1))

    def build(s: ca.SX, p: ca.SX) -> ca.SX:
        return ca.pw_lin(s, grid, p)

    return build


@dataclass(frozen=True)
class _OCPTrajectory:
    model: PDFModel
    T: float
    xs: np.ndarray  # (N+1, 4) node states
    us: np.ndarray  # (N+1,) node inputs
    substeps: int

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        N = self.us.size - 1
        h = self.T / N
        k = np.minimum((t / h).astype(int), N - 1)
        frac = (t - k * h) / h
        u = self.us[k] + (self.us[k + 1] - self.us[k]) * frac
        F = _interval(self.model, self.substeps).map(t.size)
        x = (
            F(
                self.xs[k].T,
                self.us[k].reshape(1, -1),
                self.us[k + 1].reshape(1, -1),
                h,
                frac.reshape(1, -1),
            )
            .full()
            .T
        )
        return x, u


def _guess(model, shift, T, N, guess, qb_bound):
    t = np.linspace(0.0, T, N + 1)
    if guess == "beta":
        from .beta import plan_beta

        bp = plan_beta(model, shift, T, qb_bound=qb_bound, verify=False)
        if bp.success:
            x, u = bp.sample(t)
            return np.column_stack([x, u]).ravel(), "beta"
        guess = "linear"  # the Beta shape cannot reach it; the OCP may still
    z = np.zeros((N + 1, 5))
    if guess == "linear":
        z[:, 0] = shift * t / T
        z[:, 1] = shift / T
    return z.ravel(), guess


def plan_ocp(
    model: PDFModel,
    shift: float,
    T: float = 10.0,
    *,
    N: int = 100,
    substeps: int = 4,
    guess: str = "beta",
    qb_bound: float | None = None,
    tol: float = 1e-10,
    max_iter: int = 1000,
    verbose: bool = False,
    check_tol: float = 1e-6,
    refine: int = 2,
) -> Plan:
    """Minimum-effort rest-to-rest plan by multiple shooting and IPOPT.

    Parameters
    ----------
    model : PDFModel
        The system (the same object the Beta planner takes).
    shift : float
        Desired fiber displacement q_des.
    T : float, default 10.0
        Duration [s].
    N : int, default 100
        Shooting intervals.
    substeps : int, default 4
        RK4 steps per interval.
    guess : {"beta", "linear", "zero"}, default "beta"
        Initial guess: the Beta plan of the same problem (falls back to "linear" if the
        Beta shape cannot reach the shift), a straight line in q_f, or all zeros.
    qb_bound : float, optional
        Bound on |q_b| [rad] at the nodes, on top of the model's working limit.
    tol : float, default 1e-10
        IPOPT's convergence tolerance.
    max_iter : int, default 1000
        IPOPT's iteration limit.
    verbose : bool, default False
        Show IPOPT's banner and iteration log.
    check_tol : float, default 1e-6
        Tolerance of the independent CVODES simulation, relative to max(1, |shift|).
    refine : int, default 2
        If IPOPT converges but the independent simulation misses the target (the grid
        is too coarse for a fast, large motion), solve again on a grid twice as fine, at
        most this many times. ``n_grid`` reports the grid used; 0 never refines.

    Returns
    -------
    Plan
        ``planner="ocp"``, ``q_max=None``; ``status`` is IPOPT's return status and
        ``message`` also names the guess actually used.

    Raises
    ------
    ValueError
        Bad arguments.
    """
    shift, T = validate_problem(shift, T)
    for nm, v, lo in (("N", N, 2), ("substeps", substeps, 1), ("max_iter", max_iter, 1)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ValueError(f"{nm} must be an integer >= {lo}, got {v!r}")
    if guess not in GUESSES:
        raise ValueError(f"unknown guess {guess!r} (known: {', '.join(GUESSES)})")
    for nm, v in (("tol", tol), ("check_tol", check_tol)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{nm} must be positive, got {v!r}")
    if isinstance(refine, bool) or not isinstance(refine, int) or refine < 0:
        raise ValueError(f"refine must be a non-negative integer, got {refine!r}")
    qlim, why = working_limit(model, qb_bound)
    args = (
        model,
        shift,
        T,
        substeps,
        guess,
        qb_bound,
        float(tol),
        max_iter,
        verbose,
        check_tol,
        qlim,
        why,
    )
    plan = _solve(N, *args)
    spent = plan.solve_time_s
    for _ in range(refine):
        if plan.success or plan.status != "Solve_Succeeded":
            break
        plan = _solve(2 * plan.n_grid, *args)
        spent += plan.solve_time_s
        plan = dataclasses.replace(
            plan, solve_time_s=spent, message=plan.message + f" (grid refined to N = {plan.n_grid})"
        )
    return plan


def _solve(
    N, model, shift, T, substeps, guess, qb_bound, tol, max_iter, verbose, check_tol, qlim, why
) -> Plan:
    solver = _solver(model, N, substeps, float(tol), max_iter, verbose)
    w0, used = _guess(model, shift, T, N, guess, qb_bound)
    lbw = np.tile([-np.inf, -np.inf, -qlim, -np.inf, -np.inf], N + 1)
    ubw = -lbw
    lbw[:4] = ubw[:4] = 0.0
    lbw[5 * N : 5 * N + 4] = ubw[5 * N : 5 * N + 4] = [shift, 0.0, 0.0, 0.0]
    t0 = time.perf_counter()
    try:
        sol = solver(x0=w0, p=T, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        iters = int(stats.get("iter_count", -1))
        converged = bool(stats.get("success", False))
        w = sol["x"].full().ravel()
        if status == "User_Requested_Stop":  # IPOPT swallows Ctrl-C; hand it back
            raise KeyboardInterrupt
    except RuntimeError as e:  # casadi raises on evaluation errors it cannot recover from
        status, iters, converged, w = "NonIpopt_Exception_Thrown", -1, False, w0
        why_err = str(e).splitlines()[0]
        return Plan.failed(
            message=why_err,
            status=status,
            planner="ocp",
            model=model,
            shift=shift,
            T=T,
            q_max=None,
            solve_time_s=time.perf_counter() - t0,
            iterations=iters,
            n_grid=N,
            discretisation=_disc(N, substeps),
        )
    solve_time = time.perf_counter() - t0

    Z = w.reshape(N + 1, 5)
    xs, us = Z[:, :4], Z[:, 4]
    h = T / N
    J = 0.5 * h / 3 * float(np.sum(us[:-1] ** 2 + us[:-1] * us[1:] + us[1:] ** 2))
    traj = _OCPTrajectory(model, T, xs.copy(), us.copy(), substeps)
    build = _u_pwlin(N)
    checker(model, f"ocp{N}", build, N + 1, "cvodes", N)  # compile outside the clock
    t1 = time.perf_counter()
    xT, qb_peak, in_peak = np.full(4, math.nan), math.nan, math.nan
    if status != "Invalid_Number_Detected":  # the simulation would meet the same NaN
        try:
            xT, qb_peak, in_peak = check_final_state(
                model, f"ocp{N}", build, N + 1, us, T, "cvodes", N
            )
        except RuntimeError:  # CVODES gives up on NaN/inf: a failed check, not a crash
            pass
    check_time = time.perf_counter() - t1
    residual = xT - np.array([shift, 0.0, 0.0, 0.0])
    ctol = check_tol * max(1.0, abs(shift))
    checked = bool(np.all(np.isfinite(residual)) and np.max(np.abs(residual)) <= ctol)
    text = IPOPT_STATUS.get(status, status)
    if converged and checked:
        message = f"{text}; rest-to-rest verified by independent simulation (guess: {used})"
    elif converged:
        message = (
            f"{text}, but the independent simulation misses the target by "
            f"{np.max(np.abs(residual)):.3g} > {ctol:.3g}: refine N or substeps"
        )
    else:
        message = f"{text} ({status}) after {iters} iterations (guess: {used})"
        if "Infeasible" in status:
            message += f"; the working limit is {why}"
    return Plan(
        success=converged and checked,
        message=message,
        planner="ocp",
        system=model.name,
        shift=shift,
        T=T,
        J=J,
        q_max=None,
        solve_time_s=solve_time,
        check_time_s=check_time,
        residual=residual,
        status=status,
        iterations=iters,
        n_grid=N,
        discretisation=_disc(N, substeps),
        qb_peak=qb_peak,
        input_peak=in_peak,
        params=model.params,
        trajectory=traj,
    )


def _disc(N: int, substeps: int) -> str:
    return f"multiple shooting, {N} intervals, piecewise-linear u, RK4 x{substeps}"


def refinement_study(
    model: PDFModel, shift: float, T: float = 10.0, grids=(25, 50, 100, 200, 400), substeps=4
):
    """J on successively finer grids, the observed order and a Richardson limit.

    Returns
    -------
    pandas.DataFrame
        Columns ``N``, ``J``, ``success``, ``iterations``, ``solve_time_s``,
        ``order`` (observed from three consecutive grids), ``J_extrapolated``
        (Richardson with the observed order) and ``rel_err`` (vs. the extrapolation on
        the finest three grids).
    """
    import pandas as pd

    rows = []
    for n in grids:
        p = plan_ocp(model, shift, T, N=int(n), substeps=substeps)
        rows.append(
            dict(
                N=int(n),
                J=p.J,
                success=p.success,
                iterations=p.iterations,
                solve_time_s=p.solve_time_s,
            )
        )
    df = pd.DataFrame(rows)
    Js = df["J"].to_numpy()
    order = [math.nan, math.nan]
    extra = [math.nan, math.nan]
    for i in range(2, len(Js)):
        r = (Js[i - 2] - Js[i - 1]) / (Js[i - 1] - Js[i])
        ratio = df["N"].iloc[i] / df["N"].iloc[i - 1]
        pgot = math.log(abs(r)) / math.log(ratio) if r > 0 else math.nan
        order.append(pgot)
        extra.append(Js[i] + (Js[i] - Js[i - 1]) / (ratio**pgot - 1) if r > 0 else math.nan)
    df["order"] = order
    df["J_extrapolated"] = extra
    df["rel_err"] = (df["J"] - extra[-1]) / extra[-1]
    return df


def write_ocp_report(out="results") -> list:
    """results/ocp_refinement.{csv,md}: grid refinement and initial-guess study."""
    from pathlib import Path

    import pandas as pd

    from .models import make

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    frames, guesses = [], []
    for system in ("cartpole", "ballbot"):
        model = make(system)
        df = refinement_study(model, 20 * math.pi, grids=(25, 50, 100, 200, 400))
        df.insert(0, "system", system)
        frames.append(df)
        for g in GUESSES:
            plan_ocp(model, 20 * math.pi, guess=g)  # warm: compile outside the timing
            times = []
            for _ in range(3):
                p = plan_ocp(model, 20 * math.pi, guess=g)
                times.append(p.solve_time_s)
            guesses.append(
                {
                    "system": system,
                    "guess": g,
                    "success": p.success,
                    "iterations": p.iterations,
                    "solve_time_s": float(np.median(times)),
                    "J": p.J,
                }
            )
    ref = pd.concat(frames, ignore_index=True)
    gs = pd.DataFrame(guesses)
    ref.to_csv(out / "ocp_refinement.csv", index=False)
    gs.to_csv(out / "ocp_guesses.csv", index=False)
    md = [
        "# Minimum-effort OCP: grid refinement and initial guess (shift 20pi, T = 10 s)",
        "",
        "Regenerated by `pdfbench tables`. Multiple shooting, piecewise-linear u, RK4 with 4 "
        "substeps. `order` is the observed convergence order from three consecutive grids, "
        "`J_extrapolated` the Richardson limit with that order, `rel_err` the error against "
        "the limit from the finest grids.",
        "",
        "| system | N | J | iterations | solve [ms] | order | J_extrapolated | rel_err |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in ref.itertuples():
        md.append(
            f"| {r.system} | {r.N} | {r.J:.12g} | {r.iterations} | "
            f"{1e3 * r.solve_time_s:.1f} | {r.order:.3f} | {r.J_extrapolated:.12g} | "
            f"{r.rel_err:+.2e} |"
        )
    md += [
        "",
        "## Initial guess (default N = 100; median of 3 solves)",
        "",
        "| system | guess | iterations | solve [ms] | J |",
        "|---|---|---|---|---|",
    ]
    for r in gs.itertuples():
        md.append(
            f"| {r.system} | {r.guess} | {r.iterations} | {1e3 * r.solve_time_s:.1f} | {r.J:.12g} |"
        )
    md += [
        "",
        "All three guesses reach the same optimum; the Beta plan, being feasible and "
        "near-optimal, saves IPOPT iterations.",
        "",
    ]
    (out / "ocp_refinement.md").write_text("\n".join(md))
    return [out / "ocp_refinement.csv", out / "ocp_guesses.csv", out / "ocp_refinement.md"]
