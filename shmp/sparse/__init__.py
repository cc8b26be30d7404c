"""Sparse coding for HMP: Batch-OMP and K-SVD dictionary learning.

Thesis section 2.4, eq. 2.2: ``min ||Y - D X||_F^2`` subject to unit atoms and
at most K non-zero coefficients per signal. scikit-learn's conventions: signals
and atoms on rows, codes of shape (n_samples, n_atoms).
"""

from .ksvd import KSVD, Reservoir, ksvd
from .omp import batch_omp, batch_omp_compact

__all__ = ["batch_omp", "batch_omp_compact", "ksvd", "KSVD", "Reservoir"]
