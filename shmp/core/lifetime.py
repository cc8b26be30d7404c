"""Worker lifetime: a worker process must not outlive the ``shmp`` command that started it.

Whatever ends that command (SIGTERM, SIGKILL, a crash), three mechanisms,
each enough in its own case:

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

This module imports nothing heavy, so ``shmp --help`` stays fast.

"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np

from shmp.core.errors import ConfigError

__all__ = ["PARENT_ENV", "available_cores", "parent_gone", "watch_parent", "kill_with_parent", "Guardian", "start_guardian", "check_n_jobs"]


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


_watch_if_shmp_worker()
