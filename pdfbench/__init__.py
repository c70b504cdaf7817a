"""pdfbench: motion planning and control of partially differentially flat systems.

The package is split by job: :mod:`pdfbench.models` (symbolic systems),
:mod:`pdfbench.planning` (the :class:`Plan`, planners, the independent check),
:mod:`pdfbench.control` (FAT control and closed-loop simulation),
:mod:`pdfbench.harness` (sweeps, records, provenance), :mod:`pdfbench.studies`
(the computations behind results/), :mod:`pdfbench.reports` (rendering records into
Markdown and figures) and :mod:`pdfbench.cli`.
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

from . import models
from .planning import (
    PLANNERS,
    Collocation,
    HermiteSimpson,
    Method,
    MultipleShooting,
    Plan,
    Problem,
    ShapeBasis,
    fast_backend,
    plan_beta,
    plan_beta_batch,
    plan_ocp,
    plan_transfer,
    run_planner,
    solve,
    verify,
)
from .plugins import SYSTEMS, register_planner, register_system, verify_plan

__all__ = [
    "models",
    "Problem",
    "Method",
    "solve",
    "verify",
    "ShapeBasis",
    "Collocation",
    "MultipleShooting",
    "HermiteSimpson",
    "plan_beta",
    "plan_beta_batch",
    "fast_backend",
    "plan_ocp",
    "plan_transfer",
    "run_planner",
    "Plan",
    "PLANNERS",
    "SYSTEMS",
    "register_planner",
    "register_system",
    "verify_plan",
]

try:
    __version__ = _version("pdfbench")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"
