"""Plugins: planners and systems from other packages.

Planners
    :func:`register_planner` in code, or the entry-point group ``pdfbench.planners``
    (``name = "module:function"``) in an installed package's metadata. The planner
    protocol (what a planner receives and returns, and the independent check every plan
    passes) is documented in ``pdfbench.planning.registry``.
Systems
    :func:`register_system` in code, or the entry-point group ``pdfbench.systems``: a
    factory ``fn(**params) -> PDFModel`` (build one with
    :func:`pdfbench.models.build_model` or :func:`pdfbench.models.from_lagrangian`).
    Registered systems are found by :func:`pdfbench.models.make`, the CLI's ``--system``
    and the sweep harness.

Entry points are loaded once, on the first lookup; a plugin that fails to load is
ignored, and one warning line on stderr names it only when it is asked for by name or its
registry is listed (:func:`~pdfbench.planning.registry.warn_broken`).

Example ``pyproject.toml`` of a plugin package::

    [project.entry-points."pdfbench.planners"]
    poly3 = "pdfbench_polyplanner:poly3"

    [project.entry-points."pdfbench.systems"]
    my_robot = "my_package.models:my_robot"
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Mapping

from .models import SYSTEMS as BUILTIN_SYSTEMS
from .models import PDFModel
from .models.systems import SYSTEM_LOOKUP
from .planning.registry import (
    PLANNER_GROUP,
    PLANNERS,
    RegistryView,
    _name,
    load_entry_points,
    planner_source,
    register_planner,
    verify_plan,
    warn_broken,
)
from .validation import InputError, boolean, lookup

__all__ = [
    "PLANNERS",
    "SYSTEMS",
    "PLANNER_GROUP",
    "SYSTEM_GROUP",
    "register_planner",
    "register_system",
    "planner_source",
    "system_source",
    "verify_plan",
]

#: Entry-point group of installed system plugins.
SYSTEM_GROUP = "pdfbench.systems"

_SYSTEMS: dict[str, tuple[Callable[..., PDFModel], str]] = {
    name: (fn, "pdfbench") for name, fn in BUILTIN_SYSTEMS.items()
}


def register_system(
    name: str,
    factory: Callable[..., PDFModel],
    *,
    replace: bool = False,
    source: str = "register_system",
) -> None:
    """Register a system factory under ``name``.

    Parameters
    ----------
    name : str
        System name: lower-case letters, digits, ``_`` and ``-``.
    factory : callable
        ``factory(**params) -> PDFModel``; called with no arguments for the defaults.
    replace : bool, default False
        Replace a system registered under the same name (never a built-in one).
    source : str, default "register_system"
        Where the system came from, for messages.

    Returns
    -------
    None

    Raises
    ------
    InputError
        Bad name, a clash (with a built-in system, or without ``replace``), or a
        non-callable factory.
    """
    name = _name(name, "system")
    replace = boolean(replace, "replace")
    if not callable(factory):
        raise InputError(f"system {name!r} must be a callable factory, got {type(factory)}")
    if name in _SYSTEMS and (not replace or name in BUILTIN_SYSTEMS):
        raise InputError(
            f"system {name!r} is already registered (from {_SYSTEMS[name][1]})"
            + ("" if name in BUILTIN_SYSTEMS else "; pass replace=True to replace it")
        )
    _SYSTEMS[name] = (factory, str(source))


def _register_ep(name: str, obj: object, source: str) -> None:
    register_system(name, obj, source=source)


def _systems() -> dict[str, tuple[Callable[..., PDFModel], str]]:
    load_entry_points(SYSTEM_GROUP, _register_ep)
    return _SYSTEMS


#: System name -> factory: the built-ins, then registered and installed plugins.
SYSTEMS: Mapping[str, Callable[..., PDFModel]] = RegistryView(
    _systems, SYSTEM_GROUP, "SYSTEMS", operator.itemgetter(0)
)

if SYSTEM_LOOKUP[-1] is not SYSTEMS:
    SYSTEM_LOOKUP.append(SYSTEMS)  # pdfbench.models.make now finds plugin systems too


def system_source(name: str) -> str:
    """Where a system came from (``"pdfbench"`` for the built-ins).

    Parameters
    ----------
    name : str
        A key of :data:`SYSTEMS`.

    Returns
    -------
    str
        ``"pdfbench"``, ``"register_system"`` or ``"<distribution> (<module:attr>)"``.

    Raises
    ------
    InputError
        Unknown system.
    """
    systems = _systems()
    if isinstance(name, str) and name not in systems:
        warn_broken(SYSTEM_GROUP, name)
    return lookup(systems, name, "system")[1]
