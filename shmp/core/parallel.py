"""Work in worker processes: independent estimator fits, and pools that end with their parent.

:func:`fit_on_rows`: liblinear (scikit-learn's LinearSVC) seeds one
process-wide random generator, so concurrent fits in threads would not be
reproducible; each fit here runs alone in a process (joblib/loky), and the
shared arrays reach the workers once, memory-mapped, with the rows sliced in
the worker. Warnings raised in a worker are re-issued in the calling process.

:class:`WorkerPool`: the per-frame work of ``shmp predict`` and ``shmp
evaluate``. Its workers end with the process that started them, whatever
ends it (:func:`shmp.core.lifetime.kill_with_parent` and
:func:`shmp.core.lifetime.watch_parent`); a worker that dies (killed, out of
memory) fails only the task it was running, and the pool starts another.

On a Dask cluster (inside :func:`shmp.core.cluster.use_scheduler`) both run
their tasks on the cluster's workers instead, whatever ``n_jobs`` says:
:func:`fit_on_rows` sends the shared arrays to the cluster once
(``scatter``) and one task per fit; :class:`WorkerPool` submits one task per
call, and reports a failed task, or one whose workers died
(``distributed.KilledWorker``, after the scheduler's retries), as the same
``(index, False, message)``. A task's exception reaches the caller as
itself: shmp's errors pickle (:mod:`shmp.core.errors`).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import warnings
from collections import deque
from multiprocessing.connection import wait

from joblib import Parallel, delayed
from threadpoolctl import threadpool_limits

from shmp.core.cluster import cluster_client, cluster_slots
from shmp.core.errors import ConfigError, ShmpError
from shmp.core.lifetime import available_cores, kill_with_parent, watch_parent
from shmp.core.runtime import limit_process_threads

__all__ = ["fit_on_rows", "WorkerPool", "cluster_tasks"]

#: liblinear seeds one process-wide generator: fits that share a process
#: (a Dask worker of several threads) run one at a time.
_FIT_LOCK = threading.Lock()


def _fit_rows(estimator, rows, X, y, row_kwargs):
    if rows is None:
        return estimator.fit(X, y, **row_kwargs)
    return estimator.fit(X[rows], y[rows], **{k: v[rows] for k, v in row_kwargs.items()})


def _fit_rows_recording(estimator, rows, X, y, row_kwargs):
    """:func:`_fit_rows` in a worker: its warnings go back to the caller's process."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        est = _fit_rows(estimator, rows, X, y, row_kwargs)
    return est, [(w.message, w.category) for w in caught]


def _fit_rows_on_worker(estimator, rows, data):
    """A cluster task of :func:`fit_on_rows`: ``data`` is the scattered ``(X, y, row_kwargs)``."""
    X, y, row_kwargs = data
    limit_process_threads(1)
    with _FIT_LOCK:
        return _fit_rows_recording(estimator, rows, X, y, row_kwargs)


def cluster_tasks(client, fn, arg_lists, in_flight=None, on_error=None):
    """Run ``fn(*args)`` on a Dask cluster for each ``args``; yield ``(index, result)`` as each ends.

    Parameters
    ----------
    client : distributed.Client
    fn : callable
    arg_lists : iterable of tuple
        Consumed lazily: at most ``in_flight`` tasks are submitted and not
        yet ended at any time, so the caller never holds every task's
        arguments (e.g. frames) at once.
    in_flight : int, optional
        Default: twice the cluster's slots, plus two.
    on_error : callable, optional
        ``on_error(exception)`` gives the result of a task that raised (or
        whose workers died, ``distributed.KilledWorker``). Without it the
        first such exception cancels the other tasks and is raised here (a
        worker's :class:`~shmp.core.errors.ShmpError` as itself).
    """
    from distributed import as_completed


    it = iter(arg_lists)
    limit = max(1, int(in_flight or 2 * cluster_slots(client) + 2))
    index: dict = {}  # future key -> position in arg_lists
    pending: set = set()
    done = as_completed(loop=client.loop)  # this client's loop: it need not be the default client
    submitted = [0]

    def submit_next() -> bool:
        try:
            args = next(it)
        except StopIteration:
            return False
        fut = client.submit(fn, *args, pure=False)
        index[fut.key] = submitted[0]
        submitted[0] += 1
        pending.add(fut)
        done.add(fut)
        return True

    for _ in range(limit):
        if not submit_next():
            break
    try:
        for fut in done:
            pending.discard(fut)
            i = index.pop(fut.key)
            try:
                result = fut.result()
            except Exception as e:  # given to on_error or raised
                if on_error is None:
                    raise
                result = on_error(e)
            fut.release()
            submit_next()
            yield i, result
    finally:
        if pending:
            client.cancel(list(pending))


def fit_on_rows(estimators, rows, X, y, n_jobs=None, **row_kwargs) -> list:
    """Fit ``estimators[i]`` on the rows ``rows[i]`` of ``(X, y, **row_kwargs)``.

    Parameters
    ----------
    estimators : sequence of estimators
        Unfitted and seeded, so that a fit does not depend on where it runs.
    rows : sequence of (index array or None)
        The rows of each fit; None: all rows.
    X, y : ndarray
    n_jobs : int or None
        Worker processes; None or 1 fits in this process one after the other,
        -1 uses every core (joblib's convention). The result does not
        depend on it. Inside :func:`shmp.core.cluster.use_scheduler` every fit
        is a task of the cluster instead, whatever ``n_jobs``.
    **row_kwargs : ndarray
        Per-row arguments of ``fit`` (``sample_weight``, ``groups``), sliced
        like ``X``.

    Returns
    -------
    list
        The fitted estimators, in the order given.

    Raises
    ------
    ConfigError
        If ``estimators`` and ``rows`` differ in length.
    """
    estimators, rows = list(estimators), list(rows)
    if len(estimators) != len(rows):
        raise ConfigError(f"fit_on_rows needs one row selection per estimator, got {len(rows)} for "
                          f"{len(estimators)} estimators")
    client = cluster_client()
    n = 1 if n_jobs is None else int(n_jobs)
    if client is not None and estimators:
        [data] = client.scatter([(X, y, row_kwargs)], hash=False)  # sent once, fetched by the workers
        try:
            out = [None] * len(estimators)
            tasks = [(e, r, data) for e, r in zip(estimators, rows)]
            for i, res in cluster_tasks(client, _fit_rows_on_worker, tasks, in_flight=len(tasks)):
                out[i] = res
        finally:
            client.cancel([data])
    elif n == 1 or len(estimators) <= 1:
        return [_fit_rows(e, r, X, y, row_kwargs) for e, r in zip(estimators, rows)]
    else:
        out = Parallel(n_jobs=n, backend="loky")(delayed(_fit_rows_recording)(e, r, X, y, row_kwargs)
                                                 for e, r in zip(estimators, rows))
    # re-issued here, so the caller's warning filters apply as in a serial fit
    for _, caught in out:
        for message, category in caught:
            warnings.warn(message, category, stacklevel=2)
    return [est for est, _ in out]


def _exit_reason(code) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        hint = " (out of memory, or killed)" if -code == signal.SIGKILL else ""
        return f"killed by {name}{hint}"
    return f"exit status {code}"


def _call_reporting(fn, args):
    """A :class:`WorkerPool` task on a Dask worker: ``(True, fn(*args))`` or ``(False, message)``."""
    limit_process_threads(1)
    try:
        return True, fn(*args)
    except ShmpError as e:
        return False, str(e)
    except Exception as e:  # noqa: BLE001 - reported as this task's failure
        return False, f"{type(e).__name__}: {e}"


def _worker_main(conn, parent_pid: int, fn, threads: int) -> None:
    """A :class:`WorkerPool` worker: run ``fn(*args)`` for each task received, until told to stop."""
    kill_with_parent()
    watch_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group; the parent decides
    if threads:
        limit_process_threads(threads)
        threadpool_limits(limits=threads)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        idx, args = msg
        try:
            out = (idx, True, fn(*args))
        except ShmpError as e:
            out = (idx, False, str(e))
        except Exception as e:  # noqa: BLE001 - reported as this task's failure
            out = (idx, False, f"{type(e).__name__}: {e}")
        try:
            conn.send(out)
        except (OSError, ValueError):
            return


class WorkerPool:
    """Worker processes that end with the process that started them.

    Parameters
    ----------
    fn : callable
        A module-level function (workers receive it by reference); a task
        ``args`` runs ``fn(*args)`` in a worker.
    n_jobs : int
        Worker processes (at least 1).
    threads : int or None
        Threads per worker for numba, BLAS and OpenCV; default the cores
        divided among the workers.

    Notes
    -----
    Inside :func:`shmp.core.cluster.use_scheduler` the tasks run on the
    cluster's workers instead (``n_jobs`` and ``threads`` then unused),
    with the same results and failure reports.

    Workers are started with the ``spawn`` method from the thread that
    iterates :meth:`imap_unordered` and are asked to be killed by the kernel
    when that thread ends, so the pool is used from one thread, inside a
    ``with`` block. Leaving the block, normally or by an exception (a
    signal in the parent), stops every worker.
    """

    def __init__(self, fn, n_jobs: int, threads: int | None = None):
        if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs < 1:
            raise ConfigError(f"n_jobs must be a positive int, got {n_jobs!r}")
        self.fn = fn
        self.n_jobs = n_jobs
        self.threads = max(1, available_cores() // n_jobs) if threads is None else int(threads)
        self._workers: dict = {}  # connection -> [process, running task index or None]

    def __enter__(self) -> "WorkerPool":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(graceful=exc_type is None)

    def _spawn(self):
        ctx = mp.get_context("spawn")
        mine, theirs = ctx.Pipe(duplex=True)
        p = ctx.Process(target=_worker_main, args=(theirs, os.getpid(), self.fn, self.threads),
                        name="shmp-worker", daemon=True)
        p.start()
        theirs.close()
        self._workers[mine] = [p, None]
        return mine

    def _feed(self, conn, pending) -> bool:
        """Send ``conn``'s worker the next task (or the stop message); False if it is gone."""
        w = self._workers[conn]
        task = pending.popleft() if pending else None
        try:
            conn.send(task)
        except (OSError, ValueError):
            if task is not None:
                pending.appendleft(task)
            return False
        w[1] = None if task is None else task[0]
        return True

    def _drop(self, conn) -> None:
        p, _ = self._workers.pop(conn)
        conn.close()
        p.join(timeout=5)
        if p.is_alive():
            p.kill()
            p.join(timeout=5)

    def imap_unordered(self, tasks):
        """Run every task; yield ``(index, ok, value)`` as each ends.

        Parameters
        ----------
        tasks : iterable of tuple
            The arguments of each call of ``fn``.

        Yields
        ------
        index : int
            Position of the task in ``tasks``.
        ok : bool
            False when ``fn`` raised or its worker died.
        value
            ``fn``'s result; else the error message (a :class:`ShmpError`'s
            text, ``"Type: message"`` for another exception, or how the
            worker died).
        """
        client = cluster_client()
        if client is not None:
            yield from self._cluster_imap(client, tasks)
            return

        pending = deque(enumerate(tasks))
        for _ in range(min(self.n_jobs, len(pending))):
            self._spawn()
        for conn in list(self._workers):
            if not self._feed(conn, pending):
                self._drop(conn)
        while True:
            busy = {c: w for c, w in self._workers.items() if w[1] is not None}
            if not busy:
                if pending:  # every worker died before taking its task
                    self._feed(self._spawn(), pending)
                    continue
                return
            by_sentinel = {w[0].sentinel: c for c, w in busy.items()}
            for r in wait(list(busy) + list(by_sentinel)):
                conn = by_sentinel.get(r, r)
                if conn not in self._workers or self._workers[conn][1] is None:
                    continue
                p, idx = self._workers[conn]
                msg = None
                try:
                    if conn.poll():
                        msg = conn.recv()
                except (EOFError, OSError):
                    msg = None
                if msg is not None:
                    self._workers[conn][1] = None
                    yield msg
                    if not self._feed(conn, pending):
                        self._drop(conn)
                    continue
                p.join(timeout=5)
                if p.is_alive():  # readable but nothing came: not dead yet
                    continue
                reason = _exit_reason(p.exitcode)
                self._drop(conn)
                yield idx, False, f"worker process died ({reason})"
                if pending:
                    self._feed(self._spawn(), pending)

    def _cluster_imap(self, client, tasks):
        """:meth:`imap_unordered` on a Dask cluster: one task per call."""

        def died(e):
            return False, f"worker process died ({type(e).__name__}: {e})"

        for i, (ok, value) in cluster_tasks(client, _call_reporting, ((self.fn, args) for args in tasks),
                                            on_error=died):
            yield i, ok, value

    def close(self, graceful: bool = True) -> None:
        """Stop every worker: idle ones are told to stop; the rest (or all, unless ``graceful``) are terminated."""
        for conn, (p, idx) in list(self._workers.items()):
            if graceful and idx is None:
                try:
                    conn.send(None)
                except (OSError, ValueError):
                    pass
            else:
                p.terminate()
        for conn, (p, _) in list(self._workers.items()):
            p.join(timeout=2 if graceful else 1)
            if p.is_alive():
                p.terminate()
                p.join(timeout=2)
            if p.is_alive():
                p.kill()
                p.join(timeout=2)
            conn.close()
        self._workers.clear()
