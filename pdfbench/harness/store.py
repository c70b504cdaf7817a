"""Transactional store of sweep cases: one SQLite file per output folder.

Every case (one planner solving one shift for one configuration) is one row, keyed by
the SHA-256 of a canonical JSON of its whole configuration (system, every model
parameter, T, planner, every planner option, timed repetitions, shift and
:func:`case_version`). A finished case is written in one committed transaction, so a
killed process never leaves a torn row. Before computing a case a process records a
claim (its pid, host and the time) in a transaction of its own; other processes skip a
case claimed by a live process and take over a claim whose process is gone or which is
older than ``claim_timeout``, so concurrent sweeps into one store never compute the same
case twice. The file runs in WAL mode with a busy timeout.

The schema version is ``PRAGMA user_version`` and the file is marked with ``PRAGMA
application_id``; a store of another version, another program's database or a damaged
file is refused with a one-line :class:`ValueError` naming the file.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import math
import os
import re
import socket
import sqlite3
import time
import uuid
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from .. import __version__
from ..validation import InputError
from .provenance import source_fingerprint

__all__ = [
    "APPLICATION_ID",
    "CLAIM_TIMEOUT_S",
    "FAILED_STATUSES",
    "MEASURED",
    "SCHEMA_VERSION",
    "STORE_NAME",
    "Store",
    "canonical_json",
    "canonical_value",
    "case_key",
    "case_version",
    "check_writable",
]

#: File name of the store inside an output folder.
STORE_NAME = "pdfbench-store.sqlite"

#: Format of the store (``PRAGMA user_version``); bump it with every schema change.
SCHEMA_VERSION = 1

#: ``PRAGMA application_id`` of a pdfbench store ("PDFB").
APPLICATION_ID = 0x50444642

#: A claim older than this [s] is taken over even if its process seems alive.
CLAIM_TIMEOUT_S = 3600.0

#: Statuses of a case that ended without a result of its own: the computation raised
#: (``"error"``, ``sys.exit`` included), ran past its time limit (``"timeout"``) or its
#: process died (``"crashed"``). Resuming keeps such rows; ``retry_failed`` recomputes them.
FAILED_STATUSES = ("error", "timeout", "crashed")

#: Measured columns of a case and their SQL types (the configuration is stored beside).
MEASURED = {
    "success": "INTEGER",
    "message": "TEXT",
    "status": "TEXT",
    "J": "REAL",
    "q_max": "REAL",
    "solve_time_s": "REAL",
    "repeat": "INTEGER",
    "iterations": "INTEGER",
    "n_grid": "INTEGER",
    "residual_norm": "REAL",
    "qb_peak": "REAL",
    "input_peak": "REAL",
    "params": "TEXT",
}

_SCHEMA = f"""
CREATE TABLE cases (
    key TEXT PRIMARY KEY,
    config TEXT NOT NULL,
    system TEXT NOT NULL,
    planner TEXT NOT NULL,
    shift REAL NOT NULL,
    T REAL NOT NULL,
    version TEXT NOT NULL,
    {", ".join(f'"{c}" {t}' for c, t in MEASURED.items())},
    qb_samples BLOB,
    finished_at REAL NOT NULL,
    pid INTEGER NOT NULL,
    host TEXT NOT NULL,
    n_computed INTEGER NOT NULL DEFAULT 1
);
CREATE TABLE claims (
    key TEXT PRIMARY KEY,
    token TEXT NOT NULL,
    pid INTEGER NOT NULL,
    host TEXT NOT NULL,
    claimed_at REAL NOT NULL
);
"""

_HOST = socket.gethostname()


def case_version() -> str:
    """The code version that is part of every case's key.

    Returns
    -------
    str
        ``"<pdfbench version>+<source fingerprint>"``: a case computed by other code (any
        change to a module that can move a number) is a different case, so a store never
        mixes results of two versions of the planners.
    """
    return f"{__version__}+{_fingerprint()}"


@functools.cache
def _fingerprint() -> str:
    return source_fingerprint()


def canonical_json(obj) -> str:
    """Canonical JSON of a configuration: sorted keys, no spaces, floats by ``repr``.

    Parameters
    ----------
    obj : JSON-compatible object
        Nested dicts, lists, str, int, float (finite), bool and None.

    Returns
    -------
    str
        The same text for equal configurations, whatever the order of their keys.

    Raises
    ------
    ValueError
        A non-finite float or a value JSON cannot encode.
    """
    try:
        return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as e:
        raise InputError(f"configuration is not canonical JSON: {e}") from None


def canonical_value(value: object) -> object:
    """A JSON value that is the same in every process for equal option values.

    A ``repr`` is not: a set's iteration order, and so its repr, changes with the string
    hash seed of each process, so a set-valued option would key every run anew and
    ``--resume`` would never find its own work. Sets become sorted lists, tuples lists,
    mappings dicts (sorted by :func:`canonical_json`), non-finite floats their repr; any
    other object its repr, which :func:`case_key` refuses if it holds a memory address.

    Parameters
    ----------
    value : object
        An option value (a planner default, say).

    Returns
    -------
    object
        bool, int, float, str, None, or lists and dicts of them.
    """
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    if isinstance(value, (list, tuple)):
        return [canonical_value(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): canonical_value(v) for k, v in value.items()}
    if isinstance(value, (set, frozenset)):
        items = [canonical_value(v) for v in value]
        return sorted(items, key=lambda v: json.dumps(v, sort_keys=True))
    return repr(value)


def case_key(config: Mapping) -> str:
    """Primary key of a case: SHA-256 (hex) of its canonical JSON.

    Parameters
    ----------
    config : Mapping
        The whole configuration of the case.

    Returns
    -------
    str
        64 hexadecimal digits.

    Raises
    ------
    InputError
        A value that is not canonical JSON, or a text that is the ``repr`` of an object
        holding its memory address (``<object object at 0x7f...>``, e.g. a planner
        option's default that is an object): its key would differ in every process, so
        the case would never be found again (one line naming the value).
    """
    try:
        text = canonical_json(config)
    except InputError:
        _refuse_address(config)  # the address is the more useful of the two messages
        raise
    if _ADDRESS.search(text):  # one search of the text, the walk only on a hit
        _refuse_address(config)
    return hashlib.sha256(text.encode()).hexdigest()


def _refuse_address(config: Mapping) -> None:
    """Raise the one-line InputError for a text of ``config`` that holds an address."""
    found = _address_repr(config, ())
    if found is not None:
        where, text = found
        raise InputError(
            f"case configuration value {where or 'config'} = {text!r} cannot key a case "
            "reproducibly (the repr holds a memory address, different in every process); "
            "give it a bool, int, float, str or None value"
        )


#: The memory address in an object's default ``repr`` (``<Foo object at 0x7f3a...>``).
_ADDRESS = re.compile(r"\bat 0x[0-9a-fA-F]+>")


def _address_repr(obj, path: tuple[str, ...]) -> tuple[str, str] | None:
    """The first text in ``obj`` that holds a memory address: (dotted path, text)."""
    if isinstance(obj, str):
        return (".".join(path), obj) if _ADDRESS.search(obj) else None
    if isinstance(obj, Mapping):
        items = ((str(k), v) for k, v in obj.items())
    elif isinstance(obj, (list, tuple)):
        items = ((str(i), v) for i, v in enumerate(obj))
    else:
        return None
    for k, v in items:
        found = _address_repr(v, (*path, k))
        if found is not None:
            return found
    return None


def check_writable(path: str | os.PathLike) -> Path:
    """Check, before anything is computed, that a store can be written at ``path``.

    SQLite in WAL mode writes the file, ``<file>-wal`` and ``<file>-shm`` beside it, so
    the folder (or, if it does not exist yet, its nearest existing ancestor) must be
    writable, and so must each of those files that exists.

    Parameters
    ----------
    path : path
        The store file.

    Returns
    -------
    Path
        ``path`` as a Path.

    Raises
    ------
    InputError
        Something that must be written is read-only (one line naming it).
    """
    path = Path(path)
    probe = path.parent
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(f"{probe}: not a folder: cannot write the store {path}")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise InputError(
            f"{probe}: read-only folder (permission denied): cannot write the store {path}"
        )
    for f in (path, Path(f"{path}-wal"), Path(f"{path}-shm")):
        if f.is_file() and not os.access(f, os.R_OK | os.W_OK):
            raise InputError(f"{f}: read-only file (permission denied): cannot write the store")
    return path


def is_retried(status, finished_at: float, retry_before: float | None) -> bool:
    """Whether a stored case is computed again by a retry of failed cases.

    Parameters
    ----------
    status : str or None
        Its stored status.
    finished_at : float
        When it was stored (``time.time()``).
    retry_before : float or None
        The retry's start (None: no retry).

    Returns
    -------
    bool
        Its status is in :data:`FAILED_STATUSES` and it was stored before the retry began.
    """
    return retry_before is not None and status in FAILED_STATUSES and finished_at < retry_before


def _alive(pid: int, host: str) -> bool:
    """Whether the claiming process may still be running (unknowable on another host)."""
    if host != _HOST:
        return True
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    except OSError:
        return True
    try:  # Linux: a killed child not yet reaped is a zombie that computes nothing
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rsplit(b")", 1)[1].split()[0] != b"Z"
    except (OSError, IndexError):
        return True


class Store:
    """A pdfbench store: cases, their results and the claims of running sweeps.

    Parameters
    ----------
    path : path or ``":memory:"``
        SQLite file (created with its folder if missing), or ``":memory:"`` for a store
        that lives only as long as this object.
    timeout : float, default 60
        Seconds to wait for a lock held by another process (SQLite busy timeout).
    claim_timeout : float, default :data:`CLAIM_TIMEOUT_S`
        Age [s] after which another process's claim is taken over even if it seems alive.

    Attributes
    ----------
    path : Path or str
        The file (or ``":memory:"``).
    token : str
        Identifies this object's claims (a process may hold several stores).

    Raises
    ------
    ValueError
        The file is not a pdfbench store, was written by another store format, is
        damaged, or cannot be written (a read-only folder, file, ``-wal`` or ``-shm``:
        :func:`check_writable`); one line, naming the file.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        timeout: float = 60.0,
        claim_timeout: float = CLAIM_TIMEOUT_S,
    ):
        self.memory = str(path) == ":memory:"
        self.path = path if self.memory else Path(path)
        self.claim_timeout = float(claim_timeout)
        self.token = uuid.uuid4().hex  # identifies this object's claims
        self._con = None
        self._batch_depth = 0  # > 0 inside batch(): one transaction holds every write
        if not self.memory:
            if self.path.is_dir():
                raise InputError(f"{self.path}: is a directory, not a pdfbench store")
            check_writable(self.path)
            self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._errors():
            self._con = sqlite3.connect(
                str(self.path), timeout=timeout, isolation_level=None, check_same_thread=False
            )
            self._con.execute(f"PRAGMA busy_timeout = {int(timeout * 1000)}")
            self._open()

    # -- opening and checking ----------------------------------------------------------

    def _open(self) -> None:
        con = self._con
        version, app = self._header()
        if version == 0 and app == 0 and not self._tables():
            with self._transaction():  # another process may be creating it right now
                version, app = self._header()
                if version == 0 and app == 0 and not self._tables():
                    for statement in _SCHEMA.split(";"):
                        if statement.strip():
                            con.execute(statement)
                    con.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                    con.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            version, app = self._header()
        if app != APPLICATION_ID:
            raise InputError(f"{self.path}: not a pdfbench store (another program's database)")
        if version < SCHEMA_VERSION:
            raise InputError(
                f"{self.path}: written by an older pdfbench (store format {version}, this "
                f"version reads format {SCHEMA_VERSION}); move it away to start a new store"
            )
        if version > SCHEMA_VERSION:
            raise InputError(
                f"{self.path}: written by a newer pdfbench (store format {version}, this "
                f"version reads format {SCHEMA_VERSION}); upgrade pdfbench to read it"
            )
        check = [r[0] for r in con.execute("PRAGMA quick_check")]
        if check != ["ok"]:
            raise InputError(f"{self.path}: damaged pdfbench store ({check[0]})")
        cols = {r[1] for r in con.execute("PRAGMA table_info(cases)")}
        if not set(MEASURED) <= cols or "qb_samples" not in cols:
            raise InputError(f"{self.path}: damaged pdfbench store (columns missing)")
        if not self.memory:
            mode = con.execute("PRAGMA journal_mode = WAL").fetchone()[0]
            if mode.lower() != "wal":
                raise InputError(f"{self.path}: cannot use WAL mode (journal mode {mode})")
            con.execute("PRAGMA synchronous = NORMAL")  # WAL: durable against crashes

    def _header(self) -> tuple[int, int]:
        version = self._con.execute("PRAGMA user_version").fetchone()[0]
        app = self._con.execute("PRAGMA application_id").fetchone()[0]
        return int(version), int(app)

    def _tables(self) -> list[str]:
        return [r[0] for r in self._con.execute("SELECT name FROM sqlite_master")]

    def _errors(self):
        return _SQLiteErrors(self)

    def _transaction(self):
        if self._batch_depth:  # inside batch(): its transaction holds
            return contextlib.nullcontext(self._con)
        return _Transaction(self._con)

    @contextlib.contextmanager
    def batch(self):
        """Run several claims or results as one transaction (one commit, not one each).

        A chunk of cases is claimed, and its results stored, together: a transaction per
        case would make the process that drives the workers the bottleneck of a study of
        light cases. What was done inside commits at the end even when an exception (a
        Ctrl-C, say) ends it early: each claim and each result is whole by itself, and a
        finished case must never be lost; only an SQLite error rolls the batch back.

        Yields
        ------
        Store
            This store.
        """
        if self._batch_depth:
            yield self
            return
        with self._errors():
            self._con.execute("BEGIN IMMEDIATE")
            self._batch_depth = 1
            try:
                yield self
            except sqlite3.Error:
                self._batch_depth = 0
                with contextlib.suppress(sqlite3.Error):
                    self._con.execute("ROLLBACK")
                raise
            finally:
                if self._batch_depth:
                    self._batch_depth = 0
                    self._con.execute("COMMIT")

    def close(self) -> None:
        """Close the connection (claims stay until released or taken over)."""
        if self._con is not None:
            self._con.close()
            self._con = None

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    # -- claims and results --------------------------------------------------------------

    def claim(
        self, key: str, *, fresh_after: float | None = None, retry_before: float | None = None
    ) -> str:
        """Claim a case for computing, unless it is done or another process works on it.

        Parameters
        ----------
        key : str
            The case's key (:func:`case_key`).
        fresh_after : float, optional
            A result finished before this time (``time.time()``) does not count as done
            (a sweep that recomputes); None: any stored result counts.
        retry_before : float, optional
            A stored result whose status is one of :data:`FAILED_STATUSES` and that
            finished before this time does not count as done either (a retry of failed
            cases; a failure stored after it, by this run, counts).

        Returns
        -------
        str
            ``"done"`` (a result is stored), ``"busy"`` (a live process holds the claim)
            or ``"claimed"`` (this store object now holds it: compute, then
            :meth:`finish` or :meth:`release`).
        """
        now = time.time()
        with self._errors(), self._transaction():
            row = self._con.execute(
                "SELECT finished_at, status FROM cases WHERE key = ?", (key,)
            ).fetchone()
            if row is not None and (fresh_after is None or row[0] >= fresh_after):
                if not (retry_before is not None and is_retried(row[1], row[0], retry_before)):
                    return "done"
            c = self._con.execute(
                "SELECT token, pid, host, claimed_at FROM claims WHERE key = ?", (key,)
            ).fetchone()
            if c is not None and c[0] != self.token:
                stale = now - c[3] > self.claim_timeout or not _alive(c[1], c[2])
                if not stale:
                    return "busy"
            self._con.execute(
                "INSERT OR REPLACE INTO claims (key, token, pid, host, claimed_at) "
                "VALUES (?, ?, ?, ?, ?)",
                (key, self.token, os.getpid(), _HOST, now),
            )
        return "claimed"

    def release(self, keys: Iterable[str]) -> None:
        """Drop this object's claims on some cases (an interrupted computation).

        Parameters
        ----------
        keys : iterable of str
            Case keys; claims held by others are left alone.
        """
        keys = list(keys)
        if not keys or self._con is None:
            return
        with self._errors(), self._transaction():
            self._con.executemany(
                "DELETE FROM claims WHERE key = ? AND token = ?", [(k, self.token) for k in keys]
            )

    def release_all(self) -> None:
        """Drop every claim this object holds (however its computation ended)."""
        if self._con is None:
            return
        with self._errors(), self._transaction():
            self._con.execute("DELETE FROM claims WHERE token = ?", (self.token,))

    def finish(
        self, key: str, config: Mapping, row: Mapping, qb_samples: np.ndarray | None
    ) -> None:
        """Store a computed case and drop its claim, in one transaction.

        Parameters
        ----------
        key : str
            ``case_key(config)``.
        config : Mapping
            The case's configuration (keys ``system``, ``planner``, ``shift``, ``T``,
            ``version`` at least).
        row : Mapping
            The measured values (keys :data:`MEASURED`; NaN is stored as NULL).
        qb_samples : ndarray or None
            q_b(t) on the comparison grid, or None if the plan has no trajectory.
        """
        cols = list(MEASURED)
        vals = [_to_sql(row.get(c), MEASURED[c]) for c in cols]
        blob = None if qb_samples is None else np.asarray(qb_samples, dtype="<f8").tobytes()
        names = ["key", "config", "system", "planner", "shift", "T", "version", *cols]
        names += ["qb_samples", "finished_at", "pid", "host"]
        quoted = _quoted(names)
        update = ", ".join(f'"{n}" = excluded."{n}"' for n in names[1:])
        sql = (
            f"INSERT INTO cases ({quoted}) VALUES ({', '.join('?' * len(names))}) "
            f"ON CONFLICT(key) DO UPDATE SET {update}, n_computed = n_computed + 1"
        )
        args = [
            key,
            canonical_json(config),
            config["system"],
            config["planner"],
            float(config["shift"]),
            float(config["T"]),
            config["version"],
            *vals,
            blob,
            time.time(),
            os.getpid(),
            _HOST,
        ]
        with self._errors(), self._transaction():
            self._con.execute(sql, args)
            self._con.execute("DELETE FROM claims WHERE key = ? AND token = ?", (key, self.token))

    def results(self, keys: Iterable[str]) -> dict[str, dict]:
        """Stored results of some cases.

        Parameters
        ----------
        keys : iterable of str
            Case keys; those without a result are left out.

        Returns
        -------
        dict
            key -> measured values (:data:`MEASURED`, NULL read back as NaN) plus
            ``qb_samples`` (ndarray or None), ``config`` (dict), ``n_computed``, ``pid``
            and ``finished_at``.
        """
        keys = list(dict.fromkeys(keys))
        out: dict[str, dict] = {}
        cols = ["key", "config", *MEASURED, "qb_samples", "n_computed", "pid", "finished_at"]
        sql = f"SELECT {_quoted(cols)} FROM cases WHERE key IN "
        with self._errors():
            for i in range(0, len(keys), 500):
                chunk = keys[i : i + 500]
                q = sql + f"({', '.join('?' * len(chunk))})"
                for rec in self._con.execute(q, chunk):
                    out[rec[0]] = _from_sql(dict(zip(cols, rec, strict=True)))
        return out

    def frame(self):
        """Every stored case as a DataFrame (the store's export view).

        Returns
        -------
        pandas.DataFrame
            One row per case: ``key``, the configuration columns (``system``, ``planner``,
            ``shift``, ``T``, ``version``, ``config``), the measured columns,
            ``n_computed``, ``pid`` and ``finished_at``; sorted by system, planner, T and
            shift.
        """
        cols = ["key", "system", "planner", "shift", "T", "version", "config", *MEASURED]
        cols += ["n_computed", "pid", "finished_at"]
        with self._errors():
            recs = self._con.execute(
                f"SELECT {_quoted(cols)} FROM cases ORDER BY system, planner, T, shift, key"
            ).fetchall()
        df = pd.DataFrame(recs, columns=cols)
        for c, t in MEASURED.items():
            if t == "REAL" or (t == "INTEGER" and df[c].isna().any()):
                df[c] = df[c].astype(float)
        df["success"] = df["success"].astype(bool)
        return df

    def claims(self) -> list[dict]:
        """Claims currently recorded (held by running sweeps or left by killed ones).

        Returns
        -------
        list of dict
            Keys ``key``, ``token``, ``pid``, ``host``, ``claimed_at``.
        """
        with self._errors():
            recs = self._con.execute(
                "SELECT key, token, pid, host, claimed_at FROM claims"
            ).fetchall()
        return [
            dict(zip(("key", "token", "pid", "host", "claimed_at"), r, strict=True)) for r in recs
        ]


def _quoted(names) -> str:
    return ", ".join(f'"{n}"' for n in names)


def _to_sql(value, kind: str):
    if value is None:
        return None
    if kind == "REAL":
        v = float(value)
        return None if math.isnan(v) else v
    if kind == "INTEGER":
        if isinstance(value, float) and math.isnan(value):
            return None
        return int(value)
    text = str(value)
    # one row, one line: a plugin's multi-line message would split a CSV record
    return " ".join(text.split()) if "\n" in text or "\r" in text else text


def _from_sql(rec: dict) -> dict:
    for c, t in MEASURED.items():
        if t != "TEXT" and rec[c] is None:
            rec[c] = math.nan
    rec["success"] = bool(rec["success"])
    blob = rec["qb_samples"]
    rec["qb_samples"] = None if blob is None else np.frombuffer(blob, dtype="<f8")
    rec["config"] = json.loads(rec["config"])
    return rec


class _Transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT`` (``ROLLBACK`` on any exception)."""

    def __init__(self, con: sqlite3.Connection):
        self.con = con

    def __enter__(self):
        self.con.execute("BEGIN IMMEDIATE")
        return self.con

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.con.execute("COMMIT")
        else:
            try:
                self.con.execute("ROLLBACK")
            except sqlite3.Error:
                pass
        return False


class _SQLiteErrors:
    """Turn any SQLite error into a one-line ValueError naming the store's file."""

    def __init__(self, store: Store):
        self.store = store

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None and issubclass(exc_type, sqlite3.Error):
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else exc_type.__name__
            if isinstance(exc, sqlite3.DatabaseError) and not isinstance(
                exc, sqlite3.OperationalError
            ):
                msg = f"damaged or not a pdfbench store ({msg})"
            raise InputError(f"{self.store.path}: {msg}") from None
        return False
