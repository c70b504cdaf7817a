"""The one Markdown writer of every report: number formatting and tables.

Units live here so that renderers hold no numeric literals: a renderer says
``ms(t)``, never ``1e3 * t``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import pandas as pd

__all__ = [
    "num", "ms", "us", "in_ms", "in_us", "pct", "percent", "yes_no", "table", "verdict",
    "headed", "MISSING",
]  # fmt: skip

#: How a missing or non-finite value is written.
MISSING = "n/a"

#: Quantiles a report gives of a distribution over a sample (median, 90 %, 99 %).
QUANTILES = (0.5, 0.9, 0.99)

_MS, _US, _PCT = 1e3, 1e6, 1e2

#: A table cell's formatter: value -> text.
Formatter = Callable[[object], str]


def num(value: object, spec: str = ".6g") -> str:
    """``value`` formatted with ``spec``; NaN, inf and None become :data:`MISSING`.

    Parameters
    ----------
    value : object
        A number (or anything: non-numbers are written with ``str``).
    spec : str, default ".6g"
        Format specification.

    Returns
    -------
    str
        The text.
    """
    if value is None:
        return MISSING
    if isinstance(value, bool):
        return yes_no(value)
    if isinstance(value, (int, float)) or hasattr(value, "item"):
        v = float(value)
        if not math.isfinite(v):
            return MISSING
        return format(int(v), spec) if spec.endswith("d") else format(v, spec)
    return str(value)


def ms(seconds: float, spec: str = ".2f", unit: bool = False) -> str:
    """A time in seconds written in milliseconds.

    Parameters
    ----------
    seconds : float or None
        Time [s]; None (a missing value) is written as :data:`MISSING`.
    spec : str, default ".2f"
        Format of the millisecond value.
    unit : bool, default False
        Append `` ms`` to a number (a missing value stays :data:`MISSING` alone).

    Returns
    -------
    str
        The text.
    """
    return _timed(num(None if seconds is None else _MS * seconds, spec), " ms" if unit else "")


def _timed(text: str, unit: str) -> str:
    return text if text == MISSING else text + unit


def us(seconds: float, spec: str = ".1f", unit: bool = False) -> str:
    """A time in seconds written in microseconds.

    Parameters
    ----------
    seconds : float or None
        Time [s]; None (a missing value) is written as :data:`MISSING`.
    spec : str, default ".1f"
        Format of the microsecond value.
    unit : bool, default False
        Append `` us`` to a number (a missing value stays :data:`MISSING` alone).

    Returns
    -------
    str
        The text.
    """
    return _timed(num(None if seconds is None else _US * seconds, spec), " us" if unit else "")


def in_ms(spec: str) -> Formatter:
    """A cell formatter for :func:`table` writing a time in seconds in milliseconds.

    Parameters
    ----------
    spec : str
        Format of the millisecond value.

    Returns
    -------
    callable
        ``value -> ms(value, spec)``.
    """
    # One factory instead of a ``lambda v: ms(v, spec)`` in every table of every report.
    return lambda seconds: ms(seconds, spec)


def in_us(spec: str) -> Formatter:
    """A cell formatter for :func:`table` writing a time in seconds in microseconds.

    Parameters
    ----------
    spec : str
        Format of the microsecond value.

    Returns
    -------
    callable
        ``value -> us(value, spec)``.
    """
    return lambda seconds: us(seconds, spec)


def percent(fraction: float) -> float:
    """A fraction as a number of percent (for comparing with a claim stated in percent).

    Parameters
    ----------
    fraction : float
        E.g. a relative gap.

    Returns
    -------
    float
        ``100 * fraction``.
    """
    return _PCT * float(fraction)


def pct(fraction: float, spec: str = ".5f") -> str:
    """A fraction written as a percentage (without the % sign).

    Parameters
    ----------
    fraction : float
        E.g. a relative gap.
    spec : str, default ".5f"
        Format of the percentage.

    Returns
    -------
    str
        The text.
    """
    return num(_PCT * fraction, spec)


def yes_no(flag: object) -> str:
    """``"yes"`` or ``"no"`` (for a missing value, :data:`MISSING`).

    Parameters
    ----------
    flag : object
        A truth value (NaN counts as missing).

    Returns
    -------
    str
        The text.
    """
    if flag is None or (isinstance(flag, float) and math.isnan(flag)):
        return MISSING
    return "yes" if bool(flag) else "no"


def verdict(condition: bool, if_true: str, if_false: str) -> str:
    """The sentence that the records support: ``if_true`` when ``condition`` holds.

    Parameters
    ----------
    condition : bool
        A condition computed from records.
    if_true, if_false : str
        The two readings.

    Returns
    -------
    str
        One of them.
    """
    return if_true if bool(condition) else if_false


def headed(columns: Sequence[str], **headers: str) -> dict[str, str]:
    """Columns with their headers: each its own name unless ``headers`` names it otherwise.

    Parameters
    ----------
    columns : sequence of str
        Record columns, in order.
    **headers : str
        Column -> header, e.g. ``solve_time_s="solve [ms]"`` where the values are written in
        another unit than the column's name says.

    Returns
    -------
    dict[str, str]
        For :func:`table`.
    """
    return {c: headers.get(c, c) for c in columns}


def table(
    df: pd.DataFrame,
    columns: Sequence[str] | Mapping[str, str],
    formats: Mapping[str, Formatter | str] | None = None,
) -> str:
    """A Markdown table of ``df`` (pandas ``to_markdown``), every cell formatted first.

    Parameters
    ----------
    df : pandas.DataFrame
        The records.
    columns : sequence of str, or mapping column -> header
        Columns to show, in order (with their headers).
    formats : mapping, optional
        Column -> format spec (``".3g"``) or callable; other columns use :func:`num`.

    Returns
    -------
    str
        The table, without a trailing newline.
    """
    headers = dict(columns) if isinstance(columns, Mapping) else {c: c for c in columns}
    formats = dict(formats or {})
    # Cells are keyed by the record column, never by the header text: two columns may
    # share a header ("dev" beside J_ocp and beside J_beta) and must keep their own values.
    rows = []
    for col in headers:
        f = formats.get(col, ".6g")
        fn = f if callable(f) else (lambda v, spec=f: num(v, spec))
        rows.append([fn(v).replace("|", "\\|") for v in df[col]])
    body = [list(r) for r in zip(*rows, strict=True)] if rows else []
    out = pd.DataFrame(body, columns=range(len(headers)))
    return out.to_markdown(index=False, headers=list(headers.values()), disable_numparse=True)
