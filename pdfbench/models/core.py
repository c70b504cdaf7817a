"""Symbolic models of 2-DOF partially differentially flat (PDF) systems.

Every system is written once, as CasADi expressions of the paper's eq. (1)::

    M(q) q'' + h(q, q') = E (B_orig tau + d) = B tau + E d,        q = (q_f, q_b)

with ``q_f`` the fiber and ``q_b`` the base coordinate, ``B_orig`` the constant
generalised force of a unit input in the Lagrangian coordinates, ``d`` any other
generalised force (friction, disturbance) in those same coordinates and ``E`` a constant
invertible row combination (identity unless the printed equations are combinations of
the Lagrange equations, as the ballbot's eq. (45) is their sum), so ``B = E B_orig``.
Everything else -- the fiber acceleration of eq. (2)/(16), the partially linearised
state-space form (6), the physical input recovered from the actuated equation, the
forward dynamics used by the closed-loop plant -- is derived here by one code path,
whichever coordinate the input acts on.
"""

from __future__ import annotations

import functools
import inspect
import math
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from numbers import Real
from types import MappingProxyType
from typing import NamedTuple

import casadi as ca
import numpy as np

from ..numerics import evaluate_columns
from ..validation import InputError, InputTypeError, instance

__all__ = [
    "PDFModel",
    "System",
    "Bound",
    "ParamSpec",
    "Labels",
    "build_model",
    "build_system",
    "parametric",
    "validate_params",
    "pdf_model",
]


@dataclass(frozen=True)
class ParamSpec:
    """One physical parameter: default value, unit and meaning."""

    default: float
    unit: str
    doc: str


class Labels(NamedTuple):
    """Names and units of a system's coordinates and input: what its plots are labelled with.

    A factory declares them once and passes them on to :func:`build_model` (positionally,
    ``*labels``, in this order) or :func:`~pdfbench.models.from_lagrangian` (as
    ``**labels._asdict()``); reports look them up by system name with
    :func:`pdfbench.models.labels`, without building a model.

    Attributes
    ----------
    coords : tuple[str, str]
        Names of ``(q_f, q_b)``, e.g. ``("s", "theta")``.
    coord_units : tuple[str, str]
        Units of ``(q_f, q_b)``, e.g. ``("m", "rad")``.
    input_name, input_unit : str
        Name and unit of the physical input, e.g. ``"f"`` and ``"N"``.
    """

    coords: tuple[str, str]
    coord_units: tuple[str, str]
    input_name: str
    input_unit: str

    @property
    def state_labels(self) -> tuple[str, str, str, str]:
        """Labels of the four states with units, e.g. ``"s [m]"``."""
        (qf, qb), (uf, ub) = self.coords, self.coord_units
        return (f"{qf} [{uf}]", f"d{qf}/dt [{uf}/s]", f"{qb} [{ub}]", f"d{qb}/dt [{ub}/s]")


class Bound:
    """A system function with one model's parameter values bound as its last input.

    ``model.rhs(x, u)`` is ``system.rhs(x, u, p)``: numeric arguments give numbers and
    symbolic ones (SX or MX) give expressions with the values inlined, exactly as a function
    built with the values baked in would. ``map(n)`` maps the system's function once per
    ``n`` and broadcasts ``p`` over the columns.
    """

    __slots__ = ("fn", "p", "_system")

    def __init__(self, fn: ca.Function, p: ca.DM, system: System) -> None:
        self.fn, self.p, self._system = fn, p, system

    def __call__(self, *args):
        return self.fn(*args, self.p)

    def __repr__(self) -> str:
        return f"Bound({self.fn.name()!r}, p={self.p.full().ravel().tolist()})"

    def map(self, n: int, *how: object) -> Bound:
        """The same function evaluated on ``n`` columns at once (``p`` shared).

        Parameters
        ----------
        n : int
            Number of columns.
        *how : object
            Passed on to ``casadi.Function.map`` (e.g. ``"thread", 2``).

        Returns
        -------
        Bound
            The mapped function with the same parameter values.
        """
        return Bound(self._system.mapped(self.fn, n, *how), self.p, self._system)

    def columns(self, *args: np.ndarray) -> np.ndarray:
        """The function on ``n`` points at once, in numpy (CasADi's buffer interface).

        Parameters
        ----------
        *args : ndarray
            One per input but ``p``: shape (n, rows) or (n,), row j the input at point j.

        Returns
        -------
        ndarray, shape (n, rows)
            The first output at each point, bit for bit what ``map(n)`` gives.
        """
        n = len(args[0])
        p = np.tile(self.p.full().ravel(), n)
        return evaluate_columns(self._system.mapped(self.fn, n), *args, p)


#: Held while pdfbench builds a CasADi function (a map, a search, a cached builder of
#: :mod:`pdfbench.cache`): CasADi's symbolic core is not thread-safe, and two threads
#: building at once crashed the process. Re-entrant: builders build their parts under it.
BUILD_LOCK = threading.RLock()

#: Mapped functions a system keeps (per function and column count), oldest dropped first.
_MAPS_KEPT = 64


@dataclass(frozen=True, eq=False)
class System:
    """The parameter-independent part of a model: expressions and functions of ``p``.

    Built once per system definition and shared by every parameter set of it, so that a
    new parameter set costs a validation and a binding, not a symbolic derivation. Every
    function takes the parameter vector ``p`` (in ``param_names`` order) as its last
    input, the way acados and CasADi users pass ``p``; a system with its values baked into
    the expressions has ``p`` of size 0.

    Attributes
    ----------
    name : str
        System name.
    param_names : tuple of str
        The entries of ``p``.
    p : casadi.SX, shape (n_p, 1)
        Parameter symbols.
    f, G, rhs, fiber_acc, fiber_coeff, physical_input, forward : casadi.Function
        As on :class:`PDFModel`, each with ``p`` as an extra last input.
    """

    name: str
    param_names: tuple[str, ...]
    param_units: Mapping[str, str]
    coords: tuple[str, str]
    coord_units: tuple[str, str]
    input_name: str
    input_unit: str
    p: ca.SX = field(repr=False)
    q: ca.SX = field(repr=False)
    dq: ca.SX = field(repr=False)
    M: ca.SX = field(repr=False)
    h: ca.SX = field(repr=False)
    B: tuple[float, float] = field(repr=False)
    B_orig: tuple[float, float] = field(repr=False)
    E: tuple[tuple[float, float], tuple[float, float]] = field(repr=False)
    f: ca.Function = field(repr=False)
    G: ca.Function = field(repr=False)
    rhs: ca.Function = field(repr=False)
    fiber_acc: ca.Function = field(repr=False)
    fiber_coeff: ca.Function = field(repr=False)
    physical_input: ca.Function = field(repr=False)
    forward: ca.Function = field(repr=False)
    _maps: dict = field(default_factory=dict, repr=False, compare=False)

    def mapped(self, fn: ca.Function, n: int, *how: object) -> ca.Function:
        """``fn.map(n, *how)``, built once per (function, n, how) for this system.

        Parameters
        ----------
        fn : casadi.Function
            One of this system's functions.
        n : int
            Number of columns.
        *how : object
            Parallelisation arguments of ``casadi.Function.map``.

        Returns
        -------
        casadi.Function
            The mapped function (kept for later calls).
        """
        key = (id(fn), n, how)
        hit = self._maps.get(key)
        if hit is None or hit[0] is not fn:  # an id can be reused once fn is gone
            with BUILD_LOCK:
                hit = self._maps.get(key)
                if hit is None or hit[0] is not fn:
                    hit = self._maps[key] = (fn, fn.map(n, *how) if how else fn.map(n))
                    if len(self._maps) > _MAPS_KEPT:
                        self._maps.pop(next(iter(self._maps)))
        return hit[1]

    def symbolic(self) -> PDFModel:
        """The model of this system at the symbolic parameters ``p``.

        Its functions give expressions of ``p``: a builder that makes a function of them
        passes ``model.pvec`` (that is, ``p``) as the function's last input, so the function
        serves every parameter set (see ``pdfbench.cache.shared``).

        Returns
        -------
        PDFModel
            ``pvec`` is the SX symbol ``p``; ``params`` is empty.
        """
        return PDFModel(self, MappingProxyType({}), self.p, None)

    def bind(
        self, params: Mapping[str, float], factory: Callable[..., PDFModel] | None = None
    ) -> PDFModel:
        """The model of this system at the parameter values ``params``.

        Parameters
        ----------
        params : Mapping[str, float]
            A value for every name of ``param_names`` (more names are recorded only:
            a system with baked values keeps them for reports).
        factory : callable, optional
            Rebuilds the model from its parameters (for pickling).

        Returns
        -------
        PDFModel
            Shares every function of this system.
        """
        return PDFModel(self, MappingProxyType(dict(params)), None, factory)


@dataclass(frozen=True, eq=False)
class PDFModel:
    """Immutable model of a 2-DOF PDF system: a shared :class:`System` and its parameters.

    Build it with a factory (:func:`cartpole`, :func:`ballbot`, :func:`make`)
    rather than directly. State ``x = (q_f, q_f', q_b, q_b')`` (shape (4,)),
    auxiliary input ``u = q_b''`` (scalar). Models of one system with different parameters
    share the system's CasADi functions (``system``) and differ only in ``params``.

    Attributes
    ----------
    system : System
        The parametric expressions and functions, shared by every parameter set.
    params : Mapping[str, float]
        Parameter values (read-only).
    pvec : casadi.DM, shape (n_p, 1)
        The values of ``system.param_names``, the ``p`` input of every system function
        (the symbol ``p`` itself for :meth:`System.symbolic`).
    values : ndarray, shape (n_p,)
        The same values as a read-only float array.
    name : str
        System name, e.g. ``"cartpole"``.
    param_units : Mapping[str, str]
        Unit of each parameter.
    coords : tuple[str, str]
        Names of ``(q_f, q_b)``, e.g. ``("s", "theta")``.
    coord_units : tuple[str, str]
        Units of ``(q_f, q_b)``.
    input_name, input_unit : str
        Name and unit of the physical input (cart force ``f`` [N], joint torque ``tau`` [N m]).
    labels : Labels
        The four above together (what a built-in system's factory declares).
    qb_singular : float or None
        Smallest ``|q_b|`` [rad] at which the coefficient of ``q_f''`` in the
        unactuated equation vanishes (the partial feedback linearisation is
        singular there), or None if it never vanishes on ``|q_b| <= pi``.
    f, G : Bound
        ``f(x)`` (4,) and ``G(x)`` (4,) of eq. (6).
    rhs : Bound
        ``rhs(x, u) = f(x) + G(x) u``, shape (4,).
    fiber_acc : Bound
        ``fiber_acc(q_b, q_b', u) = q_f''`` (eq. 16); independent of q_f, q_f' by construction.
    physical_input : Bound
        ``physical_input(x, u)``: the force/torque that realises ``u`` (eq. 3 generalised).
    forward : Bound
        ``forward(q, q', tau, d)`` -> ``q''`` (2,): full dynamics under the physical input ``tau``
        and an extra generalised force ``d`` (2,) (friction, disturbance) for plant simulation.
        ``d`` is always the generalised force in the Lagrangian coordinates ``(q_f, q_b)``,
        i.e. the right-hand side of ``d/dt dL/dq' - dL/dq = B_orig tau + d``, whatever row
        combination ``M``, ``h`` are written in: ``d = (F, 0)`` is a force doing work
        ``F dq_f`` for every system.
    B : tuple of float
        Input map on the rows of ``M q'' + h`` (``E B_orig``).
    B_orig : tuple of float
        Input map in the Lagrangian coordinates: the generalised force of a unit input.
    E : tuple of tuple of float
        The constant row combination ``M q'' + h = E (B_orig tau + d)`` (2 x 2, invertible).
    """

    system: System = field(repr=False)
    params: Mapping[str, float]
    symbols: ca.SX | None = field(repr=False)  # p of a symbolic model, None for values
    factory: Callable[..., PDFModel] | None = field(repr=False, default=None)

    def __repr__(self) -> str:
        return f"PDFModel(name={self.name!r}, params={dict(self.params)!r})"

    def __reduce__(self):
        # The CasADi expressions are rebuilt by the factory, not serialised: a pickled
        # model (or plan) is its factory and parameters, as small and as exact as that.
        if self.factory is None:
            raise TypeError(
                f"the {self.name} model was built without a factory and cannot be pickled: "
                "pass factory= to from_lagrangian or build_model"
            )
        return (_rebuild, (self.factory, dict(self.params)))

    name = property(lambda self: self.system.name)
    param_units = property(lambda self: self.system.param_units)
    coords = property(lambda self: self.system.coords)
    coord_units = property(lambda self: self.system.coord_units)
    input_name = property(lambda self: self.system.input_name)
    input_unit = property(lambda self: self.system.input_unit)
    q = property(lambda self: self.system.q)
    dq = property(lambda self: self.system.dq)
    B = property(lambda self: self.system.B)
    B_orig = property(lambda self: self.system.B_orig)
    E = property(lambda self: self.system.E)

    def _bound(self, name: str) -> Bound:
        fn = Bound(getattr(self.system, name), self.pvec, self.system)
        self.__dict__[name] = fn  # built once per model: the dataclass is frozen
        return fn

    f = property(lambda self: self.__dict__.get("f") or self._bound("f"))
    G = property(lambda self: self.__dict__.get("G") or self._bound("G"))
    rhs = property(lambda self: self.__dict__.get("rhs") or self._bound("rhs"))
    fiber_acc = property(lambda self: self.__dict__.get("fiber_acc") or self._bound("fiber_acc"))
    fiber_coeff = property(
        lambda self: self.__dict__.get("fiber_coeff") or self._bound("fiber_coeff")
    )
    physical_input = property(
        lambda self: self.__dict__.get("physical_input") or self._bound("physical_input")
    )
    forward = property(lambda self: self.__dict__.get("forward") or self._bound("forward"))

    @functools.cached_property
    def M(self) -> ca.SX:
        """Mass matrix (2, 2) as an expression of ``q`` at this model's parameters."""
        return ca.substitute(self.system.M, self.system.p, self.pvec)

    @functools.cached_property
    def h(self) -> ca.SX:
        """Coriolis, centrifugal and gravity terms (2,) at this model's parameters."""
        return ca.substitute(self.system.h, self.system.p, self.pvec)

    @functools.cached_property
    def qb_singular(self) -> float | None:
        """Smallest singular ``|q_b|`` [rad] on ``[0, pi]``, or None (computed on first use)."""
        return _first_zero(self.system, self.values)

    @functools.cached_property
    def values(self) -> np.ndarray:
        """The parameter vector as a read-only float array, shape (n_p,)."""
        if self.symbols is not None:
            raise TypeError("a symbolic model has no parameter values")
        v = np.array([float(self.params[k]) for k in self.system.param_names])
        v.flags.writeable = False
        return v

    @functools.cached_property
    def pvec(self) -> ca.DM | ca.SX:
        """The ``p`` input of the system's functions: the values, shape (n_p, 1), as a DM.

        Built on first use: the compiled planners read :attr:`values`, and a DM costs tens
        of microseconds, a fifth of a new parameter set's first plan.
        """
        if self.symbols is not None:
            return self.symbols
        return ca.DM(self.values.reshape(-1, 1))

    @property
    def labels(self) -> Labels:
        """Names and units of the coordinates and the input (see :class:`Labels`)."""
        return Labels(self.coords, self.coord_units, self.input_name, self.input_unit)

    @property
    def state_labels(self) -> tuple[str, str, str, str]:
        """Labels of the four states with units, e.g. ``"s [m]"``."""
        return self.labels.state_labels

    def with_params(self, **params: float) -> PDFModel:
        """A model of the same system with some parameters changed.

        Cheap: the new model shares this model's :class:`System` (its expressions and
        compiled functions); only the parameter vector differs.

        Parameters
        ----------
        **params : float
            Parameter overrides, by name.

        Returns
        -------
        PDFModel
            The same system at the new values.

        Raises
        ------
        ValueError
            Unknown parameter, a value outside its range, or a model whose parameters are
            baked into its expressions and that has no factory.
        """
        if self.factory is not None:
            return self._from_factory(params)
        if not self.system.param_names:
            raise InputError(
                f"{self.name!r} was built from expressions without a factory, so its "
                "parameters cannot be changed: build it again with new values"
            )
        specs = {k: ParamSpec(v, self.param_units.get(k, ""), k) for k, v in self.params.items()}
        return self.system.bind(validate_params(self.name, specs, params))

    def _from_factory(self, params: dict) -> PDFModel:
        """The factory's model at the overrides, checked to be this system at those values
        (a factory that drops, renames or ignores an override would give a silently
        different model)."""
        unknown = sorted(set(params) - set(self.params))
        if unknown:
            raise InputError(
                f"unknown parameter {unknown[0]!r} for {self.name!r} "
                f"(parameters: {', '.join(self.params)})"
            )
        want = {**self.params, **params}
        new = self.factory(**want)
        if not isinstance(new, PDFModel) or new.name != self.name:
            got = new.name if isinstance(new, PDFModel) else type(new).__name__
            raise InputError(f"the factory of {self.name!r} returned {got!r}, not {self.name!r}")
        for k, v in want.items():
            if new.params.get(k) != v:
                raise InputError(
                    f"the factory of {self.name!r} gave {k} = {new.params.get(k)!r}, not the "
                    f"{v!r} asked for"
                )
        return new

    def linearization(self) -> tuple[np.ndarray, np.ndarray]:
        """Linearisation (7) of eq. (6) at the origin.

        Returns
        -------
        A : ndarray, shape (4, 4)
        b : ndarray, shape (4, 1)
        """
        x = ca.SX.sym("x", 4)
        u = ca.SX.sym("u")
        e = self.rhs(x, u)
        AB = ca.Function("AB", [x, u], [ca.jacobian(e, x), ca.jacobian(e, u)])
        A, b = AB(np.zeros(4), 0.0)
        return A.full(), b.full()


@functools.lru_cache(maxsize=16)
def _rebuilt(factory: Callable[..., PDFModel], params: tuple) -> PDFModel:
    return factory(**dict(params))


def _rebuild(factory: Callable[..., PDFModel], params: dict) -> PDFModel:
    """The model a pickle names: ``factory(**params)``, shared by the plans loaded with it."""
    return _rebuilt(factory, tuple(sorted(params.items())))


def parametric(
    specs: Mapping[str, ParamSpec],
) -> Callable[[Callable[[Mapping[str, ca.SX]], PDFModel]], Callable[..., PDFModel]]:
    """Turn a system definition ``define(p) -> PDFModel`` into a factory ``f(**params)``.

    ``define`` receives one CasADi symbol per parameter of ``specs`` and builds the
    model once (with ``symbols=p``); every call of the factory then validates its
    parameters against ``specs`` and binds them to that one system, in microseconds.

    Parameters
    ----------
    specs : Mapping[str, ParamSpec]
        The parameters, their defaults and units.

    Returns
    -------
    callable
        A decorator; the factory it returns keeps ``define``'s name and docstring.
    """

    def decorate(define: Callable[[Mapping[str, ca.SX]], PDFModel]) -> Callable[..., PDFModel]:
        built: list[System] = []
        lock = threading.Lock()

        @functools.wraps(define)
        def factory(**params: float) -> PDFModel:
            values = validate_params(define.__name__, specs, params)
            if not built:
                with lock:  # threads of one worker build the system once
                    if not built:
                        built.append(define({k: ca.SX.sym(k) for k in specs}).system)
            return built[0].bind(values, factory)

        factory.__signature__ = inspect.Signature(
            [inspect.Parameter("params", inspect.Parameter.VAR_KEYWORD, annotation="float")],
            return_annotation="PDFModel",
        )
        return factory

    return decorate


def build_model(
    name: str,
    params: Mapping[str, float],
    param_units: Mapping[str, str],
    coords: tuple[str, str],
    coord_units: tuple[str, str],
    input_name: str,
    input_unit: str,
    q: ca.SX,
    dq: ca.SX,
    M: ca.SX,
    h: ca.SX,
    B: tuple[float, float],
    *,
    factory: Callable[..., PDFModel] | None = None,
    E=None,
    symbols: Mapping[str, ca.SX] | None = None,
) -> PDFModel:
    """Derive everything a planner or controller needs from ``M q'' + h = E (B tau + d)``.

    Parameters
    ----------
    name : str
        System name.
    params, param_units : Mapping
        Parameter values and their units (recorded on the model).
    coords, coord_units : tuple of str
        Names and units of ``(q_f, q_b)``.
    input_name, input_unit : str
        Name and unit of the physical input.
    q, dq : casadi.SX, shape (2,)
        Symbols ``(q_f, q_b)`` and ``(q_f', q_b')``.
    M : casadi.SX, shape (2, 2)
        Mass matrix (need not be symmetric: a row may be a combination of equations).
    h : casadi.SX, shape (2,)
        Coriolis, centrifugal and gravity terms.
    B : tuple of float, length 2
        Constant input map in the Lagrangian coordinates: the generalised force of a unit
        input (``B_orig``).
    factory : callable, optional
        Rebuilds the system with other parameters (used by :meth:`PDFModel.with_params`).
    E : array_like, shape (2, 2), optional
        Constant invertible row combination: the rows of ``M q'' + h`` are ``E`` times the
        Lagrange equations ``d/dt dL/dq' - dL/dq = B tau + d``. Default identity. The
        ballbot's eq. (45) is the sum of the hoop and body equations, so
        ``E = [[1, 1], [0, 1]]`` with ``B = (-1, 1)``; the model's ``PDFModel.B`` is then
        ``E B = (0, 1)``, and an external force ``d`` keeps its meaning in ``forward``.
    symbols : Mapping[str, casadi.SX], optional
        One scalar symbol per name of ``params``, as used in ``M`` and ``h``: the
        parameters stay inputs of every function, so :meth:`PDFModel.with_params` is cheap
        and needs no factory. Without it the values are baked into ``M`` and ``h``.

    Returns
    -------
    PDFModel
        The immutable model.

    Raises
    ------
    ValueError
        If the system is not PDF in the paper's sense (the fiber acceleration
        depends on q_f or q_f'), ``B`` is zero or ``E`` is not a finite invertible 2 x 2.
    """
    if symbols is not None and set(symbols) != set(params):
        raise InputError(f"{name}: symbols must name exactly the parameters {sorted(params)}")
    system = build_system(
        name, symbols or {}, param_units, coords, coord_units, input_name, input_unit,
        q, dq, M, h, B, E=E, values=params,
    )  # fmt: skip
    return system.bind(params, factory)


def build_system(
    name: str,
    p: Mapping[str, ca.SX],
    param_units: Mapping[str, str],
    coords: tuple[str, str],
    coord_units: tuple[str, str],
    input_name: str,
    input_unit: str,
    q: ca.SX,
    dq: ca.SX,
    M: ca.SX,
    h: ca.SX,
    B: tuple[float, float],
    *,
    E=None,
    values: Mapping[str, float] | None = None,
) -> System:
    """The parametric :class:`System` of ``M q'' + h = E (B tau + d)``.

    Parameters
    ----------
    name : str
        System name.
    p : Mapping[str, casadi.SX]
        One scalar symbol per parameter, in the order of the parameter vector; ``{}`` when
        the values are baked into ``M`` and ``h``.
    param_units : Mapping[str, str]
        Unit of each parameter.
    coords, coord_units : tuple of str
        Names and units of ``(q_f, q_b)``.
    input_name, input_unit : str
        Name and unit of the physical input.
    q, dq : casadi.SX, shape (2,)
        Symbols ``(q_f, q_b)`` and ``(q_f', q_b')``.
    M : casadi.SX, shape (2, 2)
        Mass matrix, an expression of ``q`` and ``p``.
    h : casadi.SX, shape (2,)
        Coriolis, centrifugal and gravity terms, of ``q``, ``dq`` and ``p``.
    B : tuple of float, length 2
        Input map in the Lagrangian coordinates (``B_orig``).
    E : array_like, shape (2, 2), optional
        Constant invertible row combination (see :func:`build_model`).
    values : Mapping[str, float], optional
        Parameter values at which the structural checks sample numbers (default 1 each).

    Returns
    -------
    System
        Shared by every parameter set (:meth:`System.bind`).

    Raises
    ------
    ValueError
        As :func:`build_model`.
    """
    B0, Em = _input_map(name, B, E)
    Bv = Em @ B0  # the input map on the rows of M q'' + h
    names = tuple(p)
    pv = ca.vertcat(*[p[k] for k in names]) if names else ca.SX(0, 1)
    at = ca.DM([float((values or {}).get(k, 1.0)) for k in names]) if names else ca.DM(0, 1)
    # The unactuated equation is the combination a^T (M q'' + h) = 0 with a orthogonal to B.
    # Using it, rather than "the first row", lets the cart-pole (input on the fiber) and the
    # ballbot (input on the base) go through the same derivation.
    a = ca.DM([-Bv[1], Bv[0]]).T
    u = ca.SX.sym("u")
    aM = a @ M
    c_f, c_b = aM[0], aM[1]
    ddqf = -(c_b * u + a @ h) / c_f
    checks = (q, dq, u, pv, at)
    ddqf = _drop_fiber(name, "fiber acceleration", ddqf, *checks)
    c_f = _drop_fiber(name, "coefficient of q_f''", c_f, *checks)
    _drop_fiber(name, "coefficient of q_b''", c_b, *checks)

    qb, dqb = q[1], dq[1]
    x = ca.vertcat(q[0], dq[0], qb, dqb)
    f_expr = ca.vertcat(dq[0], ca.substitute(ddqf, u, 0.0), dqb, 0.0)
    G_expr = ca.vertcat(0.0, ca.jacobian(ddqf, u), 0.0, 1.0)
    tau_expr = (ca.DM(Bv).T @ (M @ ca.vertcat(ddqf, u) + h)) / float(Bv @ Bv)
    tau = ca.SX.sym("tau")
    d = ca.SX.sym("d", 2)
    # d is a generalised force in the Lagrangian coordinates, like B_orig tau: both go through
    # the same row combination E as the equations M, h are written in.
    ddq_fwd = ca.solve(M, ca.DM(Bv) * tau + ca.DM(Em) @ d - h)

    def fn(fname, ins, out, names_in, name_out):
        return ca.Function(fname, [*ins, pv], [out], [*names_in, "p"], [name_out])

    return System(
        name=name,
        param_names=names,
        param_units=MappingProxyType(dict(param_units)),
        coords=coords,
        coord_units=coord_units,
        input_name=input_name,
        input_unit=input_unit,
        p=pv,
        q=q,
        dq=dq,
        M=M,
        h=h,
        B=(float(Bv[0]), float(Bv[1])),
        B_orig=(float(B0[0]), float(B0[1])),
        E=((float(Em[0, 0]), float(Em[0, 1])), (float(Em[1, 0]), float(Em[1, 1]))),
        f=fn("f", [x], f_expr, ["x"], "f"),
        G=fn("G", [x], G_expr, ["x"], "G"),
        rhs=fn("rhs", [x, u], f_expr + G_expr * u, ["x", "u"], "xdot"),
        fiber_acc=fn("fiber_acc", [qb, dqb, u], ddqf, ["q_b", "dq_b", "u"], "ddq_f"),
        fiber_coeff=fn("fiber_coeff", [qb], c_f, ["q_b"], "c_f"),
        physical_input=fn("physical_input", [x, u], tau_expr, ["x", "u"], input_name),
        forward=fn("forward", [q, dq, tau, d], ddq_fwd, ["q", "dq", "tau", "d"], "ddq"),
    )


def check_input_pair(name: str, B) -> None:
    """Refuse an input map ``B`` that is not a pair of real numbers (``InputTypeError``).

    Parameters
    ----------
    name : str
        The system, for the message.
    B : object
        The input map as given.

    Raises
    ------
    InputTypeError
        A string, a non-sequence, a sequence of another length, or a non-real entry
        (bools included), in one line.
    """
    pair = len(B) == 2 if isinstance(B, (tuple, list)) else getattr(B, "shape", None) == (2,)
    if not (pair and all(isinstance(b, Real) and not isinstance(b, bool) for b in B)):
        got = " ".join(repr(B).split())  # an array's repr spans lines; the message may not
        raise InputTypeError(f"{name}: B must be a pair of real numbers, got {got}")


def _input_map(name: str, B, E) -> tuple[np.ndarray, np.ndarray]:
    """``B`` and ``E`` as arrays, checked: a finite nonzero 2-vector, a finite invertible 2 x 2."""
    check_input_pair(name, B)
    B0 = np.asarray(B, dtype=float)
    if B0.shape != (2,) or not np.all(np.isfinite(B0)) or np.allclose(B0, 0.0):
        raise InputError(f"{name}: input map B must be a finite nonzero 2-vector, got {B!r}")
    Em = np.eye(2) if E is None else np.asarray(E, dtype=float)
    if (
        Em.shape != (2, 2)
        or not np.all(np.isfinite(Em))
        or abs(np.linalg.det(Em)) <= 1e-12 * max(1.0, np.abs(Em).max() ** 2)
    ):
        raise InputError(f"{name}: row combination E must be a finite invertible 2 x 2, got {E!r}")
    return B0, Em


def _drop_fiber(name, what, expr, q, dq, u, pv, at):
    """Check eq. (2): ``expr`` must not depend on q_f or q_f'; return it without them.

    Symbolic derivation (from a Lagrangian, say) can leave terms that cancel only
    numerically (``a*b - b*a``), so a structural dependence is confirmed by evaluating the
    derivative at random states before the system is rejected.
    """
    fib = ca.vertcat(q[0], dq[0])
    if not ca.depends_on(expr, fib):
        return expr
    # Sampling proves an identity only for analytic expressions: a branch, a comparison or
    # a rounding of the fiber state can hide a dependence wherever no sample falls.
    ops = _nonsmooth_ops(expr, fib)
    if ops:
        raise InputError(
            f"{name}: the {what} holds the fiber coordinate or its rate together with "
            f"non-smooth operations ({', '.join(ops)}), so its independence of them (eq. 2) "
            "cannot be proven: write the system so that q_f and q_f' do not appear there"
        )
    jac = ca.Function("j", [q, dq, u, pv], [ca.jacobian(expr, fib), expr])
    rng = np.random.default_rng(12345)
    for _ in range(64):
        qq, dd = rng.uniform(-3, 3, 2) * (1.0, 0.5), rng.uniform(-3, 3, 2)
        J, e = jac(qq, dd, rng.uniform(-3, 3), at)
        if np.max(np.abs(J.full())) > 1e-9 * max(1.0, abs(float(e))):
            raise InputError(
                f"{name}: the {what} depends on the fiber coordinate or its rate, so the "
                "system is not partially differentially flat in the sense of eq. (2)"
            )
    return ca.substitute(expr, fib, ca.DM.zeros(2))


#: CasADi operations that are not analytic: where they appear, sampled identity tests fail.
_NONSMOOTH = {
    getattr(ca, f"OP_{op}"): name
    for op, name in (
        ("IF_ELSE_ZERO", "if_else"),
        ("LT", "<"),
        ("LE", "<="),
        ("EQ", "=="),
        ("NE", "!="),
        ("NOT", "not"),
        ("AND", "and"),
        ("OR", "or"),
        ("FMIN", "fmin"),
        ("FMAX", "fmax"),
        ("FABS", "fabs"),
        ("SIGN", "sign"),
        ("FLOOR", "floor"),
        ("CEIL", "ceil"),
        ("FMOD", "fmod"),
        ("REMAINDER", "remainder"),
        ("COPYSIGN", "copysign"),
    )  # fmt: skip
}


def _nonsmooth_ops(expr: ca.SX, fib: ca.SX) -> list[str]:
    """Names of the non-analytic operations in ``expr`` that act on the fiber state."""
    found, seen, stack = set(), set(), [expr[k] for k in range(expr.numel())]
    while stack:
        node = stack.pop()
        key = node.element_hash()
        if key in seen or node.is_symbolic() or node.is_constant():
            continue
        seen.add(key)
        deps = [node.dep(i) for i in range(node.n_dep())]
        name = _NONSMOOTH.get(node.op())
        if name and any(ca.depends_on(d, fib) for d in deps):
            found.add(name)
        stack += deps
    return sorted(found)


def _first_zero(system: System, p: np.ndarray, span: float = math.pi, n: int = 4001):
    """Smallest |q_b| <= span where c_f(q_b; p) changes sign or vanishes, to rounding.

    A grid of ``n`` points per side brackets the first sign change on each side
    (:meth:`_Search.brackets`); bisection then shrinks both brackets at once to adjacent
    doubles (one more call). Both are functions of the system built once, with their
    buffers (:class:`_Search`), so a new parameter set costs a few calls here.
    """
    search = _coeff_functions(system, span, n)
    with search.lock:
        search.p[:] = p
        i, found = search.brackets()
        if not found:
            return None
        g, (i0, i1) = search.grid, i.tolist()
        search.ends[:] = (g[i0], -g[i1], g[i0 + 1], -g[i1 + 1])
        for _ in range(_BISECTION_CALLS):
            search.bisect()
            search.ends[:] = search.out
            a, b = search.ends[:2], search.ends[2:]
            if all(np.nextafter(a[k], b[k]) == b[k] for k in found):
                break
        return float(min(abs(search.ends[2 + k]) for k in found))


def _changes(rows: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """Per side (row), the grid interval ``[i, i + 1]`` of the first point whose value
    differs in sign from the first one's, is zero or NaN (``i = 0`` where none does), and
    the sides where one does."""
    if not rows[:, 0].all():
        raise InputError("the coefficient of q_f'' vanishes at the equilibrium q_b = 0")
    hit = ~(rows[:, 1:] * np.sign(rows[:, :1]) > 0.0)
    first = hit.argmax(axis=1)
    found = [k for k in (0, 1) if hit[k, first[k]]]
    return np.where(hit[np.arange(2), first], first, 0), found


#: Halvings per call of the bisection of :func:`_first_zero`: from a grid interval (pi /
#: 4000) to adjacent doubles is at most 53 of them unless the zero is in the first interval,
#: next to 0, where doubles are denser; there the calls repeat, at most
#: :data:`_BISECTION_CALLS` times (enough to reach the subnormals).
_BISECTIONS = 64
_BISECTION_CALLS = 20


def _bisection(system: System) -> ca.Function:
    """``(a (2,) ++ b (2,), sign c_f(a) (2,), p) -> a ++ b``: both brackets (``a`` nearer 0,
    of either sign) halved ``_BISECTIONS`` times, keeping the sign change of c_f between
    them and ``b`` the side whose sign differs from ``c_f(a)``'s; a halving that no longer
    moves (adjacent doubles) leaves the bracket as it is."""
    ab, s0, p = ca.SX.sym("ab", 4), ca.SX.sym("s0", 2), system.p
    a, b = ab[:2].T, ab[2:].T
    c = a + 0.5 * (b - a)
    moves = ca.logic_and(c != a, c != b)
    same = ca.sign(system.fiber_coeff(c, p)) == s0.T
    a = ca.if_else(ca.logic_and(moves, same), c, a)
    b = ca.if_else(ca.logic_and(moves, ca.logic_not(same)), c, b)
    step = ca.Function("coeff_halve", [ab, s0, p], [ca.vertcat(a.T, b.T)])
    out = ab
    for _ in range(_BISECTIONS):  # inlined by CasADi: a few ms, where SX built here took 25
        out = step(out, s0, p)
    return ca.Function("coeff_bisect", [ab, s0, p], [out])


class _Into:
    """A call of ``fn`` that reads ``args`` and writes ``out`` in place.

    CasADi's buffer interface: no conversion of inputs or outputs, which for a few
    thousand points costs several times the evaluation. A new buffer per caller, so
    threads never share one. The call holds on to its buffer and to the arrays the buffer
    points into: it would read freed memory once they were collected.
    """

    __slots__ = ("_buf", "_call", "_arrays")

    def __init__(self, fn: ca.Function, args: tuple[np.ndarray, ...], out: np.ndarray) -> None:
        self._buf, self._call = fn.buffer()
        for i, a in enumerate(args):
            self._buf.set_arg(i, memoryview(a))
        self._buf.set_res(0, memoryview(out))
        self._arrays = (args, out)

    def __call__(self) -> None:
        self._call()


class _Search:
    """The singular-angle search of one system (:func:`_first_zero`): its functions
    bound to buffers of its own, used under its lock.

    The scan function evaluates c_f on the grid. Where c_f is affine in its
    parameter-free parts (``a0(p) + sum_k a_k(p) phi_k(q_b)``, as every built-in system's
    is), numpy on those parts, evaluated on the grid once per system, finds the brackets
    in a few microseconds where the scan function takes fifty. Its values may differ from
    the scan function's by rounding, so it decides only where a value is farther from zero
    than :data:`_NEAR_ZERO` times the largest sum of the terms' magnitudes: the first point
    that is not, and the next ones up to a sign change, take the scan function's values
    (at most :data:`_NEAR_POINTS` of them, else the whole scan runs). The brackets are
    the scan function's.
    """

    def __init__(self, system: System, span: float, n: int) -> None:
        self.grid = np.linspace(0.0, span, n)
        both, p = np.r_[self.grid, -self.grid], system.p
        scan = ca.Function("coeff_scan", [p], [system.fiber_coeff(ca.DM(both).T, p)])
        self.p, self.values = np.zeros(p.numel()), np.empty(2 * n)
        self.ends, self.ref, self.out = np.zeros(4), np.ones(2), np.empty(4)
        self.scan = _Into(scan, (self.p,), self.values)
        self.bisect = _Into(_bisection(system), (self.ends, self.ref, self.p), self.out)
        self.lock = threading.Lock()
        self.parts = _affine_parts(system, both)
        if self.parts is not None:
            coeffs, self.phi = self.parts
            self.a, self.sum = np.empty(2 + self.phi.shape[0]), np.empty(2 * n)
            self.coeffs = _Into(coeffs, (self.p,), self.a)
            self.phi_max = np.abs(self.phi).max(axis=1, initial=0.0)
            q, self.q_near, self.near = (
                ca.SX.sym("q"),
                np.zeros(_NEAR_POINTS),
                np.empty(_NEAR_POINTS),
            )
            point = ca.Function("coeff_point", [q, p], [system.fiber_coeff(q, p)])
            near = point.map("coeff_near", "serial", _NEAR_POINTS, [1], [])
            self.point = _Into(near, (self.q_near, self.p), self.near)

    def brackets(self) -> tuple[np.ndarray, list[int]]:
        """The first sign changes of c_f at ``p`` on the grid (see :func:`_changes`); sets
        :attr:`ref`, the sign of c_f(0), for the bisection."""
        n = self.grid.size
        if self.parts is not None:
            self.coeffs()
            a0, a, bound = self.a[0], self.a[1:-1], self.a[-1]
            tol = _NEAR_ZERO * max(bound, abs(a0) + float(np.abs(a) @ self.phi_max))
            vals = self.sum
            with np.errstate(all="ignore"):  # an overflow only sends the search to the scan
                if a.size:
                    np.multiply(self.phi[0], a[0], out=vals)
                    for k in range(1, a.size):
                        vals += a[k] * self.phi[k]
                    vals += a0
                else:
                    vals.fill(a0)
            ref = 1.0 if vals[0] > 0.0 else -1.0
            if tol < 1e290 and ref * vals[0] > tol and ref * vals[n] > tol:
                low = (vals <= tol if ref > 0.0 else vals >= -tol).reshape(2, n)
                self.ref[:] = ref
                return self._settled(low, ref, tol)
        self.scan()  # not affine, or c_f(0) near zero (or not finite): the scan decides
        return self._exact(self.values.reshape(2, n))

    def _settled(self, low: np.ndarray, ref: float, tol: float):
        """The brackets where numpy's values are ``low`` (near zero or of the other sign
        than ``ref``): a point far below zero decides; a near one, the scan function."""
        n = self.grid.size
        rows = self.sum.reshape(2, n)
        first, i, found = low.argmax(axis=1), np.zeros(2, dtype=int), []
        for k in (0, 1):
            j = first[k]
            if not low[k, j]:
                continue
            if rows[k, j] * ref < -tol:
                i[k] = j - 1
                found.append(k)
                continue
            end, side = min(j + _NEAR_POINTS, n), 1.0 - 2.0 * k
            self.q_near[:] = side * self.grid[j]  # a full map: the points past ``end`` padded
            self.q_near[: end - j] = side * self.grid[j:end]
            self.point()
            w = ~(self.near[: end - j] * ref > 0.0)  # a sign change, a zero or a NaN
            if w.any():
                i[k] = j + int(w.argmax()) - 1
                found.append(k)
            elif end < n:  # no sign change among those points: the scan decides
                self.scan()
                return self._exact(self.values.reshape(2, n))
        return i, found

    def _exact(self, rows: np.ndarray) -> tuple[np.ndarray, list[int]]:
        i, found = _changes(rows)
        self.ref[:] = np.sign(rows[:, 0])
        return i, found


#: How close to zero, relative to the largest sum of the magnitudes of c_f's terms, a value
#: of the numpy scan of :class:`_Search` may be and still decide a sign: far beyond the
#: rounding of either evaluation, a few units of 1e-16 of that sum.
_NEAR_ZERO = 1e-9
#: Points the scan function evaluates after the first near-zero one; where they show no
#: sign change, the whole scan function runs.
_NEAR_POINTS = 8


def _affine_parts(system: System, qs: np.ndarray):
    """``(p -> (a0, a_1 .. a_K, bound), phi (K, len(qs)))`` where c_f is affine in its
    parameter-free parts phi_k(q_b), evaluated on ``qs`` (finite there); None where not.

    ``bound`` is :func:`_magnitude` of c_f's expression: the rounding of either evaluation
    of c_f is a small multiple of 1e-16 of it, however the expression cancels.
    """
    q, p = ca.SX.sym("q"), system.p
    expr, syms, parts = ca.extract_parametric(system.fiber_coeff(q, p), q)
    v = ca.vertcat(*syms) if syms else ca.SX(0, 1)
    jac = ca.jacobian(expr, v)
    if ca.depends_on(expr, q) or (v.numel() and ca.depends_on(jac, v)):
        return None
    phi = np.zeros((0, qs.size))
    if v.numel():
        at = ca.Function("coeff_parts", [q], [ca.vertcat(*parts)]).map(qs.size)
        phi = np.array(at(ca.DM(qs).T), dtype=float).reshape(-1, qs.size)
        if not np.isfinite(phi).all():
            return None
    try:
        bound = _magnitude(expr, syms, np.abs(phi).max(axis=1))
    except ValueError:  # an operation on the parts that is not a sum, product or quotient
        return None
    a0 = ca.substitute(expr, v, ca.SX.zeros(v.numel()))
    return ca.Function("coeff_affine", [p], [ca.vertcat(a0, jac.T, bound)]), phi


_SUMS, _SAME = (ca.OP_ADD, ca.OP_SUB), (ca.OP_NEG, ca.OP_FABS)


def _magnitude(expr: ca.SX, syms: list, largest: np.ndarray) -> ca.SX:
    """An upper bound of the magnitudes that evaluating ``expr`` adds up, each part
    ``syms[k]`` at its ``largest[k]``: |a| + |b| for a sum, |a| |b| for a product, |a| / |b|
    for a quotient by parts-free ``b``; the value's magnitude for a parts-free term.

    Raises
    ------
    ValueError
        Any other operation on the parts.
    """
    v = ca.vertcat(*syms) if syms else ca.SX(0, 1)
    memo: dict = {}

    def m(node: ca.SX) -> ca.SX:
        key = node.element_hash()
        if key not in memo:
            memo[key] = _term(node)
        return memo[key]

    def _term(node: ca.SX) -> ca.SX:
        if not ca.depends_on(node, v):
            return ca.fabs(node)
        if node.is_symbolic():
            return next(
                float(b) for s, b in zip(syms, largest, strict=True) if ca.is_equal(s, node)
            )
        op, d = node.op(), [node.dep(i) for i in range(node.n_dep())]
        if op in _SUMS:
            return m(d[0]) + m(d[1])
        if op in _SAME:
            return m(d[0])
        if op == ca.OP_MUL:
            return m(d[0]) * m(d[1])
        if op == ca.OP_TWICE:
            return 2.0 * m(d[0])
        if op == ca.OP_SQ:
            return m(d[0]) ** 2
        if op == ca.OP_DIV and not ca.depends_on(d[1], v):
            return m(d[0]) / ca.fabs(d[1])
        raise ValueError(f"operation {op} on the parameter-free parts")

    return m(expr)


def _coeff_functions(system: System, span: float, n: int) -> _Search:
    """The system's :class:`_Search` on ``n`` points of ``[0, span]`` per side, cached (the
    system's cache of maps evicts entries one by one)."""
    key = ("coeff", span, n)
    hit = system._maps.get(key)
    if hit is None:
        with BUILD_LOCK:
            hit = system._maps.get(key)
            if hit is None:
                hit = system._maps[key] = _Search(system, span, n)
    return hit


#: Physical parameters pdfbench accepts: far beyond any real system, and small enough that
#: the products and powers in a model's expressions (masses times lengths squared times g,
#: and their squares in the planners) stay inside double precision.
MIN_PARAM, MAX_PARAM = 1e-12, 1e12


def _short(v: object) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def validate_params(
    name: str, specs: Mapping[str, ParamSpec], given: Mapping[str, float]
) -> dict[str, float]:
    """Fill defaults and check every parameter of a system.

    Parameters
    ----------
    name : str
        System name, for messages.
    specs : Mapping[str, ParamSpec]
        The system's parameter table.
    given : Mapping[str, float]
        Overrides.

    Returns
    -------
    dict[str, float]
        Every parameter, as floats.

    Raises
    ------
    InputTypeError
        A value that is not a number (a bool, a string, None): a TypeError.
    InputError
        An unknown name, or a number that is not positive and finite (a ValueError).
    """
    unknown = sorted(set(given) - set(specs))
    if unknown:
        known = ", ".join(specs)
        raise InputError(f"unknown parameter {unknown[0]!r} for {name} (known: {known})")
    out = {}
    for key, spec in specs.items():
        raw = given.get(key, spec.default)
        if isinstance(raw, bool) or not isinstance(raw, (int, float, np.floating, np.integer)):
            raise InputTypeError(f"parameter {key!r} of {name} must be a number, got {raw!r}")
        try:
            val = float(raw)
        except OverflowError:  # an int past the float range
            val = math.inf
        if not math.isfinite(val) or val <= 0.0:
            raise InputError(
                f"parameter {key!r} of {name} must be positive and finite, got {_short(raw)}"
            )
        if not MIN_PARAM <= val <= MAX_PARAM:
            raise InputError(
                f"parameter {key!r} of {name} = {val:g} is outside [{MIN_PARAM:g}, "
                f"{MAX_PARAM:g}]: products of such values overflow or vanish in double "
                "precision"
            )
        out[key] = val
    return out


def pdf_model(value: object, name: str = "model"):
    """``value`` if it is a :class:`~pdfbench.models.PDFModel`.

    Parameters
    ----------
    value : object
        The argument.
    name : str, default "model"
        Argument name, for the message.

    Returns
    -------
    PDFModel
        ``value``.

    Raises
    ------
    InputTypeError
        Anything else, e.g. a system name (build it with ``pdfbench.models.make(name)``).
    """
    if type(value) is PDFModel:  # the common case, without the generic checks
        return value
    if isinstance(value, str):
        raise InputTypeError(
            f"{name} must be a PDFModel, got the string {value!r}: build it with "
            f"pdfbench.models.make({value!r})"
        )
    return instance(value, name, PDFModel, "a PDFModel")
