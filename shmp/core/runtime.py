"""Thread limits: the one place shmp sets how many threads numba kernels, BLAS products and OpenCV calls use.

Every stage that runs numba kernels, BLAS products or OpenCV calls on
several threads does so through these helpers, so a worker process that
must stay on one thread (the processes already fill the cores) and a kernel
that wants all of them are set the same way everywhere.

"""

from __future__ import annotations

from contextlib import contextmanager

import cv2
import numba
import numpy as np
from scipy.linalg.blas import sgemm
from threadpoolctl import ThreadpoolController

from shmp.core.lifetime import check_n_jobs

__all__ = ["numba_threads", "blas_single_thread", "limit_process_threads"]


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
