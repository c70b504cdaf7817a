"""Symbolic models of 2-DOF partially differentially flat (PDF) systems.

- :mod:`.core`: the immutable :class:`PDFModel` and the one derivation path
  :func:`build_model` from ``M(q) q'' + h(q, q') = B tau``;
- :mod:`.lagrangian`: any system from its kinetic and potential energy;
- :mod:`.systems`: the built-in systems and their registry.
"""

from .core import (
    Bound,
    ParamSpec,
    PDFModel,
    System,
    build_model,
    build_system,
    parametric,
    pdf_model,
    validate_params,
)
from .lagrangian import from_lagrangian, lagrangian_dynamics
from .systems import (
    PARAMS,
    SYSTEMS,
    ballbot,
    cartpole,
    hoop_pendulum,
    inverted_cartpole,
    make,
    segway,
    upright_ballbot,
)

__all__ = [
    "PDFModel",
    "System",
    "Bound",
    "ParamSpec",
    "SYSTEMS",
    "PARAMS",
    "build_model",
    "build_system",
    "parametric",
    "validate_params",
    "pdf_model",
    "from_lagrangian",
    "lagrangian_dynamics",
    "cartpole",
    "ballbot",
    "hoop_pendulum",
    "segway",
    "inverted_cartpole",
    "upright_ballbot",
    "make",
]
