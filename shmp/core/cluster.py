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
import sys
from contextlib import contextmanager

from shmp.core.errors import ConfigError

__all__ = ["SCHEDULER_ENV", "WORKER_ENV", "cluster_client", "cluster_slots", "use_scheduler"]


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
