"""Progress display: a bar on a terminal, plain log lines otherwise.

On a terminal (stderr is a TTY) the display is a tqdm bar. Anywhere else (a log file, CI)
it is one plain line when a stage starts, then one line at every 10 % of the steps or
every 30 s, whichever comes first, and one when it ends, each with done/total, the rate
and the ETA, and never a carriage return.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import TypeVar

__all__ = ["progress", "counter", "LOG_EVERY_S", "LOG_EVERY_FRACTION"]

T = TypeVar("T")

#: Off a terminal, at most this many seconds between two progress lines.
LOG_EVERY_S = 30.0
#: Off a terminal, a progress line at every this fraction of the steps.
LOG_EVERY_FRACTION = 0.1


def _duration(s: float) -> str:
    s = int(round(s))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


class _Lines:
    """The non-terminal stand-in for a tqdm bar: plain lines every 10 % or 30 s."""

    def __init__(self, total: int | None, desc: str, enabled: bool, clock=time.monotonic):
        self.total, self.desc, self.enabled, self._clock = total, desc, enabled, clock
        self.n = 0
        self._start = self._last = clock()
        self._next = self._step()
        self._closed = False
        if enabled:
            self._print(f"{desc}: {total if total is not None else '?'} steps")

    def _step(self) -> int | None:
        if not self.total:
            return None
        every = max(1, int(self.total * LOG_EVERY_FRACTION))
        return (self.n // every + 1) * every

    def _print(self, text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    def _line(self) -> str:
        elapsed = self._clock() - self._start
        rate = self.n / elapsed if elapsed > 0 else 0.0
        if self.total:
            pct = f" ({100 * self.n / self.total:.0f}%)"
            left = self.total - self.n
            eta = f", ETA {_duration(left / rate)}" if rate > 0 and left > 0 else ""
            done = f"{self.n}/{self.total}{pct}"
        else:
            done, eta = f"{self.n}", ""
        return f"{self.desc}: {done}, {rate:.3g}/s, elapsed {_duration(elapsed)}{eta}"

    def update(self, n: int = 1) -> None:
        """Count ``n`` finished steps; print a line at each 10 % or after 30 s.

        Parameters
        ----------
        n : int, default 1
            Steps finished.
        """
        self.n += n
        if not self.enabled:
            return
        now = self._clock()
        due = self._next is not None and self.n >= self._next
        if due or now - self._last >= LOG_EVERY_S:
            if self.total is None or self.n < self.total:  # the last line is close()'s
                self._print(self._line())
            self._last = now
            self._next = self._step()

    def close(self) -> None:
        """End the stage: one final line with the count and the elapsed time."""
        if self.enabled and not self._closed:
            self._print(self._line())
        self._closed = True


def progress(
    items: Iterable[T], desc: str, *, enabled: bool = True, total: int | None = None
) -> Iterator[T]:
    """Iterate over ``items`` with a progress display on stderr.

    Parameters
    ----------
    items : iterable
        What to iterate over.
    desc : str
        Stage name.
    enabled : bool, default True
        False shows nothing.
    total : int, optional
        Number of items, if ``items`` has no ``len``.

    Yields
    ------
    object
        The items, unchanged.
    """
    if not enabled:
        yield from items
        return
    if sys.stderr.isatty():
        from tqdm import tqdm

        yield from tqdm(items, desc=desc, total=total, delay=1.0, file=sys.stderr)
        return
    n = total if total is not None else (len(items) if hasattr(items, "__len__") else None)
    bar = _Lines(n, desc, True)
    try:
        for item in items:
            yield item
            bar.update()
    finally:
        bar.close()


def counter(total: int, desc: str, *, enabled: bool = True):
    """A progress counter with ``update(n)`` and ``close()``.

    Parameters
    ----------
    total : int
        Steps expected.
    desc : str
        Stage name.
    enabled : bool, default True
        False shows nothing.

    Returns
    -------
    tqdm.tqdm or object
        A tqdm bar when stderr is a terminal, otherwise an object that prints plain lines
        (every 10 % of ``total`` or every 30 s, and at the end).
    """
    if enabled and sys.stderr.isatty():
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, delay=1.0, file=sys.stderr)
    return _Lines(total, desc, enabled)
