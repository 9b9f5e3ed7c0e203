"""PCA of visual-encoder features and shape descriptors of the class-mean curve (Fig. 2d: number line vs U-shape).

Paper: Results, Fig. 2d and the paragraphs on visual-encoder PCA ("a clear linear trajectory" for the pretrained
embodied model, "U-shaped representational geometries" for vision-only models, where "items at opposite ends of
the numerical range (e.g. 1 and 10) may occupy nearby positions"). The paper only shows the scatter; the
descriptors below make the comparison quantitative (docs/analysis.md). Labels must be aligned with the frames
row by row (the official code's timestep column is misaligned; reference notes section 6, "Visual features").
"""

from __future__ import annotations

import numpy as np
from scipy import stats
from sklearn.decomposition import PCA

from repro.analysis.selectivity import check_states_and_counts, count_means


def curve_descriptors(class_means: np.ndarray, counts: np.ndarray) -> dict[str, float]:
    """Shape of the curve through class means taken in count order (rows of ``class_means``, (n_counts, d)).

    - ``ordinality_rho``: |Spearman rho| of count vs the first coordinate (PC1); PC signs are arbitrary.
    - ``linearity_index``: end-to-end distance / path length, in (0, 1]; 1 for a straight monotone line.
    - ``first_axis_variance_ratio``: share of the class means' variance on their own first principal axis.
    - ``endpoint_proximity``: distance between the first and last count's means / largest pairwise distance;
      1 when the extreme counts are the farthest apart (a line), near 0 when they meet (a closed U).
    """
    means = np.asarray(class_means, dtype=float)
    counts = np.asarray(counts)
    if means.ndim != 2 or means.shape[0] != counts.size or counts.size < 3:
        raise ValueError(f"class_means must be (n_counts >= 3, d) matching counts; got {means.shape}")
    means = means[np.argsort(counts, kind="stable")]
    steps = np.linalg.norm(np.diff(means, axis=0), axis=1)
    path = steps.sum()
    end_to_end = np.linalg.norm(means[-1] - means[0])
    pairwise = np.linalg.norm(means[:, None] - means[None, :], axis=-1)
    centred = means - means.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False) ** 2
    rho = stats.spearmanr(np.sort(counts), means[:, 0]).statistic
    return {
        "ordinality_rho": float(abs(rho)) if np.isfinite(rho) else 0.0,
        "linearity_index": float(end_to_end / path) if path > 0 else np.nan,
        "first_axis_variance_ratio": float(sv[0] / sv.sum()) if sv.sum() > 0 else np.nan,
        "endpoint_proximity": float(end_to_end / pairwise.max()) if pairwise.max() > 0 else np.nan,
    }


class VisualFeaturePCA:
    """PCA of encoder features (n_frames, n_features) with class-mean positions and curve descriptors (Fig. 2d).

    Fitted attributes: ``pca_``, ``embedding_`` (n_frames, n_components), ``explained_variance_ratio_``,
    ``counts_``, ``class_means_`` (n_counts, n_components), and the descriptors of :func:`curve_descriptors`
    computed in the ``n_components``-D PCA space (default 2, the plotted plane): ``ordinality_rho_``,
    ``linearity_index_``, ``first_axis_variance_ratio_``, ``endpoint_proximity_`` (also as ``descriptors_``).
    """

    def __init__(self, n_components: int = 2) -> None:
        self.n_components = n_components

    def fit(self, features: np.ndarray, ball_count: np.ndarray) -> VisualFeaturePCA:
        features, ball_count = check_states_and_counts(features, ball_count)
        if not 2 <= self.n_components <= min(features.shape):
            raise ValueError(f"n_components must be in 2..{min(features.shape)}; got {self.n_components}")
        self.pca_ = PCA(n_components=self.n_components, svd_solver="full").fit(features)
        self.embedding_ = self.pca_.transform(features)
        self.explained_variance_ratio_ = self.pca_.explained_variance_ratio_
        self.counts_, self.class_means_ = count_means(self.embedding_, ball_count)
        self.descriptors_ = curve_descriptors(self.class_means_, self.counts_)
        for name, value in self.descriptors_.items():
            setattr(self, name + "_", value)
        return self

    def transform(self, features: np.ndarray) -> np.ndarray:
        """Project new features onto the fitted principal components."""
        return self.pca_.transform(np.asarray(features, dtype=float))
