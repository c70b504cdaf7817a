"""Registry of planners: every entry takes ``(model, shift, T, **options)`` and returns a Plan."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType

from .beta import plan_beta
from .models import PDFModel
from .ocp import plan_ocp
from .plan import Plan

__all__ = ["PLANNERS", "run_planner"]

#: Planner name -> planning function.
PLANNERS: Mapping[str, Callable[..., Plan]] = MappingProxyType({"beta": plan_beta, "ocp": plan_ocp})


def run_planner(
    name: str,
    model: PDFModel,
    shift: float,
    T: float,
    *,
    qb_bound: float | None = None,
    verbose: bool = False,
) -> Plan:
    """Run a registered planner with the options every planner shares.

    Raises
    ------
    ValueError
        Unknown planner name, or bad arguments.
    """
    try:
        fn = PLANNERS[name]
    except KeyError:
        raise ValueError(f"unknown planner {name!r} (known: {', '.join(PLANNERS)})") from None
    opts = {"qb_bound": qb_bound}
    if name != "beta":
        opts["verbose"] = verbose
    return fn(model, shift, T, **opts)
