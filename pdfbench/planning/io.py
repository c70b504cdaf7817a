"""Plans (and simulations) as files: one ``.npz`` archive each, versioned, read without pickle.

The format, version 1
---------------------
A file is a NumPy ``.npz`` archive (:func:`numpy.savez`, uncompressed) that holds no
pickled object: it is read with ``allow_pickle=False``. Its members are

``meta``
    A 0-d unicode array holding one JSON object (strict JSON: no NaN literals)::

        {"format": "pdfbench-plan",        # or "pdfbench-sim"
         "format_version": 1,              # an integer, raised on incompatible change
         "pdfbench_version": "1.2.0",      # the pdfbench that wrote it (informative)
         "fields": {...},                  # every non-array field of the result
         "trajectory": {...} or null}      # plans only: how the arrays sample the motion

    A float field that is not finite is written as the string ``"NaN"``, ``"Infinity"`` or
    ``"-Infinity"``; ``null`` is None (``q_max`` of an OCP plan).
float64 arrays
    For a plan (``"pdfbench-plan"``), the motion sampled on ``m`` segments of ``[0, T]``
    with ``q`` points each (``"trajectory": {"segments": m, "points_per_segment": q,
    "nodes": "chebyshev-gauss"}``), ``n = m q``:

    ``edges`` (m + 1,)
        Segment boundaries [s], ``0 = edges[0] < ... < edges[m] = T``; they include every
        breakpoint of the planner's representation (collocation or mesh intervals), so
        the motion is smooth inside each segment.
    ``t`` (n,)
        Sample times [s]: in segment ``k``, ``edges[k] + (edges[k+1] - edges[k]) (1 +
        s_j) / 2`` with the Chebyshev-Gauss nodes ``s_j = -cos((2 j + 1) pi / (2 q))``,
        ``j = 0 .. q-1`` (interior points: a segment never samples a breakpoint, so an
        input that jumps there is stored on both sides).
    ``x`` (n, 4)
        States ``(q_f, q_f', q_b, q_b')`` at ``t``.
    ``u`` (n,)
        Auxiliary input ``q_b''`` [rad/s^2] at ``t``.
    ``tau`` (n,)
        Physical input (force [N] or torque [N m]) at ``t``.

    A plan without a trajectory (a failure) has ``"trajectory": null`` and empty arrays.
    For a simulation (``"pdfbench-sim"``) see :class:`pdfbench.control.SimResult`.

A file is refused, with one line (:class:`~pdfbench.validation.InputError`), if it is
missing, not an ``.npz`` archive, of another format, of a newer ``format_version``, or
damaged (a member or key missing, bad JSON, a field of the wrong type, an array of the
wrong shape or dtype, non-finite where finite is required).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np

from ..validation import InputError, InputTypeError, replaceable_file, temporary_beside
from .plan import breakpoints

if TYPE_CHECKING:
    from ..models import PDFModel
    from .plan import Plan

__all__ = [
    "FORMAT_VERSION",
    "PLAN_FORMAT",
    "POINTS_PER_SEGMENT",
    "MIN_SEGMENTS",
    "SampledTrajectory",
    "PLAN_FIELDS",
    "plan_fields",
    "save_plan",
    "load_plan",
    "write_archive",
    "read_archive",
    "encode_real",
    "decode_field",
]

#: Version of the file format this pdfbench writes and the newest it reads.
FORMAT_VERSION = 1
#: Format name of a saved plan.
PLAN_FORMAT = "pdfbench-plan"
#: Points per segment of a saved plan (a degree-7 polynomial per segment on loading).
POINTS_PER_SEGMENT = 8
#: At least this many segments cover ``[0, T]`` (more where the planner has breakpoints).
MIN_SEGMENTS = 256

#: Largest array a file may hold [bytes], and the largest metadata string [characters].
_MAX_BYTES = 2**31
_MAX_META = 1_000_000
_NONFINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


# -- the container ---------------------------------------------------------------------------


def _path(path: object, what: str = "path") -> Path:
    if not isinstance(path, (str, os.PathLike)) or isinstance(path, bytes):
        raise InputTypeError(f"{what} must be a file path, got {type(path).__name__}")
    text = os.fspath(path)
    if not isinstance(text, str) or not text.strip() or "\0" in text:
        raise InputError(f"{what} must be a file path, got {text!r}")
    return Path(text).expanduser()


def write_archive(path: object, fmt: str, fields: dict, arrays: dict, **meta: object) -> Path:
    """Write one result file: the JSON metadata and float64 arrays, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write (exactly this name; ``.npz`` is the customary suffix). An
        existing file is replaced only once the new one is complete.
    fmt : str
        Format name, e.g. ``"pdfbench-plan"``.
    fields : dict
        JSON-ready fields of the result (floats through :func:`encode_real`).
    arrays : dict of str to array_like
        The arrays, stored as float64.
    **meta : object
        More JSON-ready top-level metadata (``trajectory=`` for a plan).

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    InputError
        The file cannot be written (its folder is missing or read-only, ...), or ``path``
        names a folder or an entry that is not a regular file (``/dev/null``).
    """
    from .. import __version__

    p = _path(path)
    head = {"format": fmt, "format_version": FORMAT_VERSION, "pdfbench_version": __version__}
    text = json.dumps({**head, "fields": fields, **meta}, allow_nan=False)
    data = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in arrays.items()}
    replaceable_file(p)
    tmp = None
    try:
        tmp = temporary_beside(p)
        with open(tmp, "wb") as fh:
            np.savez(fh, meta=np.array(text), **data)
        os.replace(tmp, p)
    except OSError as err:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise InputError(f"cannot write {str(p)!r}: {err.strerror or err}") from None
    return p


def read_archive(path: object, fmt: str, shapes: Mapping[str, int]) -> tuple[dict, dict]:
    """Read and check one result file written by :func:`write_archive`.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    fmt : str
        The format name expected.
    shapes : Mapping[str, int]
        The arrays expected, each with its number of dimensions (shapes are the caller's
        to check against each other).

    Returns
    -------
    meta : dict
        The JSON metadata, its format and version checked.
    arrays : dict of str to ndarray
        The float64 arrays.

    Raises
    ------
    InputError
        A missing or unreadable file, not an ``.npz`` archive, another format, a newer
        format version, a member missing or not a float64 array of the right rank.
    """
    p = _path(path)
    if not p.exists():
        raise InputError(f"no such file: {str(p)!r}")
    if not p.is_file():
        raise InputError(f"not a file: {str(p)!r}")
    try:
        npz = np.load(p, allow_pickle=False)
    except Exception as err:  # noqa: BLE001 - whatever a foreign file makes numpy raise
        why = "it would unpickle" if "pickle" in str(err) else _why(err)
        raise InputError(f"{str(p)!r} is not a {fmt} file (not an .npz archive: {why})") from None
    if not isinstance(npz, np.lib.npyio.NpzFile):
        raise InputError(f"{str(p)!r} is not a {fmt} file: a single .npy array, not an .npz")
    with npz:
        meta = _read_meta(npz, p, fmt)
        arrays = {k: _member(npz, p, k, nd) for k, nd in shapes.items()}
    return meta, arrays


def _why(err: BaseException) -> str:
    first = next((ln.strip() for ln in str(err).splitlines() if ln.strip()), "")
    return f"{type(err).__name__}: {first}"[:200]


def _header(npz: np.lib.npyio.NpzFile, p: Path, key: str) -> tuple[tuple, np.dtype]:
    """Shape and dtype of member ``key`` from its .npy header, before anything is read."""
    if key not in npz.files:
        raise InputError(f"{str(p)!r} is damaged: it has no {key!r} array")
    try:
        info = npz.zip.getinfo(key + ".npy")
        with npz.zip.open(info) as fp:
            version = np.lib.format.read_magic(fp)
            if version == (1, 0):
                shape, _fortran, dtype = np.lib.format.read_array_header_1_0(fp)
            elif version == (2, 0):
                shape, _fortran, dtype = np.lib.format.read_array_header_2_0(fp)
            else:
                raise ValueError(f"unsupported .npy version {version}")
            start = fp.tell()
    except Exception as err:  # noqa: BLE001 - a damaged archive can raise anything here
        raise InputError(f"{str(p)!r} is damaged: {key!r}: {_why(err)}") from None
    if dtype.hasobject:
        raise InputError(f"{str(p)!r} is not a pdfbench file: {key!r} holds pickled objects")
    nbytes = math.prod(shape) * dtype.itemsize
    if nbytes > _MAX_BYTES or start + nbytes != info.file_size:
        raise InputError(f"{str(p)!r} is damaged: {key!r} does not hold the array it declares")
    return shape, dtype


def _load(npz: np.lib.npyio.NpzFile, p: Path, key: str) -> np.ndarray:
    try:
        return npz[key]
    except Exception as err:  # noqa: BLE001 - CRC errors, truncation, ...
        raise InputError(f"{str(p)!r} is damaged: {key!r}: {_why(err)}") from None


def _read_meta(npz: np.lib.npyio.NpzFile, p: Path, fmt: str) -> dict:
    shape, dtype = _header(npz, p, "meta")
    if shape != () or dtype.kind != "U" or dtype.itemsize > 4 * _MAX_META:
        raise InputError(f"{str(p)!r} is not a {fmt} file: 'meta' is not one string")
    try:
        meta = json.loads(str(_load(npz, p, "meta")[()]))
    except (ValueError, RecursionError) as err:
        raise InputError(f"{str(p)!r} is damaged: its metadata is not JSON: {_why(err)}") from None
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise InputError(f"{str(p)!r} is not a {fmt} file (format {found!r})")
    version = meta.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise InputError(f"{str(p)!r} is damaged: format_version {version!r} is not 1, 2, ...")
    if version > FORMAT_VERSION:
        raise InputError(
            f"{str(p)!r} was written by a newer pdfbench: format version {version} > "
            f"{FORMAT_VERSION}"
        )
    if not isinstance(meta.get("fields"), dict):
        raise InputError(f"{str(p)!r} is damaged: its metadata has no 'fields' object")
    return meta


def _member(npz: np.lib.npyio.NpzFile, p: Path, key: str, ndim: int) -> np.ndarray:
    shape, dtype = _header(npz, p, key)
    if dtype != np.dtype("<f8") or len(shape) != ndim:
        raise InputError(
            f"{str(p)!r} is damaged: {key!r} is a {len(shape)}-d {dtype} array, "
            f"not a {ndim}-d float64 one"
        )
    return np.asarray(_load(npz, p, key), dtype=np.float64)


# -- fields ----------------------------------------------------------------------------------


def encode_real(v: float | None) -> float | str | None:
    """A float as strict JSON: itself if finite, else ``"NaN"``, ``"Infinity"``, ...

    Parameters
    ----------
    v : float or None
        The number.

    Returns
    -------
    float, str or None
        The JSON value (None stays None).
    """
    if v is None:
        return None
    v = float(v)
    if math.isfinite(v):
        return v
    return "NaN" if math.isnan(v) else ("Infinity" if v > 0 else "-Infinity")


def _real(v: object, finite: bool) -> float:
    if isinstance(v, str) and v in _NONFINITE and not finite:
        return _NONFINITE[v]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError("not a number" if not finite else "not a finite number")
    out = float(v)
    if finite and not math.isfinite(out):
        raise ValueError("not a finite number")
    return out


def _vector(v: object, finite: bool) -> np.ndarray:
    if not isinstance(v, list) or len(v) != 4:
        raise ValueError("not a list of 4 numbers")
    return np.array([_real(a, finite) for a in v])


def _params(v: object) -> MappingProxyType:
    if not isinstance(v, dict):
        raise ValueError("not an object of numbers")
    return MappingProxyType({str(k): _real(a, True) for k, a in v.items()})


def _pair(v: object) -> tuple[float, float]:
    if not (isinstance(v, list) and len(v) == 2):
        raise ValueError("a bound is not a pair [lo, hi]")
    lo, hi = (_real(a, False) for a in v)
    if not lo < hi:
        raise ValueError(f"a bound [{lo}, {hi}] does not have lo < hi")
    return lo, hi


def _bounds(v: object) -> MappingProxyType:
    """A plan's bounds: ``qb_bound`` a number, ``input_bounds`` a pair, ``position_bounds``
    an object of pairs (each key optional)."""
    if not isinstance(v, dict) or not set(v) <= {"qb_bound", "input_bounds", "position_bounds"}:
        raise ValueError("not an object of qb_bound, input_bounds, position_bounds")
    out: dict[str, object] = {}
    if "qb_bound" in v:
        out["qb_bound"] = _real(v["qb_bound"], True)
    if "input_bounds" in v:
        out["input_bounds"] = _pair(v["input_bounds"])
    if "position_bounds" in v:
        pb = v["position_bounds"]
        if not isinstance(pb, dict):
            raise ValueError("position_bounds is not an object of pairs")
        out["position_bounds"] = {str(k): _pair(p) for k, p in pb.items()}
    return MappingProxyType(out)


def _typed(kind: type) -> Callable[[object], object]:
    def check(v: object) -> object:
        if type(v) is not kind:
            raise ValueError(f"not a {kind.__name__}")
        return v

    return check


#: Decoders of a field's JSON value, by kind.
_KINDS: dict[str, Callable[[object], object]] = {
    "bool": _typed(bool),
    "str": _typed(str),
    "int": _typed(int),
    "real": lambda v: _real(v, False),
    "finite": lambda v: _real(v, True),
    "real?": lambda v: None if v is None else _real(v, False),
    "vec4": lambda v: _vector(v, False),
    "finite4": lambda v: _vector(v, True),
    "params": _params,
    "bounds": _bounds,
}


def decode_field(fields: dict, name: str, kind: str, p: object) -> object:
    """One field of a file's metadata, checked and converted.

    Parameters
    ----------
    fields : dict
        The metadata's ``fields`` object.
    name : str
        The field.
    kind : str
        ``"bool"``, ``"str"``, ``"int"``, ``"real"`` (NaN and infinities allowed),
        ``"finite"``, ``"real?"`` (a real or None), ``"vec4"``, ``"finite4"`` (lists of 4
        reals, as ndarray shape (4,)), ``"params"`` (an object of finite reals) or
        ``"bounds"`` (a plan's bounds: ``qb_bound``, ``input_bounds``, ``position_bounds``).
    p : object
        The file, for the message.

    Returns
    -------
    object
        The value.

    Raises
    ------
    InputError
        The field is missing or not of its kind.
    """
    if name not in fields:
        raise InputError(f"{str(p)!r} is damaged: field {name!r} is missing")
    try:
        return _KINDS[kind](fields[name])
    except ValueError as err:
        raise InputError(f"{str(p)!r} is damaged: field {name!r}: {err}") from None


# -- plans -----------------------------------------------------------------------------------

#: Every field of a Plan but its trajectory, with the kind of its JSON value.
PLAN_FIELDS = {
    "success": "bool",
    "message": "str",
    "planner": "str",
    "system": "str",
    "shift": "finite",
    "T": "finite",
    "J": "real",
    "q_max": "real?",
    "solve_time_s": "real",
    "check_time_s": "real",
    "residual": "vec4",
    "status": "str",
    "iterations": "int",
    "n_grid": "int",
    "discretisation": "str",
    "qb_peak": "real",
    "input_peak": "real",
    "params": "params",
    "x0": "finite4",
    "xf": "finite4",
    "cost": "str",
    "bounds": "bounds",
}


def _nodes(q: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev-Gauss nodes on [-1, 1] (ascending) and their barycentric weights."""
    s = -np.cos((2 * np.arange(q) + 1) * np.pi / (2 * q))
    w = np.array([1.0 / np.prod(s[i] - np.delete(s, i)) for i in range(q)])
    return s, w / np.max(np.abs(w))


class SampledTrajectory:
    """A loaded plan's motion: a degree ``q - 1`` polynomial through the stored samples of
    each segment (barycentric form), for the state and the input alike.

    Where the saved motion is smooth inside each segment, which holds for every built-in
    planner because the segments end at its breakpoints (see
    ``pdfbench.planning.plan.breakpoints``), this
    reproduces the original ``sample()`` to rounding: measured on a 300001-point grid, at
    most 1e-14 relative to the state's magnitude (4e-13 for a 20 pi cart-pole shift). A
    trajectory whose kinks are unknown is reproduced to the error of polynomial
    interpolation across the kink near it (1e-8 in x, 3e-5 in u for a transfer's 100
    Hermite-Simpson intervals on 256 uniform segments).

    Parameters
    ----------
    model : PDFModel
        The system.
    edges : ndarray, shape (m + 1,)
        Segment boundaries [s], strictly increasing from 0 to T.
    x : ndarray, shape (m, q, 4)
        States at the Chebyshev-Gauss points of each segment.
    u : ndarray, shape (m, q)
        Auxiliary input ``q_b''`` [rad/s^2] at the same points.
    """

    def __init__(self, model: PDFModel, edges: np.ndarray, x: np.ndarray, u: np.ndarray) -> None:
        self.model, self.edges, self.x, self.u = model, edges, x, u
        self.T = float(edges[-1])

    def __repr__(self) -> str:
        m, q = self.u.shape
        return f"SampledTrajectory(model={self.model.name!r}, segments={m}, points={q})"

    @property
    def breakpoints(self) -> np.ndarray:
        """Segment boundaries [s], shape (m + 1,): re-saving keeps the same segments."""
        return self.edges

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The motion at times ``t``.

        Parameters
        ----------
        t : ndarray, shape (n,)
            Times in ``[0, T]`` [s].

        Returns
        -------
        x : ndarray, shape (n, 4)
            States.
        u : ndarray, shape (n,)
            Auxiliary input ``q_b''`` [rad/s^2].
        """
        t = np.asarray(t, dtype=float).ravel()
        s, w = _nodes(self.u.shape[1])
        x, u = np.empty((t.size, 4)), np.empty(t.size)
        m = self.u.shape[0]
        for lo in range(0, t.size, 65536):  # bounded temporaries for 10^7 times
            tt = t[lo : lo + 65536]
            k = np.clip(np.searchsorted(self.edges, tt, side="right") - 1, 0, m - 1)
            a, b = self.edges[k], self.edges[k + 1]
            d = (2.0 * (tt - a) / (b - a) - 1.0)[:, None] - s[None, :]
            hit = d == 0.0
            c = w / np.where(hit, 1.0, d)
            row = hit.any(axis=1)
            c[row] = hit[row]  # exactly on a node: that sample
            c /= c.sum(axis=1, keepdims=True)
            x[lo : lo + 65536] = np.einsum("nj,nja->na", c, self.x[k])
            u[lo : lo + 65536] = np.einsum("nj,nj->n", c, self.u[k])
        return x, u


def _segments(trajectory: object, T: float) -> np.ndarray:
    """At least MIN_SEGMENTS segment boundaries, every breakpoint among them."""
    b = breakpoints(trajectory, T)
    b = b[np.concatenate([[True], np.diff(b) > 1e-12 * T])]
    b[-1] = T
    parts = [
        np.linspace(lo, hi, max(1, math.ceil(MIN_SEGMENTS * (hi - lo) / T)) + 1)[:-1]
        for lo, hi in zip(b[:-1], b[1:], strict=True)
    ]
    return np.concatenate([*parts, [T]])


def _sample_times(edges: np.ndarray, q: int) -> np.ndarray:
    s, _ = _nodes(q)
    a, b = edges[:-1, None], edges[1:, None]
    return (a + (b - a) * (1.0 + s[None, :]) / 2.0).ravel()


def plan_fields(plan: Plan) -> dict:
    """The JSON fields of a plan's file (every field but the trajectory).

    Parameters
    ----------
    plan : Plan
        The plan.

    Returns
    -------
    dict
        JSON-ready, floats through :func:`encode_real`.
    """
    out = {}
    for name, kind in PLAN_FIELDS.items():
        v = getattr(plan, name)
        if kind in ("vec4", "finite4"):
            v = [encode_real(a) for a in np.asarray(v, dtype=float).ravel()]
        elif kind == "params":
            v = {str(k): encode_real(a) for k, a in v.items()}
        elif kind == "bounds":
            v = _encode_bounds(v)
        elif kind in ("real", "finite", "real?"):
            v = encode_real(v)
        elif kind == "int":
            v = int(v)
        elif kind == "bool":
            v = bool(v)
        out[name] = v
    return out


def _encode_bounds(bounds) -> dict:
    out: dict[str, object] = {}
    for key, v in bounds.items():
        if key == "qb_bound":
            out[key] = encode_real(v)
        elif key == "input_bounds":
            out[key] = [encode_real(a) for a in v]
        else:
            out[key] = {str(n): [encode_real(a) for a in p] for n, p in v.items()}
    return out


def save_plan(plan: Plan, path: object) -> Path:
    """Write ``plan`` to one ``.npz`` file (the format of this module).

    Parameters
    ----------
    plan : Plan
        The plan; a failed one (no trajectory) is written with empty arrays.
    path : str or os.PathLike
        The file to write.

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    InputError
        The file cannot be written.
    """
    q = POINTS_PER_SEGMENT
    if plan.trajectory is None:
        edges, t = np.empty(0), np.empty(0)
        x, u, tau = np.empty((0, 4)), np.empty(0), np.empty(0)
        traj = None
    else:
        edges = _segments(plan.trajectory, plan.T)
        t = _sample_times(edges, q)
        x, u = plan.sample(t)
        tau = plan.physical_input(t)
        traj = {"segments": edges.size - 1, "points_per_segment": q, "nodes": "chebyshev-gauss"}
    arrays = {"edges": edges, "t": t, "x": x, "u": u, "tau": tau}
    return write_archive(path, PLAN_FORMAT, plan_fields(plan), arrays, trajectory=traj)


#: The arrays of a plan's file and their dimensions.
_PLAN_ARRAYS = {"edges": 1, "t": 1, "x": 2, "u": 1, "tau": 1}


def load_plan(path: object, cls: type[Plan] | None = None) -> Plan:
    """Read a plan written by :func:`save_plan` (or :meth:`~pdfbench.planning.Plan.save`).

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    cls : type, optional
        The class to build (default :class:`~pdfbench.planning.Plan`).

    Returns
    -------
    Plan
        Every field as saved; its trajectory (if it had one) a :class:`SampledTrajectory`
        on the model ``pdfbench.models.make(system, **params)``.

    Raises
    ------
    InputError
        Missing, foreign, newer or damaged file (see the module), or a system this
        installation does not know.
    """
    from .plan import Plan

    meta, arrays = read_archive(path, PLAN_FORMAT, _PLAN_ARRAYS)
    saved = {"bounds": {}, **meta["fields"]}  # files written before plans kept their bounds
    fields = {n: decode_field(saved, n, k, path) for n, k in PLAN_FIELDS.items()}
    if not fields["T"] > 0.0:
        raise InputError(f"{str(path)!r} is damaged: field 'T' is not positive")
    traj = meta.get("trajectory")
    trajectory = None if traj is None else _trajectory(path, traj, arrays, fields)
    plan = (cls or Plan)(**fields, trajectory=trajectory)
    _check_claims(path, plan, saved, arrays)
    return plan


def _check_claims(path: object, plan: Plan, saved: dict, arrays: dict) -> None:
    """Refuse a plan whose fields do not make the problem they claim: a cost, a bound or a
    shift that no plan of this version writes, parameters the model would fill in, or a
    model whose physical input differs from the saved one (another system of that name)."""
    shift = float(plan.xf[0] - plan.x0[0])
    if math.isfinite(shift) and not abs(plan.shift - shift) <= 1e-12 * max(1.0, abs(shift)):
        raise InputError(f"{str(path)!r} is damaged: its shift is not xf[0] - x0[0] = {shift:g}")
    if plan.trajectory is None:  # its system may be a plugin's this installation lacks
        return
    missing = sorted(set(plan.trajectory.model.params) - set(saved.get("params", {})))
    if missing:
        raise InputError(f"{str(path)!r} is damaged: its params lack {', '.join(missing)}")
    try:
        plan.problem  # noqa: B018 - validates the cost and the bounds as the planners do
    except InputError as err:
        raise InputError(f"{str(path)!r} is damaged: its problem is not valid: {err}") from None
    # on every saved sample: near rest (the first ones) two systems can agree
    tau = plan.trajectory.model.physical_input.columns(arrays["x"], arrays["u"]).ravel()
    want = arrays["tau"]
    if not np.allclose(tau, want, rtol=1e-9, atol=1e-9 * max(1.0, float(np.max(np.abs(want))))):
        raise InputError(
            f"{str(path)!r}: the system {plan.system!r} here has other dynamics than the "
            "plan's (its input differs on the saved motion): another system of that name?"
        )


def _trajectory(path: object, traj: object, arrays: dict, fields: dict) -> SampledTrajectory:
    """The loaded motion, every array checked against the segments it claims."""
    from ..models import make

    def bad(what: str) -> InputError:
        return InputError(f"{str(path)!r} is damaged: {what}")

    if not isinstance(traj, dict) or traj.get("nodes") != "chebyshev-gauss":
        raise bad("its 'trajectory' metadata is not {segments, points_per_segment, nodes}")
    m, q = traj.get("segments"), traj.get("points_per_segment")
    if not all(type(v) is int for v in (m, q)) or not (m >= 1 and 2 <= q <= 32):
        raise bad(f"segments {m!r} and points_per_segment {q!r} are not 1.. and 2..32")
    n, T = m * q, fields["T"]
    want = {"edges": (m + 1,), "t": (n,), "x": (n, 4), "u": (n,), "tau": (n,)}
    for key, shape in want.items():
        if arrays[key].shape != shape:
            raise bad(f"{key!r} has shape {arrays[key].shape}, not {shape}")
    for key in ("edges", "t", "x", "u"):
        if not np.all(np.isfinite(arrays[key])):
            raise bad(f"{key!r} holds non-finite values")
    e = arrays["edges"]
    if e[0] != 0.0 or abs(e[-1] - T) > 1e-12 * T or not np.all(np.diff(e) > 0):
        raise bad(f"'edges' do not increase from 0 to T = {T:g} s")
    if np.max(np.abs(arrays["t"] - _sample_times(e, q))) > 1e-9 * T:
        raise bad("'t' is not at the Chebyshev-Gauss points of the segments")
    system = fields["system"]
    try:
        model = make(system, **fields["params"])
    except InputError as err:  # unknown system (register a plugin's first) or parameter
        raise InputError(f"{str(path)!r}: the plan's system {system!r}: {err}") from None
    e = e.copy()
    e[-1] = T
    return SampledTrajectory(model, e, arrays["x"].reshape(m, q, 4), arrays["u"].reshape(m, q))
