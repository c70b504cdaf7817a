"""Records: the tidy tables every study produces, saved as CSV with their provenance.

Layout under a results folder::

    records/<name>.csv      one tidy table per record (one row per measured case)
    manifest.json           per study: its records, their integrity, its full
                            configuration, provenance
    manifest.json.lock      taken by every save (and shared by every load)

Reports are rendered from what :func:`load` returns, never from in-memory results, so
``pdfbench report`` reproduces them exactly from the committed files. :func:`load`
refuses a record file that is not the one its study saved: each manifest entry holds,
per record, the SHA-256 of the file's bytes, its row count and its column names
(``"files"``). Entries written before these were recorded have no ``"files"``: they
still load, but :func:`verified` says they are unverified.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import re
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from ..validation import InputError, creation_refused
from .files import csv_text, write_atomic
from .provenance import PACKAGE_ROOT, provenance

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: saves are not serialised there
    fcntl = None

__all__ = [
    "RecordSet",
    "save",
    "load",
    "load_manifest",
    "verified",
    "audit",
    "check_writable",
    "MANIFEST",
    "RECORDS_DIR",
    "LOCK",
]

#: Manifest file name inside a results folder.
MANIFEST = "manifest.json"
#: Folder of the record CSVs inside a results folder.
RECORDS_DIR = "records"
#: Lock file beside the manifest: held exclusively by :func:`save`, shared by :func:`load`.
LOCK = MANIFEST + ".lock"

#: A record name becomes a file name: only plain identifiers, so that no name reaches
#: outside records/ (``../x``, ``a/b``) or differs only by case-folding tricks of a shell.
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_SHA256 = re.compile(r"[0-9a-f]{64}")
#: Keys every manifest entry must have (``files`` and ``extra_sources`` are optional:
#: entries written by earlier versions lack them).
_REQUIRED = ("records", "config", "provenance")


@dataclass(frozen=True)
class RecordSet:
    """The records of one study, as read back from disk.

    Attributes
    ----------
    study : str
        Study name.
    frames : Mapping[str, pandas.DataFrame]
        Record name -> table.
    config : Mapping
        The study's full configuration.
    provenance : Mapping
        See :func:`pdfbench.harness.provenance.provenance`.
    verified : bool
        Every file was checked against the hash, row count and columns its manifest
        entry holds (False for entries saved before these were recorded, and for record
        sets built in memory).
    """

    study: str
    frames: Mapping[str, pd.DataFrame]
    config: Mapping
    provenance: Mapping
    verified: bool = False

    def __getitem__(self, name: str) -> pd.DataFrame:
        """The record ``name``.

        Parameters
        ----------
        name : str
            Record name.

        Returns
        -------
        pandas.DataFrame
            The table.
        """
        return self.frames[name]


def _jsonable(obj):
    """Configuration values as JSON (tuples as lists, non-finite floats as strings)."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj)
    if hasattr(obj, "item"):  # numpy scalar
        return _jsonable(obj.item())
    return obj


def _is_name(name: object) -> bool:
    return isinstance(name, str) and _NAME.fullmatch(name) is not None


def _is_str_list(value: object) -> bool:
    return isinstance(value, list) and all(isinstance(v, str) for v in value)


def _file_problem(name: str, meta: object) -> str | None:
    """What is wrong with one record's integrity entry (None: nothing)."""
    if not isinstance(meta, dict):
        return f"the integrity of record {name!r} is not an object"
    sha, rows, cols = meta.get("sha256"), meta.get("rows"), meta.get("columns")
    if not (isinstance(sha, str) and _SHA256.fullmatch(sha)):
        return f"record {name!r} has no valid sha256"
    if isinstance(rows, bool) or not isinstance(rows, int) or rows < 0:
        return f"record {name!r} has no valid row count"
    if not _is_str_list(cols) or not cols:
        return f"record {name!r} has no list of column names"
    return None


def _entry_problem(entry: object) -> str | None:
    """What is wrong with the shape of one manifest entry (None: nothing)."""
    if not isinstance(entry, dict):
        return f"is a JSON {type(entry).__name__}, not an object"
    missing = [k for k in _REQUIRED if k not in entry]
    if missing:
        return f"has no {', '.join(repr(k) for k in missing)}"
    names = entry["records"]
    if not _is_str_list(names):
        return "has 'records' that is not a list of record names"
    bad = [n for n in names if not _is_name(n)]
    if bad:
        return f"lists record {bad[0]!r}, which is not a plain identifier ([A-Za-z_][A-Za-z0-9_]*)"
    if len(set(names)) != len(names):
        return "lists a record twice"
    for key in ("config", "provenance"):
        if not isinstance(entry[key], dict):
            return f"has {key!r} that is not an object"
    if "extra_sources" in entry and not _is_str_list(entry["extra_sources"]):
        return "has 'extra_sources' that is not a list of paths"
    if "files" not in entry:
        return None
    files = entry["files"]
    if not isinstance(files, dict) or set(files) != set(names):
        return "has 'files' that does not describe exactly its records"
    return next(filter(None, (_file_problem(n, files[n]) for n in names)), None)


def load_manifest(results: str | os.PathLike) -> dict:
    """The manifest of a results folder (empty if there is none yet), checked for shape.

    Parameters
    ----------
    results : path
        Results folder.

    Returns
    -------
    dict
        Study name -> ``{"records", "config", "provenance"}``, plus ``"extra_sources"``
        and ``"files"`` (per record: ``sha256``, ``rows``, ``columns``) where recorded.

    Raises
    ------
    InputError
        The manifest exists but is not valid JSON, is not an object of entries, an entry
        lacks ``records``, ``config`` or ``provenance`` or has a malformed field, a record
        name is not a plain identifier, or two studies claim one record.
    """
    path = Path(results) / MANIFEST
    if not path.exists():
        return {}
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"{path} is not valid JSON: {e}") from None
    if not isinstance(manifest, dict):
        raise InputError(
            f"{path} is a JSON {type(manifest).__name__}, not an object of study entries"
        )
    owner: dict[str, str] = {}
    for study, entry in manifest.items():
        problem = _entry_problem(entry)
        if problem is not None:
            raise InputError(f"{path}: the entry of study {study!r} {problem}")
        for name in entry["records"]:
            # One file per name: a second claimant would silently overwrite the first's.
            other = owner.setdefault(name, study)
            if other != study:
                raise InputError(f"{path}: studies {other!r} and {study!r} both claim {name!r}")
    return manifest


def verified(entry: Mapping) -> bool:
    """Whether a manifest entry records the integrity of its files (hash, rows, columns).

    Entries saved before integrity was recorded lack it: :func:`load` can then refuse
    only a missing, empty or unreadable file, not an edited or truncated one.

    Parameters
    ----------
    entry : Mapping
        One value of :func:`load_manifest`.

    Returns
    -------
    bool
        True if :func:`load` checks every file of the entry against its hash.
    """
    return isinstance(entry, Mapping) and isinstance(entry.get("files"), Mapping)


#: The checkout (or installation) folder holding the package: extra sources are named
#: relative to it.
CHECKOUT = PACKAGE_ROOT.parent


def _source_name(path: str | os.PathLike) -> str:
    """A source's path relative to the checkout (its bare name if outside it)."""
    p = Path(path).resolve()
    return p.relative_to(CHECKOUT).as_posix() if p.is_relative_to(CHECKOUT) else p.name


@contextlib.contextmanager
def _locked(root: Path, *, exclusive: bool) -> Iterator[None]:
    """Hold the folder's lock file: exclusively to save, shared to load.

    A reader never creates the lock file (a results folder may be read-only): where it
    does not exist no save has ever run, so there is nothing to wait for.
    """
    fd = None
    if fcntl is not None and exclusive:
        fd = os.open(root / LOCK, os.O_RDWR | os.O_CREAT, 0o666)
    elif fcntl is not None:
        with contextlib.suppress(OSError):  # absent or unreadable: no lock to share
            fd = os.open(root / LOCK, os.O_RDONLY)
    if fd is None:
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _integrity(text: str, df: pd.DataFrame) -> dict:
    return {
        "sha256": hashlib.sha256(text.encode("utf-8")).hexdigest(),
        "rows": len(df),
        "columns": [str(c) for c in df.columns],
    }


def _checked_frames(study: object, frames: object) -> dict[str, pd.DataFrame]:
    """Refuse, before anything is written, what could not be read back as saved."""
    if not isinstance(study, str) or not study:
        raise InputError(f"study must be a non-empty string, got {study!r}")
    if not isinstance(frames, Mapping) or not frames:
        raise InputError(f"study {study!r}: frames must map record names to tables")
    for name, df in frames.items():
        if not _is_name(name):
            raise InputError(
                f"study {study!r}: record name {name!r} is not a plain identifier "
                "([A-Za-z_][A-Za-z0-9_]*)"
            )
        if not isinstance(df, pd.DataFrame):
            raise InputError(f"record {name!r} of {study!r} is a {type(df).__name__}, not a table")
        cols = [str(c) for c in df.columns]
        if not cols:  # its CSV would be an empty line, which no reader takes for a table
            raise InputError(f"record {name!r} of {study!r} has no columns")
        if len(set(cols)) != len(cols):  # read back, pandas would rename the duplicates
            raise InputError(f"record {name!r} of {study!r} has duplicate column names")
    return dict(frames)


def check_writable(results: str | os.PathLike, *, figures: bool = False) -> Path:
    """Check, before anything is computed, that a study's records can be saved here.

    :func:`save` writes into the folder (the manifest and its lock file) and into
    ``records/``; rendering writes the reports into the folder and the figures into
    ``figures/``. A folder that does not exist yet must be creatable (its nearest existing
    ancestor writable); one that exists must be writable, and so must the lock file if it
    exists. Nothing is created.

    Parameters
    ----------
    results : path
        Results folder.
    figures : bool, default False
        Check ``figures/`` too.

    Returns
    -------
    Path
        ``results`` as a Path.

    Raises
    ------
    InputError
        Something that must be written is read-only, or is a file where a folder must be
        (one line naming it).
    """
    root = Path(results)
    probe = root
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    _writable_folder(probe)
    subfolders = [RECORDS_DIR, "figures"] if figures else [RECORDS_DIR]
    for sub in subfolders:
        if (root / sub).exists() or (root / sub).is_symlink():
            _writable_folder(root / sub)
    lock = root / LOCK
    if lock.exists() and not os.access(lock, os.R_OK | os.W_OK):
        raise InputError(f"{lock}: read-only file (permission denied): cannot save records")
    return root


def _writable_folder(folder: Path) -> None:
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder: cannot save records in it")
    refused = creation_refused(folder)
    if refused is not None:
        what = "read-only folder" if refused == "permission denied" else "folder refuses writes"
        raise InputError(f"{folder}: {what} ({refused}): cannot save records")


def save(
    results: str | os.PathLike,
    study: str,
    frames: Mapping[str, pd.DataFrame],
    config: Mapping,
    extra_sources: Iterable[str | os.PathLike] = (),
) -> RecordSet:
    """Write a study's records and manifest entry atomically; return them as read back.

    Concurrent saves into one folder (other studies, other processes) are serialised by
    an exclusive lock on :data:`LOCK`, so none loses another's manifest entry.

    Parameters
    ----------
    results : path
        Results folder.
    study : str
        Study name (manifest key).
    frames : Mapping[str, pandas.DataFrame]
        Record name (a plain identifier) -> tidy table with at least one column and
        unique column names. Names are unique across studies.
    config : Mapping
        The full configuration of the study (JSON-serialisable after tuples become lists).
    extra_sources : iterable of path
        Source files outside the package the numbers depend on (fingerprinted too).

    Returns
    -------
    RecordSet
        The records as :func:`load` reads them back.

    Raises
    ------
    InputError
        A bad record name or table; a configuration that is not a mapping; a record name
        another study owns; a malformed manifest already in the folder.
    """
    root = Path(results)
    frames = _checked_frames(study, frames)
    if not isinstance(config, Mapping):  # load would refuse the entry after it was written
        raise InputError(f"study {study!r}: config must be a mapping, got {type(config).__name__}")
    extra_sources = list(extra_sources)
    texts = {name: csv_text(df) for name, df in frames.items()}
    entry = {
        "records": list(frames),
        "extra_sources": [_source_name(e) for e in extra_sources],
        "config": _jsonable(config),
        # Slow (it fingerprints the sources) and independent of the folder: kept outside
        # the lock so that concurrent saves wait only for each other's writes.
        "provenance": provenance(extra_sources),
        "files": {name: _integrity(texts[name], frames[name]) for name in frames},
    }
    json.dumps(entry)  # fail on an unserialisable configuration before writing anything
    (root / RECORDS_DIR).mkdir(parents=True, exist_ok=True)
    with _locked(root, exclusive=True):
        # The CSVs are written under the lock too: two saves of one study must not leave
        # one's files under the other's hashes.
        manifest = load_manifest(root)
        for other, e in manifest.items():
            taken = set(e["records"]) & set(frames) if other != study else set()
            if taken:
                raise InputError(
                    f"record {sorted(taken)[0]!r} of study {study!r} already belongs to "
                    f"study {other!r} in {root / MANIFEST}"
                )
        for name, text in texts.items():
            write_atomic(root / RECORDS_DIR / f"{name}.csv", text)
        manifest[study] = entry
        write_atomic(root / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return load(root, study)


def _recompute(study: str) -> str:
    return f"recompute with `pdfbench reproduce --only {study}`"


def _read_record(root: Path, study: str, entry: Mapping, name: str) -> pd.DataFrame:
    """One record file, checked against its manifest entry where it has integrity."""
    path = root / RECORDS_DIR / f"{name}.csv"
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(
            f"{path}, a record of study {study!r} in {root / MANIFEST}, is missing; "
            + _recompute(study)
        ) from None
    except OSError as e:
        raise InputError(f"{path} cannot be read: {e.strerror or e}") from None
    if not data.strip():
        raise InputError(f"{path} is empty; {_recompute(study)}")
    meta = entry["files"][name] if verified(entry) else None
    if meta is not None:
        got = hashlib.sha256(data).hexdigest()
        if got != meta["sha256"]:
            raise InputError(
                f"{path} does not match its manifest entry (sha256 {got[:12]}..., recorded "
                f"{meta['sha256'][:12]}...): it was edited or truncated; {_recompute(study)}"
            )
    try:
        df = pd.read_csv(io.BytesIO(data))
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise InputError(f"{path} is not a readable CSV ({' '.join(str(e).split())})") from None
    if meta is not None:
        # The hash matched, so a difference here means the manifest entry was edited.
        cols = [str(c) for c in df.columns]
        if len(df) != meta["rows"] or cols != meta["columns"]:
            raise InputError(
                f"{path} holds {len(df)} rows and columns {cols}, its manifest entry says "
                f"{meta['rows']} rows and {meta['columns']}; {_recompute(study)}"
            )
    return df


def load(results: str | os.PathLike, study: str) -> RecordSet:
    """Read a study's records back from a results folder, verified against its manifest.

    Parameters
    ----------
    results : path
        Results folder.
    study : str
        Study name.

    Returns
    -------
    RecordSet
        Its records, configuration and provenance; ``verified`` says whether each file
        was checked against its recorded hash (see :func:`verified`).

    Raises
    ------
    InputError
        The study has no records there; the manifest is malformed (see
        :func:`load_manifest`); a record file is missing, empty, not CSV, or differs from
        the hash, row count or columns its manifest entry records.
    """
    root = Path(results)
    # Shared lock: a save in progress replaces the files and then the manifest, and
    # between the two a reader would see new files under old hashes.
    with _locked(root, exclusive=False):
        entry = load_manifest(root).get(study)
        if entry is None:
            raise InputError(f"no records of study {study!r} in {root} (run its study first)")
        frames = {name: _read_record(root, study, entry, name) for name in entry["records"]}
    return RecordSet(study, frames, entry["config"], entry["provenance"], verified(entry))


def audit(results: str | os.PathLike) -> list[str]:
    """Check every record file of every study in a results folder.

    Parameters
    ----------
    results : path
        Results folder.

    Returns
    -------
    list of str
        The studies whose entries carry no integrity record (see :func:`verified`):
        their files were found present and readable, but could not be checked against a
        hash. Empty when every record is verified.

    Raises
    ------
    InputError
        The first problem :func:`load` finds in any study.
    """
    manifest = load_manifest(results)
    for study in manifest:
        load(results, study)
    return [study for study, entry in manifest.items() if not verified(entry)]
