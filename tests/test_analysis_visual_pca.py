"""Known-answer tests for repro.analysis.visual_pca (Fig. 2d: number line vs U-shaped geometry)."""

import numpy as np
import pytest

from repro.analysis.visual_pca import VisualFeaturePCA, curve_descriptors

COUNTS = np.arange(1, 11)
N_FEATURES = 256


def _frames(curve, seed=0, n_per_count=30, noise=0.05):
    """Frames whose class means follow ``curve`` (10, 2) in a random plane of a 256-D feature space."""
    rng = np.random.default_rng(seed)
    plane, _ = np.linalg.qr(rng.normal(size=(N_FEATURES, 2)))
    ball_count = np.repeat(COUNTS, n_per_count)
    X = curve[ball_count - 1] @ plane.T + rng.normal(0, noise, (ball_count.size, N_FEATURES))
    return X, ball_count


LINE = np.c_[np.linspace(-1, 1, 10), 0.05 * np.linspace(-1, 1, 10)]
_ARC = np.linspace(-0.85, 0.85, 10) * np.pi  # a horseshoe on the unit circle: 1 and 10 end 0.9 apart
U_SHAPE = np.c_[np.cos(_ARC), np.sin(_ARC)]


def test_line_is_linear_and_ordinal():
    X, ball_count = _frames(LINE)
    vp = VisualFeaturePCA().fit(X, ball_count)
    assert vp.embedding_.shape == (300, 2) and vp.class_means_.shape == (10, 2)
    assert vp.ordinality_rho_ == pytest.approx(1.0)
    assert vp.linearity_index_ > 0.9 and vp.endpoint_proximity_ > 0.99
    assert vp.first_axis_variance_ratio_ > 0.95


def test_u_shape_brings_the_ends_together():
    X, ball_count = _frames(U_SHAPE)
    vp = VisualFeaturePCA().fit(X, ball_count)
    line = VisualFeaturePCA().fit(*_frames(LINE))
    assert vp.endpoint_proximity_ < 0.5 and vp.linearity_index_ < 0.3
    assert vp.first_axis_variance_ratio_ < line.first_axis_variance_ratio_ - 0.3
    np.testing.assert_allclose(vp.transform(X), vp.embedding_)


def test_descriptors_are_invariant_to_rotation_and_scale():
    rng = np.random.default_rng(4)
    rot, _ = np.linalg.qr(rng.normal(size=(2, 2)))
    a = curve_descriptors(U_SHAPE, COUNTS)
    b = curve_descriptors(3.0 * U_SHAPE @ rot, COUNTS)
    for key in ("linearity_index", "first_axis_variance_ratio", "endpoint_proximity"):
        assert a[key] == pytest.approx(b[key])


def test_known_descriptor_values():
    d = curve_descriptors(np.c_[np.arange(5.0), np.zeros(5)], np.arange(1, 6))
    assert d == pytest.approx(
        {
            "ordinality_rho": 1.0,
            "linearity_index": 1.0,
            "first_axis_variance_ratio": 1.0,
            "endpoint_proximity": 1.0,
        }
    )
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    d = curve_descriptors(square, np.arange(1, 5))
    assert d["linearity_index"] == pytest.approx(1 / 3) and d["endpoint_proximity"] == pytest.approx(
        1 / np.sqrt(2)
    )


def test_validation():
    X, ball_count = _frames(LINE)
    with pytest.raises(ValueError, match="n_components"):
        VisualFeaturePCA(n_components=1).fit(X, ball_count)
    with pytest.raises(ValueError, match="at least 3 distinct"):
        VisualFeaturePCA().fit(X[:60], ball_count[:60])
