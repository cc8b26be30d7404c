"""Dask cluster: :func:`use_scheduler` runs the parallel work of a block on a ``dask.distributed`` scheduler's workers.

``--scheduler ADDRESS`` (:data:`SCHEDULER_ENV`) for the length of a block;
inside it :func:`cluster_client` returns the client and the parallel stages
(:func:`shmp.core.parallel.fit_on_rows`, :class:`shmp.core.parallel.WorkerPool`,
:func:`shmp.model.frame_features.extract_frames`,
:class:`shmp.experiments.bank.FeatureBank`) run their tasks on the cluster's
workers, whatever ``n_jobs`` says: ``--jobs`` sizes local process pools
only. Every worker, including one that joins or is restarted later, gets
the client's :data:`WORKER_ENV` variables it lacks (a worker plugin), so
that one numba cache (``NUMBA_CACHE_DIR``, on storage every worker sees)
serves the whole cluster. ``distributed`` (the ``shmp[cluster]`` extra) is
imported only when a scheduler is named.

"""

from __future__ import annotations

import os
import socket
import sys
from contextlib import contextmanager

from shmp.core.errors import ConfigError

__all__ = ["SCHEDULER_ENV", "WORKER_ENV", "check_scheduler_address", "cluster_client", "cluster_slots",
           "use_scheduler"]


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
    config = sys.modules.get("numba.core.config")  # numba re-reads it only if this worker has loaded it
    if changed and config is not None:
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


def check_scheduler_address(address: str, timeout: float = 5.0) -> str:
    """Refuse, within ``timeout`` seconds, a scheduler address that is malformed or that nothing answers on.

    The address is parsed as ``distributed`` does; for a TCP-like scheme
    (``tcp``, ``tls``, ``ws``, ``wss``) the port must be given and a plain
    TCP connection to it must open. No ``distributed.Client`` is made for a
    refused address, so none is left to stall in its finaliser. An address
    read from ``SHMP_SCHEDULER`` (a string with an ``env_name`` attribute,
    as :mod:`shmp.core.options` passes it) is named by that variable,
    otherwise as ``--scheduler``.

    Returns
    -------
    str
        The address, stripped.

    Raises
    ------
    ConfigError
        Naming the option or variable and the address.
    """
    from distributed.comm.addressing import parse_address, parse_host_port

    name = getattr(address, "env_name", None) or "--scheduler"
    text = str(address).strip()
    try:
        scheme, loc = parse_address(text)
        hostport = parse_host_port(loc) if scheme in ("tcp", "tls", "ws", "wss") else None
    except (ValueError, TypeError) as e:
        raise ConfigError(f"{name}: {text!r} is not a Dask scheduler address such as tcp://host:8786 ({e})") from None
    if hostport is not None:
        try:
            socket.create_connection(hostport, timeout=timeout).close()
        except (OSError, ValueError, OverflowError) as e:
            raise ConfigError(f"{name}: cannot reach the Dask scheduler at {text}: {e}") from None
    return text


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
        If ``distributed`` is not installed or the scheduler cannot be reached
        (a malformed address or a closed port is refused within seconds by
        :func:`check_scheduler_address`).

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
        address = check_scheduler_address(scheduler, timeout=min(float(timeout), 5.0))
        try:
            client = distributed.Client(address, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as e:
            name = getattr(scheduler, "env_name", None) or "--scheduler"
            raise ConfigError(f"{name}: cannot reach the Dask scheduler at {address}: {e}") from None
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
