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
    "animate",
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


def animate(plans, path, **options):
    """Draw systems moving along plans, side by side, to a file.

    A thin wrapper of :func:`pdfbench.reports.animate.animate_plans`, which see. It lives
    here, above every layer, so that a :class:`Plan` never imports the report code.

    Parameters
    ----------
    plans : Plan or sequence of Plan
        One plan, or several drawn beside each other (e.g. the Beta and the OCP plan).
    path : str or os.PathLike
        ``.gif`` (Pillow), ``.mp4`` (needs ffmpeg) or, with ``still=t``, ``.png``.
    **options
        ``geometry``, ``fps``, ``frames``, ``dpi``, ``still`` of ``animate_plans``.

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    InputError
        As ``animate_plans`` (a plan without a trajectory, a bad path or option).
    """
    # On demand: the drawing code pulls in matplotlib (~0.45 s) that planning never needs.
    from .reports.animate import animate_plans

    return animate_plans([plans] if isinstance(plans, Plan) else list(plans), path, **options)


try:
    __version__ = _version("pdfbench")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"
