"""Sparse coding for HMP: Batch-OMP and K-SVD dictionary learning.

Thesis section 2.4, eq. 2.2: ``min ||Y - D X||_F^2`` subject to unit atoms and
at most K non-zero coefficients per signal. scikit-learn's conventions: signals
and atoms on rows, codes of shape (n_samples, n_atoms).

:func:`batch_omp` / :func:`batch_omp_compact` code signals (Batch-OMP, dense
or compact codes), :func:`residual_sq_norms` scores compact codes, and
:func:`ksvd` / :class:`KSVD` learn dictionaries (the estimator also from a
stream of batches, through :class:`Reservoir`). Kernels of other stages that
form their signals themselves and code them in the same pass build on
:mod:`shmp.sparse.fused`.
"""

from .ksvd import KSVD, Reservoir, ksvd
from .omp import batch_omp, batch_omp_compact, residual_sq_norms

__all__ = ["batch_omp", "batch_omp_compact", "residual_sq_norms", "ksvd", "KSVD", "Reservoir"]
