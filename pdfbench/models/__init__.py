"""Symbolic models of 2-DOF partially differentially flat (PDF) systems.

- :mod:`.core`: the immutable :class:`PDFModel` and the one derivation path
  :func:`build_model` from ``M(q) q'' + h(q, q') = B tau``;
- :mod:`.lagrangian`: any system from its kinetic and potential energy;
- :mod:`.systems`: the built-in systems, their registry and their :class:`Labels`;
- :mod:`.drawing`: how each system is drawn (its geometry), for the animations.
"""

from .core import (
    Bound,
    Labels,
    ParamSpec,
    PDFModel,
    System,
    build_model,
    build_system,
    parametric,
    pdf_model,
    validate_params,
)
from .drawing import (
    GEOMETRY,
    ballbot_geometry,
    cartpole_geometry,
    find_geometry,
    geometry,
    hoop_pendulum_geometry,
    inverted_cartpole_geometry,
    register_geometry,
    segway_geometry,
    upright_ballbot_geometry,
)
from .lagrangian import from_lagrangian, lagrangian_dynamics
from .systems import (
    LABELS,
    PARAMS,
    SYSTEMS,
    ballbot,
    cartpole,
    hoop_pendulum,
    inverted_cartpole,
    labels,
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
    "Labels",
    "LABELS",
    "labels",
    "GEOMETRY",
    "register_geometry",
    "find_geometry",
    "geometry",
    "cartpole_geometry",
    "ballbot_geometry",
    "hoop_pendulum_geometry",
    "segway_geometry",
    "inverted_cartpole_geometry",
    "upright_ballbot_geometry",
]
