"""The one loop behind every sweep and study: claim a missing case, run it, commit it.

A case is anything with a ``key`` (:func:`~pdfbench.harness.store.case_key` of its
configuration). The loop claims each case in the store, submits the claimed ones to a
:class:`concurrent.futures.Executor` (:func:`~pdfbench.harness.executors.executor`: this
process, local processes or a Dask cluster), and commits each result as it arrives, so
the store only ever holds whole rows. Cases that another process holds are waited for,
not computed twice. However the loop ends (finished, Ctrl-C, an exception), every claim
this store object still holds is released in one transaction, so an interrupted run
leaves no claim behind and a resumed one computes exactly the missing cases.

A case that times out or kills its process
(:class:`~pdfbench.harness.executors.CaseFailure`, from an
:class:`~pdfbench.harness.executors.IsolatedPool` or a Dask worker)
is committed as a failed row made by ``on_failure``; every other case goes on. Losing the
executor itself (a Dask scheduler) raises
:class:`~pdfbench.harness.executors.ExecutorLost`, one line, the committed rows kept.
"""

from __future__ import annotations

import concurrent.futures as cf
import signal
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any, Protocol

from .executors import CaseFailure, IsolatedPool
from .store import Store

__all__ = [
    "Case",
    "InterruptFlag",
    "compute_cases",
    "run_chunk",
    "slots",
    "user_interrupt",
    "CHUNK_TARGET_S",
    "CHUNK_MIN_S",
]

_ACTIVE: list = []  # the InterruptFlags installed now
_GRACE_S = 1.0  # after Ctrl-C, a case still running in this process is interrupted

_POLL_S = 0.1  # wait between looks at cases another process is computing


class Case(Protocol):
    """What the loop needs of a case: its store key."""

    key: str


class InterruptFlag:
    """Record Ctrl-C instead of raising it at an arbitrary point.

    IPOPT and CVODES catch SIGINT themselves and either swallow it or turn it into a
    failed solve, which would be stored as a wrong "failed" case; and a
    KeyboardInterrupt raised between a claim and its bookkeeping could tear it. The flag
    is checked between the steps of the loop (and by in-process cases between their
    timed solves), where :meth:`check` raises the KeyboardInterrupt. Outside the main
    thread, where no signal handler can be installed, it is never raised.

    A case computed in this process that is still running ``_GRACE_S`` (1 s) after
    Ctrl-C (a hanging planner), or a second Ctrl-C, raises the KeyboardInterrupt in the
    main thread at once, so Ctrl-C always stops a run within about a second.

    Attributes
    ----------
    raised : bool
        Ctrl-C arrived.
    """

    def __init__(self):
        self.raised = False
        self._old = None
        self._installed = False
        self._at = 0.0
        self._timer: threading.Timer | None = None

    def _handler(self, signum, frame):
        now = time.monotonic()
        if self.raised and now - self._at >= _GRACE_S * 0.9:
            raise KeyboardInterrupt  # a second Ctrl-C, or the grace is over
        if not self.raised:
            self.raised, self._at = True, now
            main = threading.main_thread().ident
            self._timer = threading.Timer(_GRACE_S, self._kick, args=(main,))
            self._timer.daemon = True
            self._timer.start()

    def _kick(self, main: int) -> None:
        if self._installed:  # the loop is still running: interrupt what it is doing
            signal.pthread_kill(main, signal.SIGINT)

    def check(self) -> None:
        """Raise KeyboardInterrupt if Ctrl-C arrived."""
        if self.raised:
            raise KeyboardInterrupt

    def __enter__(self) -> InterruptFlag:
        # A process started with SIGINT ignored (nohup, a background job) keeps it ignored.
        if (
            threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is not signal.SIG_IGN
        ):
            self._old = signal.signal(signal.SIGINT, self._handler)
            self._installed = True
        _ACTIVE.append(self)
        return self

    def __exit__(self, *exc) -> bool:
        if self in _ACTIVE:
            _ACTIVE.remove(self)
        if self._timer is not None:
            self._timer.cancel()
        if self._installed:
            # The previous handler exactly (None: one installed outside Python, the default).
            signal.signal(signal.SIGINT, signal.SIG_DFL if self._old is None else self._old)
            self._installed = False
        return False


def user_interrupt() -> bool:
    """Whether a KeyboardInterrupt raised now may be the user's Ctrl-C.

    False where SIGINT cannot raise one (an :class:`InterruptFlag` is installed and has
    not seen Ctrl-C, or SIGINT is ignored, as in a worker process): then a planner raised
    it itself, and the case fails instead of the program stopping.

    Returns
    -------
    bool
    """
    if any(f.raised for f in _ACTIVE):
        return True
    return signal.getsignal(signal.SIGINT) is signal.default_int_handler


def slots(ex: cf.Executor, per_worker: int) -> int:
    """How many cases to keep in flight on an executor.

    Parameters
    ----------
    ex : concurrent.futures.Executor
        From :func:`~pdfbench.harness.executors.executor`.
    per_worker : int
        Cases in flight per worker process or thread.

    Returns
    -------
    int
        ``per_worker`` times the workers (1 for an executor of unknown size).
    """
    if isinstance(ex, IsolatedPool):
        return per_worker * ex.workers
    if isinstance(ex, cf.ProcessPoolExecutor):
        return per_worker * ex._max_workers
    client = getattr(ex, "client", None)
    if client is not None:
        return per_worker * max(1, sum(client.nthreads().values()))
    return 1


def run_chunk(fn: Callable[[Any], Any], args: list) -> tuple[list, float]:
    """``[fn(a) for a in args]`` and the seconds they took: one task of a chunk of cases.

    Parameters
    ----------
    fn : callable
        The computation of one case (it must not raise for a case's own failure).
    args : list
        One argument per case.

    Returns
    -------
    results : list
        ``fn(a)`` for every ``a``, in order.
    seconds : float
        Their wall time in the worker, which sizes the next chunks.
    """
    t0 = time.perf_counter()
    out = [fn(a) for a in args]
    return out, time.perf_counter() - t0


#: Work per task that chunking aims at [s]: long enough that an executor's per-task cost
#: (a Dask round trip is milliseconds) is a few percent, short enough to balance the load.
CHUNK_TARGET_S = 0.3
#: Least work per task once the load is balanced [s]: the last chunks shrink to balance
#: the workers, but not below this, since a task of one light case costs an executor more
#: than the case (a Dask task costs its client and scheduler milliseconds of CPU, taken
#: from the workers when there is one core per worker). At most this long idles a worker.
CHUNK_MIN_S = 0.05
#: Most cases in one task.
CHUNK_MAX = 512


class _Chunker:
    """The size of the next chunk, from the measured time per case (starts at 1)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled, self.per_case = enabled, None

    def size(self, pending: int, in_flight: int) -> int:
        if not self.enabled or self.per_case is None:
            return 1
        per = max(self.per_case, 1e-9)
        want, least = int(CHUNK_TARGET_S / per), int(CHUNK_MIN_S / per)
        # never so large that the last cases wait on one worker while the others idle
        fair = max(1, pending // max(1, 2 * in_flight), least)
        return max(1, min(want, fair, CHUNK_MAX))

    def measured(self, n: int, seconds: float) -> None:
        per = seconds / max(n, 1)
        self.per_case = per if self.per_case is None else 0.5 * (self.per_case + per)


def compute_cases(
    st: Store,
    ex: cf.Executor,
    todo: Iterable[Case],
    *,
    submit: Callable[[cf.Executor, Any], cf.Future],
    commit: Callable[[Any, Any], None],
    fresh_after: float | None,
    in_flight: int,
    bar,
    stop: InterruptFlag | None = None,
    on_result: Callable[[int], None] | None = None,
    on_failure: Callable[[Any, CaseFailure], Any] | None = None,
    retry_before: float | None = None,
    submit_many: Callable[[cf.Executor, list], cf.Future] | None = None,
) -> int:
    """Claim, compute and commit every case of ``todo`` (or see another process do it).

    Parameters
    ----------
    st : Store
        The open store; its claims mark the cases this call computes.
    ex : concurrent.futures.Executor
        Where the cases run.
    todo : iterable of Case
        The cases to compute, in order.
    submit : callable
        ``submit(ex, case)`` submits the case's computation and returns its future.
    commit : callable
        ``commit(case, result)`` stores a result (and drops its claim) in one
        transaction.
    fresh_after : float or None
        A stored result older than this (``time.time()``) does not count as done; None:
        any stored result counts.
    in_flight : int
        Tasks submitted at a time (:func:`slots`).
    bar : object
        A :func:`~pdfbench.harness.progress.counter`, advanced once per case finished
        here or elsewhere.
    stop : InterruptFlag, optional
        Checked between steps: Ctrl-C stops the loop there.
    on_result : callable, optional
        Called with the number of cases computed so far after each commit (an exception
        it raises stops the loop, e.g. a KeyboardInterrupt).
    on_failure : callable, optional
        ``on_failure(case, exc)`` makes the result (a failed row) of a case that timed
        out or whose process died (:class:`~pdfbench.harness.executors.CaseFailure`);
        it is committed like any result. None: the exception propagates.
    retry_before : float, optional
        A stored result whose status is a failure (``Store.claim``'s ``retry_before``)
        and that finished before this time is computed again.
    submit_many : callable, optional
        ``submit_many(ex, cases)`` submits several cases as one task whose result is
        :func:`run_chunk`'s ``(results, seconds)``. Given, cases go in chunks sized from
        the measured time per case to about ``CHUNK_TARGET_S`` of work per task (one
        case per task on an executor with a per-case timeout). A chunk whose process
        dies is run again case by case, so only the case that killed it fails.

    Returns
    -------
    int
        The cases this call computed.

    Raises
    ------
    KeyboardInterrupt
        Interrupted: the committed cases stay, every claim of ``st`` is released.
    ExecutorLost
        The executor is gone (a Dask scheduler killed): one line, the same release.
    Exception
        What a case's computation raised (the same release applies).
    """
    chunker = _Chunker(
        submit_many is not None
        and getattr(ex, "timeout", None) is None
        # in this process a task costs nothing to send, and a case that kills the process
        # would take a whole chunk of finished results with it: one case per commit
        and not getattr(ex, "in_process", isinstance(ex, cf.ThreadPoolExecutor))
    )
    pending, waiting, inflight = list(todo)[::-1], [], {}
    done_count = [0]

    def launch(batch: list) -> None:
        if not chunker.enabled:
            for c in batch:
                inflight[_guard(ex, submit, ex, c)] = ([c], False)
        else:
            inflight[_guard(ex, submit_many, ex, batch)] = (batch, True)

    def finish(c, result) -> None:
        commit(c, result)
        done_count[0] += 1
        bar.update(1)
        if on_result is not None:
            on_result(done_count[0])

    try:
        while pending or waiting or inflight:
            _check(stop)
            while pending and len(inflight) < in_flight:
                with st.batch():
                    batch = _claim_batch(st, pending, waiting, bar, fresh_after, retry_before,
                                         chunker.size(len(pending), in_flight))  # fmt: skip
                if batch:
                    launch(batch)
            if not inflight:
                if waiting:  # other processes compute these: look again
                    time.sleep(_POLL_S)
                    pending, waiting = waiting[::-1], []
                continue
            done, _ = cf.wait(list(inflight), timeout=_POLL_S, return_when="FIRST_COMPLETED")
            done = set(done) | {f for f in inflight if f.cancelled()}  # cf.wait misses some
            for fut in done:
                batch, chunked = inflight.pop(fut)
                try:
                    result = _guard(ex, fut.result)
                except CaseFailure as e:
                    if len(batch) > 1:  # find the case that killed the chunk: one by one
                        for c in batch:
                            inflight[_guard(ex, submit, ex, c)] = ([c], False)
                        continue
                    if on_failure is None:
                        raise
                    finish(batch[0], on_failure(batch[0], e))
                    continue
                results = result[0] if chunked else [result]
                if chunked:
                    chunker.measured(len(batch), result[1])
                with st.batch():
                    for c, r in zip(batch, results, strict=True):
                        finish(c, r)
            if not pending and waiting and not done:
                pending, waiting = waiting[::-1], []
    finally:
        for fut in inflight:
            fut.cancel()
        st.release_all()
    return done_count[0]


def _claim_batch(st, pending, waiting, bar, fresh_after, retry_before, size: int) -> list:
    """Claim up to ``size`` cases from the end of ``pending``: those this process computes."""
    batch = []
    while pending and len(batch) < size:
        c = pending.pop()
        state = st.claim(c.key, fresh_after=fresh_after, retry_before=retry_before)
        if state == "busy":
            waiting.append(c)
        elif state == "done":
            bar.update(1)
        else:
            batch.append(c)
    return batch


def _guard(ex: cf.Executor, fn, *args):
    """``fn(*args)``, an executor's loss turned into its one-line ExecutorLost."""
    try:
        return fn(*args)
    except CaseFailure:
        raise
    except BaseException as e:
        lost = getattr(ex, "lost", None)
        err = lost(e) if lost is not None and not isinstance(e, KeyboardInterrupt) else None
        if err is not None:
            raise err from None
        raise


def _check(stop: InterruptFlag | None) -> None:
    if stop is not None:
        stop.check()
