"""Sweeps of the shift 0..20pi and the motion surfaces behind Figs. 4, 5, 8 and 9."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np
import pandas as pd

from ..harness.progress import progress
from ..harness.sweep import DEFAULT_REPEAT, sweep
from ..models import make
from ..planning import run_planner
from .tables import VARIANTS

__all__ = ["CONFIG", "compute", "variant_tag"]

#: The study's configuration.
CONFIG = MappingProxyType(
    {
        "variants": {s: dict(v) for s, v in VARIANTS.items()},
        "planners": ["beta", "ocp"],
        "T": 10.0,
        "shift_max_pi": 20,
        "n_shifts": 41,
        "n_surface": 21,
        "n_t": 101,
        "repeat": dict(DEFAULT_REPEAT),
    }
)


def variant_tag(system: str, variant: str) -> str:
    """File-name tag of a model variant: the system name, plus the variant unless printed.

    Parameters
    ----------
    system : str
        System name.
    variant : str
        Variant name (``"as-printed"``, ``"default"``, ``"shell-hoop kc=5/3"``).

    Returns
    -------
    str
        E.g. ``"ballbot_shell_hoop_kc_5_3"``.
    """
    if variant == "as-printed":
        return system
    slug = "".join(c if c.isalnum() else "_" for c in variant).strip("_")
    while "__" in slug:
        slug = slug.replace("__", "_")
    return f"{system}_{slug}"


def _surfaces(model, tag, variant, planner, shifts, T, n_t) -> pd.DataFrame:
    t = np.linspace(0.0, T, n_t)
    frames = []
    for s in shifts:
        p = run_planner(planner, model, float(s), T)
        x = np.full((n_t, 4), np.nan)
        if p.success and p.trajectory is not None:
            x, _ = p.sample(t)
        frames.append(
            pd.DataFrame(
                {
                    "tag": tag,
                    "system": model.name,
                    "variant": variant,
                    "planner": planner,
                    "shift": float(s),
                    "t": t,
                    "q_f": x[:, 0],
                    "q_b": x[:, 2],
                }
            )
        )
    return pd.concat(frames, ignore_index=True)


def compute(config: Mapping = CONFIG, show_progress: bool = True) -> dict[str, pd.DataFrame]:
    """One sweep record per model variant and one record of all motion surfaces.

    Parameters
    ----------
    config : Mapping, default CONFIG
        The study configuration.
    show_progress : bool, default True
        Progress display on stderr.

    Returns
    -------
    dict[str, pandas.DataFrame]
        ``sweep_<tag>`` (see :func:`~pdfbench.harness.sweep.sweep`, with a ``variant``
        column) and ``surfaces`` (q_f(t) and q_b(t) per variant, planner and shift).
    """
    out, surfaces = {}, []
    jobs = [(s, v, kw) for s, vs in config["variants"].items() for v, kw in vs.items()]
    top = config["shift_max_pi"] * math.pi
    for system, variant, kw in progress(jobs, "planning sweeps", enabled=show_progress):
        model = make(system, **kw)
        tag = variant_tag(system, variant)
        df = sweep(
            model,
            np.linspace(0.0, top, config["n_shifts"]),
            T=config["T"],
            planners=config["planners"],
            repeat=config["repeat"],
            progress=False,
        )
        df.insert(1, "variant", variant)
        out[f"sweep_{tag}"] = df
        for planner in config["planners"]:
            surfaces.append(
                _surfaces(
                    model,
                    tag,
                    variant,
                    planner,
                    np.linspace(0.0, top, config["n_surface"]),
                    config["T"],
                    config["n_t"],
                )
            )
    out["surfaces"] = pd.concat(surfaces, ignore_index=True)
    return out


def recompute(record: str, row: Mapping, config: Mapping) -> dict[str, float]:
    """One stored sweep row's cost, computed again (surfaces are not sampled).

    Parameters
    ----------
    record : str
        Record name (``sweep_<tag>``; other records give an empty dict).
    row : Mapping
        The stored row (``system``, ``params``, ``planner``, ``shift``, ``T``).
    config : Mapping
        The study's recorded configuration.

    Returns
    -------
    dict[str, float]
        ``{"J": ...}`` for a sweep row, else empty.
    """
    if not record.startswith("sweep_"):
        return {}
    model = make(row["system"], **json.loads(row["params"]))
    plan = run_planner(row["planner"], model, float(row["shift"]), float(row["T"]))
    return {"J": plan.J}
