"""pdfbench: plan, control and benchmark partially differentially flat systems.

Exit status: 0 success; 1 a computed result that failed (solver failure, failed check,
unreachable shift) or an internal error; 2 bad input, reported in one line on stderr
(``pdfbench: error: ...``), never a traceback. With ``--json``, every run that reaches
planning prints exactly one JSON object on stdout, success or failure, with non-finite
numbers as null; solver logs (``--verbose``) go to stderr.
"""

from __future__ import annotations

import argparse
import copy
import io
import json
import math
import os
import re
import sys
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, nullcontext, redirect_stderr, redirect_stdout
from pathlib import Path

# Only the standard library here: building the parser (``--help``, ``--version``) must not
# import numpy, CasADi, the models, the planners, pandas or matplotlib. Each command
# imports what it needs when it runs (the input checks below on their first call).

__all__ = ["main", "UsageError", "solver_output"]


class UsageError(ValueError):
    """Bad command-line input: reported as one line, exit status 2.

    A ``ValueError`` like :class:`~pdfbench.validation.InputError` (not a subclass of it:
    that module imports numpy, which ``--help`` must not pay for); :func:`main` reports
    both alike.
    """


def _input_errors() -> tuple[type[Exception], ...]:
    """The exceptions that are the user's input (for ``except``; imports numpy)."""
    from .validation import InputError

    return (InputError, UsageError)


# The input checks, imported on first call (pdfbench.validation and pdfbench.parsing
# import numpy).
def lookup(registry, name, what):
    from .validation import lookup

    return lookup(registry, name, what)


def integer(*args, **kwargs):
    from .validation import integer

    return integer(*args, **kwargs)


def output_folder(*args, **kwargs):
    from .validation import output_folder

    return output_folder(*args, **kwargs)


# The planners, likewise (module-level names, so that a test can replace them).
def run_planner(*args, **kwargs):
    from .planning import run_planner

    return run_planner(*args, **kwargs)


def plan_beta(*args, **kwargs):
    from .planning import plan_beta

    return plan_beta(*args, **kwargs)


def plan_transfer(*args, **kwargs):
    from .planning import plan_transfer

    return plan_transfer(*args, **kwargs)


def parse_params(*args, **kwargs):
    from .parsing import parse_params

    return parse_params(*args, **kwargs)


def parse_shifts(*args, **kwargs):
    from .parsing import parse_shifts

    return parse_shifts(*args, **kwargs)


def parse_shift(*args, **kwargs):
    from .parsing import parse_shift

    return parse_shift(*args, **kwargs)


def parse_int(*args, **kwargs):
    from .parsing import parse_int

    return parse_int(*args, **kwargs)


def parse_vector(*args, **kwargs):
    from .parsing import parse_vector

    return parse_vector(*args, **kwargs)


#: Option values that start with "-" but are numbers, not options: -3, -.5pi, -pi,
#: -1,0,0,0, -2pi:2pi:3 (and -inf/-nan, so that they get the number parser's message).
_NEGATIVE_VALUE = re.compile(r"^-(?:[0-9]|\.[0-9]|pi|inf|nan)", re.ASCII | re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    """argparse, with one-line errors and negative numbers taken as option values."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # argparse reads a token as a value, not an option, when this matches it and the
        # parser has no option that looks like a negative number (none here).
        self._negative_number_matcher = _NEGATIVE_VALUE

    def error(self, message: str):  # one line, exit 2, no usage dump
        raise UsageError(message)


def _shift_arg(text: str) -> float:
    try:
        return parse_shift(text)
    except _input_errors() as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _positive(text: str) -> float:
    val = _shift_arg(text)
    if not val > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return val


def _int_arg(text: str) -> int:
    try:
        return parse_int(text)
    except _input_errors() as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _vector(text: str, n: int = 4) -> tuple[float, ...]:
    try:
        return parse_vector(text, n)
    except _input_errors() as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _pair(text: str) -> tuple[float, ...]:
    return _vector(text, 2)


def _bound(text: str, what: str) -> tuple[float, float]:
    """``LO:HI`` (numbers or multiples of pi; an empty side is unbounded)."""
    parts = text.split(":")
    if len(parts) != 2:
        raise UsageError(f"{what} must be LO:HI, got {text!r}")
    lo, hi = (
        (-math.inf, math.inf)[i] if not part.strip() else parse_shift(part.strip())
        for i, part in enumerate(parts)
    )
    if not lo < hi:
        raise UsageError(f"{what} must have LO < HI, got {text!r}")
    return lo, hi


def _bound_arg(text: str) -> tuple[float, float]:
    try:
        return _bound(text, "--input-bound")
    except _input_errors() as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _version() -> str:
    # The installed metadata, not ``pdfbench.__version__``: reading it imports nothing heavy.
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"pdfbench {version('pdfbench')}"
    except PackageNotFoundError:  # a source tree that is not installed
        return "pdfbench 0+unknown"


class _VersionAction(argparse.Action):
    """``--version``, reading the version only when asked (importlib.metadata costs
    ~0.05 s that ``--help`` need not pay)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, **kwargs):
        kwargs.setdefault("help", "print the version and exit")
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(_version())
        parser.exit()


#: The built-in systems, named here so that building the parser imports no model (a test
#: checks them against ``pdfbench.models.SYSTEMS``); plugins are accepted too.
SYSTEM_NAMES = (
    "cartpole",
    "ballbot",
    "hoop_pendulum",
    "segway",
    "inverted_cartpole",
    "upright_ballbot",
)

#: The built-in planners (a test checks them against ``pdfbench.planning.PLANNERS``).
PLANNER_NAMES = ("beta", "ocp", "transfer")

#: The studies ``reproduce --only`` takes, named here so that building the parser imports
#: no study (a test checks it against ``pdfbench.studies.STUDIES``).
STUDY_NAMES = (
    "tables",
    "ocp",
    "known_answers",
    "remedies",
    "control",
    "planning",
    "reproduction",
    "space_gap",
    "space_tracking",
    "space_random",
)

#: The shipped study files ``study NAME`` finds (a test checks them against
#: ``pdfbench.studies.space.FILES``).
STUDY_FILES = ("space_gap", "space_tracking", "space_random")


def _systems():
    from .plugins import SYSTEMS

    return SYSTEMS


def _planners():
    from .plugins import PLANNERS

    return PLANNERS


class _Registry:
    """argparse ``choices`` read from a registry only when a value is checked.

    Building the parser and printing its help load no registry (that would import the
    models and CasADi); ``FILE.py:NAME`` / ``module:NAME`` specs pass, to be loaded by the
    command.
    """

    def __init__(self, load, files: bool = True):
        self._load, self._files = load, files

    def __contains__(self, name: object) -> bool:
        if self._files and isinstance(name, str) and ":" in name:
            return True
        return name in self._load()

    def __iter__(self):
        return iter(self._load())


class _Formatter(argparse.HelpFormatter):
    """Help that shows every default, and names registered choices without loading them."""

    def __init__(self, prog, **kwargs):
        kwargs.setdefault("max_help_position", 30)
        super().__init__(prog, **kwargs)

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if (
            "default" in text
            or default is None
            or default is False
            or default is argparse.SUPPRESS
            or not action.option_strings
        ):
            return text
        if isinstance(default, (tuple, list)):
            shown = ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in default)
        elif isinstance(default, float):
            shown = f"{default:g}"
        else:
            shown = str(default)
        return f"{text} (default {shown.replace('%', '%%')})"

    def _expand_help(self, action):
        if isinstance(action.choices, _Registry):
            action = copy.copy(action)
            action.choices = None
        return super()._expand_help(action)


def _system_option(sp, **extra) -> None:
    help_text = extra.pop(
        "help",
        "a system: " + ", ".join(SYSTEM_NAMES) + ", a registered plugin, or FILE.py:FACTORY "
        "(module:FACTORY) for your own (a PDFModel or a factory called with the --param "
        "overrides)",
    )
    sp.add_argument(
        "--system", choices=_Registry(_systems), metavar="SYSTEM", help=help_text, **extra
    )


_PLANNER_HELP = (
    ", ".join(PLANNER_NAMES) + ", a registered plugin, or FILE.py:FUNC (module:FUNC), "
    "registered under FUNC's name"
)


def _command(sub, name: str, help_text: str) -> argparse.ArgumentParser:
    """A subcommand's parser, its help line also its description."""
    return sub.add_parser(name, help=help_text, description=help_text, formatter_class=_Formatter)


def _results_option(sp, help_text: str = "results folder") -> None:
    """``--out``, the results folder of the commands that render the paper's results."""
    sp.add_argument("--out", default="results", help=help_text)


#: ``--param``'s help where it is not an override of a plan's model.
_PARAM_HELP = "model parameter, repeatable (default the model's values)"


def _param_option(sp, help_text: str = _PARAM_HELP) -> None:
    """``--param NAME=VALUE``, repeatable."""
    sp.add_argument("--param", action="append", metavar="NAME=VALUE", help=help_text)


def _model_options(sp, qb_bound_help: str, param_help: str = _PARAM_HELP) -> None:
    """``--T``, ``--param`` and ``--qb-bound``: the model and limits of a Beta plan."""
    sp.add_argument("--T", type=_positive, default=10.0, help="duration [s]")
    _param_option(sp, param_help)
    sp.add_argument("--qb-bound", type=_positive, default=None, help=qb_bound_help)


def _planning_options(sp, verbose: bool = True) -> None:
    """The options ``plan`` and ``sweep`` share: the system, its model and limits."""
    _system_option(sp, required=True)
    _model_options(
        sp,
        param_help="model parameter override, repeatable (default the model's values)",
        qb_bound_help="bound on |q_b| [rad] for both planners (default unbounded)",
    )
    if verbose:  # a sweep's IPOPT logs would bury its table: plan only
        sp.add_argument("--verbose", action="store_true", help="show IPOPT's log on stderr")


def _planners_option(sp, help_text: str) -> None:
    """``--planners``, a comma-separated list of planners."""
    sp.add_argument(
        "--planners", default="beta,ocp", metavar="PLANNER[,PLANNER...]", help=help_text
    )


def _store_options(sp) -> None:
    """``--resume`` and ``--force``: whether a run reuses the cases its store holds."""
    sp.add_argument(
        "--resume", action="store_true", help="compute only the cases missing from the store"
    )
    sp.add_argument(
        "--force",
        action="store_true",
        help="recompute every case even if the store holds it, replacing its row (what "
        "a run without --resume does; excludes --resume)",
    )


def _executor_options(sp, workers_help: str) -> None:
    """``--workers``, ``--timeout``, ``--retry-failed`` and ``--scheduler``: where cases run."""
    sp.add_argument("--workers", type=_int_arg, default=1, help=workers_help)
    sp.add_argument(
        "--timeout",
        type=_positive,
        default=None,
        metavar="S",
        help="seconds each case may run; a case past it is a failed row 'timed out after "
        "S s' (cases then run in worker processes, even with --workers 1; default none)",
    )
    sp.add_argument(
        "--retry-failed",
        action="store_true",
        help="with --resume, recompute stored cases whose status is error, timeout or "
        "crashed (--resume keeps them otherwise)",
    )
    sp.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS|FILE",
        help="run on a Dask cluster: tcp://HOST:PORT or a scheduler file (pdfbench[dask]; "
        "default local processes)",
    )


def _progress_option(sp) -> None:
    """``--no-progress``."""
    sp.add_argument(
        "--no-progress",
        action="store_true",
        help="hide the progress display (a bar on a terminal, plain lines in a log)",
    )


def _transfer_options(sp) -> None:
    """``plan``'s options of ``--planner transfer``, in their own help section."""
    tr = sp.add_argument_group("--planner transfer (any states, full dynamics, limits)")
    tr.add_argument(
        "--x0",
        type=_vector,
        default=None,
        help="initial state q_f,dq_f,q_b,dq_b, with --xf (without both: rest to rest from 0 "
        "by --shift)",
    )
    tr.add_argument(
        "--xf",
        type=_vector,
        default=None,
        help="final state q_f,dq_f,q_b,dq_b, with --x0 (without both: SHIFT,0,0,0)",
    )
    tr.add_argument(
        "--cost",
        choices=("effort", "input"),
        default=None,
        help="effort: 1/2 int (q_b'')^2 dt (default); input: 1/2 int tau^2 dt",
    )
    tr.add_argument(
        "--input-bound",
        type=_bound_arg,
        default=None,
        metavar="LO:HI",
        help="bounds on tau (default unbounded)",
    )
    tr.add_argument(
        "--position-bound",
        action="append",
        default=None,
        metavar="NAME=LO:HI",
        help="bounds on a coordinate by the model's name (s=-2:2), repeatable (default none)",
    )
    tr.add_argument("--N", type=_int_arg, default=None, help="collocation intervals (default 100)")


def _add_plan(sub) -> argparse.ArgumentParser:
    """``plan``: one motion, by any planner."""
    sp = _command(sub, "plan", "plan one rest-to-rest motion")
    _planning_options(sp)
    sp.add_argument(
        "--planner",
        default="beta",
        choices=_Registry(_planners),
        metavar="PLANNER",
        help=_PLANNER_HELP,
    )
    sp.add_argument(
        "--shift",
        type=_shift_arg,
        default=None,
        help="fiber shift, a number or a multiple of pi (6pi, 2.5pi, -3pi); required "
        "except for --planner transfer with --x0/--xf",
    )
    sp.add_argument(
        "--points",
        type=_int_arg,
        default=201,
        help="samples of the trajectory in the JSON (201..100001; 0 leaves it out)",
    )
    sp.add_argument(
        "--solver-option",
        action="append",
        default=None,
        metavar="NAME=VALUE",
        help="an IPOPT option for --planner ocp or transfer, repeatable; VALUE is read as an "
        "int, else a float, else text (max_iter=50, tol=1e-8, mu_strategy=adaptive; "
        "default pdfbench's own settings)",
    )
    _transfer_options(sp)
    return sp


def _add_sweep(sub) -> argparse.ArgumentParser:
    """``sweep``: a range of shifts, several planners."""
    sp = _command(sub, "sweep", "solve a range of shifts with several planners")
    _planning_options(sp, verbose=False)
    sp.add_argument("--shifts", required=True, metavar="START:STOP:COUNT", help="e.g. 0:20pi:41")
    _planners_option(sp, "comma-separated, any order: " + _PLANNER_HELP)
    sp.add_argument(
        "--out",
        default=None,
        help="directory of the store (pdfbench-store.sqlite) and of the sweep's CSV, "
        "sweep_<system>_<hash of its configuration>.csv, so another sweep never overwrites "
        "it (default none: nothing written)",
    )
    _store_options(sp)
    _executor_options(sp, "local processes (timing: keep 1)")
    sp.add_argument(
        "--repeat",
        type=int,
        default=None,
        help="timed repetitions per solve (default: beta 21, ocp 3)",
    )
    _progress_option(sp)
    return sp


def _add_tables(sub) -> argparse.ArgumentParser:
    """``tables``: the paper's Tables I and II."""
    sp = _command(
        sub, "tables", "recompute the paper's Tables I and II (and the other systems' tables)"
    )
    _results_option(sp)
    _system_option(
        sp,
        action="append",
        help="only this system's table, repeatable (default the built-in ones: "
        + ", ".join(SYSTEM_NAMES)
        + "); a registered plugin or FILE.py:FACTORY too",
    )
    _planners_option(
        sp,
        "comma-separated, any order; must include beta and ocp (the two the table "
        "compares), any other planner is tabulated beside them: " + _PLANNER_HELP,
    )
    sp.add_argument(
        "--verbose",
        action="store_true",
        help="print the full Markdown tables (default one summary line per table)",
    )
    _progress_option(sp)
    return sp


def _add_figures(sub) -> argparse.ArgumentParser:
    """``figures``: the planning sweeps and every figure."""
    sp = _command(
        sub, "figures", "recompute the planning sweeps and surfaces, then draw every figure"
    )
    _results_option(sp, "results folder (figures in OUT/figures)")
    _progress_option(sp)
    return sp


def _add_reproduce(sub) -> argparse.ArgumentParser:
    """``reproduce``: every study, recorded and rendered."""
    sp = _command(
        sub, "reproduce", "run every study, record it and render everything under results/"
    )
    _results_option(sp)
    sp.add_argument(
        "--only",
        default=None,
        metavar="STUDY[,STUDY...]",
        help="only these studies (default all: " + ", ".join(STUDY_NAMES) + ")",
    )
    sp.add_argument(
        "--stale",
        action="store_true",
        help="only the studies whose code or configuration changed since their records "
        "were computed (docstrings, comments and formatting do not count)",
    )
    # Not _store_options' --force: studies, not cases, and it excludes --stale.
    sp.add_argument(
        "--force",
        action="store_true",
        help="recompute every study given, current or not (what a run without --stale "
        "does: its studies never reuse stored results; excludes --stale)",
    )
    _progress_option(sp)
    return sp


def _add_study(sub) -> argparse.ArgumentParser:
    """``study``: a TOML study over the parameter space."""
    sp = _command(
        sub, "study", "run a study over the parameter space from a TOML file (grid or sample)"
    )
    sp.add_argument(
        "file",
        nargs="?",
        default=None,
        metavar="NAME|FILE.toml",
        help="a shipped study by name (" + ", ".join(STUDY_FILES) + "; see --list) or "
        "a TOML file (see pdfbench/studies/files/ for examples)",
    )
    sp.add_argument(
        "--list", action="store_true", help="list the shipped studies and their files, then exit"
    )
    sp.add_argument(
        "--out",
        default=None,
        help="folder of the store, records/, manifest.json, the report and figures/ "
        "(required to run)",
    )
    _executor_options(sp, "local processes")
    _store_options(sp)
    sp.add_argument("--no-figures", action="store_true", help="Markdown report only")
    _progress_option(sp)
    return sp


def _add_report(sub) -> argparse.ArgumentParser:
    """``report``: re-render (or check, or verify) from the records."""
    sp = _command(
        sub,
        "report",
        "re-render every report and figure from the records (the shipped studies and any "
        "`pdfbench study` written to the folder), solving nothing",
    )
    _results_option(sp)
    sp.add_argument(
        "--check",
        action="store_true",
        help="write nothing; exit 1 if a report differs from what its records render to",
    )
    sp.add_argument(
        "--verify",
        action="store_true",
        help="write nothing; recompute a random sample of stored cases of every study that "
        "can and compare their deterministic numbers (J, ...) to 1e-9; exit 1 on a mismatch",
    )
    sp.add_argument(
        "--sample",
        type=_int_arg,
        default=3,
        help="with --verify: cases drawn per study",
    )
    sp.add_argument("--seed", type=_int_arg, default=0, help="with --verify: seed of the draw")
    sp.add_argument("--no-figures", action="store_true", help="Markdown reports only")
    return sp


def _add_control(sub) -> argparse.ArgumentParser:
    """``control``: the FAT controller in closed loop."""
    sp = _command(sub, "control", "simulate the FAT adaptive controller in closed loop")
    _system_option(sp, required=True)
    _param_option(sp)
    sp.add_argument(
        "--plant-param",
        action="append",
        metavar="NAME=VALUE",
        help="parameter of the true plant where it differs from the model (default none)",
    )
    sp.add_argument(
        "--x0",
        type=_vector,
        default=None,
        help="initial state, 4 comma-separated (default the system's example; 0 with "
        "--track-shift)",
    )
    sp.add_argument(
        "--t-end",
        type=_positive,
        default=None,
        help="final time [s] (default the system's example; T + 5 with --track-shift)",
    )
    sp.add_argument(
        "--K", type=_vector, default=None, help="diagonal of K, 4 numbers (default the system's)"
    )
    sp.add_argument("--gstar", choices=["lqr", "pinv"], default="lqr", help="G* design")
    sp.add_argument("--basis", default="poly", help="poly, npoly, chebyshev or fourier")
    sp.add_argument("--N", type=_int_arg, default=0, help="highest basis index (0..20)")
    sp.add_argument("--gamma", type=_shift_arg, default=1.0, help="adaptation gain (0: off)")
    sp.add_argument(
        "--delta", type=_positive, default=None, help="robust term bound (default none)"
    )
    sp.add_argument(
        "--boundary-layer",
        type=_positive,
        default=None,
        help="sat width phi (default none: sign)",
    )
    sp.add_argument("--friction", type=_pair, default=(0.0, 0.0), help="b_f,b_b viscous")
    sp.add_argument("--disturbance", type=_shift_arg, default=0.0, help="constant input-side")
    sp.add_argument(
        "--track-shift",
        type=_shift_arg,
        default=None,
        help="track a plan of this shift (feedforward + FAT feedback; default "
        "regulate to the origin)",
    )
    sp.add_argument(
        "--track-planner",
        default=None,
        help="the planner of the tracked plan with --track-shift: a registered planner or "
        "FILE.py:FUNC (default beta)",
    )
    sp.add_argument(
        "--T",
        type=_positive,
        default=None,
        help="plan duration with --track-shift (default 10)",
    )
    sp.add_argument(
        "--tol",
        type=_positive,
        default=None,
        help="converged if every state ends within tol of its target, in the states' "
        "units (default 0.01 m or rad, and per second); exit 1 otherwise",
    )
    sp.add_argument("--verbose", action="store_true", help="show solver messages on stderr")
    return sp


def _add_animate(sub) -> argparse.ArgumentParser:
    """``animate``: the system drawn moving along its plan."""
    sp = _command(
        sub, "animate", "draw the system to scale moving along its plan (GIF, MP4 or PNG)"
    )
    _system_option(
        sp,
        required=True,
        help="one of " + ", ".join(SYSTEM_NAMES) + ", a registered plugin, or FILE.py:FACTORY "
        "(or module:FACTORY) for your own system; the file may register its drawing with "
        "register_geometry",
    )
    sp.add_argument("--shift", type=_shift_arg, required=True, help="fiber shift (6pi, 2.5pi)")
    sp.add_argument(
        "--planner",
        default="beta",
        metavar="PLANNER[,PLANNER]",
        help="comma-separated, side by side: " + _PLANNER_HELP,
    )
    _model_options(sp, qb_bound_help="bound on |q_b| [rad] (default unbounded)")
    sp.add_argument(
        "--out", default=None, help="FILE.gif or FILE.mp4 (PNG with --still; default SYSTEM.gif)"
    )
    sp.add_argument(
        "--still", type=_shift_arg, default=None, help="write one PNG frame at t (default none)"
    )
    sp.add_argument("--fps", type=_int_arg, default=12, help="frames per second")
    sp.add_argument("--frames", type=_int_arg, default=None, help="frame count (default T*fps)")
    sp.add_argument("--dpi", type=_int_arg, default=80, help="resolution")
    return sp


def _add_cache(sub) -> argparse.ArgumentParser:
    """``cache``: the compiled fast-path libraries."""
    sp = _command(
        sub,
        "cache",
        "show or empty the folder of compiled fast-path libraries ($PDFBENCH_CACHE_DIR, "
        "default ~/.cache/pdfbench), bounded by $PDFBENCH_CACHE_MAX_MB megabytes of 2**20 "
        "bytes (default 256; the least recently used go first)",
    )
    sp.add_argument(
        "action",
        choices=("info", "clear"),
        help="info: the folder, its libraries (name, size, last use), their total and the "
        "limit; clear: remove every library",
    )
    return sp


def _build_parser() -> argparse.ArgumentParser:
    """The ``pdfbench`` parser; building it imports nothing outside the standard library."""
    p = _Parser(prog="pdfbench", description=__doc__.splitlines()[0], formatter_class=_Formatter)
    p.add_argument("--version", action=_VersionAction)
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in (
        _add_plan,
        _add_sweep,
        _add_tables,
        _add_figures,
        _add_reproduce,
        _add_study,
        _add_report,
        _add_control,
        _add_animate,
        _add_cache,
    ):
        # Every command takes --json (the module's contract: one JSON object on stdout),
        # declared here once, after the command's own options, as the help lists it.
        add(sub).add_argument("--json", action="store_true", help="print one JSON object")
    return p


def _load_module(where: str, option: str):
    """The module of ``FILE.py`` or an importable ``module``; whatever it raises (even
    ``sys.exit``) is bad input, reported in one line naming it."""
    import importlib
    import importlib.util

    try:
        if where.endswith(".py"):
            if not Path(where).is_file():
                raise UsageError(f"{option}: no file {where!r}")
            loader = importlib.util.spec_from_file_location(Path(where).stem, where)
            module = importlib.util.module_from_spec(loader)
            loader.loader.exec_module(module)
            return module
        return importlib.import_module(where)
    except _input_errors():
        raise
    except KeyboardInterrupt:
        raise
    except SystemExit as e:
        raise UsageError(f"{option}: {where!r} called sys.exit({e.code!r}) while loading") from None
    except BaseException as e:
        raise UsageError(
            f"{option}: cannot load {where!r}: {type(e).__name__}: {_one_line(e)}"
        ) from None


#: Planners this process registered from ``FILE.py:FUNC`` (spawned workers lack them).
_FILE_PLANNERS: set[str] = set()


def _load_planner(spec: str, option: str = "--planner") -> str:
    """A registered planner's name, or ``FILE.py:FUNC`` / ``module:FUNC`` loaded and
    registered (replacing an earlier registration) under FUNC's name."""
    if ":" not in spec:
        lookup(_planners(), spec, "planner")
        return spec
    where, _, func = spec.rpartition(":")
    module = _load_module(where, option)
    fn = getattr(module, func, None)
    if fn is None:
        raise UsageError(f"{option}: {where!r} defines no {func!r}")
    from .planning.core import Method

    if not callable(fn) and not isinstance(fn, Method):
        raise UsageError(
            f"{option}: {spec!r} is neither a planner function nor a method (name, supports, solve)"
        )
    name = re.sub(r"[^a-z0-9_-]", "_", func.lower()).strip("_-") or "planner"
    if name in PLANNER_NAMES:
        raise UsageError(f"{option}: {spec!r} would replace the built-in planner {name!r}")
    from .plugins import register_planner

    register_planner(name, fn, replace=True, source=spec)
    _FILE_PLANNERS.add(name)
    return name


def _planner_list(text: str, option: str) -> list[str]:
    """A comma-separated planner list, in any order, each registered or loaded from a file."""
    specs = [p.strip() for p in text.split(",") if p.strip()]
    if not specs:
        raise UsageError(f"{option} needs at least one planner")
    names = [_load_planner(p, option) for p in specs]
    for i, p in enumerate(names):
        if p in names[:i]:
            raise UsageError(f"{option} names {p!r} twice")
    return names


def _no_file_planner_in_workers(args, planners) -> None:
    files = [p for p in planners if p in _FILE_PLANNERS]
    # --timeout runs every case in a worker process too, even with --workers 1
    elsewhere = args.workers != 1 or args.scheduler is not None
    if files and (elsewhere or getattr(args, "timeout", None) is not None):
        raise UsageError(
            f"planner {files[0]!r} is loaded from a file in this process only: "
            "use --workers 1, no --scheduler and no --timeout, or install it as a plugin"
        )


def _make_model(system: str, params: dict[str, float], base=None):
    """The model, or ``base`` with changed parameters (bad parameters raise InputError)."""
    if base is not None:
        return base.with_params(**params)
    from .models import make

    return make(system, **params)


def _c_flush() -> None:
    import ctypes

    try:
        ctypes.CDLL(None).fflush(None)  # C stdio buffers (IPOPT, CasADi) before moving fds
    except Exception:  # pragma: no cover - no C library to flush
        pass


@contextmanager
def solver_output(verbose: bool) -> Iterator[None]:
    """Route what solvers print at the C level while a solve runs.

    File descriptor 1 goes to 2 (and ``sys.stdout`` to ``sys.stderr``) in either mode, so
    that logs such as IPOPT's land on stderr and stdout keeps only our own output (one JSON
    object with ``--json``), also when ``--solver-option print_level=5`` asks IPOPT for its
    log without ``--verbose``. Without ``verbose``, file descriptor 2 then goes to
    ``/dev/null``, ``sys.stderr`` to a discarded buffer and Python warnings are ignored,
    which silences solver dumps (CasADi, CVODES) and keeps stderr to our own one-line
    messages; what a solver prints on stdout still reaches stderr.

    Parameters
    ----------
    verbose : bool
        Show solver logs (on stderr) rather than hide them.

    Yields
    ------
    None
        While the descriptors are redirected; they are restored on exit, exceptions included.
    """
    _flush_all()
    saved: list[tuple[int, int]] = []
    try:
        for fd in (1, 2):
            saved.append((fd, os.dup(fd)))
        os.dup2(2, 1)
        if not verbose:
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 2)
            os.close(null)
    except OSError:  # a closed descriptor: nothing redirected, whatever was is put back
        for fd, copy_ in saved:
            os.dup2(copy_, fd)
            os.close(copy_)
        saved = []
    # CasADi's Python bindings print through sys.stdout / sys.stderr, not the descriptors
    # (IPOPT's log among them): stdout goes to the stderr we were given, not to fd 2 as now
    err = sys.stderr
    if not verbose and saved:
        err = os.fdopen(os.dup(saved[1][1]), "w", buffering=1, closefd=True)
    quiet = redirect_stderr(io.StringIO()) if not verbose else nullcontext()
    try:
        with warnings.catch_warnings(), redirect_stdout(err), quiet:
            if not verbose:
                warnings.simplefilter("ignore")
            yield
    finally:
        if err is not sys.stderr:
            err.close()
        if saved:
            _flush_all()
            for fd, copy_ in saved:
                os.dup2(copy_, fd)
                os.close(copy_)


def _flush_all() -> None:
    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except Exception:
            pass
    _c_flush()


def _jsonable(obj):
    """``obj`` with numpy values as plain Python ones and non-finite floats as None."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (complex, np.complexfloating)):
        return _jsonable([obj.real, obj.imag])
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)


def _print_json(out: dict) -> None:
    print(json.dumps(_jsonable(out), allow_nan=False))


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


def _transfer_args(args, model) -> dict | None:
    """plan_transfer's arguments from the transfer options (None: not a general transfer)."""
    extra = {
        "--x0": args.x0,
        "--xf": args.xf,
        "--cost": args.cost,
        "--input-bound": args.input_bound,
        "--position-bound": args.position_bound,
        "--N": args.N,
    }
    given = [k for k, v in extra.items() if v is not None]
    if args.planner != "transfer":
        if given:
            raise UsageError(f"{given[0]} needs --planner transfer")
        if args.shift is None:
            raise UsageError("--shift is required")
        return None
    if (args.x0 is None) != (args.xf is None):
        raise UsageError("--x0 and --xf go together")
    if args.x0 is None and args.shift is None:
        raise UsageError("--planner transfer needs --x0 and --xf, or --shift")
    if args.x0 is not None and args.shift is not None:
        raise UsageError("--shift and --x0/--xf exclude each other")
    bounds = {}
    for item in args.position_bound or []:
        name, sep, rng = item.partition("=")
        if not sep or not name.strip():
            raise UsageError(f"--position-bound must be NAME=LO:HI, got {item!r}")
        if name.strip() in bounds:
            raise UsageError(f"--position-bound names {name.strip()!r} twice")
        bounds[name.strip()] = _bound(rng, f"--position-bound {name.strip()}")
    if args.qb_bound is not None:
        if model.coords[1] in bounds:
            raise UsageError(f"--qb-bound and --position-bound {model.coords[1]} both bound it")
        bounds[model.coords[1]] = (-args.qb_bound, args.qb_bound)
    x0 = args.x0 if args.x0 is not None else (0.0, 0.0, 0.0, 0.0)
    xf = args.xf if args.xf is not None else (args.shift, 0.0, 0.0, 0.0)
    return dict(
        x0=x0,
        xf=xf,
        cost=args.cost or "effort",
        input_bounds=args.input_bound,
        position_bounds=bounds,
        N=100 if args.N is None else args.N,
    )


def _option_value(text: str) -> int | float | str:
    """A ``--solver-option`` value: an int, else a float, else the text itself."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _solver_options(items: Sequence[str] | None, planner: str) -> dict[str, int | float | str]:
    """The ``--solver-option NAME=VALUE`` pairs, checked by IPOPT before any work.

    Parameters
    ----------
    items : sequence of str or None
        The option's values as given.
    planner : str
        The planner they are for.

    Returns
    -------
    dict
        IPOPT option name -> value (:func:`_option_value`); empty without the option.

    Raises
    ------
    UsageError
        Not NAME=VALUE, a name given twice, or a planner that runs no IPOPT.
    InputError
        An option IPOPT does not know or a value it refuses (one line naming it).
    """
    import inspect

    options: dict[str, int | float | str] = {}
    for item in items or ():
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not sep or not name or not text or any(c.isspace() for c in name):
            raise UsageError(f"--solver-option must be NAME=VALUE, got {item!r}")
        if name in options:
            raise UsageError(f"--solver-option names {name!r} twice")
        options[name] = _option_value(text)
    if not options:
        return options
    registry = _planners()
    takes = [
        n
        for n in PLANNER_NAMES
        if n == "transfer" or "solver_options" in inspect.signature(registry[n]).parameters
    ]
    if planner not in takes:
        raise UsageError(
            f"--solver-option sets IPOPT options of --planner {' or '.join(takes)}; "
            f"{planner!r} takes none"
        )
    from .planning.ipopt import ipopt_options

    ipopt_options(options, "--solver-option")
    return options


def _cmd_plan(args) -> int:
    import numpy as np

    from .planning.registry import PlannerError  # imported by the planning below anyway

    model = _load_system(args.system, parse_params(args.param))
    args.planner = _load_planner(args.planner)
    points = args.points
    if points != 0 and not 201 <= points <= 100_001:
        raise UsageError(f"--points must be 0 (no trajectory) or in 201..100001, got {points}")
    transfer = _transfer_args(args, model)
    options = _solver_options(args.solver_option, args.planner)
    extra = {"solver_options": options} if options else {}
    head = {"system": model.name, "planner": args.planner, "shift": args.shift, "T": args.T}
    if transfer is not None:
        head.update(x0=list(transfer["x0"]), xf=list(transfer["xf"]))
    try:
        with solver_output(args.verbose):
            if transfer is not None:
                plan = plan_transfer(model, T=args.T, verbose=args.verbose, **transfer, **extra)
            elif extra:  # a built-in, which checks its own plan: called as run_planner does
                fn = _planners()[args.planner]
                plan = fn(
                    model, args.shift, args.T, qb_bound=args.qb_bound, verbose=args.verbose, **extra
                )
            else:
                plan = run_planner(
                    args.planner,
                    model,
                    args.shift,
                    args.T,
                    qb_bound=args.qb_bound,
                    verbose=args.verbose,
                )
            out = plan.summary()
            if transfer is not None:
                out.update(x0=head["x0"], xf=head["xf"], cost=transfer["cost"])
            if args.json and points and plan.trajectory is not None:
                t = np.linspace(0.0, plan.T, points)
                x, u = plan.sample(t)
                out.update(t=t, x=x, u=u, input=plan.physical_input(t))
    except (*_input_errors(), KeyboardInterrupt):
        raise
    except (SystemExit, PlannerError) as e:  # a planner's exit or fault: a failed case
        from .planning.registry import planner_exit_message

        message = str(e) if isinstance(e, PlannerError) else planner_exit_message(e)
        if args.json:
            _print_json({**head, "success": False, "message": message})
        else:
            print(f"{model.name}: FAILED: {message}")
        return 1
    except Exception as e:  # a bug in planning: still one JSON object with --json
        if args.json:
            _print_json({**head, "success": False, "message": f"internal error: {_one_line(e)}"})
        raise _Internal(e) from e
    if args.json:
        out.setdefault("t", [])
        for key in ("x", "u", "input"):
            out.setdefault(key, [])
        _print_json(out)
    else:
        print(_describe(plan, model))
    return 0 if plan.success else 1


def _cost_text(plan) -> str:
    from .planning import TRANSFER_COSTS

    cost = getattr(plan.trajectory, "cost", None)
    return TRANSFER_COSTS[cost] if cost in TRANSFER_COSTS else "1/2 int u^2 dt"


def _describe(plan, model) -> str:
    qf, qb = model.coords
    uf = model.coord_units[0]
    lines = [
        f"{plan.planner} plan, {plan.system}: shift {plan.shift:.6g} {uf} in T = {plan.T:g} s",
        f"  {'success' if plan.success else 'FAILED'}: {plan.message}",
        f"  J = {plan.J:.9g}   ({_cost_text(plan)})",
    ]
    if plan.q_max is not None and plan.planner == "beta":
        lines.append(f"  q_max = {plan.q_max:.9g} rad")
    elif plan.q_max is not None:  # a shape basis: the coefficient of its first shape
        lines.append(f"  amplitude of the first shape = {plan.q_max:.9g}")
    lines += [
        f"  solver: {plan.status}, {plan.iterations} iterations, {plan.discretisation}",
        f"  solve time {plan.solve_time_s * 1e3:.3f} ms, check {plan.check_time_s * 1e3:.3f} ms",
        f"  final-state miss of the independent check, max|x(T) - xf|: {plan.residual_norm:.3g}",
        f"  max |{qb}| = {plan.qb_peak:.4g} rad, "
        f"max |{model.input_name}| = {plan.input_peak:.4g} {model.input_unit}",
    ]
    return "\n".join(lines)


def _sweep_of(args, model, shifts, planners, repeat):
    """The sweep the options ask for."""
    from .harness.sweep import sweep

    return sweep(
        model,
        shifts,
        T=args.T,
        planners=planners,
        repeat=repeat,
        qb_bound=args.qb_bound,
        folder=Path(args.out) if args.out else None,
        resume=args.resume,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.no_progress,
        timeout=args.timeout,
        retry_failed=args.retry_failed,
    )


def _cmd_sweep(args) -> int:
    # On demand: the harness imports pandas (~0.2 s), which `pdfbench plan` never needs.
    from .harness.store import STORE_NAME
    from .harness.store import check_writable as check_store

    model = _load_system(args.system, parse_params(args.param))
    shifts = parse_shifts(args.shifts)
    planners = _planner_list(args.planners, "--planners")
    if args.out is not None and not args.out.strip():
        raise UsageError("--out needs a directory, got ''")
    _check_executor_args(args)
    _no_file_planner_in_workers(args, planners)
    if args.repeat is not None and not 1 <= args.repeat <= MAX_REPEAT:
        raise UsageError(f"--repeat must be in 1..{MAX_REPEAT}, got {args.repeat}")
    if args.resume and args.out is None:
        raise UsageError("--resume needs --out")
    _check_force(args, "--resume")
    if args.out is not None:
        output_folder(args.out)
        check_store(Path(args.out) / STORE_NAME)
    repeat = None if args.repeat is None else dict.fromkeys(planners, args.repeat)
    with solver_output(verbose=True):  # routing only: a planner's stdout goes to stderr
        df = _sweep_of(args, model, shifts, planners, repeat)
    ok = bool(df["success"].astype(bool).all())
    out = df.attrs.get("csv")  # one file per sweep configuration: others are never touched
    if args.json:
        _print_json({"success": ok, "rows": df.to_dict("records"), "csv": out and str(out)})
        return 0 if ok else 1
    cols = ["planner", "shift", "success", "J", "solve_time_s", "iterations", "qb_diff_rad"]
    print(df[cols].to_string(index=False))
    if out is not None:
        print(f"wrote {out}")
    return 0 if df["success"].astype(bool).all() else 1


def _studies():
    """The study pipeline, imported on demand: it pulls in pandas, scipy and the studies,
    which would triple the start-up time of ``pdfbench plan``."""
    from . import pipeline
    from .harness.records import save
    from .studies import STUDIES

    return pipeline, save, STUDIES


def _table_config(config: dict, args) -> dict:
    """The tables study's configuration for ``--system`` and ``--planners``."""
    # On demand, as in _studies: the study module pulls in pandas.
    from .studies.tables import EXTRA_REPEAT, TABLE_FILES, VARIANTS, planner_defaults

    planners = _planner_list(args.planners, "--planners")
    missing = [p for p in ("beta", "ocp") if p not in planners]
    if missing:
        raise UsageError(
            f"--planners must include beta and ocp (the two planners the table compares), "
            f"got {args.planners!r}"
        )
    extra = [p for p in planners if p not in ("beta", "ocp")]
    PLANNERS = _planners()
    if extra:
        config["extra_planners"] = extra
        config["repeat"] = {**config["repeat"], **dict.fromkeys(extra, EXTRA_REPEAT)}
        config["planner_defaults"] = {
            **config["planner_defaults"],
            **{p: planner_defaults(PLANNERS[p]) for p in extra},
        }
    if args.system:
        config["systems"] = list(dict.fromkeys(_table_system(s) for s in args.system))
        config["variants"] = {s: VARIANTS.get(s, {"default": {}}) for s in config["systems"]}
        config["records"] = {s: TABLE_FILES.get(s, f"table_{s}") for s in config["systems"]}
    return config


def _table_system(spec: str) -> str:
    """A system name for the tables study: ``FILE.py:FACTORY`` is registered under its
    model's name (the study builds its systems by name)."""
    if ":" not in spec:
        lookup(_systems(), spec, "system")
        return spec
    model = _load_system(spec, {})
    from .plugins import register_system

    factory = _FACTORIES.get(spec)
    register_system(
        model.name,
        factory if factory is not None else (lambda **p: model.with_params(**p)),
        replace=True,
        source=spec,
    )
    return model.name


def _table_verdicts(text: str) -> str:
    """The verdicts of one rendered table report, in a few words."""
    lines = text.splitlines()
    holds = sum(ln.count("**holds**") for ln in lines)
    fails = sum(ln.count("**does not hold**") for ln in lines)
    parts = []
    checked = [ln for ln in lines if "passed its independent check" in ln or "rows failed" in ln]
    bad = [ln for ln in checked if "rows failed" in ln]
    if checked:
        parts.append("every plan checked" if not bad else f"{len(bad)} variant(s) with failed rows")
    fidelity = [ln for ln in lines if ln.startswith("Fidelity:")]
    if fidelity:
        off = [ln for ln in fidelity if "deviate by more" in ln]
        parts.append("fidelity ok" if not off else f"fidelity off in {len(off)} variant(s)")
    if holds or fails:
        parts.append(f"claims {holds}/{holds + fails} hold")
    return ", ".join(parts) or "rendered"


def _cmd_tables(args) -> int:
    output_folder(args.out)
    pipeline, save, STUDIES = _studies()
    from .harness.records import check_writable

    check_writable(args.out)  # before computing, not after it
    config = _table_config(dict(STUDIES["tables"].config), args)
    frames = STUDIES["tables"].compute(config, not args.no_progress)
    save(args.out, "tables", frames, config)
    paths = [Path(args.out) / "records" / f"{n}.csv" for n in frames]
    paths += pipeline.render(args.out, touched=["tables"], figures=False)
    if args.json:
        rows = {name: df.to_dict("records") for name, df in frames.items()}
        _print_json({"records": rows, "written": [str(p) for p in paths]})
        return 0
    names = {f"{config['records'][s]}.md": s for s in config["systems"]}
    shown = set()
    for p in paths:
        if p.name not in names:
            continue
        shown.add(p)
        text = p.read_text()
        if args.verbose:
            print(text)
            continue
        record = config["records"][names[p.name]]
        csv = Path(args.out) / "records" / f"{record}.csv"
        print(f"{p.stem} ({names[p.name]}): {_table_verdicts(text)} -> {p}, {csv}")
    if args.verbose:
        print("wrote " + ", ".join(str(p) for p in paths))
    else:
        rest = [p for p in paths if p not in shown and p.suffix != ".csv"]
        if rest:
            print("also wrote " + ", ".join(str(p) for p in rest))
        print("(--verbose prints the full tables)")
    return 0


def _cmd_figures(args) -> int:
    output_folder(args.out)
    pipeline, save, STUDIES = _studies()
    from .harness.records import check_writable

    check_writable(args.out, figures=True)  # before computing, not after it
    st = STUDIES["planning"]
    save(args.out, st.name, st.compute(st.config, not args.no_progress), st.config)
    paths = pipeline.render(args.out)
    if args.json:
        _print_json({"written": [str(p) for p in paths]})
        return 0
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def _cmd_reproduce(args) -> int:
    output_folder(args.out)
    pipeline, _, STUDIES = _studies()
    only = None if args.only is None else [s.strip() for s in args.only.split(",") if s.strip()]
    if only is not None and not only:
        raise UsageError("--only names no study")
    _check_force(args, "--stale")
    for name in only or ():
        lookup(STUDIES, name, "study")
    if args.stale:
        outdated = pipeline.outdated(args.out)
        only = [n for n in (only or STUDIES) if n in outdated]
        if not only:
            print(f"every study under {args.out} is current", file=sys.stderr)
    paths = (
        pipeline.reproduce(args.out, only, show_progress=not args.no_progress) if only != [] else []
    )
    if args.json:
        _print_json({"written": [str(p) for p in paths]})
        return 0
    print(f"wrote {len(paths)} files under {args.out}")
    return 0


#: Most worker processes one machine is given (far above any core count here).
MAX_WORKERS = 1024
#: Most timed repeats of one case.
MAX_REPEAT = 100_000


def _check_force(args, reuse: str) -> None:
    """Refuse ``--force`` beside the option that reuses stored results.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``force`` and the attribute of ``reuse``).
    reuse : str
        ``"--resume"`` or ``"--stale"``.
    """
    if args.force and getattr(args, reuse.lstrip("-").replace("-", "_")):
        raise UsageError(f"--force and {reuse} exclude each other")


def _check_executor_args(args) -> None:
    if not 1 <= args.workers <= MAX_WORKERS:
        raise UsageError(f"--workers must be in 1..{MAX_WORKERS}, got {args.workers}")
    if args.scheduler is not None and args.workers != 1:
        raise UsageError("--workers and --scheduler exclude each other")


def _no_clash(name: str, out: Path) -> None:
    """Refuse a study whose records would replace another record set's in ``out``."""
    from .harness.records import load_manifest

    manifest = load_manifest(out) if (out / "manifest.json").exists() else {}
    for other, entry in manifest.items():
        if other != name and name in (entry.get("records") or []):
            raise UsageError(
                f"study {name!r} would replace records/{name}.csv of {other!r} in {out}: "
                "give the study another [study] name"
            )
    if (out / f"{name}.md").exists() and name not in manifest:
        raise UsageError(
            f"study {name!r} would replace {name}.md in {out}, which is not its report: give "
            "the study another [study] name"
        )


def _cmd_study(args) -> int:
    # On demand, like the other study commands: the studies pull in pandas and scipy.
    from .harness.files import write_atomic
    from .harness.records import check_writable, save
    from .harness.store import STORE_NAME
    from .harness.store import check_writable as check_store
    from .reports.space import render, space_figures
    from .studies.space import FILES, load_study, run

    if args.list:
        if args.json:
            _print_json({"studies": {name: str(path) for name, path in FILES.items()}})
            return 0
        for name, path in FILES.items():
            print(f"{name}  {path}")
        return 0
    if args.file is None:
        raise UsageError("the following arguments are required: NAME|FILE.toml (see --list)")
    if args.out is None:
        raise UsageError("the following arguments are required: --out")
    _check_executor_args(args)
    _check_force(args, "--resume")
    path = args.file
    if path in FILES and not Path(path).exists():
        path = str(FILES[path])
    elif not Path(path).exists() and not path.endswith(".toml"):
        raise UsageError(
            f"no study {path!r}: give a TOML file or one of {', '.join(FILES)} (see --list)"
        )
    args.file = path
    cfg = load_study(args.file)
    out = output_folder(args.out)
    check_writable(out, figures=not args.no_figures)  # before computing, not after it
    check_store(out / STORE_NAME)
    _no_clash(cfg["name"], out)
    out.mkdir(parents=True, exist_ok=True)
    with solver_output(verbose=True):  # routing only: a planner's stdout goes to stderr
        df = run(
            cfg,
            store=out / STORE_NAME,
            workers=args.workers,
            scheduler=args.scheduler,
            resume=args.resume,
            progress=not args.no_progress,
            timeout=args.timeout,
            retry_failed=args.retry_failed,
        )
    records = save(out, cfg["name"], {cfg["name"]: df}, cfg, extra_sources=[args.file])
    paths = [out / "records" / f"{cfg['name']}.csv"]
    paths += [write_atomic(out / n, t) for n, t in render(records).items()]
    if not args.no_figures:
        paths += space_figures(records, out / "figures")
    succeeded = int(df["success"].astype(bool).sum())
    # a study of some failed cases is a result; one where nothing succeeded failed
    rc = 0 if succeeded or not len(df) else 1
    if args.json:
        _print_json(
            {
                "study": cfg["name"],
                "cases": len(df),
                "computed": df.attrs["computed"],
                "succeeded": succeeded,
                # the exit status's verdict: failed cases are results, none solved is not
                "success": rc == 0,
                "all_succeeded": succeeded == len(df),
                "written": [str(p) for p in paths],
            }
        )
        return rc
    print(
        f"study {cfg['name']}: {len(df)} cases ({df.attrs['computed']} computed, "
        f"{succeeded} succeeded)"
    )
    print("wrote " + ", ".join(str(p) for p in paths))
    return rc


def _cmd_report(args) -> int:
    from .harness.records import MANIFEST

    output_folder(args.out)
    if not (Path(args.out) / MANIFEST).is_file():  # a typo must not pass as "current"
        raise UsageError(
            f"--out: {args.out!r} holds no records ({MANIFEST} is missing): run "
            f"`pdfbench reproduce --out {args.out}` or a study first"
        )
    pipeline, _, _ = _studies()
    if args.verify:
        return _verify(pipeline, args)
    if args.check:
        bad = pipeline.stale(args.out)
        if args.json:
            _print_json({"current": not bad, "stale": [str(p) for p in bad]})
            return 1 if bad else 0
        for p in bad:
            print(f"stale: {p}")
        print("results are current" if not bad else f"{len(bad)} reports are stale")
        return 1 if bad else 0
    paths = pipeline.render(args.out, figures=not args.no_figures)
    if args.json:
        _print_json({"written": [str(p) for p in paths]})
        return 0
    print(f"rendered {len(paths)} file{'' if len(paths) == 1 else 's'} under {args.out}")
    return 0


def _verify(pipeline, args) -> int:
    if not 1 <= args.sample <= 1000 or args.seed < 0:
        raise UsageError(f"--sample must be in 1..1000 and --seed >= 0, got {args.sample}")
    found = pipeline.verify(args.out, sample=args.sample, seed=args.seed)
    if args.json:
        _print_json({"verified": not found["mismatches"], **found})
    else:
        for line in found["mismatches"]:
            print(f"mismatch: {line}")
        print(
            f"{found['checked']} recomputed numbers, {len(found['mismatches'])} mismatches; "
            f"not sampled (no recompute hook): {', '.join(found['unchecked']) or 'none'}"
        )
    return 1 if found["mismatches"] else 0


def _control_defaults(args, model, example) -> tuple:
    """``(K, x0, t_end)``: the system's control example, else the options' values.

    A system without an example (a plugin's) needs ``--K``, and ``--x0`` and ``--t-end``
    unless ``--track-shift`` sets them; a missing one is bad input.
    """
    if example is not None:
        return example
    need = ["--K"] if args.K is None else []
    if args.track_shift is None:
        need += [o for o, v in (("--x0", args.x0), ("--t-end", args.t_end)) if v is None]
    if need:
        raise UsageError(f"system {model.name!r} has no control example: give {', '.join(need)}")
    return (args.K, args.x0, args.t_end)


def _control_untrackable(args, model, ref, planner: str) -> int:
    """Report a tracked plan that failed (a planning result, not bad input): exit 1."""
    message = f"cannot track: {ref.message}"
    if args.json:
        _print_json(
            {
                "system": model.name,
                "success": False,
                "message": message,
                "tracking_shift": args.track_shift,
                "tracking_planner": planner,
                "converged": False,
            }
        )
    else:
        print(f"{model.name}: FAILED: {message}")
    return 1


def _control_report(args, model, ctrl, res, x0, t_end, planner: str | None = None) -> int:
    """Print a closed-loop simulation's result; exit 0 if it converged, else 1."""
    import numpy as np

    converged = res.converged
    if args.json:
        out = res.summary()
        out.update(
            system=model.name,
            x0=list(x0),
            eigs=[[e.real, e.imag] for e in ctrl.eigs],
            tracking_shift=args.track_shift,
            tracking_planner=planner,
        )
        _print_json(out)
    else:
        print(f"{model.name}: {res.controller}")
        if planner is not None:
            print(
                f"  tracking the {planner} plan of shift {args.track_shift:g} in "
                f"T = {10.0 if args.T is None else args.T:g} s"
            )
        print(f"  A - B G* K eigenvalues: {np.round(ctrl.eigs, 3).tolist()}")
        print(f"  {'success' if res.success else 'FAILED'}: {res.message}")
        shown = (np.round(res.final_state, 6) + 0.0).tolist()  # + 0.0: no "-0.0"
        print(f"  x(t_end = {t_end:g} s) = {shown}")
        print(
            f"  ||x(t_end) - target|| = {res.final_norm:.3g}, max |{model.input_name}| = "
            f"{res.peak_input:.3g} {model.input_unit}, max |dhat| = {res.dhat_peak:.3g}"
        )
        print(f"  {'converged' if converged else 'NOT converged'}")  # the message is above
    return 0 if converged else 1


def _cmd_control(args) -> int:
    # On demand, like the studies: scipy's control-design imports cost ~0.15 s of start-up.
    from .control import TOL, fat_controller, simulate
    from .studies.control import CONTROL_DEFAULTS

    if args.T is not None and args.track_shift is None:
        raise UsageError("--T sets the duration of the tracked plan: it needs --track-shift")
    if args.track_planner is not None and args.track_shift is None:
        raise UsageError("--track-planner plans the tracked motion: it needs --track-shift")
    planner = _load_planner(args.track_planner or "beta", "--track-planner")
    if args.t_end is not None and not 1e-6 <= args.t_end <= 1e9:  # before any planning
        raise UsageError(f"--t-end must be in [1e-06, 1e+09] s, got {args.t_end:g}")
    model = _load_system(args.system, parse_params(args.param))
    plant = model
    if args.plant_param:
        plant = _make_model(args.system, parse_params(args.plant_param), base=model)
    defaults = _control_defaults(args, model, CONTROL_DEFAULTS.get(model.name))
    K = args.K or defaults[0]
    ref = None
    if args.track_shift is not None:
        T = 10.0 if args.T is None else args.T
        with solver_output(args.verbose):
            ref = run_planner(planner, model, args.track_shift, T, verbose=args.verbose)
        if not ref.success:
            return _control_untrackable(args, model, ref, planner)
    x0 = args.x0 or ((0.0,) * 4 if ref is not None else defaults[1])
    t_end = args.t_end or (ref.T + 5.0 if ref is not None else defaults[2])
    if not 1e-6 <= t_end <= 1e9:  # the controller's time scale is t_end: name the option
        raise UsageError(f"--t-end must be in [1e-06, 1e+09] s, got {t_end:g}")
    ctrl = fat_controller(
        model,
        K,
        gstar=args.gstar,
        basis=args.basis,
        N=args.N,
        gamma=args.gamma,
        delta=None if args.delta is None else (args.delta,) * 4,
        boundary_layer=args.boundary_layer,
        t_scale=t_end,
    )
    with solver_output(args.verbose):
        res = simulate(
            model,
            ctrl,
            x0,
            t_end,
            plant=plant,
            friction=args.friction,
            disturbance=args.disturbance,
            reference=ref,
            tol=TOL if args.tol is None else args.tol,
        )
    return _control_report(args, model, ctrl, res, x0, t_end, None if ref is None else planner)


#: Factories loaded from ``FILE.py:FACTORY`` specs in this process, by spec.
_FACTORIES: dict = {}


def _load_system(spec: str, params: dict[str, float]):
    """A registered system by name, or ``FILE.py:FACTORY`` / ``module:FACTORY`` (a callable
    returning a PDFModel, called with the ``--param`` overrides, or a PDFModel itself)."""
    if ":" not in spec:
        lookup(_systems(), spec, "system")
        return _make_model(spec, params)
    where, _, name = spec.rpartition(":")
    module = _load_module(where, "--system")
    obj = getattr(module, name, None)
    if obj is None:
        raise UsageError(f"--system: {where!r} defines no {name!r}")
    from .models import PDFModel

    if not isinstance(obj, PDFModel):
        if not callable(obj):
            raise UsageError(f"--system: {spec!r} is neither a PDFModel nor a factory")
        _FACTORIES[spec] = obj
        try:
            obj = obj(**params)
        except _input_errors():
            raise
        except KeyboardInterrupt:
            raise
        except SystemExit as e:
            raise UsageError(f"--system: {spec}(...) called sys.exit({e.code!r})") from None
        except BaseException as e:
            raise UsageError(
                f"--system: {spec}(...) failed: {type(e).__name__}: {_one_line(e)}"
            ) from None
    elif params:
        obj = _make_model(obj.name, params, base=obj)
    if not isinstance(obj, PDFModel):
        raise UsageError(f"--system: {spec!r} returned {type(obj).__name__}, not a PDFModel")
    return obj


def _cmd_animate(args) -> int:
    # On demand: matplotlib and the reports package cost ~0.5 s that `plan` never pays.
    from .reports.animate import animate_plans, mp4_available

    model = _load_system(args.system, parse_params(args.param))
    planners = _planner_list(args.planner, "--planner")
    suffix = ".png" if args.still is not None else ".gif"
    out = Path(args.out) if args.out else Path(f"{model.name}{suffix}")
    ok = (".png",) if args.still is not None else (".gif", ".mp4")
    if out.suffix.lower() not in ok:
        raise UsageError(f"--out must end in {' or '.join(ok)}, got {str(out)!r}")
    output_folder(out.parent if str(out.parent) else ".", "--out's folder")
    if out.suffix.lower() == ".mp4" and not mp4_available():
        raise UsageError(f"--out {out}: MP4 needs ffmpeg on the PATH (not found); use .gif")
    if args.still is not None and not 0.0 <= args.still <= args.T:
        raise UsageError(f"--still must lie in [0, {args.T:g}] s, got {args.still:g}")
    head = {"system": model.name, "planners": planners, "shift": args.shift, "T": args.T}
    with solver_output(False):
        plans = [
            run_planner(p, model, args.shift, args.T, qb_bound=args.qb_bound) for p in planners
        ]
    missing = [p for p in plans if p.trajectory is None]
    if missing:
        message = "; ".join(f"{p.planner}: {p.message}" for p in missing)
        if args.json:
            _print_json({**head, "success": False, "message": f"cannot animate: {message}"})
        else:
            print(f"{model.name}: FAILED: cannot animate: {message}")
        return 1
    path = animate_plans(
        plans, out, fps=args.fps, frames=args.frames, dpi=args.dpi, still=args.still
    )
    success = all(p.success for p in plans)
    message = "; ".join(f"{p.planner}: {p.message}" for p in plans)
    if args.json:
        _print_json({**head, "success": success, "message": message, "out": str(path)})
    else:
        print(f"wrote {path}" + ("" if success else f" (FAILED: {message})"))
    return 0 if success else 1


def _size(n: int) -> str:
    """Bytes as KB or MB (of 1024 and 2**20 bytes, as ``$PDFBENCH_CACHE_MAX_MB``)."""
    return f"{n / 1024:.1f} KB" if n < 2**20 else f"{n / 2**20:.1f} MB"


def _cmd_cache(args) -> int:
    # On demand, like every command: the cache's code lives beside the compiled fast path.
    from .cache import UntrustedCacheError
    from .planning import native

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            out = native.cache_info() if args.action == "info" else native.clear_cache()
        except UntrustedCacheError as e:
            raise UsageError(f"refused the compiled-code cache: {_one_line(e)}") from None
        except OSError as e:
            raise UsageError(f"the compiled-code cache: {_one_line(e)}") from None
    for w in caught:  # e.g. a bad $PDFBENCH_CACHE_MAX_MB: one line each, on stderr
        text = _one_line(w.message).removeprefix("pdfbench: ")
        print(f"pdfbench: warning: {text}", file=sys.stderr)
    if args.json:
        _print_json(out)
    elif args.action == "clear":
        n = out["removed"]
        done = f"removed {n} librar{'y' if n == 1 else 'ies'} ({_size(out['bytes'])})"
        print(
            f"{done} from {out['folder']}"
            if out["removed"]
            else f"nothing to remove in {out['folder']}"
        )
    else:
        print(f"cache folder: {out['folder']}")
        print(
            f"libraries: {out['libraries']}, {_size(out['bytes'])} "
            f"of a {_size(out['limit_bytes'])} limit"
        )
        for e in out["entries"]:
            system = f"  {e['system']}" if e.get("system") else ""
            print(f"  {e['name']}{system}  {_size(e['bytes'])}  last used {e['last_used']}")
    return 0


_COMMANDS = {
    "plan": _cmd_plan,
    "sweep": _cmd_sweep,
    "tables": _cmd_tables,
    "figures": _cmd_figures,
    "reproduce": _cmd_reproduce,
    "report": _cmd_report,
    "study": _cmd_study,
    "control": _cmd_control,
    "animate": _cmd_animate,
    "cache": _cmd_cache,
}


def _exit_code(code: object) -> int:
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    print(f"pdfbench: error: {code}", file=sys.stderr)  # pragma: no cover
    return 2  # pragma: no cover


class _Internal(Exception):
    """Carries an exception that is a bug whatever its type (reported as internal, exit 1)."""


def _executor_lost(e: Exception) -> bool:
    if "pdfbench.harness.executors" not in sys.modules:  # never loaded: cannot be its error
        return False
    from .harness.executors import ExecutorLost

    return isinstance(e, ExecutorLost)


def _planner_fault(e: Exception) -> bool:
    """A function planner that is not pdfbench's raised (its PlannerError)."""
    if "pdfbench.planning.registry" not in sys.modules:
        return False
    from .planning.registry import PlannerError

    return isinstance(e, PlannerError)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pdfbench`` command.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit status: 0 success; 1 a failed result or an internal error; 2 bad input
        (:class:`~pdfbench.validation.InputError` or an argparse usage error), reported
        in one line on stderr; 130 interrupted; 141 broken pipe.
    """
    try:
        args = _build_parser().parse_args(sys.argv[1:] if argv is None else list(argv))
        if sys.stdout is None or sys.stdout.closed:
            raise UsageError("standard output is closed: nowhere to write the result")
        code = _COMMANDS[args.command](args)
        sys.stdout.flush()  # a write error (a full disk, a closed pipe) is this run's error
        return code
    except SystemExit as e:  # --help, --version
        return _exit_code(e.code)
    except KeyboardInterrupt:
        print("pdfbench: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. piped into `head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except Exception as e:
        if isinstance(e, _input_errors()):  # the user's input: UsageError, parsing, API checks
            print(f"pdfbench: error: {_one_line(e)}", file=sys.stderr)
            return 2
        if _executor_lost(e) or _planner_fault(e):  # the cluster went away (every finished
            # row is stored), or a user's planner failed: one line, a failure, not bad input
            print(f"pdfbench: error: {_one_line(e)}", file=sys.stderr)
            return 1
        # a bug: one line, unless PDFBENCH_DEBUG asks for the traceback
        if isinstance(e, _Internal):
            e = e.__cause__
        if os.environ.get("PDFBENCH_DEBUG"):
            raise e
        print(
            f"pdfbench: internal error: {type(e).__name__}: {_one_line(e)[:300]} "
            "(set PDFBENCH_DEBUG=1 for the traceback)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
