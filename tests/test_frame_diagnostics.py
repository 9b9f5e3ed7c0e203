"""Frame diagnostics (repro.analysis.frames) on small synthetic arrays."""

from __future__ import annotations

import numpy as np
import pytest

from repro.analysis import frames


def _sequences(rng: np.random.Generator, n: int = 30, dim: int = 8) -> tuple[np.ndarray, np.ndarray]:
    lengths = rng.integers(2, 12, size=n)  # N + 1 real frames, N = 1..10
    return rng.normal(size=(int(lengths.sum()), dim)), lengths


def test_padded_repeats_have_distance_zero_and_visits_do_not():
    rng = np.random.default_rng(0)
    X, lengths = _sequences(rng)
    for kind in frames.DISTANCES:
        d = frames.distinctness(X, lengths, kind)
        short = lengths < frames.PADDED_STEPS
        assert np.all(d["padded_repeat"][short] == 0)
        assert np.all(np.isnan(d["padded_repeat"][~short]))
        assert np.all(d["visit_consecutive"] > 0)
        assert np.all(np.isnan(d["visit_nearest_other"][lengths == 2]))  # one visit: no other


def test_nearest_other_visit_finds_a_revisit():
    # sequence of 3 visits where visit 3 looks exactly like visit 1: its nearest other visit is at distance 0
    a, b, home = np.ones(4), np.full(4, 5.0), np.zeros(4)
    X = np.stack([home, a, b, a])
    d = frames.distinctness(X, [4], "mean_abs")
    # visits 1 and 3 have nearest distance 0, visit 2 has 4: mean 4/3
    assert d["visit_nearest_other"][0] == pytest.approx(4 / 3)
    assert d["visit_consecutive"][0] == pytest.approx((1 + 4 + 4) / 3)
    assert frames.distance(a[None], b[None], "normalised_l2")[0] == pytest.approx(
        np.linalg.norm(a - b) / np.sqrt((4 + 100) / 2)
    )


def test_new_visit_pairs_labels_and_zero_repeats():
    rng = np.random.default_rng(1)
    X, lengths = _sequences(rng, n=5)
    Z, y, groups = frames.new_visit_pairs(X, lengths)
    assert Z.shape == (5 * 10, 8) and y.sum() == (lengths - 1).sum()
    assert np.all(Z[y == 0] == 0) and np.all(np.abs(Z[y == 1]).sum(1) > 0)
    assert np.array_equal(np.bincount(groups), np.full(5, 10))


def test_probe_on_separable_features_is_near_perfect_and_on_noise_near_majority():
    rng = np.random.default_rng(2)
    n_seq, per = 60, 8
    groups = np.repeat(np.arange(n_seq), per)
    y = rng.integers(0, 3, size=groups.size)
    separable = np.eye(3)[y] * 4 + rng.normal(scale=0.1, size=(y.size, 3))
    probe = frames.HeldOutProbe(seed=0).fit(np.hstack([separable, rng.normal(size=(y.size, 5))]), y, groups)
    assert probe.accuracy_[0] > 0.98
    y_skew = (rng.random(groups.size) < 0.75).astype(int)  # majority 75 %
    noise = frames.HeldOutProbe(seed=0).fit(rng.normal(size=(y.size, 8)), y_skew, groups)
    low, high = noise.majority_accuracy_[1], noise.majority_accuracy_[2]
    assert abs(noise.accuracy_[0] - noise.majority_accuracy_[0]) < 0.08
    assert 0.65 < noise.majority_accuracy_[0] < 0.85 and low < noise.majority_accuracy_[0] < high


def test_held_out_folds_never_share_a_sequence():
    rng = np.random.default_rng(3)
    groups = np.repeat(rng.permutation(40), rng.integers(1, 6, size=40))
    probe = frames.HeldOutProbe(n_splits=5, seed=4).fit(
        rng.normal(size=(groups.size, 3)), rng.integers(0, 2, size=groups.size), groups
    )
    scored = np.concatenate([s for _, s in probe.folds_])
    assert np.array_equal(np.sort(scored), np.arange(groups.size))  # every sample scored once
    for fit_rows, score_rows in probe.folds_:
        assert not set(groups[fit_rows]) & set(groups[score_rows])


def test_bootstrap_resamples_whole_sequences():
    # two sequences: one all correct, one all wrong; a per-sequence bootstrap can draw both from one
    values = np.array([1.0] * 50 + [0.0] * 50)
    mean, low, high = frames.bootstrap_interval(values, np.repeat([0, 1], 50))
    assert mean == 0.5 and low == 0.0 and high == 1.0
    _, low_iid, high_iid = frames.bootstrap_interval(values)
    assert 0.35 < low_iid < 0.5 < high_iid < 0.65


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: frames.distinctness(np.zeros((5, 3)), [2, 2]), "lengths"),
        (lambda: frames.distinctness(np.zeros((5, 3)), [5], kind="cosine"), "kind"),
        (lambda: frames.new_visit_pairs(np.zeros((4, 2)), [2, 2], form="ratio"), "form"),
        (lambda: frames.HeldOutProbe().fit(np.zeros((10, 2)), np.zeros(9, int), np.arange(10)), "y"),
        (lambda: frames.HeldOutProbe().fit(np.zeros((10, 2)), np.zeros(10, int), np.arange(8)), "groups"),
        (lambda: frames.distance(np.zeros((2, 3)), np.zeros((2, 4)), "mean_abs"), "a"),
        (lambda: frames.bootstrap_interval(np.zeros(4), np.zeros(3)), "values"),
    ],
)
def test_bad_input_raises_one_line_value_error_naming_the_argument(call, name):
    with pytest.raises(ValueError) as err:
        call()
    message = str(err.value)
    assert "\n" not in message and message.startswith(name)


@pytest.mark.parametrize(
    "target", ["repro.models.EmbodiedCountingModel", "repro.models.EarlierEmbodiedModel"]
)
def test_checkpoint_encoder_reads_the_trained_visual_encoder(tmp_path, target):
    import torch

    from repro.figures.diagnostics import checkpoint_encoder, encode
    from repro.training.modules import build_network

    model = {"kind": "embodied", "_target_": target, "pretrained": False, "joint_loss_weight": 0.3,
             "count_loss_steps": "all", "lstm_dropout": 0.0, "mlp_dropout": 0.1, "modality_gate": False,
             "visual_stream": True, "hidden_size": 16, "num_layers": 1}  # fmt: skip
    torch.manual_seed(5)
    net = build_network(model, 11, 2).eval()
    path = tmp_path / "best.ckpt"
    state = {f"net.{k}": v for k, v in net.state_dict().items()}
    torch.save(
        {"hyper_parameters": {"model": model, "max_count": 10, "joint_dim": 2}, "state_dict": state}, path
    )
    encoder, name = checkpoint_encoder(path)
    images = np.random.default_rng(0).integers(0, 256, size=(3, 64, 64, 3), dtype=np.uint8)
    feats, fmap = encode(encoder, images)
    x = torch.from_numpy(images).permute(0, 3, 1, 2)
    with torch.no_grad():
        want = net.visual_encoder(x) if name == "alexnet" else net.cnn(x).mean(dim=(2, 3))
    assert name == ("alexnet" if "Counting" in target else "earlier_cnn")
    assert fmap == ("1x1" if name == "alexnet" else "8x8")
    np.testing.assert_allclose(feats, want.numpy(), rtol=1e-5, atol=1e-6)
