"""Throughput of studies on each executor, and what a new parameter set costs.

Runs :mod:`pdfbench.studies.scaling` and :mod:`pdfbench.studies.parametric`, saves their
records with their provenance and renders results/scaling.md (``nox -s bench`` runs it)::

    python benchmarks/scaling.py [RESULTS]
"""

from __future__ import annotations

import sys
from pathlib import Path

from pdfbench import pipeline
from pdfbench.harness.records import save
from pdfbench.studies import parametric, scaling

HERE = Path(__file__).resolve()


def main(out: str = "results") -> None:
    frames = scaling.compute(scaling.CONFIG)
    frames.update(parametric.compute(parametric.CONFIG))
    config = {**scaling.CONFIG, "parametric": parametric.CONFIG}
    save(out, "scaling", frames, config, extra_sources=[HERE])
    for p in pipeline.render(out, touched=["scaling"]):
        print(f"wrote {p}")


if __name__ == "__main__":
    main(*sys.argv[1:])
