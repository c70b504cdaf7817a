"""Studies over the parameter space, described by a TOML file.

A study file names a system and a kind of case, and the axes it varies::

    [study]
    name = "space_gap"          # record name (default: the file's stem)
    kind = "planning"           # or "control"
    system = "cartpole"

    [grid]                      # every combination of these values
    params.l = [0.05, 0.1, 0.2]
    T = [10.0]
    shift = "0:20pi:11"         # START:STOP:COUNT, or a list of numbers / "6pi"
    planners = ["beta", "optimum"]

    [sample]                    # n seeded random points, crossed with the grid
    n = 60
    seed = 1
    mass_factor = { uniform = [0.7, 1.3] }
    friction = { uniform = [[0.0, 0.0], [0.5, 0.005]] }
    disturbance = [-0.5, 0.5]   # a list: one of these values

In ``[grid]`` a list is the axis's values and a single value is fixed; a vector axis
(``friction`` = (b_f, b_b), ``x0``) takes one vector or a list of vectors. In
``[sample]`` ``{ uniform = [lo, hi] }`` draws uniformly (bounds may be vectors),
``{ normal = [mean, std] }`` from a normal distribution, a list draws one of its values
and a single value is fixed; draws come from ``numpy.random.default_rng(seed)`` in the
order of the axes' names. A drawn value outside what the file could hold (a negative
mass, ``T <= 0``, a negative friction) is that case's failure (status ``"invalid"``, the
reason in its message) where the case uses the axis; the study goes on. A ``params.NAME``
the system lacks is the file's error.

Planning axes: ``params.NAME`` (model parameters), ``T``, ``shift``, ``planners`` (a
registered planner, or ``"optimum"``: the OCP's extrapolated optimum,
:func:`~pdfbench.planning.converged_cost`); ``[study]`` may set ``qb_bound``.
Control axes: ``params.NAME``, ``mass_factor`` (multiplies the plant's ``mass_param``,
default ``"mp"``), ``friction``, ``disturbance``, ``x0``, ``adaptation`` (FAT with
``gamma``, or gamma = 0), and ``shift`` / ``T`` for tracking a Beta plan of that shift
(then ``t_end = T + settle_s``); ``[study]`` may set ``K``, ``gamma``, ``settle_s``,
``t_end`` and ``mass_param``.

Each case is one row. Its key is the store's hash of its whole configuration
(:func:`~pdfbench.harness.store.case_key`), so a study resumed, enlarged or run on
another executor computes only the cases missing from the store. A case's measured
values are kept in the store's columns where they mean the same (``success``, ``J``,
``residual_norm``, ...) and in full, as JSON, in its ``params`` column.
"""

from __future__ import annotations

import concurrent.futures as cf
import functools
import json
import math
import os
import re
import time
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from itertools import product
from pathlib import Path

import numpy as np
import pandas as pd

from ..control import TOL, fat_controller, simulate
from ..harness.engine import InterruptFlag, compute_cases, run_chunk, slots, user_interrupt
from ..harness.executors import CaseTimeout, check_timeout
from ..harness.executors import executor as make_executor
from ..harness.progress import counter
from ..harness.store import MEASURED, Store, case_key, case_version, is_retried
from ..harness.sweep import planner_options
from ..models import make
from ..parsing import parse_shift, parse_shifts
from ..planning import PLANNERS, converged_optimum, plan_beta, run_planner
from ..planning.limits import MAX_SHIFT, T_RANGE
from ..planning.registry import (
    error_message,
    planner_code,
    planner_exit_message,
    system_code,
)
from ..plugins import SYSTEMS
from ..validation import InputError, lookup
from .control import CONTROL_DEFAULTS, end_facts

__all__ = [
    "STUDY_DIR",
    "FILES",
    "OPTIMUM",
    "load_study",
    "expand",
    "run_case",
    "run",
    "compute",
    "config_of",
]

#: The shipped study files (package data, so an installed pdfbench has them too).
STUDY_DIR = Path(__file__).resolve().parent / "files"

#: Registered study name -> shipped file.
FILES = {
    "space_gap": STUDY_DIR / "gap_over_l_and_shift.toml",
    "space_tracking": STUDY_DIR / "tracking_under_mismatch.toml",
    "space_random": STUDY_DIR / "random_ballbot_parameters.toml",
}

#: Pseudo-planner of a planning study: the OCP's extrapolated (converged) optimum.
OPTIMUM = "optimum"
#: Relative gaps (J / J_opt - 1) closer than this are not told apart: the accuracy the
#: converged optimum and the OCP are held to (1e-9 relative in J, results/performance.md).
#: Recorded in a planning study's configuration, for its report.
GAP_RESOLUTION = 1e-9

_KINDS = ("planning", "control")
_AXES = {
    "planning": ("T", "shift", "planners"),
    "control": ("mass_factor", "friction", "disturbance", "x0", "adaptation", "shift", "T"),
}
_VECTORS = {"friction": 2, "x0": 4}
_STUDY_KEYS = {
    "planning": {"name", "kind", "system", "qb_bound"},
    "control": {"name", "kind", "system", "K", "gamma", "settle_s", "t_end", "mass_param"},
}
_DIGITS = 12  # values equal to this many significant digits are the same case
_PER_WORKER = 4  # cases in flight per worker: keeps workers busy between commits


def _round(v: float) -> float:
    return float(f"{float(v):.{_DIGITS}g}") + 0.0


def _number(v, where: str) -> float:
    if isinstance(v, bool):
        raise InputError(f"{where}: expected a number, got {v!r}")
    if isinstance(v, str):
        return parse_shift(v)
    if isinstance(v, (int, float)) and math.isfinite(v):
        return float(v)
    raise InputError(f"{where}: expected a finite number, got {v!r}")


def _value(axis: str, v, where: str):
    """One value of an axis, checked and normalised."""
    if axis == "planners":
        if not isinstance(v, str):
            raise InputError(f"{where}: a planner is a name, got {v!r}")
        if v != OPTIMUM:
            lookup({**PLANNERS, OPTIMUM: None}, v, "planner")
        return v
    if axis == "adaptation":
        if not isinstance(v, bool):
            raise InputError(f"{where}: adaptation is true or false, got {v!r}")
        return v
    if axis in _VECTORS:
        n = _VECTORS[axis]
        if not isinstance(v, list) or len(v) != n:
            raise InputError(f"{where}: expected {n} numbers, got {v!r}")
        out = [_round(_number(x, where)) for x in v]
        if axis == "friction" and min(out) < 0:
            raise InputError(f"{where}: friction must be non-negative, got {v!r}")
        return out
    x = _round(_number(v, where))
    lo, hi = _RANGES.get(axis, (-math.inf, math.inf))
    if not lo <= x <= hi or (axis in _POSITIVE and x <= 0):
        raise InputError(f"{where}: {axis} = {x:g} is outside {_range_text(axis, lo, hi)}")
    return x


#: Ranges of the scalar axes and [study] options, checked before anything is computed.
_RANGES = {
    "T": T_RANGE,
    "shift": (-MAX_SHIFT, MAX_SHIFT),
    "mass_factor": (0.0, 1e6),
    "disturbance": (-1e12, 1e12),
    "qb_bound": (0.0, math.inf),
    "t_end": (0.0, 1e6),
    "gamma": (0.0, 1e12),
    "settle_s": (0.0, 1e6),
}
#: Of those, the ones that must be strictly positive.
_POSITIVE = frozenset({"T", "mass_factor", "qb_bound", "t_end"})

#: A study's name becomes file names: a plain identifier, never a path.
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_-]{0,99}")


def _range_text(axis: str, lo: float, hi: float) -> str:
    left = "(" if axis in _POSITIVE else "["
    return f"{left}{lo:g}, {hi:g}]"


def _option(study: Mapping, key: str, default) -> float:
    """A numeric [study] option, checked against its range."""
    return _value(key, study.get(key, default), f"[study] {key}")


def _grid_values(axis: str, v, where: str) -> list:
    if axis == "shift" and isinstance(v, str) and ":" in v:
        return [_value(axis, float(s), where) for s in parse_shifts(v)]
    if axis in _VECTORS:
        single = isinstance(v, list) and not any(isinstance(x, list) for x in v)
        vals = [v] if single else v
    else:
        vals = v if isinstance(v, list) else [v]
    if not isinstance(vals, list) or not vals:
        raise InputError(f"{where}: needs at least one value")
    return [_value(axis, x, where) for x in vals]


def _distribution(axis: str, v, where: str) -> dict:
    if isinstance(v, dict) and set(v) == {"normal"}:
        return _normal(axis, v["normal"], where)
    if isinstance(v, dict):
        if set(v) != {"uniform"}:
            raise InputError(
                f"{where}: a distribution is {{ uniform = [lo, hi] }} or "
                f"{{ normal = [mean, std] }}, got {v!r}"
            )
        b = v["uniform"]
        if not isinstance(b, list) or len(b) != 2:
            raise InputError(f"{where}: uniform needs [lo, hi], got {b!r}")
        if axis in ("planners", "adaptation"):
            raise InputError(f"{where}: {axis} cannot be drawn uniformly; give a list")
        lo, hi = (_value(axis, x, where) for x in b)
        if np.any(np.asarray(lo) > np.asarray(hi)):
            raise InputError(f"{where}: uniform needs lo <= hi, got {b!r}")
        return {"uniform": [lo, hi]}
    return {"choice": _grid_values(axis, v, where)}


def _normal(axis: str, b, where: str) -> dict:
    if not isinstance(b, list) or len(b) != 2:
        raise InputError(f"{where}: normal needs [mean, std], got {b!r}")
    if axis in ("planners", "adaptation"):
        raise InputError(f"{where}: {axis} cannot be drawn from a normal; give a list")
    mean = _value(axis, b[0], where)
    # the spread is not a value of the axis: only finite and >= 0 (0 draws the mean)
    spread = b[1] if isinstance(b[1], list) else [b[1]]
    std = [_round(_number(x, where)) for x in spread]
    std = std if isinstance(b[1], list) else std[0]
    if not np.all(np.isfinite(std)) or np.any(np.asarray(std) < 0):
        raise InputError(f"{where}: normal needs a finite std >= 0, got {b!r}")
    if np.shape(std) != np.shape(mean):
        raise InputError(f"{where}: normal needs a std of the mean's shape, got {b!r}")
    return {"normal": [mean, std]}


def _axis_name(kind: str, name: str, where: str) -> None:
    if name not in _AXES[kind]:
        known = ", ".join(["params.NAME", *_AXES[kind]])
        raise InputError(f"{where}: unknown {kind} axis {name!r} (known: {known})")


def _axes(table: Mapping, kind: str, section: str, parse: Callable) -> dict:
    out = {}
    for name, v in table.items():
        if section == "sample" and name in ("n", "seed"):
            continue
        if name == "params":
            if not isinstance(v, dict):
                raise InputError(f"[{section}] params must be a table (params.l = [...])")
            for p, pv in v.items():
                out[f"params.{p}"] = parse("params", pv, f"[{section}] params.{p}")
            continue
        _axis_name(kind, name, f"[{section}]")
        out[name] = parse(name, v, f"[{section}] {name}")
    return out


def config_of(data: Mapping, name: str) -> dict:
    """A study's configuration from the tables of its TOML file, checked.

    Parameters
    ----------
    data : Mapping
        The parsed file (``[study]``, ``[grid]`` and/or ``[sample]``).
    name : str
        Name to use when ``[study]`` has none.

    Returns
    -------
    dict
        JSON-compatible: ``name``, ``kind``, ``system``, the ``[study]`` options,
        ``grid`` (axis -> list of values) and ``sample`` (``n``, ``seed``, axis ->
        ``{"uniform": [lo, hi]}`` or ``{"choice": [...]}``).

    Raises
    ------
    InputError
        Anything missing, unknown or malformed (one line).
    """
    extra = set(data) - {"study", "grid", "sample"}
    if extra:
        raise InputError(f"unknown table [{sorted(extra)[0]}] (known: study, grid, sample)")
    study = data.get("study")
    if not isinstance(study, dict):
        raise InputError("a study file needs a [study] table with kind and system")
    kind = study.get("kind")
    if kind not in _KINDS:
        raise InputError(f"[study] kind must be 'planning' or 'control', got {kind!r}")
    unknown = set(study) - _STUDY_KEYS[kind]
    if unknown:
        known = ", ".join(sorted(_STUDY_KEYS[kind]))
        raise InputError(f"[study] unknown key {sorted(unknown)[0]!r} (known: {known})")
    system = study.get("system")
    if isinstance(system, str) and ":" in system:
        raise InputError(
            f"[study] system {system!r}: a study's workers build its system by name, so a "
            "study names a registered one; install FILE.py's factory as a plugin (entry "
            "point group 'pdfbench.systems', see the own-system tutorial)"
        )
    lookup(SYSTEMS, system, "system")
    cfg = {"name": study.get("name", name), "kind": kind, "system": system}
    if not isinstance(cfg["name"], str) or not _NAME.fullmatch(cfg["name"]):
        raise InputError(
            f"[study] name must be a plain name of letters, digits, '_' and '-' (it names "
            f"files), got {cfg['name']!r}"
        )
    if kind == "planning":
        qb = study.get("qb_bound")
        cfg["qb_bound"] = None if qb is None else _option(study, "qb_bound", None)
        cfg["gap_resolution"] = GAP_RESOLUTION
    else:
        K, x0, t_end = CONTROL_DEFAULTS.get(system, ((5.0,) * 4, (0.0,) * 4, 15.0))
        cfg["K"] = _value("x0", study.get("K", list(K)), "[study] K")
        if min(cfg["K"]) <= 0:
            raise InputError(f"[study] K must hold positive numbers, got {cfg['K']!r}")
        cfg["gamma"] = _option(study, "gamma", 1.0)
        cfg["settle_s"] = _option(study, "settle_s", 5.0)
        cfg["t_end"] = _option(study, "t_end", t_end)
        cfg["mass_param"] = str(study.get("mass_param", "mp"))
        cfg["default_x0"] = list(x0)
        cfg["converged_tol"] = list(TOL)
    grid, sample = data.get("grid", {}), data.get("sample", {})
    if not isinstance(grid, dict) or not isinstance(sample, dict):
        raise InputError("[grid] and [sample] must be tables")
    cfg["grid"] = _axes(grid, kind, "grid", _grid_values)
    cfg["sample"] = {}
    if sample:
        n, seed = sample.get("n"), sample.get("seed")
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 100_000:
            raise InputError(f"[sample] n must be an integer in 1..100000, got {n!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise InputError(f"[sample] seed must be a non-negative integer, got {seed!r}")
        cfg["sample"] = {"n": n, "seed": seed, **_axes(sample, kind, "sample", _distribution)}
    both = set(cfg["grid"]) & set(cfg["sample"])
    if both:
        raise InputError(f"axis {sorted(both)[0]!r} is in both [grid] and [sample]")
    _check_param_names(cfg)
    _check_written_params(cfg)
    axes = {*cfg["grid"], *cfg["sample"]}
    if kind == "planning" and "planners" not in axes:
        raise InputError("a planning study needs planners (e.g. planners = ['beta'])")
    if kind == "control" and "T" in axes and "shift" not in axes:
        raise InputError(
            "a control study's T is the duration of the plan it tracks: give a shift axis "
            "too, or set [study] t_end for regulation"
        )
    if kind == "planning" and cfg["qb_bound"] is not None and OPTIMUM in _planners_of(cfg):
        raise InputError(
            f"[study] qb_bound: planner {OPTIMUM!r} is the unbounded converged optimum and "
            "takes no bound; drop it from planners or drop qb_bound"
        )
    if kind == "planning" and "shift" not in {*cfg["grid"], *cfg["sample"]}:
        raise InputError("a planning study needs shift (e.g. shift = '0:20pi:11')")
    return cfg


def _planners_of(cfg: Mapping) -> list:
    """Every planner a planning study names, in [grid] or drawn in [sample]."""
    grid, drawn = cfg["grid"].get("planners", []), cfg["sample"].get("planners", {})
    return [*grid, *drawn.get("choice", [])]


def _check_param_names(cfg: Mapping) -> None:
    """Refuse a ``params.NAME`` axis the system has no parameter of: a typo in the file,
    not a value drawn out of range (which fails its cases only)."""
    known = _model(cfg["system"], {}).params
    for section in ("grid", "sample"):
        for axis in cfg[section]:
            name = axis.split(".", 1)[1] if axis.startswith("params.") else None
            if name is not None and name not in known:
                raise InputError(
                    f"[{section}] params.{name}: unknown parameter {name!r} for "
                    f"{cfg['system']} (known: {', '.join(known)})"
                )


def _check_written_params(cfg: Mapping) -> None:
    """Refuse a combination of written ``params.NAME`` values the system does not accept
    (the file's error, named as such), before any case runs; drawn values fail their own
    cases only."""
    axes = [a for a in cfg["grid"] if a.startswith("params.")]
    for values in product(*(cfg["grid"][a] for a in axes)):
        written = {a.split(".", 1)[1]: v for a, v in zip(axes, values, strict=True)}
        try:
            _model(cfg["system"], written)
        except InputError as e:
            shown = ", ".join(f"params.{k} = {v:g}" for k, v in written.items())
            raise InputError(f"[grid] {shown}: {e}") from None


def _out_of_range(point: Mapping, drawn: frozenset, config: Mapping) -> str | None:
    """Why a drawn axis the case uses (T, shift, friction, ...) is outside what a value
    written in the file may be (:func:`_value`), or None. The model parameters are the
    model's to check (:func:`_case_config`)."""
    for axis in sorted(drawn):
        if axis.startswith("params.") or axis not in config or config[axis] != point[axis]:
            continue  # a model parameter, or an axis this kind of case does not use
        try:
            _value(axis, point[axis], f"invalid drawn {axis}")
        except InputError as e:
            return str(e)
    return None


def load_study(path: str | os.PathLike) -> dict:
    """Read and check a study file.

    Parameters
    ----------
    path : path
        A TOML file (see the module's documentation).

    Returns
    -------
    dict
        :func:`config_of` of its tables, named after the file's stem by default.

    Raises
    ------
    InputError
        A missing or unreadable file, bad TOML, or a bad study (one line, naming the file).
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{p}: no such study file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{p}: cannot read: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{p}: not valid TOML: {e}") from None
    try:
        return config_of(data, p.stem)
    except InputError as e:
        raise InputError(f"{p}: {e}") from None


@dataclass(frozen=True)
class _Case:
    key: str
    config: dict  # hashed: the whole configuration of the case
    tags: dict  # recorded beside it, not hashed (the sample point's index)


def _draw(rng: np.random.Generator, dist: dict):
    if "uniform" in dist or "normal" in dist:
        a, b = (np.asarray(x, dtype=float) for x in dist.get("uniform") or dist["normal"])
        v = rng.uniform(a, b) if "uniform" in dist else rng.normal(a, b)
        return [_round(x) for x in np.atleast_1d(v)] if np.ndim(v) else _round(v)
    values = dist["choice"]
    return values[int(rng.integers(len(values)))]


def _points(cfg: Mapping) -> list[tuple[dict, dict]]:
    """(axis values, tags) of every case: the grid crossed with the sample points."""
    grid = cfg["grid"]
    names = list(grid)
    combos = [dict(zip(names, vals, strict=True)) for vals in product(*grid.values())]
    sample = cfg["sample"]
    if not sample:
        return [(c, {}) for c in combos]
    rng = np.random.default_rng(sample["seed"])
    axes = sorted(k for k in sample if k not in ("n", "seed"))
    drawn = [{a: _draw(rng, sample[a]) for a in axes} for _ in range(sample["n"])]
    return [({**d, **c}, {"sample": i}) for i, d in enumerate(drawn) for c in combos]


def _model(system: str, params: Mapping):
    return _model_of(system, tuple(sorted(params.items())))


@functools.lru_cache(maxsize=256)
def _model_of(system: str, params: tuple):
    # A model is a binding of its system's shared functions (microseconds, a few kB), so
    # a worker keeps only the recent ones: memory stays flat over any number of samples.
    return make(system, **dict(params))


@functools.lru_cache(maxsize=64)
def _options(planner: str, qb_bound) -> dict:
    # the options of a planner's signature, read once per expansion rather than per case
    return planner_options(planner, qb_bound)


def _case_config(cfg: Mapping, point: Mapping, drawn: frozenset = frozenset()) -> dict:
    overrides = {k.split(".", 1)[1]: v for k, v in point.items() if k.startswith("params.")}
    try:
        model = _model(cfg["system"], overrides)
    except InputError as e:
        # a value written in the file is the study's error (its combinations were checked
        # at load, _check_written_params); beside a drawn one, the case's failure
        if not any(f"params.{k}" in drawn for k in overrides):
            raise
        config = _case_config(cfg, {k: v for k, v in point.items() if not k.startswith("params.")})
        config["params"] = {**config["params"], **{k: float(v) for k, v in overrides.items()}}
        return {**config, "invalid": f"invalid parameters: {e}"}
    params = {k: float(v) for k, v in model.params.items()}
    if cfg["kind"] == "planning":
        planner = point["planners"]
        opts = {} if planner == OPTIMUM else dict(_options(planner, cfg["qb_bound"]))
        return {
            "space": "planning",
            "system": cfg["system"],
            "params": params,
            "planner": planner,
            "options": opts,
            "T": point.get("T", 10.0),
            "shift": point["shift"],
            "version": case_version(),
            "code": {
                "planner": "" if planner == OPTIMUM else planner_code(planner),
                "system": system_code(model),
            },
        }
    adapt = point.get("adaptation", True)
    tracking = "shift" in point
    T = point.get("T", 10.0)
    if cfg["mass_param"] not in params:
        raise InputError(f"[study] mass_param {cfg['mass_param']!r} is not a parameter")
    return {
        "space": "control",
        "system": cfg["system"],
        "params": params,
        "planner": "FAT" if adapt else "adaptation off",
        "adaptation": adapt,
        "gamma": cfg["gamma"] if adapt else 0.0,
        "K": cfg["K"],
        "tracking": tracking,
        "shift": point.get("shift", 0.0),
        "T": T if tracking else cfg["t_end"],
        "t_end": _round(T + cfg["settle_s"]) if tracking else cfg["t_end"],
        "x0": point.get("x0", [0.0] * 4 if tracking else cfg["default_x0"]),
        "mass_param": cfg["mass_param"],
        "mass_factor": point.get("mass_factor", 1.0),
        "friction": point.get("friction", [0.0, 0.0]),
        "disturbance": point.get("disturbance", 0.0),
        "version": case_version(),
        "code": {"system": system_code(model)},
    }


def expand(cfg: Mapping) -> list[_Case]:
    """Every case of a study, in a fixed order (repeated configurations once).

    Parameters
    ----------
    cfg : Mapping
        A study's configuration (:func:`load_study`).

    Returns
    -------
    list
        Cases with ``key``, ``config`` (the hashed configuration) and ``tags``.
    """
    cases, seen = [], set()
    drawn = frozenset(cfg["sample"]) - {"n", "seed"}
    _options.cache_clear()  # a planner registered since the last expansion is read again
    for point, tags in _points(cfg):
        config = _case_config(cfg, point, drawn if "sample" in tags else frozenset())
        why = _out_of_range(point, drawn, config) if "sample" in tags else None
        if why and "invalid" not in config:  # a drawn value the planners would refuse
            config["invalid"] = why
        key = case_key(config)
        if key not in seen:
            seen.add(key)
            cases.append(_Case(key, config, tags))
    return cases


def _planning_case(c: Mapping) -> dict:
    model = _model(c["system"], c["params"])
    if c["planner"] == OPTIMUM:
        # the solves' own time: a worker's first optimum also builds both solvers (~25 s)
        J, ok, seconds = converged_optimum(model, c["shift"], c["T"])
        return {
            "success": bool(ok),
            "message": "converged optimum (Richardson N = 200, 400)",
            "status": "ok" if ok else "failed",
            "J": float(J),
            "solve_time_s": seconds,
        }
    plan = run_planner(c["planner"], model, c["shift"], c["T"], qb_bound=c["options"]["qb_bound"])
    return {
        "success": bool(plan.success),
        "message": plan.message,
        "status": plan.status,
        "J": float(plan.J),
        "solve_time_s": float(plan.solve_time_s),
        "iterations": float(plan.iterations),
        "residual_norm": float(plan.residual_norm),
        "qb_peak": float(plan.qb_peak),
        "input_peak": float(plan.input_peak),
    }


def _control_case(c: Mapping) -> dict:
    model = _model(c["system"], c["params"])
    plant = model.with_params(**{c["mass_param"]: c["mass_factor"] * c["params"][c["mass_param"]]})
    t0 = time.perf_counter()
    ref = plan_beta(model, c["shift"], c["T"]) if c["tracking"] else None
    if ref is not None and not ref.success:
        return {"success": False, "message": f"cannot track: {ref.message}", "status": "error"}
    ctrl = fat_controller(model, c["K"], t_scale=c["t_end"], gamma=c["gamma"])
    res = simulate(
        model,
        ctrl,
        c["x0"],
        c["t_end"],
        plant=plant,
        friction=tuple(c["friction"]),
        disturbance=c["disturbance"],
        reference=ref,
        tol=TOL,
    )
    return {
        "success": bool(res.success),
        "message": res.message,
        "status": "converged" if res.converged else "not converged",
        "converged": bool(res.converged),
        **end_facts(res, c["t_end"]),
        "final_norm": float(res.final_norm),
        "residual_norm": float(res.final_norm),
        "input_peak": float(res.peak_input),
        "dhat_peak": float(res.dhat_peak),
        "solve_time_s": time.perf_counter() - t0,
    }


def run_case(config: Mapping) -> dict:
    """Compute one case: a pure function of its configuration (safe on any worker).

    Parameters
    ----------
    config : Mapping
        A case's configuration (:func:`expand`); the model is rebuilt from its system
        and parameters.

    Returns
    -------
    dict
        The measured values (``success``, ``message``, ``status``, and ``J`` for
        planning or ``converged``, ``final_norm`` for control). An exception, a
        ``sys.exit`` or a KeyboardInterrupt that is not the user's Ctrl-C becomes a
        failed case (status ``"error"``) whose message names it.
    """
    if "invalid" in config:
        return {"success": False, "message": config["invalid"], "status": "invalid"}
    try:
        if config["space"] == "planning":
            return _planning_case(config)
        return _control_case(config)
    except Exception as e:  # noqa: BLE001 - a study never stops on one case
        message = error_message(e)
    except SystemExit as e:  # a planner's exit is not the program's
        message = planner_exit_message(e)
    except KeyboardInterrupt:
        if user_interrupt():
            raise
        message = "planner raised KeyboardInterrupt"
    return {"success": False, "message": message, "status": "error"}


def _failure(case: _Case, e) -> dict:
    """The measured values of a case that timed out or whose process died."""
    if isinstance(e, CaseTimeout):
        return {"success": False, "message": str(e), "status": "timeout"}
    c = case.config
    where = f"planner {c['planner']} at shift {c['shift']:g}"
    return {"success": False, "message": f"{e} while computing {where}", "status": "crashed"}


def _store_row(measured: Mapping) -> dict:
    row = {k: measured.get(k, math.nan) for k in MEASURED if k != "params"}
    row["repeat"] = 1
    row["params"] = json.dumps(dict(measured), sort_keys=True)  # every measured value
    return row


def _record(case: _Case, measured: Mapping) -> dict:
    c = case.config
    row = {**case.tags, "system": c["system"], "planner": c["planner"]}
    for k, v in c["params"].items():
        row[f"params.{k}"] = v
    if c["space"] == "planning":
        row.update(T=c["T"], shift=c["shift"])
        cols = ("success", "status", "J", "solve_time_s", "residual_norm", "message")
    else:
        row.update(
            adaptation=c["adaptation"],
            tracking=c["tracking"],
            shift=c["shift"],
            T=c["T"],
            t_end=c["t_end"],
            x0=",".join(format(v, "g") for v in c["x0"]),
            mass_factor=c["mass_factor"],
            friction_f=c["friction"][0],
            friction_b=c["friction"][1],
            disturbance=c["disturbance"],
        )
        # The final time and per-state errors: the report recomputes convergence from them.
        cols = ("success", "converged", "t_final", *(f"error_{j}" for j in range(len(TOL))))
        cols += ("final_norm", "input_peak", "dhat_peak", "solve_time_s", "message")
    for k in cols:
        row[k] = measured.get(k, math.nan)
    return row


def run(
    cfg: Mapping,
    *,
    store: str | os.PathLike = ":memory:",
    workers: int = 1,
    scheduler: str | os.PathLike | None = None,
    executor: cf.Executor | None = None,
    resume: bool = True,
    progress: bool = True,
    on_result: Callable[[int], None] | None = None,
    timeout: float | None = None,
    retry_failed: bool = False,
) -> pd.DataFrame:
    """Run a study through a store: claim each missing case, compute it, commit it.

    Parameters
    ----------
    cfg : Mapping
        The study (:func:`load_study`).
    store : path, default ":memory:"
        The store file (shared with sweeps; created if missing).
    workers : int, default 1
        Local processes (1: this process). Ignored with ``scheduler`` or ``executor``.
    scheduler : str or path, optional
        A Dask scheduler address or scheduler file
        (:func:`~pdfbench.harness.executors.executor`).
    executor : concurrent.futures.Executor, optional
        Use this executor (left running) instead of making one.
    resume : bool, default True
        Keep the cases already stored and compute only the missing ones (failed rows
        too: see ``retry_failed``); False computes every case again.
    progress : bool, default True
        Show progress on stderr.
    on_result : callable, optional
        Called with the number of cases computed so far after each one is committed
        (an exception it raises stops the study, e.g. a KeyboardInterrupt).
    timeout : float, optional
        Seconds each case may run; a case past it is killed and stored as failed
        (status ``"timeout"``, message ``"timed out after S s"``). With a limit no case
        runs in this process: ``workers=1`` uses one spawned worker process
        (:class:`~pdfbench.harness.executors.IsolatedPool`), Dask a child process of
        its worker per case. Not with ``executor`` (give it its own limit).
    retry_failed : bool, default False
        Compute again the stored cases whose status is an error, a timeout or a crash
        (:data:`~pdfbench.harness.store.FAILED_STATUSES`).

    Returns
    -------
    pandas.DataFrame
        One row per case, in the order of :func:`expand`: its tags, configuration and
        measured columns. ``attrs["computed"]`` counts the cases this call computed. A
        case whose worker process died is a failed row, status ``"crashed"``, message
        ``"worker died: SIGSEGV while computing planner P at shift S"``; the pool
        replaces the process and the other cases go on.

    Raises
    ------
    InputError
        A bad study, store or executor (one line).
    KeyboardInterrupt
        Interrupted: the finished cases stay in the store, the others are released.
    ExecutorLost
        The Dask scheduler was lost (one line); the finished cases stay in the store.
    """
    timeout = check_timeout(timeout)
    if timeout is not None and executor is not None:
        raise InputError(
            "timeout applies to the executor the study makes; give your executor its own "
            "(pdfbench.harness.executors.executor(..., timeout=...))"
        )
    cases = expand(cfg)
    own = executor is None
    with Store(store) as st:
        fresh_after = None if resume else time.time()
        retry_before = time.time() if retry_failed else None
        have = st.results(c.key for c in cases)
        todo = [c for c in cases if not _fresh(have.get(c.key), fresh_after, retry_before)]
        computed = 0
        if todo:
            ex = make_executor(workers, scheduler, timeout=timeout) if own else executor
            bar = counter(len(todo), f"study {cfg['name']}", enabled=progress)
            try:
                with InterruptFlag() as stop:
                    computed = compute_cases(
                        st,
                        ex,
                        todo,
                        submit=_submit,
                        submit_many=_submit_many,
                        commit=lambda c, r: st.finish(c.key, c.config, _store_row(r), None),
                        fresh_after=fresh_after,
                        in_flight=slots(ex, _PER_WORKER),
                        bar=bar,
                        stop=stop,
                        on_result=on_result,
                        on_failure=_failure,
                        retry_before=retry_before,
                    )
            finally:
                bar.close()
                if own:
                    ex.shutdown(wait=False, cancel_futures=True)
        results = st.results(c.key for c in cases)
    rows = []
    for c in cases:
        r = results.get(c.key)
        if r is None:
            raise RuntimeError(f"case {c.key[:12]} is missing from the store")
        rows.append(_record(c, json.loads(r["params"])))
    df = pd.DataFrame(rows)
    df.attrs["computed"] = computed
    return df


def _fresh(result, fresh_after, retry_before=None) -> bool:
    if result is None or is_retried(result["status"], result["finished_at"], retry_before):
        return False
    return fresh_after is None or result["finished_at"] >= fresh_after


def _submit(ex: cf.Executor, c: _Case) -> cf.Future:
    return ex.submit(run_case, c.config)


def _submit_many(ex: cf.Executor, cases: list[_Case]) -> cf.Future:
    return ex.submit(run_chunk, run_case, [c.config for c in cases])


def compute(config: Mapping, show_progress: bool = True) -> dict[str, pd.DataFrame]:
    """The pipeline's entry point: run a study in memory on this machine's cores.

    Parameters
    ----------
    config : Mapping
        A study's configuration (:func:`load_study`).
    show_progress : bool, default True
        Progress on stderr.

    Returns
    -------
    dict[str, pandas.DataFrame]
        ``{config["name"]: one row per case}``.
    """
    workers = max(1, os.cpu_count() or 1)
    df = run(config, workers=workers, progress=show_progress)
    return {config["name"]: df}
