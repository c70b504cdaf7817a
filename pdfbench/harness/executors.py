"""Where the cases of a study run: this process, local processes, or a Dask cluster.

Every executor offers the :class:`concurrent.futures.Executor` interface (``submit``,
``shutdown``); no scheduling is written here. Locally it is a
:class:`~concurrent.futures.ProcessPoolExecutor` of spawned processes; on a cluster it is
the executor that a :class:`dask.distributed.Client` provides (``Client.get_executor``),
whose scheduler retries the tasks of a worker that dies. With a per-case time limit, or
more than one local worker, the cases run in an :class:`IsolatedPool`: a case that hangs
past its limit or crashes its process (a segfault, ``os._exit``) fails alone
(:class:`CaseTimeout`, :class:`WorkerDied`), a new process replaces the lost one, and
Ctrl-C kills the processes at once. Losing a Dask scheduler is :class:`ExecutorLost`.
Cases are pure functions of their configuration, so where they run never changes a
number; the client process alone writes the store.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing as mp
import os
import signal
import threading
import time
from pathlib import Path

from ..validation import InputError

__all__ = [
    "executor",
    "process_pool",
    "SerialExecutor",
    "DaskExecutor",
    "IsolatedPool",
    "CaseFailure",
    "CaseTimeout",
    "WorkerDied",
    "ExecutorLost",
    "isolated_call",
    "check_timeout",
]


class CaseFailure(Exception):
    """A case that ended without a result: it timed out or its process died.

    The sweep and study turn it into a failed row (the other cases go on).
    """


class CaseTimeout(CaseFailure):
    """A case ran longer than its time limit; its process was killed.

    Attributes
    ----------
    timeout : float
        The limit [s].
    """

    def __init__(self, timeout: float):
        self.timeout = float(timeout)
        super().__init__(f"timed out after {self.timeout:g} s")


class WorkerDied(CaseFailure):
    """The process computing a case died (a signal such as SIGSEGV, or ``os._exit``).

    Attributes
    ----------
    cause : str
        ``"SIGSEGV"``, ``"exit code 3"``, ...
    """

    def __init__(self, cause: str):
        self.cause = cause
        super().__init__(f"worker died: {cause}")


class ExecutorLost(RuntimeError):
    """The executor itself is gone (a Dask scheduler killed mid-run): one-line message.

    The rows committed so far stay in the store; resume to compute the rest.
    """


def _cause(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            return signal.Signals(-exitcode).name
        except ValueError:
            return f"signal {-exitcode}"
    return f"exit code {exitcode}"


class SerialExecutor(cf.Executor):
    """Runs each submitted call at once, in this process (any object, no pickling).

    Submitting returns a future that is already done (holding the result or exception).
    """

    #: Cases run in the calling process: the engine commits each as it finishes.
    in_process = True

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        """Run ``fn(*args, **kwargs)`` now.

        Parameters
        ----------
        fn : callable
            The call.
        *args, **kwargs
            Its arguments.

        Returns
        -------
        concurrent.futures.Future
            Done: its result or exception. A KeyboardInterrupt is raised, not kept.
        """
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except Exception as e:  # noqa: BLE001 - the future carries it, as in any executor
            fut.set_exception(e)
        return fut


class _Box:
    """A call's function and arguments as one object Dask does not look inside."""

    __slots__ = ("fn", "args", "kwargs")

    def __init__(self, fn, args: tuple, kwargs: dict) -> None:
        self.fn, self.args, self.kwargs = fn, args, kwargs

    def __reduce__(self):
        return _Box, (self.fn, self.args, self.kwargs)


def _call_boxed(box: _Box):
    """``box.fn(*box.args, **box.kwargs)`` (in a Dask worker)."""
    return box.fn(*box.args, **box.kwargs)


class DaskExecutor(cf.Executor):
    """The ``concurrent.futures`` executor of a Dask client, closing the client with it.

    Parameters
    ----------
    client : dask.distributed.Client
        A connected client; it is closed by :meth:`shutdown`.

    Attributes
    ----------
    client : dask.distributed.Client
        The client (for example to ask the scheduler about its workers).
    """

    def __init__(self, client, timeout: float | None = None):
        self.client = client
        self.timeout = None if timeout is None else float(timeout)
        self._executor = client.get_executor(pure=False)  # a uuid key: no tokenizing of every chunk

    def lost(self, exc: BaseException) -> ExecutorLost | None:
        """The :class:`ExecutorLost` that ``exc`` means, or None (a case's own error).

        Parameters
        ----------
        exc : BaseException
            What a future or a submission raised.

        Returns
        -------
        ExecutorLost or None
            One line naming the scheduler, when the scheduler or the connection is gone.
        """
        import asyncio

        gone = isinstance(exc, (cf.CancelledError, asyncio.CancelledError, OSError))
        gone = gone or type(exc).__name__ in ("CommClosedError", "FutureCancelledError")
        if not gone and getattr(self.client, "status", "running") == "running":
            return None
        addr = getattr(getattr(self.client, "scheduler", None), "address", None) or "?"
        return ExecutorLost(
            f"lost the Dask scheduler {addr} ({type(exc).__name__}); the finished cases are "
            "stored: run again with --resume to compute the rest"
        )

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        """Submit ``fn(*args, **kwargs)`` to the cluster.

        Parameters
        ----------
        fn : callable
            A picklable function (the workers import it).
        *args, **kwargs
            Its arguments.

        Returns
        -------
        concurrent.futures.Future
            Done when a worker has computed it (the scheduler retries it elsewhere if the
            worker dies first). With a time limit the call runs in a child process of
            the worker (:func:`isolated_call`), so a hang or a crash fails this call only.
        """
        if self.timeout is not None:  # the case runs in a child process of the worker
            return self._executor.submit(isolated_call, fn, args, kwargs, timeout=self.timeout)
        # Boxed: Dask walks every list, tuple and dict of a task's arguments looking for
        # futures (about 1.5 ms of this process per chunk of case configurations, taken
        # from the workers on a machine with no spare core); a chunk holds none.
        return self._executor.submit(_call_boxed, _Box(fn, args, kwargs))

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Cancel what is left if asked, then close the client (the cluster keeps running).

        Parameters
        ----------
        wait : bool, default True
            Wait for the submitted calls to finish first.
        cancel_futures : bool, default False
            Cancel the calls that have not finished.
        """
        try:  # Dask's executor cancels what is left when it does not wait
            self._executor.shutdown(wait=wait and not cancel_futures)
        finally:
            self.client.close()


def _worker_loop(conn, parent: int) -> None:
    """A worker of :class:`IsolatedPool`: run each call sent, send back its outcome."""
    _worker_init(parent)
    import pdfbench  # noqa: F401 - imported before the first call's clock starts

    conn.send(("ready", None))
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        fn, args, kwargs = job
        try:
            out = ("ok", fn(*args, **kwargs))
        except BaseException as e:  # noqa: BLE001 - SystemExit too: the case fails, not us
            if isinstance(e, SystemExit):
                e = RuntimeError(f"called sys.exit({e.code!r})")
            out = ("err", e)
        try:
            conn.send(out)
        except Exception as e:  # noqa: BLE001 - an unpicklable result or exception
            conn.send(("err", RuntimeError(f"{type(e).__name__}: {e}")))


class _Slot:
    """One worker process of an :class:`IsolatedPool` and the call it runs."""

    def __init__(self, ctx):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_loop, args=(child, os.getpid()), daemon=True)
        self.proc.start()
        child.close()
        self.job = None  # (future, deadline or None)
        self.ready = False  # the process has started and imported pdfbench

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5.0)
        self.conn.close()


class IsolatedPool(cf.Executor):
    """Local worker processes, each case isolated: a time limit, and crashes survived.

    Each of ``workers`` spawned processes runs one call at a time. A call that runs
    longer than ``timeout`` has its process killed and its future fails with
    :class:`CaseTimeout`; a process that dies (a segfault, ``os._exit``) fails its call's
    future with :class:`WorkerDied` naming the signal. Either way a new process takes its
    place and every other call goes on. ``shutdown`` kills the processes at once (Ctrl-C
    never waits for a hanging case). Workers ignore SIGINT and exit when this process
    dies.

    Parameters
    ----------
    workers : int
        Processes.
    timeout : float, optional
        Seconds each call may run (None: no limit).

    Attributes
    ----------
    workers : int
        The number of processes.
    """

    def __init__(self, workers: int, timeout: float | None = None):
        self.workers = int(workers)
        self._max_workers = self.workers
        self.timeout = None if timeout is None else float(timeout)
        self._ctx = mp.get_context("spawn")
        self._queue: list = []
        self._slots: list[_Slot] = []
        self._lock = threading.Lock()
        self._wake_r, self._wake_w = self._ctx.Pipe(duplex=False)
        self._closed = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        """Queue ``fn(*args, **kwargs)`` (``fn`` must be importable by the workers).

        Parameters
        ----------
        fn : callable
            A picklable function.
        *args, **kwargs
            Its (picklable) arguments.

        Returns
        -------
        concurrent.futures.Future
            Its result, its exception, or :class:`CaseTimeout` / :class:`WorkerDied`.
        """
        fut: cf.Future = cf.Future()
        with self._lock:
            if self._closed:
                raise RuntimeError("cannot submit to a pool that was shut down")
            self._queue.append((fut, fn, args, kwargs))
        self._wake_w.send(None)
        return fut

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as e:  # noqa: BLE001 - never leave a future waiting forever
            with self._lock:
                self._closed = True
                futs = [q[0] for q in self._queue] + [s.job[0] for s in self._slots if s.job]
                for f in futs:
                    if not f.done() and (f.running() or f.set_running_or_notify_cancel()):
                        f.set_exception(RuntimeError(f"worker pool failed: {e}"))
                for s in self._slots:
                    s.kill()

    def _loop(self) -> None:
        from multiprocessing.connection import wait

        while True:
            with self._lock:
                if self._closed:
                    return
                self._dispatch()
                busy = [s for s in self._slots if s.job is not None or not s.ready]
            now = time.monotonic()
            deadlines = [s.job[1] for s in busy if s.job and s.job[1] is not None]
            wait_s = 0.5 if not deadlines else max(0.0, min(0.5, min(deadlines) - now))
            objs = [self._wake_r] + [s.conn for s in busy] + [s.proc.sentinel for s in busy]
            try:
                ready = wait(objs, timeout=wait_s)
            except OSError:
                ready = []
            with self._lock:
                if self._closed:
                    return
                if self._wake_r in ready:
                    while self._wake_r.poll():
                        self._wake_r.recv()
                for s in busy:
                    self._collect(s)

    def _dispatch(self) -> None:
        """Give queued calls to idle processes (starting processes as needed)."""
        self._queue = [q for q in self._queue if not q[0].cancelled()]
        while self._queue:
            idle = [s for s in self._slots if s.job is None and s.ready]
            if not idle:
                starting = sum(not s.ready for s in self._slots)
                while len(self._slots) < self.workers and starting < len(self._queue):
                    self._slots.append(_Slot(self._ctx))
                    starting += 1
                return
            fut, fn, args, kwargs = self._queue.pop(0)
            if not fut.set_running_or_notify_cancel():
                continue
            s = idle[0]
            try:
                s.conn.send((fn, args, kwargs))
            except Exception as e:  # noqa: BLE001 - unpicklable call, or a dead process
                fut.set_exception(e)
                self._replace(s)
                continue
            deadline = None if self.timeout is None else time.monotonic() + self.timeout
            s.job = (fut, deadline)

    def _collect(self, s: _Slot) -> None:
        if not s.ready:  # starting: wait for its "ready", or see it die at start
            try:
                if s.conn.poll():
                    s.conn.recv()
                    s.ready = True
                    return
            except (EOFError, OSError):
                pass
            if not s.proc.is_alive():
                self._slots.remove(s)
                s.kill()
                self._start_failed(s)
            return
        fut, deadline = s.job
        try:
            if s.conn.poll():
                kind, value = s.conn.recv()
                s.job = None
                if kind == "ok":
                    fut.set_result(value)
                else:
                    fut.set_exception(value)
                return
        except (EOFError, OSError):
            pass
        except Exception as e:  # noqa: BLE001 - a result that cannot be unpickled
            s.job = None
            fut.set_exception(RuntimeError(f"{type(e).__name__}: {e}"))
            return
        if not s.proc.is_alive():
            s.proc.join(1.0)
            fut.set_exception(WorkerDied(_cause(s.proc.exitcode)))
            self._replace(s)
        elif deadline is not None and time.monotonic() >= deadline:
            fut.set_exception(CaseTimeout(self.timeout))
            self._replace(s)

    def _start_failed(self, s: _Slot) -> None:
        """A process died before it was ready: fail the queued calls (no retry loop)."""
        err = WorkerDied(f"{_cause(s.proc.exitcode)} while starting a worker process")
        for fut, *_ in self._queue:
            if fut.set_running_or_notify_cancel():
                fut.set_exception(err)
        self._queue = []

    def _replace(self, s: _Slot) -> None:
        s.job = None
        s.kill()
        self._slots.remove(s)  # the next dispatch starts a new process

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Stop: kill the processes (after their calls finish if ``wait``).

        Parameters
        ----------
        wait : bool, default True
            Let the submitted calls finish first.
        cancel_futures : bool, default False
            Cancel the calls that have not started.
        """
        if wait and not cancel_futures:
            with self._lock:
                futs = [q[0] for q in self._queue] + [s.job[0] for s in self._slots if s.job]
            cf.wait(futs)
        with self._lock:
            if self._closed:
                return
            self._closed = True
            for q in self._queue:
                q[0].cancel()
            self._queue = []
            for s in self._slots:
                if s.job is not None:
                    s.job[0].cancel() or s.job[0].set_exception(
                        RuntimeError("the pool was shut down")
                    )
                s.kill()
            self._slots = []
        self._wake_w.send(None)
        self._thread.join(5.0)


def _one_shot(conn, fn, args, kwargs) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        out = ("ok", fn(*args, **kwargs))
    except BaseException as e:  # noqa: BLE001 - reported to the caller
        if isinstance(e, SystemExit):
            e = RuntimeError(f"called sys.exit({e.code!r})")
        out = ("err", e)
    conn.send(out)


def isolated_call(fn, args=(), kwargs=None, *, timeout: float | None = None):
    """Run ``fn(*args, **kwargs)`` in a new spawned process, with a time limit.

    What a Dask worker runs for each case when a time limit is set (a Dask task cannot
    be stopped from outside; its child process can).

    Parameters
    ----------
    fn : callable
        A picklable function.
    args : tuple
        Its arguments.
    kwargs : dict, optional
        Its keyword arguments.
    timeout : float, optional
        Seconds it may run.

    Returns
    -------
    object
        Its result.

    Raises
    ------
    CaseTimeout
        It ran longer than ``timeout`` (the process is killed).
    WorkerDied
        The process died.
    Exception
        What it raised.
    """
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_one_shot, args=(child, fn, tuple(args), dict(kwargs or {})))
    proc.start()
    child.close()
    try:
        if parent.poll(timeout):
            kind, value = parent.recv()
            if kind == "ok":
                return value
            raise value
        if proc.is_alive():
            raise CaseTimeout(timeout)
        proc.join(1.0)
        raise WorkerDied(_cause(proc.exitcode))
    except EOFError:
        proc.join(1.0)
        raise WorkerDied(_cause(proc.exitcode)) from None
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join(5.0)
        parent.close()


def _worker_init(parent: int) -> None:
    # Ctrl-C is the client's business; a worker whose parent was killed exits instead of
    # lingering.
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch():
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def process_pool(workers: int) -> cf.ProcessPoolExecutor:
    """A pool of ``workers`` spawned local processes that ignore Ctrl-C.

    Parameters
    ----------
    workers : int
        Processes (1 is a pool too: the cases still run outside this process).

    Returns
    -------
    concurrent.futures.ProcessPoolExecutor
        Its workers exit when this process dies.
    """
    return cf.ProcessPoolExecutor(
        workers,
        mp_context=mp.get_context("spawn"),
        initializer=_worker_init,
        initargs=(os.getpid(),),
    )


def executor(
    workers: int = 1,
    scheduler: str | os.PathLike | None = None,
    *,
    timeout: float | None = None,
) -> cf.Executor:
    """The executor of a sweep or study.

    Parameters
    ----------
    workers : int, default 1
        Local processes: 1 runs every case in this process, more starts a pool of
        spawned processes. Ignored with ``scheduler``.
    scheduler : str or path, optional
        A Dask scheduler: its address (``tcp://HOST:PORT``) or a scheduler file (the
        JSON written by ``dask scheduler --scheduler-file``). Needs ``dask[distributed]``
        (``pip install pdfbench[dask]``).
    timeout : float, optional
        Seconds each case may run. Locally the cases then run in an
        :class:`IsolatedPool` even for ``workers=1`` (one spawned process: a hanging case
        can only be stopped by killing its process); on Dask each case runs in a child
        process of its worker (:func:`isolated_call`).

    Returns
    -------
    concurrent.futures.Executor
        :class:`SerialExecutor` (``workers=1``, no time limit), an :class:`IsolatedPool`
        of spawned processes (a crash or a timeout fails one case, the pool goes on) or
        a :class:`DaskExecutor`. Shut it down when done (or use ``with``).

    Raises
    ------
    InputError
        ``workers`` is not a positive integer, ``timeout`` not a positive number, dask
        is not installed, or the scheduler cannot be reached (one line).
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers must be a positive integer, got {workers!r}")
    timeout = check_timeout(timeout)
    if scheduler is None:
        if workers == 1 and timeout is None:
            return SerialExecutor()
        return IsolatedPool(workers, timeout)
    text = str(scheduler).strip()
    if not text:
        raise InputError("scheduler must be an address (tcp://HOST:PORT) or a file, got ''")
    try:
        # Imported here, not at the top: dask is an optional dependency that only a
        # cluster run needs (and importing it costs about a second).
        from dask.distributed import Client
    except ImportError:
        raise InputError(
            "a Dask scheduler needs dask[distributed]: pip install 'pdfbench[dask]'"
        ) from None
    is_file = "://" not in text and Path(text).is_file()
    if "://" not in text and not is_file:
        raise InputError(f"scheduler {text!r} is neither tcp://HOST:PORT nor an existing file")
    address = _scheduler_address(text) if is_file else text
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as e:
        raise InputError(f"cannot reach the Dask scheduler {text!r}: {e}") from None
    return DaskExecutor(client, timeout)


def _scheduler_address(path: str) -> str:
    """The address in a Dask scheduler file, or a one-line InputError naming the file.

    Dask would read any JSON file and fail with an AssertionError deep inside; a file
    that is not a scheduler's is the user's mistake and gets the error contract.
    """
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise InputError(f"scheduler file {path!r} is not a Dask scheduler file: {e}") from None
    address = data.get("address") if isinstance(data, dict) else None
    if not isinstance(address, str) or "://" not in address:
        raise InputError(
            f"scheduler file {path!r} is not a Dask scheduler file: it names no address "
            "(a scheduler writes one with --scheduler-file)"
        )
    return address


def check_timeout(timeout) -> float | None:
    """A per-case time limit, checked.

    Parameters
    ----------
    timeout : float or None
        Seconds (positive, finite) or None.

    Returns
    -------
    float or None

    Raises
    ------
    InputError
        Not a positive finite number.
    """
    if timeout is None:
        return None
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)):
        raise InputError(f"timeout must be a positive number of seconds, got {timeout!r}")
    t = float(timeout)
    if not (t > 0 and t < float("inf")):
        raise InputError(f"timeout must be a positive number of seconds, got {timeout!r}")
    return t
