"""Command-line interface: ``pdfbench plan | sweep | tables | figures | control``.

Exit status: 0 success, 1 a computed result that failed (solver or check),
2 bad input (one line on stderr, never a traceback).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from collections.abc import Sequence

import numpy as np

__all__ = ["main", "parse_shift", "parse_params"]

_PI_RE = re.compile(r"^\s*([+-])?((?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)?\s*\*?\s*(pi)?\s*$")


class UsageError(ValueError):
    """Bad command-line input: reported as one line, exit status 2."""


def parse_shift(text: str) -> float:
    """Parse ``"6pi"``, ``"2.5pi"``, ``"-pi"``, ``"3.14"`` into a float.

    Raises
    ------
    ValueError
        Anything else, including NaN and infinities.
    """
    m = _PI_RE.match(text)
    if not m or (m.group(2) is None and m.group(3) is None):
        raise ValueError(f"cannot read {text!r} as a number or a multiple of pi (e.g. 6pi)")
    val = 1.0 if m.group(2) is None else float(m.group(2))
    if m.group(1) == "-":
        val = -val
    if m.group(3):
        val *= math.pi
    if not math.isfinite(val):
        raise ValueError(f"{text!r} is not finite")
    return val


def parse_params(items: Sequence[str] | None) -> dict[str, float]:
    """Parse ``["NAME=VALUE", ...]`` into a dict; values may use ``pi``."""
    out: dict[str, float] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"--param expects NAME=VALUE, got {item!r}")
        name = name.strip()
        if name in out:
            raise ValueError(f"parameter {name!r} given twice")
        out[name] = parse_shift(value)
    return out


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, no usage dump
        raise UsageError(message)


def _shift_arg(text: str) -> float:
    try:
        return parse_shift(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _positive(text: str) -> float:
    val = _shift_arg(text)
    if not val > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return val


def _build_parser() -> argparse.ArgumentParser:
    from .models import SYSTEMS
    from .planners import PLANNERS

    p = _Parser(prog="pdfbench", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def common(sp, planners: bool = True):
        sp.add_argument("--system", required=True, choices=list(SYSTEMS))
        sp.add_argument("--T", type=_positive, default=10.0, help="duration [s] (default 10)")
        sp.add_argument(
            "--param",
            action="append",
            metavar="NAME=VALUE",
            help="model parameter override, repeatable",
        )
        sp.add_argument(
            "--qb-bound",
            type=_positive,
            default=None,
            help="bound on |q_b| [rad] for both planners",
        )
        sp.add_argument("--verbose", action="store_true", help="show IPOPT's output")

    sp = sub.add_parser("plan", help="plan one rest-to-rest motion")
    common(sp)
    sp.add_argument("--planner", choices=list(PLANNERS), default="beta")
    sp.add_argument(
        "--shift",
        type=_shift_arg,
        required=True,
        help="fiber shift, a number or a multiple of pi (6pi, 2.5pi)",
    )
    sp.add_argument("--points", type=int, default=201, help="samples in the JSON (>= 201)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")

    sp = sub.add_parser("sweep", help="solve a range of shifts with several planners")
    common(sp)
    sp.add_argument("--shifts", required=True, metavar="START:STOP:COUNT", help="e.g. 0:20pi:41")
    sp.add_argument("--planners", default="beta,ocp", help="comma-separated (default beta,ocp)")
    sp.add_argument("--out", default=None, help="directory for sweep_<system>.csv")
    sp.add_argument("--resume", action="store_true", help="skip shifts already computed")
    sp.add_argument("--workers", type=int, default=1, help="processes (timing: keep 1)")
    sp.add_argument(
        "--repeat",
        type=int,
        default=None,
        help="timed repetitions per solve (default: beta 21, ocp 3)",
    )
    sp.add_argument("--no-progress", action="store_true", help="hide the progress bar")

    sp = sub.add_parser("tables", help="regenerate the paper's Tables I and II")
    sp.add_argument("--out", default="results", help="output directory (default results)")
    sp.add_argument("--no-progress", action="store_true", help="hide the progress bar")

    sp = sub.add_parser("figures", help="regenerate Figs. 4, 5, 8, 9 and the J/runtime plots")
    sp.add_argument("--out", default="results/figures", help="output directory")
    sp.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def _cmd_plan(args) -> int:
    from .models import make
    from .planners import run_planner

    model = make(args.system, **parse_params(args.param))
    if args.points < 201:
        raise UsageError(f"--points must be at least 201, got {args.points}")
    plan = run_planner(
        args.planner, model, args.shift, args.T, qb_bound=args.qb_bound, verbose=args.verbose
    )
    if plan.status == "no root":  # unreachable shift: an input problem, not a numerical one
        raise UsageError(plan.message)
    if args.json:
        out = plan.summary()
        if plan.trajectory is not None:
            t = np.linspace(0.0, plan.T, args.points)
            x, u = plan.sample(t)
            out.update(
                t=t.tolist(), x=x.tolist(), u=u.tolist(), input=plan.physical_input(t).tolist()
            )
        else:
            out.update(t=[], x=[], u=[], input=[])
        print(json.dumps(out, allow_nan=False))
    else:
        print(_describe(plan, model))
    return 0 if plan.success else 1


def _describe(plan, model) -> str:
    qf, qb = model.coords
    uf = model.coord_units[0]
    lines = [
        f"{plan.planner} plan, {plan.system}: shift {plan.shift:.6g} {uf} in T = {plan.T:g} s",
        f"  {'success' if plan.success else 'FAILED'}: {plan.message}",
        f"  J = {plan.J:.9g}   (1/2 int u^2 dt)",
    ]
    if plan.q_max is not None:
        lines.append(f"  q_max = {plan.q_max:.9g} rad")
    lines += [
        f"  solver: {plan.status}, {plan.iterations} iterations, {plan.discretisation}",
        f"  solve time {plan.solve_time_s * 1e3:.3f} ms, check {plan.check_time_s * 1e3:.3f} ms",
        f"  final-state error (independent simulation): {plan.residual_norm:.3g}",
        f"  max |{qb}| = {plan.qb_peak:.4g} rad, "
        f"max |{model.input_name}| = {plan.input_peak:.4g} {model.input_unit}",
    ]
    return "\n".join(lines)


def _cmd_sweep(args) -> int:
    from pathlib import Path

    from .models import make
    from .planners import PLANNERS
    from .sweep import parse_shifts, sweep

    model = make(args.system, **parse_params(args.param))
    shifts = parse_shifts(args.shifts)
    planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    for p in planners:
        if p not in PLANNERS:
            raise UsageError(f"unknown planner {p!r} (known: {', '.join(PLANNERS)})")
    if args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    if args.repeat is not None and args.repeat < 1:
        raise UsageError(f"--repeat must be at least 1, got {args.repeat}")
    if args.resume and args.out is None:
        raise UsageError("--resume needs --out")
    out = Path(args.out) / f"sweep_{model.name}.csv" if args.out else None
    repeat = None if args.repeat is None else dict.fromkeys(planners, args.repeat)
    df = sweep(
        model,
        shifts,
        T=args.T,
        planners=planners,
        repeat=repeat,
        qb_bound=args.qb_bound,
        out=out,
        resume=args.resume,
        workers=args.workers,
        progress=not args.no_progress,
    )
    cols = ["planner", "shift", "success", "J", "solve_time_s", "iterations", "qb_diff_rad"]
    print(df[cols].to_string(index=False))
    if out is not None:
        print(f"wrote {out}")
    return 0 if df["success"].astype(bool).all() else 1


def _cmd_tables(args) -> int:
    from .tables import write_tables

    paths = write_tables(args.out, progress=not args.no_progress, log=print)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def _cmd_figures(args) -> int:
    from .plotting import write_planning_figures

    paths = write_planning_figures(args.out, progress=not args.no_progress)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


_COMMANDS = {"plan": _cmd_plan, "sweep": _cmd_sweep, "tables": _cmd_tables, "figures": _cmd_figures}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pdfbench`` command."""
    try:
        args = _build_parser().parse_args(argv)
        return _COMMANDS[args.command](args)
    except (UsageError, ValueError) as e:
        print(f"pdfbench: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pdfbench: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. piped into `head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
