"""The CRF over superpixels of thesis section 2.5 (eqs. 2.3 and 2.4).

Pairwise weights of the region graph, alpha-expansion for the MAP labels,
mean-field marginals for the probability maps, and the CRF weight chosen by
tool-grouped cross-validation.
"""

from shmp.crf.inference import (
    alpha_expansion,
    brute_force_labels,
    brute_force_marginals,
    crf_labels,
    crf_marginals,
    energy,
    icm_labels,
)
from shmp.crf.pairwise import pairwise_weights, segment_distance
from shmp.crf.weight import DEFAULT_WEIGHT_GRID, select_crf_weight

__all__ = ["segment_distance", "pairwise_weights", "energy", "alpha_expansion", "crf_labels", "icm_labels",
           "brute_force_labels", "crf_marginals", "brute_force_marginals", "select_crf_weight",
           "DEFAULT_WEIGHT_GRID"]
