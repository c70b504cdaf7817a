"""pdfbench: motion planning and control of partially differentially flat systems.

The package is split by job: :mod:`pdfbench.models` (symbolic systems),
:mod:`pdfbench.planning` (the :class:`Plan`, planners, the independent check),
:mod:`pdfbench.control` (FAT control and closed-loop simulation),
:mod:`pdfbench.harness` (sweeps, records, provenance), :mod:`pdfbench.studies`
(the computations behind results/), :mod:`pdfbench.reports` (rendering records into
Markdown and figures) and :mod:`pdfbench.cli`.
"""

# The public names load on first use (PEP 562), so that ``import pdfbench.cli`` (the
# ``pdfbench`` command's entry point) and ``pdfbench --help`` do not import CasADi.
_LAZY = {
    **dict.fromkeys(
        (
            "PLANNERS",
            "Collocation",
            "HermiteSimpson",
            "Method",
            "MultipleShooting",
            "Plan",
            "Problem",
            "ShapeBasis",
            "fast_backend",
            "plan_beta",
            "plan_beta_batch",
            "plan_ocp",
            "plan_transfer",
            "run_planner",
            "solve",
            "verify",
        ),
        ".planning",
    ),
    **dict.fromkeys(("SYSTEMS", "register_planner", "register_system", "verify_plan"), ".plugins"),
}


def __getattr__(name):
    import importlib

    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("pdfbench")
        except PackageNotFoundError:  # running from a source tree that is not installed
            return "0+unknown"
    if name == "models":
        # With the plugins, so that models.make finds registered and installed systems.
        importlib.import_module(".plugins", __name__)
        return importlib.import_module(".models", __name__)
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | {"models"})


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
    from .planning import Plan
    from .reports.animate import animate_plans

    return animate_plans([plans] if isinstance(plans, Plan) else list(plans), path, **options)
