"""Thread limits, parallel back ends and worker lifetime: the one place shmp sets them.

Every stage that runs numba kernels, BLAS products or OpenCV calls on
several threads does so through these helpers, so a worker process that
must stay on one thread (the processes already fill the cores) and a kernel
that wants all of them are set the same way everywhere.

Worker lifetime: a worker process must not outlive the ``shmp`` command that
started it, whatever ends that command (SIGTERM, SIGKILL, a crash). Three
mechanisms, each enough in its own case:

* :func:`watch_parent` starts a daemon thread in a worker that ends the
  worker as soon as its parent process is gone (the worker is then
  re-parented, so :func:`os.getppid` changes). ``shmp.cli.main`` exports
  its pid as :data:`PARENT_ENV`; a process that imports this module (every
  worker that runs shmp code does) and whose parent is that pid watches it.
* The pools of :mod:`shmp.core.parallel` also ask the kernel to kill their
  workers with their parent (:func:`kill_with_parent`, ``PR_SET_PDEATHSIG``
  on Linux), which works even while a worker holds the GIL in a long kernel.
* :func:`start_guardian` (``shmp.cli.main`` runs it) starts a small process
  outside the command's process group that waits for the command to end:
  when it ends without saying goodbye (killed), the guardian kills every
  process left whose environment carries the command's :data:`PARENT_ENV`,
  i.e. every descendant, such as joblib/loky workers that never ran a
  task (idle loky workers otherwise live on for minutes, holding the
  caller's pipes). Linux (``/proc``) only.

Dask cluster: :func:`use_scheduler` connects to a ``dask.distributed``
scheduler (``--scheduler ADDRESS``, :data:`SCHEDULER_ENV`) for the length
of a block; inside it :func:`cluster_client` returns the client and the
parallel stages (:func:`shmp.core.parallel.fit_on_rows`,
:class:`shmp.core.parallel.WorkerPool`, :func:`shmp.model.frame_features.extract_frames`,
:class:`shmp.experiments.bank.FeatureBank`) run their tasks on the cluster's
workers, whatever ``n_jobs`` says: ``--jobs`` sizes local process pools
only. Every worker, including one that joins or is restarted later, gets
the client's :data:`WORKER_ENV` variables it lacks (a worker plugin), so
that one numba cache (``NUMBA_CACHE_DIR``, on storage every worker sees)
serves the whole cluster. ``distributed`` is imported only here, when a
scheduler is named.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager

import cv2
import numba
import numpy as np
from numba.core import config
from scipy.linalg.blas import sgemm
from threadpoolctl import ThreadpoolController

from shmp.core.errors import ConfigError

__all__ = ["numba_threads", "blas_single_thread", "limit_process_threads", "check_n_jobs", "available_cores",
           "PARENT_ENV", "watch_parent", "parent_gone", "kill_with_parent", "start_guardian", "Guardian",
           "SCHEDULER_ENV", "WORKER_ENV", "use_scheduler", "cluster_client", "cluster_slots"]

#: Environment variable holding the pid of the ``shmp`` command whose workers must end with it.
PARENT_ENV = "SHMP_PARENT_PID"

_WATCHED: list = []  # the pid this process watches (at most one)


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask; ``os.cpu_count()`` elsewhere)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def parent_gone() -> bool:
    """Whether this process watches a parent (:func:`watch_parent`) that is gone."""
    return bool(_WATCHED) and os.getppid() != _WATCHED[0]


def watch_parent(parent_pid: int, interval: float = 0.25) -> None:
    """End this process (``os._exit(1)``) soon after ``parent_pid`` stops being its parent.

    Starts one daemon thread per process (later calls do nothing). When the
    parent is already gone, the process ends at once.

    Parameters
    ----------
    parent_pid : int
        The process that started this one.
    interval : float
        Seconds between checks.
    """
    if _WATCHED:
        return
    _WATCHED.append(int(parent_pid))
    if os.getppid() != parent_pid:
        os._exit(1)

    def _watch():
        while True:
            time.sleep(interval)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=_watch, name="shmp-watch-parent", daemon=True).start()


def kill_with_parent() -> bool:
    """Ask the kernel to SIGKILL this process when the thread that started it ends (Linux).

    Call it first thing in a worker whose starting thread lives as long as
    the worker is needed (the pools of :mod:`shmp.core.parallel`). Returns
    whether the request was accepted; elsewhere :func:`watch_parent` alone
    ends the worker.
    """

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return False


# The guardian: reads its stdin until the command closes it. "q" first: a
# normal end, nothing to do. Otherwise it waits for the command to be gone,
# then kills (SIGKILL) every process whose environment carries
# SHMP_PARENT_PID=<the command's pid>, a few passes in case one was starting.
_GUARDIAN_CODE = r"""
import os, signal, sys, time
parent, me = int(sys.argv[1]), os.getpid()
tag = b"SHMP_PARENT_PID=%d" % parent
said = b""
while True:
    try:
        chunk = os.read(0, 64)
    except InterruptedError:
        continue
    except OSError:
        chunk = b""
    if not chunk:
        break
    said += chunk
    if said.startswith(b"q"):
        sys.exit(0)
def gone(pid):
    try:
        with open("/proc/%d/stat" % pid, "rb") as f:
            state = f.read().rsplit(b")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state in (b"Z", b"X", b"x")
while not gone(parent):
    time.sleep(0.1)
for _ in range(5):
    killed = 0
    for name in os.listdir("/proc"):
        if not name.isdigit() or int(name) in (me, parent):
            continue
        try:
            with open("/proc/%s/environ" % name, "rb") as f:
                env = f.read().split(b"\0")
        except OSError:
            continue
        if tag in env:
            try:
                os.kill(int(name), signal.SIGKILL)
                killed += 1
            except OSError:
                pass
    if not killed:
        break
    time.sleep(0.2)
"""


class Guardian:
    """The process of :func:`start_guardian`; :meth:`release` at a normal end."""

    def __init__(self, proc):
        self._proc = proc

    def release(self, normal: bool = True) -> None:
        """Let the guardian go: ``normal`` (nothing to clean up) or not (it cleans up once this process is gone)."""
        proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            if normal:
                proc.stdin.write(b"q")
            proc.stdin.close()
        except (OSError, ValueError):
            pass
        if normal:
            try:
                proc.wait(timeout=2)
            except Exception:  # noqa: BLE001 - it ends on its own
                pass


def start_guardian():
    """Start the guardian of this process's workers (see the module docstring); None where unsupported.

    Returns
    -------
    Guardian or None
        Call :meth:`Guardian.release` when the command ends normally.
    """

    if not (sys.platform.startswith("linux") and os.path.isdir("/proc/self")):
        return None
    env = {k: v for k, v in os.environ.items() if k != PARENT_ENV}
    try:
        proc = subprocess.Popen([sys.executable, "-I", "-S", "-c", _GUARDIAN_CODE, str(os.getpid())],
                                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                env=env, close_fds=True, start_new_session=True)
    except OSError:
        return None
    return Guardian(proc)


def _watch_if_shmp_worker() -> None:
    """At import: watch the ``shmp`` command of :data:`PARENT_ENV` when it is this process's parent."""
    pid = os.environ.get(PARENT_ENV, "")
    if pid.isdigit() and int(pid) != os.getpid() and int(pid) == os.getppid():
        watch_parent(int(pid))


def check_n_jobs(n_jobs, name: str = "n_jobs"):
    """Validate a joblib-style ``n_jobs`` (None, -1 or a positive integer)."""
    if n_jobs is None or n_jobs == -1:
        return n_jobs
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, (int, np.integer)) or n_jobs < 1:
        raise ConfigError(f"{name} must be None, -1 or a positive integer, got {n_jobs!r}")
    return int(n_jobs)


@contextmanager
def numba_threads(n_jobs):
    """Run numba kernels with ``n_jobs`` threads inside the block.

    Parameters
    ----------
    n_jobs : int or None
        None or -1: leave the current setting (all threads); a positive
        integer: at most that many (capped at ``NUMBA_NUM_THREADS``).
    """
    n_jobs = check_n_jobs(n_jobs)
    if n_jobs is None or n_jobs == -1:
        yield
        return

    old = numba.get_num_threads()
    numba.set_num_threads(min(n_jobs, numba.config.NUMBA_NUM_THREADS))
    try:
        yield
    finally:
        numba.set_num_threads(old)


_BLAS_CONTROLLER = None


@contextmanager
def blas_single_thread():
    """Hold the BLAS libraries to one thread each (threadpoolctl) inside the block."""
    global _BLAS_CONTROLLER
    if _BLAS_CONTROLLER is None:
        # OpenBLAS runs single-threaded products about 2x slower until it has
        # run one threaded product (its buffers and thread server start then):
        # do one in numpy's BLAS and one in scipy's (numba's np.dot uses it).
        a = np.ones((256, 256), dtype=np.float32)
        a @ a
        sgemm(1.0, a, a)
        _BLAS_CONTROLLER = ThreadpoolController()
    with _BLAS_CONTROLLER.limit(limits=1, user_api="blas"):
        yield


def limit_process_threads(n_threads: int) -> None:
    """Set this process's numba and OpenCV thread counts for good.

    For worker processes of a pool, where the processes already fill the
    cores; a threading layer that refuses the change leaves results
    unchanged, so that refusal is ignored.
    """
    if not n_threads:
        return

    try:
        numba.set_num_threads(min(int(n_threads), numba.config.NUMBA_NUM_THREADS))
    except ValueError:  # numba refuses more threads than it was started with
        pass
    cv2.setNumThreads(int(n_threads))


# ---------------------------------------------------------------- Dask cluster
#: Environment variable naming the Dask scheduler (the default of ``--scheduler``).
SCHEDULER_ENV = "SHMP_SCHEDULER"

#: Variables a worker gets from the client when it lacks them: the numba
#: cache (one per cluster) and the per-image pixel limit.
WORKER_ENV = ("NUMBA_CACHE_DIR", "SHMP_MAX_PIXELS")

_CLIENTS: list = []  # the clients of the open use_scheduler blocks, innermost last


def cluster_client():
    """The ``distributed.Client`` of the innermost :func:`use_scheduler` block, or None outside one."""
    return _CLIENTS[-1] if _CLIENTS else None


def cluster_slots(client=None) -> int:
    """Task slots of the cluster (worker threads in all), at least 1."""
    client = client or cluster_client()
    if client is None:
        return 1
    try:
        return max(1, int(sum(client.nthreads().values())))
    except Exception:  # noqa: BLE001 - a scheduler that does not answer: one slot
        return 1


def _set_worker_env(env: dict) -> None:
    """On a worker: set the variables of ``env`` it lacks; numba re-reads its configuration."""

    changed = False
    for k, v in env.items():
        if v and not os.environ.get(k):
            os.environ[k] = v
            changed = True
    if changed and "numba" in sys.modules:
        config.reload_config()


def _worker_env_plugin_class():
    from distributed.diagnostics.plugin import WorkerPlugin

    class WorkerEnvPlugin(WorkerPlugin):
        """Gives each worker the client's :data:`WORKER_ENV` variables it lacks (at start and restart)."""

        name = "shmp-worker-env"

        def __init__(self, env: dict):
            self.env = dict(env)

        def setup(self, worker):
            _set_worker_env(self.env)

    WorkerEnvPlugin.__module__ = __name__
    WorkerEnvPlugin.__qualname__ = "WorkerEnvPlugin"
    return WorkerEnvPlugin


def __getattr__(name):
    # the plugin's class is made on first use (pickle looks it up here on the
    # worker), so that importing this module never imports distributed
    if name == "WorkerEnvPlugin":
        cls = _worker_env_plugin_class()
        globals()[name] = cls
        return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _prepare_workers(client) -> None:
    """Register the :data:`WORKER_ENV` plugin with the cluster (workers present and future)."""
    env = {k: os.environ[k] for k in WORKER_ENV if os.environ.get(k)}
    if not env:
        return
    plugin = __getattr__("WorkerEnvPlugin")(env)
    client.register_plugin(plugin, name=plugin.name)


@contextmanager
def use_scheduler(scheduler, timeout: float = 30.0):
    """Run shmp's parallel stages on a Dask cluster inside the block.

    Parameters
    ----------
    scheduler : str, distributed.Client or None
        The scheduler's address (``tcp://host:8786``), an open client (not
        closed on leaving), or None / ``""``: no cluster (the block runs as
        without it).
    timeout : float
        Seconds to wait for the scheduler.

    Yields
    ------
    distributed.Client or None

    Raises
    ------
    ConfigError
        If ``distributed`` is not installed or the scheduler cannot be reached.

    Notes
    -----
    The data, the feature cache and the model files must lie at the same
    paths on every worker (shared storage): tasks carry paths, not files.
    Workers should run one thread each (``dask worker ... --nthreads 1``,
    one worker process per core): every task runs its numba kernels on one
    thread, and liblinear fits in one process are serialised.
    """
    if scheduler is None or (isinstance(scheduler, str) and not scheduler.strip()):
        yield None
        return
    try:
        import distributed
    except ImportError:
        raise ConfigError("a Dask scheduler was named but dask.distributed is not installed: "
                          "pip install 'shmp[cluster]'") from None
    own = isinstance(scheduler, str)
    if own:
        try:
            client = distributed.Client(scheduler.strip(), timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as e:
            raise ConfigError(f"cannot reach the Dask scheduler at {scheduler}: {e}") from None
    else:
        client = scheduler
    try:
        _prepare_workers(client)
        _CLIENTS.append(client)
        try:
            yield client
        finally:
            _CLIENTS.remove(client)
    finally:
        if own:
            client.close()


_watch_if_shmp_worker()
