"""The Beta planner's compiled fast path: C that CasADi generates, compiled once per system.

Every function of the library is CasADi's own code generation of a function the reference
path evaluates through CasADi (:func:`functions`): the residual scans that build the
response table, the whole root search of :func:`pdfbench.planning.rootfind.root_function`
(bracket, Hermite start, Newton with its acceptance rule and its bisection safeguard), and
:func:`~pdfbench.planning.rootfind.verdict_function`, the independent RK4 check of the full
model (6) with its pass rule, plus their maps over :data:`CHUNK` shifts for batches. There
is no hand-written C: the compiled and the reference path are one definition, evaluated by
two machines, and give the same numbers bit for bit (``-ffp-contract=off``).

The file is compiled with the system C compiler (``$PDFBENCH_CC``, ``$CC``, ``cc``,
``gcc`` or ``clang``) into a shared library in the user cache
(:func:`pdfbench.cache.private_cache_dir`), named by :func:`cache_key` (a hash of the C
source, the compiler, its command and flags, the CasADi version and the platform), so a
later process loads it in about a millisecond. Its functions are called through ctypes in
CasADi's calling convention, on preallocated buffers (:class:`Call`): a plan costs two
foreign calls (the root search, then the check) and no CasADi call.

Trust model: loading a library runs its code, so only a library this user built is
loaded. The cache folder is created 0700 whatever the umask; a folder, library or sidecar
owned by another user or writable by group or others is refused (a one-line
RuntimeWarning, and the CasADi path runs), as is a folder above the cache in which
another user could rename it. Each library ``beta-KEY.so`` is built in a private
temporary folder, made owner-only explicitly, hashed, loaded from there, and renamed into
place beside its sidecar ``beta-KEY.json`` (its key, size and SHA-256, written 0600 and
renamed atomically). A later process reads the library once through one descriptor,
hashes those bytes and loads the file only if the sidecar names the same key and hash
and the path still names the same inode, size and mtime; a missing or unreadable
sidecar, a different hash (a truncated, damaged or swapped library) or a changed file
means a fresh build that replaces it, never a load. Not covered: code running as this
same user (it can change anything this user can), and a library damaged in place while
a process has it loaded.

The cache is bounded: after a process installs a library, the libraries beyond
``$PDFBENCH_CACHE_MAX_MB`` megabytes (of 2**20 bytes; default 256) are removed least
recently used first, never the one just installed. "Used" is the sidecar's mtime, set when
a process installs or loads the library. Eviction holds an exclusive ``flock`` on the
folder's ``.lock`` and removes a sidecar before its library, so a half-removed entry is a
missing sidecar: a rebuild, never a load. A process that has a library loaded keeps its
mapping when the file is removed; one that finds it gone between the check and the load
builds it afresh. Two processes that need the same missing library build it once: the
second waits on the first's lock ``.lock-KEY`` (removed by its holder on release) and
then loads what the first installed. ``pdfbench cache info`` and ``pdfbench cache clear``
show and empty the folder (:func:`cache_info`, :func:`clear_cache`).

Whatever the generated functions do not finish (an unreachable shift, a failed check, a
Newton iteration that needs Brent's method, options other than the defaults) the planner
hands to its reference CasADi path, so every message and retry is the reference one.
Where no compiler exists, or ``PDFBENCH_NO_COMPILE=1``, or compilation fails, the
reference path runs for every plan; :func:`pdfbench.planning.beta.fast_backend` says
which path a model gets and why.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import functools
import hashlib
import json
import math
import os
import platform
import re
import shutil
import stat
import subprocess
import sys
import tempfile
import threading
import time
import warnings
import weakref
from collections import OrderedDict
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - no flock (Windows): builds and eviction unlocked
    fcntl = None

import casadi as ca
import numpy as np

from ..cache import UntrustedCacheError, cache_dir, owner_only, private_cache_dir, shortcut
from ..models import Bound, PDFModel, System
from . import rootfind
from .check import rk4_checker, rk4_fused, rk4_parts
from .shape import BetaInput

__all__ = [
    "FastBeta",
    "build",
    "cache_info",
    "cache_key",
    "cache_limit",
    "clear_cache",
    "evict",
    "CACHE_MAX_MB",
    "compiler",
    "FAST_NODES",
    "Library",
    "FAST_STEPS",
    "OUT_SIZE",
    "CHUNK",
    "Call",
    "Generated",
    "TABLE_SIZES",
    "functions",
    "identity",
    "source",
]

#: Quadrature nodes and RK4 check steps the compiled path is generated for (the defaults
#: of plan_beta); other values run the reference path.
FAST_NODES = 32
FAST_STEPS = 250

#: Doubles per plan of :meth:`FastBeta.batch`: status, q_max, iterations, residual (4),
#: qb_peak, input_peak, solve time, check time.
OUT_SIZE = 11

#: Compiler flags. No contraction into fused multiply-adds, so that the C does the same
#: roundings as the CasADi virtual machine.
CFLAGS = ("-O2", "-fPIC", "-shared", "-fno-math-errno", "-ffp-contract=off")
#: Libraries linked after the source.
LIBS = ("-lm",)
#: Layout of the cache (library plus sidecar), part of the key: libraries of an older
#: layout, which have no sidecar, are never looked at.
CACHE_FORMAT = "pdfbench-beta-4"
#: Default bound on the libraries in the cache [MB of 2**20 bytes]; ``$PDFBENCH_CACHE_MAX_MB``
#: sets another.
CACHE_MAX_MB = 256.0
#: Seconds a process waits for another's build of the same library (the compiler itself may
#: take 600 s) and for the cache lock, before it goes ahead without them.
BUILD_WAIT_S = 900.0
LOCK_WAIT_S = 60.0

#: Sizes of the response tables the root functions read, points per row: a new (model, T)
#: starts on the first, and a plan a table cannot bracket goes on to the next (each twice
#: the intervals of the one before, scanning only the points it adds).
TABLE_SIZES = (17, 33, 65, 129, 257)
#: Shifts per call of the generated batch functions (a batch is cut into such chunks).
CHUNK = 256


def functions(model: PDFModel, residual: Bound | ca.Function) -> list[ca.Function]:
    """The functions the library exports, every one built from the planner's own definitions.

    Parameters
    ----------
    model : PDFModel
        Any model of the system (its parameters are an input of every function).
    residual : pdfbench.models.Bound or casadi.Function
        The planner's residual with :data:`FAST_NODES` nodes, or the system's function
        ``(q_max, T, p)`` behind it.

    Returns
    -------
    list of casadi.Function
        ``beta_scan_<n>`` (the residual at n amplitudes), ``beta_root_<m>`` (the root
        search of :func:`pdfbench.planning.rootfind.root_function` on a table of m points
        per row), ``beta_verdict`` (:func:`~pdfbench.planning.rootfind.verdict_function`
        on the RK4 checker of :func:`pdfbench.planning.check.checker`), and both for
        :data:`CHUNK` shifts at once, ``beta_root_257x256`` and ``beta_verdict_batch``.
    """
    model = model.system.symbolic()
    residual = getattr(residual, "fn", residual)
    ins = residual.sx_in()
    residual = ca.Function(
        "beta_residual", ins, ca.cse(residual.call(ins)), residual.name_in(), residual.name_out()
    )
    n_p = model.pvec.numel()
    scans = [
        residual.map(f"beta_scan_{2 * m - 1}", "serial", 2 * m - 1, [1, 2], []) for m in TABLE_SIZES
    ]
    newton = rootfind.newton_function(residual)
    roots = [rootfind.root_function(residual, m, newton=newton) for m in TABLE_SIZES]
    verdict = rootfind.verdict_function(rk4_checker(model, BetaInput(), FAST_STEPS), n_p)
    batch = [
        rootfind.root_function(residual, TABLE_SIZES[-1], CHUNK),
        verdict.map("beta_verdict_batch", "serial", CHUNK, [1, 3, 4], []),
    ]
    return [*scans, *roots, verdict, *batch]


def source(model: PDFModel, residual: Bound | ca.Function) -> str:
    """The C source of the fast path of a system, all of it generated by CasADi.

    Parameters
    ----------
    model : PDFModel
        Any model of the system. The generated functions take the parameter vector as an
        input, so the source (and the library) is the same for every parameter set.
    residual : pdfbench.models.Bound or casadi.Function
        As for :func:`functions`.

    Returns
    -------
    str
        One translation unit.
    """
    cg = ca.CodeGenerator("pdfbench_beta.c", {"with_header": False})
    for fn in functions(model, residual):
        cg.add(fn)
    return cg.dump()


def identity(model: PDFModel, residual: Bound | ca.Function) -> str:
    """What determines the library's source, and costs a few milliseconds to tell.

    Generating the source takes a fifth of a second (CasADi builds and writes every
    function), so the cache names a library by this instead: the code of the modules that
    generate it (this one, :mod:`~pdfbench.planning.rootfind`, :mod:`~pdfbench.planning.check`
    and :mod:`~pdfbench.planning.shape`), and the system's residual, RK4 step and input as
    CasADi serialises them. The same identity generates the same source; only a build
    generates it.

    Parameters
    ----------
    model : PDFModel
        Any model of the system.
    residual : pdfbench.models.Bound or casadi.Function
        As for :func:`functions`.

    Returns
    -------
    str
    """
    model = model.system.symbolic()
    step, tau = rk4_fused(model, BetaInput(), FAST_STEPS), rk4_parts(model, BetaInput(), 1)[1]
    fns = (getattr(residual, "fn", residual), step, tau)
    return "\0".join([_generator_code(), *(fn.serialize() for fn in fns)])


@functools.cache
def _generator_code() -> str:
    from . import check, shape

    mods = (sys.modules[__name__], rootfind, check, shape)
    return "\0".join(Path(m.__file__).read_text(encoding="utf-8") for m in mods)


def compiler() -> tuple[str | None, str]:
    """The C compiler the fast path uses, or None and the reason there is none.

    Returns
    -------
    path : str or None
        The compiler executable.
    reason : str
        Why there is none (empty when there is one).
    """
    env = os.environ
    names = ("PDFBENCH_NO_COMPILE", "PDFBENCH_CC", "CC", "PATH")
    return _compiler(*(env.get(k) for k in names))


@functools.lru_cache(maxsize=8)
def _compiler(no_compile, pdfbench_cc, cc, path_env) -> tuple[str | None, str]:
    # Looked up once per environment: each new parameter set asks, and PATH lookups cost
    # a fifth of a millisecond.
    if (no_compile or "").strip() not in ("", "0"):
        return None, "PDFBENCH_NO_COMPILE is set"
    for cand in (pdfbench_cc, cc, "cc", "gcc", "clang"):
        if cand:
            path = shutil.which(cand, path=path_env)
            if path:
                return path, ""
    return None, "no C compiler found (set PDFBENCH_CC or CC)"


def cache_key(src: str, cc: str) -> str:
    """The name key of the library built from what ``src`` names, by ``cc``.

    Parameters
    ----------
    src : str
        What determines the C source (:func:`identity`).
    cc : str
        The compiler executable (:func:`compiler`).

    Returns
    -------
    str
        24 hex digits of the SHA-256 of the cache layout, ``src``, the CasADi version,
        the compiler (its path, the file it resolves to with its size and mtime, so an
        upgraded compiler builds afresh), the flags and libraries, and the platform.
    """
    real = os.path.realpath(cc)
    try:
        st = os.stat(real)
        ident = f"{real}:{st.st_size}:{st.st_mtime_ns}"
    except OSError:
        ident = real
    parts = [CACHE_FORMAT, src, ca.__version__, cc, ident, " ".join(CFLAGS), " ".join(LIBS)]
    parts += [sys.platform, platform.machine()]
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:24]


def _identity(st: os.stat_result) -> tuple[int, int, int, int]:
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns


_OPEN_FLAGS = (
    os.O_RDONLY
    | getattr(os, "O_NOFOLLOW", 0)  # a symbolic link is refused, not followed
    | getattr(os, "O_NONBLOCK", 0)  # a FIFO planted under the name cannot block the open
    | getattr(os, "O_CLOEXEC", 0)
)


def _read_owned(path: Path) -> tuple[bytes, os.stat_result] | None:
    """A cache file's bytes and status, both from one descriptor; None if it cannot be read.

    Parameters
    ----------
    path : pathlib.Path
        The library or sidecar.

    Returns
    -------
    (bytes, os.stat_result) or None
        None when the file is missing, unreadable or changed while read (the caller
        rebuilds).

    Raises
    ------
    UntrustedCacheError
        A symbolic link, not a regular file, another user's or writable by others.
    """
    try:
        fd = os.open(path, _OPEN_FLAGS)
    except FileNotFoundError:
        return None
    except OSError as e:
        if e.errno in (errno.ELOOP, errno.EMLINK):  # what O_NOFOLLOW reports on a link
            raise UntrustedCacheError(f"{path} is a symbolic link") from None
        return None
    try:
        st = os.fstat(fd)  # the checks are on the file read, not on whatever the name holds
        if not stat.S_ISREG(st.st_mode):
            raise UntrustedCacheError(f"{path} is not a regular file")
        owner_only(st, path)
        chunks = []
        while chunk := os.read(fd, 1 << 20):
            chunks.append(chunk)
        after = os.fstat(fd)
    except OSError:
        return None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) != st.st_size or _identity(after) != _identity(st):
        return None  # written to while read: not the file that was checked
    return data, st


def _verified(lib: Path, meta: Path, key: str) -> bool:
    """Whether ``lib`` is the library its sidecar ``meta`` recorded for ``key``.

    The library is read once and its bytes hashed; it counts only if the path still names
    the same inode, size and mtime afterwards, so the file the loader opens is the one
    hashed (only this user can write the folder, see :func:`~pdfbench.cache.private_cache_dir`).

    Parameters
    ----------
    lib, meta : pathlib.Path
        ``beta-KEY.so`` and ``beta-KEY.json``.
    key : str
        The expected key.

    Returns
    -------
    bool
        False: missing, unreadable, or not what the sidecar recorded (rebuild).

    Raises
    ------
    UntrustedCacheError
        Either file belongs to another user or is writable by others.
    """
    got, side = _read_owned(lib), _read_owned(meta)
    if got is None or side is None:
        return False
    try:
        rec = json.loads(side[0])
    except ValueError:
        return False
    data, st = got
    expected = {"format": CACHE_FORMAT, "key": key, "size": len(data)}
    if not isinstance(rec, dict) or any(rec.get(k) != v for k, v in expected.items()):
        return False
    if rec.get("sha256") != hashlib.sha256(data).hexdigest():
        return False
    try:
        return _identity(os.stat(lib, follow_symlinks=False)) == _identity(st)
    except OSError:
        return False


@contextlib.contextmanager
def _fresh_build(src: str, cc: str, folder: Path, name: str) -> Iterator[tuple[Path, str, int]]:
    """Compile ``src`` in a private temporary folder of ``folder``, made owner-only.

    Parameters
    ----------
    src : str
        The C source.
    cc : str
        The compiler.
    folder : pathlib.Path
        The checked cache folder (the temporary folder is inside it, so the rename into
        place is atomic).
    name : str
        The library's file name.

    Yields
    ------
    (pathlib.Path, str, int)
        The library (removed with the folder unless renamed away), its SHA-256 and size.
    """
    with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
        os.chmod(tmp, 0o700)  # mkdtemp's mode already, stated rather than relied on
        Path(tmp, "pdfbench_beta.c").write_text(src)
        # relative names, run inside the folder: no temporary path reaches the output
        proc = subprocess.run(
            [cc, *CFLAGS, "-o", name, "pdfbench_beta.c", *LIBS],
            cwd=tmp,
            capture_output=True,
            text=True,
            timeout=600,
        )
        if proc.returncode != 0:
            raise RuntimeError(
                f"{cc} failed ({proc.returncode}): {proc.stderr.strip()[-2000:] or proc.stdout}"
            )
        so = Path(tmp, name)
        os.chmod(so, 0o700)  # the compiler's mode follows the umask (0777 under umask 0)
        got = _read_owned(so)
        if got is None:
            raise RuntimeError(f"{cc} wrote no readable library")
        yield so, hashlib.sha256(got[0]).hexdigest(), len(got[0])


def _install(
    so: Path, digest: str, size: int, key: str, lib: Path, meta: Path, system: str = ""
) -> None:
    """Write the sidecar (0600, exclusive) and rename library and sidecar into place.

    Each rename is atomic, so another process sees no file or a whole one; between the
    two it may see a new library with an old sidecar, which fails the hash and rebuilds.

    Parameters
    ----------
    so : pathlib.Path
        The library just built, in its private build folder.
    digest : str
        Its SHA-256 (hex).
    size : int
        Its size [bytes].
    key : str
        Its :func:`cache_key`.
    lib, meta : pathlib.Path
        Where the library and its sidecar go.
    """
    # the system's name is for `pdfbench cache info` only; loading never reads it
    record = {"format": CACHE_FORMAT, "key": key, "sha256": digest, "size": size}
    record["system"] = system
    tmp_meta = so.with_suffix(".json")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(tmp_meta, flags, 0o600)
    try:
        os.fchmod(fd, 0o600)  # whatever the umask
        with os.fdopen(fd, "w", closefd=False) as f:
            json.dump(record, f, sort_keys=True)
    finally:
        os.close(fd)
    os.replace(so, lib)
    os.replace(tmp_meta, meta)


class Generated:
    """One function of a library, called through CasADi's C calling convention.

    Parameters
    ----------
    lib : ctypes.CDLL
        The loaded library.
    name : str
        The function's name (see :func:`functions`).
    """

    def __init__(self, lib: ctypes.CDLL, name: str) -> None:
        self.name = name
        self.fn = getattr(lib, name)
        # no argtypes: the arguments are ready-made pointers, which ctypes then passes
        # without a conversion (a fifth of a call's cost)
        self.fn.argtypes = None
        self.fn.restype = ctypes.c_int
        work = getattr(lib, f"{name}_work")
        sizes = [ctypes.c_longlong() for _ in range(4)]
        work.argtypes = [ctypes.POINTER(ctypes.c_longlong)] * 4
        work(*sizes)
        self.sz_arg, self.sz_res, self.sz_iw, self.sz_w = (max(int(v.value), 1) for v in sizes)

    def bind(self, inputs: list[int], outputs: list[int]) -> Call:
        """A call of the function on fixed buffers (addresses of doubles).

        Parameters
        ----------
        inputs, outputs : list of int
            The address of each input and output, 0 for an output not wanted.

        Returns
        -------
        Call
        """
        return Call(self, inputs, outputs)


class Call:
    """A generated function bound to its buffers and its own work arrays; ``call()`` runs it
    (0 on success). Not for two threads at once: each thread binds its own."""

    def __init__(self, gen: Generated, inputs: list[int], outputs: list[int]) -> None:
        self.arg = (ctypes.c_void_p * gen.sz_arg)(*inputs)
        self.res = (ctypes.c_void_p * gen.sz_res)(*outputs)
        self.iw = np.zeros(gen.sz_iw, dtype=np.int64)
        self.w = np.zeros(gen.sz_w)
        ptrs = (ctypes.addressof(self.arg), ctypes.addressof(self.res))
        ptrs += (self.iw.ctypes.data, self.w.ctypes.data)
        self.call = functools.partial(gen.fn, *(ctypes.c_void_p(a) for a in ptrs), 0)
        # the call holds on to the buffers its addresses point into, not to this Call: a
        # cycle would leave a dropped model's work arrays to the cyclic collector
        self.call.buffers = (self.arg, self.res, self.iw, self.w)

    def point(self, inputs: dict[int, int], keep: object = None):
        """This call with some input slots pointed at other buffers first, as a callable.

        Parameters
        ----------
        inputs : dict of int to int
            One or two input indices -> address of doubles, set before every call (a few
            tens of ns each), so that one bound call serves every parameter set of a system.
        keep : object, optional
            What the addresses point into, held by the callable.

        Returns
        -------
        callable
            Runs the call (0 on success); hold the lock of the buffers around it.
        """
        arg, run, pairs = self.arg, self.call, tuple(inputs.items())
        if not 1 <= len(pairs) <= 2:
            raise ValueError(f"one or two input slots, got {len(pairs)}")
        (i, a), (j, b) = pairs[0], pairs[-1]  # at most two slots: no loop on the hot path

        def call() -> int:
            arg[i] = a
            arg[j] = b
            return run()

        call.keep = keep
        return call


def _doubles(n: int) -> tuple[ctypes.Array, int]:
    buf = (ctypes.c_double * n)()
    return buf, ctypes.addressof(buf)


@dataclass
class Library:
    """The loaded library of one system (shared by every parameter set of it).

    Attributes
    ----------
    path : pathlib.Path
        The shared library.
    compiled_now : bool
        Whether this process compiled it (False: loaded from the cache).
    build_time_s : float
        Source generation, compilation (if any) and loading [s].
    loaded_from : pathlib.Path or None
        The file actually loaded when it is not :attr:`path`: a library compiled now is
        loaded from its private build folder before it is renamed to :attr:`path`.
    """

    path: Path
    compiled_now: bool
    build_time_s: float
    loaded_from: Path | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        lib = ctypes.CDLL(str(self.loaded_from or self.path))
        self._lib = lib
        self.scan = {2 * m - 1: Generated(lib, f"beta_scan_{2 * m - 1}") for m in TABLE_SIZES}
        self.root = {m: Generated(lib, f"beta_root_{m}") for m in TABLE_SIZES}
        self.verdict = Generated(lib, "beta_verdict")
        self.root_batch = Generated(lib, f"beta_root_{TABLE_SIZES[-1]}x{CHUNK}")
        self.verdict_batch = Generated(lib, "beta_verdict_batch")
        self._bind_shared()

    def _bind_shared(self) -> None:
        """One set of buffers and bound calls for every parameter set of the system.

        A new parameter set then binds nothing: its calls point the parameter (and table)
        slots of these at its own arrays (:meth:`Call.point`), which is what made its
        first plan cost tens of microseconds more than a warm one.
        """
        d = ctypes.sizeof(ctypes.c_double)
        self.x, xp = _doubles(4)
        self.root_out, rp = _doubles(5)
        self.verdict_out, vp = _doubles(7)
        outs = [rp + i * d for i in range(5)]
        self.root_calls = {m: self.root[m].bind([xp, xp + d, 0, 0], outs) for m in TABLE_SIZES}
        self.verdict_call = self.verdict.bind(
            [xp + 3 * d, xp + d, xp, xp + 2 * d, 0], [vp, vp + d, vp + 5 * d, vp + 6 * d]
        )
        self.scan_calls = {n: g.bind([0, 0, 0], [0, 0, 0]) for n, g in self.scan.items()}
        self.scan_sizes = tuple(sorted(self.scan_calls, reverse=True))
        #: Held around a call and the read of its outputs: every parameter set of the
        #: system shares the buffers (re-entrant: a table is scanned inside a plan's hold).
        self.lock = threading.RLock()


class FastBeta:
    """A system's library seen from one model's parameters.

    Parameters
    ----------
    lib : Library
        The system's loaded library.
    params : ndarray, shape (n_p,)
        The model's parameter vector (``model.pvec``).

    Attributes
    ----------
    x : ctypes array of 4 doubles
        The inputs ``shift, T, check_tol, q_max`` of the calls (the system's, shared).
    root_out : ctypes array of 5 doubles
        ``flag, q_max, iterations, lo, hi`` of the last root call.
    verdict_out : ctypes array of 7 doubles
        ``good, residual (4), qb_peak, input_peak`` of the last verdict call.
    verdict : callable
        The check of ``q_max = x[3]`` at this model's parameters.
    lock : threading.RLock
        The system's: held around a call and the read of its outputs.
    """

    def __init__(self, lib: Library, params: np.ndarray) -> None:
        self.lib = lib
        self.params = np.ascontiguousarray(params, dtype=float).ravel()
        self.params_ptr = self.params.ctypes.data
        self.x, self.root_out, self.verdict_out = lib.x, lib.root_out, lib.verdict_out
        self.lock = lib.lock
        self.verdict = lib.verdict_call.point({4: self.params_ptr})
        self.tables: OrderedDict = OrderedDict()
        self.limit: tuple[float, str] | None = None  # the working limit without a bound
        self.templates: tuple[dict, dict] = ({}, {})  # the planner's shared Plan fields

    path = property(lambda self: self.lib.path, doc="The shared library.")
    compiled_now = property(lambda self: self.lib.compiled_now, doc="Compiled by this process.")
    build_time_s = property(lambda self: self.lib.build_time_s, doc="Build or load time [s].")

    def root(self, packed: np.ndarray):
        """The root search on a packed table (kept alive by the caller), as a call.

        Parameters
        ----------
        packed : ndarray, shape (9 m,)
            A table from :func:`pdfbench.planning.rootfind.pack_table`, m in
            :data:`TABLE_SIZES`.

        Returns
        -------
        callable
            Runs ``beta_root_<m>`` on ``shift = x[0]``, ``T = x[1]`` into :attr:`root_out`.
        """
        call = self.lib.root_calls[packed.size // rootfind.ROWS]
        return call.point({2: packed.ctypes.data, 3: self.params_ptr}, keep=packed)

    def scan(self, qs: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
        """``q_f(T; q)`` and ``d q_f(T)/dq`` at every ``q`` of ``qs``.

        The scans of the library are serial maps of one residual, so a point's values do not
        depend on the scan that computes them: any number of points is covered by the
        largest scans that fit, the rest by the smallest one, padded.

        Parameters
        ----------
        qs : ndarray, shape (n,)
            Amplitudes [rad], any n >= 1.
        T : float
            Duration [s].

        Returns
        -------
        vals, ders : ndarray, shape (n,)
        """
        qs = np.ascontiguousarray(qs, dtype=float).ravel()
        sizes = self.lib.scan_sizes
        n, small = qs.size, sizes[-1]
        buf = np.zeros(n + small)  # room for the padded last call
        buf[:n] = qs
        vals, ders, t = np.empty(buf.size), np.empty(buf.size), np.array([T], dtype=float)
        with self.lock:
            at = 0
            while at < n:
                size = next((k for k in sizes if k <= n - at), small)
                call = self.lib.scan_calls[size]
                call.arg[0], call.arg[1] = buf[at:].ctypes.data, t.ctypes.data
                call.arg[2] = self.params_ptr
                call.res[0], call.res[2] = vals[at:].ctypes.data, ders[at:].ctypes.data
                call.call()
                at += size
        return vals[:n], ders[:n]

    def batch(
        self, shifts: np.ndarray, T: float, packed: np.ndarray, verify: bool, tol: float
    ) -> np.ndarray:
        """Every shift through the generated batch functions, on two threads for large batches.

        Parameters
        ----------
        shifts : ndarray, shape (n,)
        T : float
        packed : ndarray
            The whole packed response table.
        verify : bool
        tol : float

        Returns
        -------
        ndarray, shape (n, OUT_SIZE)
            Per shift: 0 done or 1 (the reference path decides), q_max, iterations, the
            residual (4), qb_peak, input_peak, and the solve and check time per plan [s].
        """
        s = np.ascontiguousarray(shifts, dtype=float)
        out = np.zeros((s.size, OUT_SIZE))
        chunks = [(i, min(i + CHUNK, s.size)) for i in range(0, s.size, CHUNK)]
        threads = min(2, os.cpu_count() or 1) if s.size >= 2000 else 1
        parts = [chunks[k::threads] for k in range(threads)]
        run = functools.partial(self._chunks, s, T, packed, verify, tol, out)
        if threads == 1:
            run(parts[0])
        else:  # ctypes releases the GIL during each call: the threads run in parallel
            with ThreadPoolExecutor(threads) as pool:
                list(pool.map(run, parts))
        return out

    def _chunks(self, s, T, packed, verify, tol, out, chunks) -> None:
        """The batch functions on some chunks of ``s``, with this thread's own buffers."""
        shift, q, its = np.zeros(CHUNK), np.zeros(CHUNK), np.zeros(CHUNK)
        flag, res, qb, peak, good = (np.zeros(k * CHUNK) for k in (1, 4, 1, 1, 1))
        scal = np.array([T, tol])
        root = self.lib.root_batch.bind(
            [shift.ctypes.data, scal.ctypes.data, packed.ctypes.data, self.params_ptr],
            [flag.ctypes.data, q.ctypes.data, its.ctypes.data, 0, 0],
        ).call
        verdict = self.lib.verdict_batch.bind(
            [q.ctypes.data, scal.ctypes.data, shift.ctypes.data, scal.ctypes.data + 8,
             self.params_ptr],
            [good.ctypes.data, res.ctypes.data, qb.ctypes.data, peak.ctypes.data],
        ).call  # fmt: skip
        for lo, hi in chunks:
            n = hi - lo
            shift[:n], shift[n:] = s[lo:hi], 0.0
            t0 = time.perf_counter()
            root()
            t1 = time.perf_counter()
            o = out[lo:hi]
            o[:, 1], o[:, 2], o[:, 9] = q[:n], its[:n], (t1 - t0) / n
            back = flag[:n] != 0.0
            if verify:
                q[:n][back] = 0.0  # no check of a plan handed back
                verdict()
                o[:, 10] = (time.perf_counter() - t1) / n
                o[:, 3:7] = res.reshape(CHUNK, 4)[:n]
                o[:, 7], o[:, 8] = qb[:n], peak[:n]
                back |= good[:n] == 0.0
            o[:, 0] = back


#: system -> {(cache folder, compiler): its loaded library, or why there is none}: one per
#: system, shared by every parameter set of it.
_LIBS: weakref.WeakKeyDictionary = shortcut(weakref.WeakKeyDictionary())
_LIBS_LOCK = threading.Lock()


def build(model: PDFModel, residual: ca.Function) -> FastBeta | str:
    """The model's fast path: its system's library, loaded or compiled once; or why not.

    Parameters
    ----------
    model : PDFModel
        The system and its parameters.
    residual : casadi.Function
        The system's residual with :data:`FAST_NODES` nodes, ``p`` its last input
        (:func:`pdfbench.cache.shared_function`).

    Returns
    -------
    FastBeta or str
        The library bound to the model's parameters, or the reason the reference CasADi
        path runs instead.
    """
    cc, why = compiler()  # decided per model, as the environment says now
    if cc is None:
        return why
    try:
        where = (str(cache_dir()), cc)
    except UntrustedCacheError as e:  # a folder that cannot even be named: CasADi runs
        return _refused(e)
    with _LIBS_LOCK:  # threads of one worker load (or compile) a system's library once
        libs = _LIBS.setdefault(model.system, {})
        lib = libs.get(where)
        if lib is None:
            lib = libs[where] = _library(model.system, residual, cc)
    return lib if isinstance(lib, str) else FastBeta(lib, model.values)


def _library(system: System, residual: ca.Function, cc: str) -> Library | str:
    """Load the system's library from the cache, or compile it now; or say why not."""
    t0 = time.perf_counter()
    try:
        folder = private_cache_dir()
        key = cache_key(identity(system.symbolic(), residual), cc)
        lib, meta = folder / f"beta-{key}.so", folder / f"beta-{key}.json"
        fast = _cached(lib, meta, key)
        if fast is None:
            # missing, damaged or not what the sidecar recorded: compile afresh, never load
            # it; one process at a time per key, the others wait and load what it installed
            with _flock(folder / f".lock-{key}", BUILD_WAIT_S):
                fast = _cached(lib, meta, key)
                if fast is None:
                    src = source(system.symbolic(), residual)
                    fast = _build_and_install(src, cc, folder, key, lib, meta, system.name)
            if fast.compiled_now:
                _evict_after_install(folder, key)
        fast.build_time_s = time.perf_counter() - t0
        return fast
    except UntrustedCacheError as e:  # another user could have written it: never executed
        return _refused(e)
    except Exception as e:  # a broken compiler or cache: reported, and the reference path runs
        msg = f"compilation of the fast path failed: {type(e).__name__}: {e}"
        warnings.warn(f"pdfbench: {msg}; plan_beta uses CasADi", RuntimeWarning, stacklevel=4)
        return msg


def _refused(e: Exception) -> str:
    msg = f"refused the compiled-code cache: {e}"
    warnings.warn(f"pdfbench: {msg}; plan_beta uses CasADi", RuntimeWarning, stacklevel=5)
    return msg


def _cached(lib: Path, meta: Path, key: str) -> Library | None:
    """The cached library, loaded and marked used; None if it must be built.

    Parameters
    ----------
    lib, meta : pathlib.Path
        ``beta-KEY.so`` and ``beta-KEY.json``.
    key : str
        Its :func:`cache_key`.

    Returns
    -------
    Library or None
        None when :func:`_verified` says no, or when the library was removed (evicted)
        between the check and the load.
    """
    if not _verified(lib, meta, key):
        return None
    try:
        fast = Library(lib, False, 0.0)
    except OSError:
        if os.path.lexists(lib):
            raise
        return None  # evicted between the check and the load: built afresh
    _touch(meta)
    return fast


def _build_and_install(
    src: str, cc: str, folder: Path, key: str, lib: Path, meta: Path, system: str = ""
) -> Library:
    """Compile ``src``, load the result from its build folder and install it as ``lib``."""
    with _fresh_build(src, cc, folder, lib.name) as (so, digest, size):
        fast = Library(lib, True, 0.0, loaded_from=so)  # the file just hashed
        _install(so, digest, size, key, lib, meta, system)
    return fast


def _touch(meta: Path) -> None:
    """Mark a library used now: its sidecar's mtime (the cache's LRU order)."""
    with contextlib.suppress(OSError, NotImplementedError):  # only the order would suffer
        os.utime(meta, follow_symlinks=False)


def cache_limit() -> int:
    """The bound on the cache's libraries: ``$PDFBENCH_CACHE_MAX_MB`` megabytes.

    A megabyte is 2**20 bytes. Unset or empty means :data:`CACHE_MAX_MB`; a value that is
    not a positive finite number warns (one line) and means :data:`CACHE_MAX_MB` too.

    Returns
    -------
    int
        The bound [bytes], at least 1.
    """
    default = int(CACHE_MAX_MB * 2**20)
    text = os.environ.get("PDFBENCH_CACHE_MAX_MB", "").strip()
    if not text:
        return default
    try:
        mb = float(text)
    except ValueError:
        mb = math.nan
    if not (math.isfinite(mb) and mb > 0):
        warnings.warn(
            f"pdfbench: PDFBENCH_CACHE_MAX_MB must be a positive number of megabytes, got "
            f"{text[:40]!r}; using {CACHE_MAX_MB:g}",
            RuntimeWarning,
            stacklevel=2,
        )
        return default
    return max(1, int(mb * 2**20))


@dataclass(frozen=True)
class _Entry:
    """One library of the cache folder: its key, bytes (with its sidecar) and last use."""

    key: str
    size: int
    used_ns: int
    has_library: bool

    @property
    def name(self) -> str:
        return f"beta-{self.key}.so" if self.has_library else f"beta-{self.key}.json"


_ENTRY_NAME = re.compile(r"beta-([0-9a-f]+)\.(so|json)")


def _entries(folder: Path) -> list[_Entry]:
    """The folder's libraries, least recently used first (a library without its sidecar,
    or a sidecar without its library, is one too: it goes first when it is older)."""
    found: dict[str, dict[str, os.stat_result]] = {}
    try:
        listing = os.scandir(folder)
    except FileNotFoundError:
        return []
    with listing:
        for item in listing:
            m = _ENTRY_NAME.fullmatch(item.name)
            if m is None or not item.is_file(follow_symlinks=False):  # not pdfbench's
                continue
            try:
                found.setdefault(m[1], {})[m[2]] = item.stat(follow_symlinks=False)
            except OSError:  # removed meanwhile
                continue
    out = []
    for key, sts in found.items():
        used = sts.get("json", sts.get("so")).st_mtime_ns
        size = sum(st.st_size for st in sts.values())
        out.append(_Entry(key, size, used, "so" in sts))
    return sorted(out, key=lambda e: (e.used_ns, e.key))


def _remove(folder: Path, key: str) -> None:
    """Remove a library: its sidecar first, so that a half-removed one is never loaded."""
    for suffix in (".json", ".so"):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(folder / f"beta-{key}{suffix}")


_LOCK_FLAGS = (
    os.O_RDWR
    | os.O_CREAT
    | getattr(os, "O_NOFOLLOW", 0)
    | getattr(os, "O_NONBLOCK", 0)
    | getattr(os, "O_CLOEXEC", 0)
)


def _try_lock(path: Path) -> int | None:
    """Open (create 0600) ``path`` and take its exclusive flock without waiting.

    Returns
    -------
    int or None
        The locked descriptor, or None if another process holds the lock or removed the
        file meanwhile (try again).

    Raises
    ------
    UntrustedCacheError
        The name is a symbolic link or not a regular file.
    """
    try:
        fd = os.open(path, _LOCK_FLAGS, 0o600)  # 0600 & ~umask: never more than 0600
    except OSError as e:
        if e.errno in (errno.ELOOP, errno.EMLINK):
            raise UntrustedCacheError(f"{path} is a symbolic link") from None
        raise
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise UntrustedCacheError(f"{path} is not a regular file")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            locked = True
        except BlockingIOError:
            locked = False
        # The holder removes the file on release, so the lock counts only on the file the
        # name still gives; and a removed file is never waited on (a child forked while
        # its parent held the lock can hold it on for as long as it lives).
        try:
            now = os.stat(path, follow_symlinks=False)
            same = (now.st_dev, now.st_ino) == (st.st_dev, st.st_ino)
        except FileNotFoundError:
            same = False
    except BaseException:
        os.close(fd)
        raise
    if not (locked and same):
        os.close(fd)
        return None
    return fd


@contextlib.contextmanager
def _flock(path: Path, wait_s: float) -> Iterator[bool]:
    """Hold the exclusive flock of the lock file ``path``, waiting up to ``wait_s`` seconds.

    The holder removes the file before it releases the lock, so no lock file outlives its
    use; a waiter that then holds the removed file's lock sees that and takes the new one.

    Parameters
    ----------
    path : pathlib.Path
        The lock file (in the checked cache folder).
    wait_s : float
        How long to wait for another holder.

    Yields
    ------
    bool
        Whether the lock is held. After ``wait_s`` (a hung process), or where there is no
        ``flock``, the body runs unlocked: every step it guards is safe without the lock,
        only no longer exclusive.
    """
    if fcntl is None:  # pragma: no cover - no flock here
        yield False
        return
    deadline, delay = time.monotonic() + wait_s, 0.005
    fd = None
    while True:
        try:
            fd = _try_lock(path)
        except OSError:  # no locks on this filesystem (some NFS), a read-only folder: unlocked
            break
        if fd is not None or time.monotonic() >= deadline:
            break
        time.sleep(delay)
        delay = min(2 * delay, 0.1)
    try:
        yield fd is not None
    finally:
        if fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(path)  # still ours: nobody else creates it while it exists
            os.close(fd)


def evict(folder: Path, keep: str | None = None, limit: int | None = None) -> list[str]:
    """Remove the least recently used libraries until the folder is within the limit.

    Runs after a process installs a library (never on a load). Nothing is locked or
    removed while the folder is within the limit; otherwise under the exclusive lock of
    ``folder/.lock``, the folder is listed again and libraries go oldest first, each
    sidecar before its library.

    Parameters
    ----------
    folder : pathlib.Path
        The checked cache folder (:func:`pdfbench.cache.private_cache_dir`).
    keep : str, optional
        The key of a library never removed (the one just installed).
    limit : int, optional
        The bound [bytes]; default :func:`cache_limit`.

    Returns
    -------
    list of str
        The names of the libraries removed, oldest first.
    """
    limit = cache_limit() if limit is None else limit
    if sum(e.size for e in _entries(folder)) <= limit:
        return []
    removed = []
    with _flock(folder / ".lock", LOCK_WAIT_S):
        entries = _entries(folder)
        total = sum(e.size for e in entries)
        for e in entries:
            if total <= limit:
                break
            if e.key == keep:
                continue
            _remove(folder, e.key)
            total -= e.size
            removed.append(e.name)
    return removed


def _evict_after_install(folder: Path, key: str) -> None:
    """:func:`evict`, keeping ``key``; a failure warns and leaves the cache as it is."""
    try:
        evict(folder, keep=key)
    except (OSError, UntrustedCacheError) as e:
        warnings.warn(f"pdfbench: cache eviction failed: {e}", RuntimeWarning, stacklevel=5)


def _existing_cache() -> tuple[Path, bool]:
    """The cache folder and whether it exists, checked as :func:`private_cache_dir` does
    when it does (never created here)."""
    folder = cache_dir().absolute()
    if not folder.exists():
        return folder, False
    return private_cache_dir(), True


def _utc(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, tz=UTC).isoformat(timespec="seconds")


def cache_info() -> dict:
    """What the compiled-code cache holds, most recently used first.

    A folder that does not exist yet holds nothing (it is not created).

    Returns
    -------
    dict
        ``folder`` (str), ``libraries`` (how many), ``bytes`` (their total size, sidecars
        included), ``limit_bytes`` (:func:`cache_limit`) and ``entries``: one dict per
        library with ``name``, ``system`` (as its sidecar records it; "" if it does not),
        ``bytes`` and ``last_used`` (ISO 8601, UTC).

    Raises
    ------
    UntrustedCacheError
        The folder, or one above it, fails the checks of
        :func:`~pdfbench.cache.private_cache_dir`.
    """
    folder, exists = _existing_cache()
    entries = _entries(folder) if exists else []
    return {
        "folder": str(folder),
        "libraries": len(entries),
        "bytes": sum(e.size for e in entries),
        "limit_bytes": cache_limit(),
        "entries": [
            {
                "name": e.name,
                "system": _system_of(folder / f"beta-{e.key}.json"),
                "bytes": e.size,
                "last_used": _utc(e.used_ns),
            }
            for e in reversed(entries)
        ],
    }


def _system_of(meta: Path) -> str:
    """The system a sidecar names ("" for one written before sidecars named it, or for
    anything that is not a small regular file of pdfbench's JSON)."""
    try:
        if not stat.S_ISREG(os.lstat(meta).st_mode) or os.lstat(meta).st_size > 4096:
            return ""
        rec = json.loads(meta.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return ""
    name = rec.get("system", "") if isinstance(rec, dict) else ""
    return name if isinstance(name, str) and name.isprintable() and len(name) <= 64 else ""


def clear_cache() -> dict:
    """Remove every library and sidecar of the cache, under its lock.

    Lock files left by a process that died are removed too (those held are not); build
    folders of running compilations are left alone. A folder that does not exist yet
    holds nothing to remove (it is not created).

    Returns
    -------
    dict
        ``folder`` (str), ``removed`` (how many libraries) and ``bytes`` (their size,
        sidecars included).

    Raises
    ------
    UntrustedCacheError
        The folder, or one above it, fails the checks of
        :func:`~pdfbench.cache.private_cache_dir`.
    """
    folder, exists = _existing_cache()
    entries = []
    if exists:
        with _flock(folder / ".lock", LOCK_WAIT_S):
            entries = _entries(folder)
            for e in entries:
                _remove(folder, e.key)
            for stale in folder.glob(".lock-*"):
                with _flock(stale, 0.0):  # removed if nobody holds it
                    pass
    return {"folder": str(folder), "removed": len(entries), "bytes": sum(e.size for e in entries)}
