"""Building blocks of fused Batch-OMP kernels, for kernels of other stages.

:func:`shmp.sparse.batch_omp_compact` codes signals that exist as an array. A
numba kernel that forms its signals itself and codes them in the same pass,
block by block, without ever storing them all (the HMP encoder cuts and
normalises its patches inside :func:`shmp.hmp._kernels.code_patches`), builds
on the pieces Batch-OMP itself runs on:

* :func:`compact_setup` (Python): sparsity, stopping thresholds and the
  output arrays of the compact codes;
* :func:`sq_norm` (numba): a signal's squared norm (float64);
* :func:`omp_block` (numba, inlined): Batch-OMP of a block of signals
  (Rubinstein et al. 2008, Algorithm 3), their correlations with the atoms
  by one BLAS product;
* :func:`omp_work`, :func:`block_rows` and :func:`run_kernel` (Python): the
  work estimate, the block size, and the launch of a ``parallel=True`` kernel
  (on one thread below :data:`SERIAL_WORK` multiply-adds, blocks handed out
  dynamically). A kernel that calls BLAS (``np.dot``) in its blocks runs
  inside :func:`shmp.core.runtime.blas_single_thread`.

A fused kernel loops ``prange`` over blocks of ``B = block_rows(n, K)``
signals ``lo .. hi - 1``: it forms the block's signals ``X_b`` and their
norms ``xn`` (:func:`sq_norm`), then calls
``omp_block(X_b, xn, DT, G, lo, hi, T, -1.0, eps, piv_tol, idx, coef)``;
its driver reads::

    T, eps, piv_tol, idx, coef = compact_setup(n, T, np.float32, None)
    with blas_single_thread():
        run_kernel(kernel, omp_work(n, p, K, T), ..., G, T, eps, piv_tol, B, idx, coef)
"""

from ._omp_kernels import SERIAL_WORK, block_rows, compact_setup, omp_block, omp_work, run_kernel, sq_norm

__all__ = ["SERIAL_WORK", "block_rows", "compact_setup", "omp_block", "omp_work", "run_kernel", "sq_norm"]
