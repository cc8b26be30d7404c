"""The raw feature kinds of one frame, coded side by side on threads."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numba

from shmp.core.runtime import blas_single_thread, numba_threads

__all__ = ["per_kind"]


def per_kind(fn, kinds, n_jobs, channels):
    """``[fn(k, n_jobs) for k in kinds]``, the kinds spread over threads.

    Each kind's work is independent and seeded on its own, so the result
    does not depend on the schedule. With several numba threads and kinds,
    one kind per thread on one core each (``n_jobs=1``, BLAS held to one
    thread): a frame's layers are too small to share the cores well. Kinds
    with more ``channels`` (a dict, kind -> count) start first.
    """
    with numba_threads(n_jobs):
        n_workers = min(numba.get_num_threads(), len(kinds))
    try:  # numba's workqueue layer must not be entered from two threads at once
        if numba.threading_layer() == "workqueue":
            n_workers = 1
    except ValueError:  # no parallel kernel has run yet: the layer is not chosen
        pass
    if n_workers <= 1:
        return [fn(k, n_jobs) for k in kinds]

    def run(k):
        with numba_threads(1):
            return fn(k, 1)

    cost = {k: channels.get(k, 1) + 1 for k in kinds}
    order = sorted(range(len(kinds)), key=lambda i: -cost[kinds[i]])
    with blas_single_thread(), ThreadPoolExecutor(n_workers) as ex:
        futures = {i: ex.submit(run, kinds[i]) for i in order}
        return [futures[i].result() for i in range(len(kinds))]
