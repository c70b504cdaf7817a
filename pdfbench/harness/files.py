"""Atomic, durable file writing: a reader never sees a half-written result file, and a
crash right after a write leaves either the old file or the new one, never a torn one."""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

from ..validation import replaceable_file, temporary_beside

__all__ = ["write_atomic", "write_csv", "csv_text"]


def _fsync_folder(folder: Path) -> None:
    """Flush a folder's entries, so that a rename into it survives a crash."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:  # folders cannot be opened on Windows; its renames are durable there
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems (and /proc-like mounts) refuse fsync on folders
        pass
    finally:
        os.close(fd)


def write_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` through a uniquely named temporary file and a rename.

    The temporary file is flushed to disk before it is renamed over ``path`` and the
    folder is flushed after, so that ``path`` holds either its old or its new content
    whatever happens (a crash, a full disk, a concurrent reader).

    Parameters
    ----------
    path : path
        Destination; its folder must exist.
    text : str
        Content (UTF-8, ``\\n`` line ends written as they are).

    Returns
    -------
    Path
        ``path``.
    """
    path = replaceable_file(Path(path))
    tmp = temporary_beside(path)
    try:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            # Without it the rename can reach the disk before the data: after a crash
            # `path` would exist, complete in name only (empty or torn).
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_folder(path.parent)
    return path


def csv_text(df: pd.DataFrame) -> str:
    """The CSV text :func:`write_csv` writes for ``df`` (to hash exactly what is written).

    Parameters
    ----------
    df : pandas.DataFrame
        The table.

    Returns
    -------
    str
        CSV without the index, ``\\n`` line ends; floats are written so that they read
        back exactly.
    """
    return df.to_csv(index=False, lineterminator="\n")


def write_csv(path: str | os.PathLike, df: pd.DataFrame) -> Path:
    """Write ``df`` as CSV (no index; floats round-trip exactly) atomically.

    Parameters
    ----------
    path : path
        Destination.
    df : pandas.DataFrame
        The table.

    Returns
    -------
    Path
        ``path``.
    """
    return write_atomic(path, csv_text(df))
