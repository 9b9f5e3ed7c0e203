"""Neural and representational analyses of the paper (Fig. 2d, Fig. 5, Table 2) on plain numpy arrays.

No file I/O and no plotting here: estimators take arrays, ``fit`` returns ``self``, results end with ``_``;
`captures` selects a run's capture arrays (hidden state per sequence, jPCA per method, visual PCA) for them.
Definitions, defaults and the official-code variants are documented in docs/analysis.md.
"""

from repro.analysis.captures import (
    JPCA_VARIANTS,
    STATE_STEPS,
    final_frame_mask,
    fit_jpca,
    sequence_states,
    visual_pca,
)
from repro.analysis.geometry import (
    AdjacentDistances,
    RatioDistances,
    RepresentationalSimilarity,
    adjacent_distance_fits,
    numerical_distance,
    ratio_distance_fits,
    representational_dissimilarity,
    spearman_rho_a,
)
from repro.analysis.jpca import (
    JPCA,
    JPCA_METHODS,
    JPCASettings,
    condition_mean_trajectories,
    fit_hidden_states,
    fit_skew_symmetric,
    rotation_quality,
)
from repro.analysis.selectivity import (
    LineFit,
    MonotonicDetectors,
    NumberSelectivity,
    count_means,
    linear_fit,
    log_and_linear_fits,
    preferred_count,
    preferred_count_histogram,
    selectivity_index,
    trial_spearman,
)
from repro.analysis.visual_pca import VisualFeaturePCA, curve_descriptors

__all__ = [
    "JPCA",
    "JPCA_METHODS",
    "JPCASettings",
    "JPCA_VARIANTS",
    "STATE_STEPS",
    "AdjacentDistances",
    "LineFit",
    "MonotonicDetectors",
    "NumberSelectivity",
    "RatioDistances",
    "RepresentationalSimilarity",
    "VisualFeaturePCA",
    "adjacent_distance_fits",
    "condition_mean_trajectories",
    "count_means",
    "final_frame_mask",
    "fit_hidden_states",
    "fit_jpca",
    "curve_descriptors",
    "fit_skew_symmetric",
    "linear_fit",
    "log_and_linear_fits",
    "numerical_distance",
    "preferred_count",
    "preferred_count_histogram",
    "ratio_distance_fits",
    "representational_dissimilarity",
    "rotation_quality",
    "selectivity_index",
    "sequence_states",
    "spearman_rho_a",
    "trial_spearman",
    "visual_pca",
]
