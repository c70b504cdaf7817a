"""Reports: pure functions that render records into Markdown and figures.

Each Markdown report is a function of record sets only; :data:`REPORTS` says which record
sets each needs, :data:`FIGURES` which figure writer draws from which record set.
"""

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

from . import (
    control,
    figures,
    known_answers,
    ocp,
    pareto,
    performance,
    remedies,
    reproduction,
    scaling,
    space,
    tables,
)

__all__ = ["Report", "REPORTS", "FIGURES"]


@dataclass(frozen=True)
class Report:
    """A registered Markdown report.

    Attributes
    ----------
    needs : tuple of str
        Record sets (study names) it is rendered from.
    render : callable
        ``render(records)`` -> {file name: Markdown}; ``records`` is one RecordSet when
        ``needs`` has one entry, else a mapping study -> RecordSet.
    """

    needs: tuple[str, ...]
    render: Callable


#: Report name -> how it is rendered.
REPORTS: Mapping[str, Report] = MappingProxyType(
    {
        "tables": Report(("tables",), tables.render),
        "ocp": Report(("ocp",), ocp.render),
        "known_answers": Report(("known_answers",), known_answers.render),
        "remedies": Report(("remedies",), remedies.render),
        "control": Report(("control",), control.render),
        "performance": Report(("bench",), performance.render),
        "pareto": Report(("pareto",), pareto.render),
        "scaling": Report(("scaling",), scaling.render),
        "reproduction": Report(reproduction.NEEDS, reproduction.render),
        "space_gap": Report(("space_gap",), space.render),
        "space_tracking": Report(("space_tracking",), space.render),
        "space_random": Report(("space_random",), space.render),
    }
)

#: Record set -> figure writer ``fn(records, folder) -> list of paths``.
FIGURES: Mapping[str, Callable] = MappingProxyType(
    {
        "planning": figures.planning_figures,
        "control": figures.control_figures,
        "bench": figures.bench_figures,
        "pareto": figures.pareto_figures,
        "space_gap": space.space_figures,
        "space_tracking": space.space_figures,
        "space_random": space.space_figures,
    }
)
