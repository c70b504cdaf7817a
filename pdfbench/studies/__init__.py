"""The studies behind results/: each computes tidy DataFrames (records) and nothing else.

Every study module has a ``CONFIG`` (its full configuration, recorded with its results)
and ``compute(config, show_progress) -> dict[name, DataFrame]``.
"""

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import pandas as pd

from . import control, known_answers, ocp, planning, remedies, reproduction, space, tables

__all__ = ["Study", "STUDIES"]


@dataclass(frozen=True)
class Study:
    """A registered study.

    Attributes
    ----------
    name : str
        Manifest key and ``--only`` name.
    description : str
        One line, for progress and help.
    config : Mapping
        Default configuration.
    compute : callable
        ``compute(config, show_progress) -> dict[str, pandas.DataFrame]``.
    sources : tuple of Path
        Configuration files the study reads (its TOML file), fingerprinted with its code.
    recompute : callable, optional
        ``recompute(record, row, config) -> {field: value}``: one stored row's
        deterministic numbers computed again, for ``pdfbench report --verify``.
    """

    name: str
    description: str
    config: Mapping
    compute: Callable[[Mapping, bool], dict[str, pd.DataFrame]]
    sources: tuple[Path, ...] = ()
    recompute: Callable[[str, Mapping, Mapping], dict] | None = None


#: Every study that ``pdfbench reproduce`` runs, in order (the benchmark runs under nox).
STUDIES: Mapping[str, Study] = MappingProxyType(
    {
        s.name: s
        for s in (
            Study(
                "tables",
                "Tables I and II and the other systems' tables",
                tables.CONFIG,
                tables.compute,
                recompute=tables.recompute,
            ),
            Study("ocp", "OCP grid refinement and initial guess", ocp.CONFIG, ocp.compute),
            Study(
                "known_answers",
                "literature problems with published optimal costs, by plan_transfer",
                known_answers.CONFIG,
                known_answers.compute,
            ),
            Study(
                "remedies",
                "Section 6 remedies against the bounded OCP",
                remedies.CONFIG,
                remedies.compute,
            ),
            Study(
                "control",
                "FAT control: Figs. 6 and 10, designs, mismatch, tracking",
                control.CONFIG,
                control.compute,
            ),
            Study(
                "planning",
                "sweeps 0..20pi and motion surfaces (figures)",
                planning.CONFIG,
                planning.compute,
                recompute=planning.recompute,
            ),
            Study(
                "reproduction",
                "parameter fits to the printed tables",
                reproduction.CONFIG,
                reproduction.compute,
            ),
            *(
                Study(
                    name,
                    f"parameter-space study {path.name}",
                    space.load_study(path),
                    space.compute,
                    (path,),
                )
                for name, path in space.FILES.items()
            ),
        )
    }
)
