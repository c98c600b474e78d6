# SPDX-License-Identifier: GPL-3.0-or-later
"""vocabulary.py: hard EM recovers known clusters, is deterministic by seed, handles empty
and singleton clusters, picks K by BIC."""

import numpy as np
import pytest

from machinedancing.core.model import gp, gp_posterior, vocabulary, vocabulary_em

S = 48
GRID = -0.5 + (np.arange(S) + 0.5) / 32.0      # windows.GRID_T


pytestmark = pytest.mark.usefixtures("one_blas_thread")


def ari(a, b) -> float:
    """Adjusted Rand index of two labelings (Hubert & Arabie), numpy only."""
    a = np.unique(np.asarray(a), return_inverse=True)[1]
    b = np.unique(np.asarray(b), return_inverse=True)[1]
    table = np.zeros((a.max() + 1, b.max() + 1))
    np.add.at(table, (a, b), 1)
    comb = lambda x: x * (x - 1) / 2.0
    sum_ij = comb(table).sum()
    sum_a, sum_b = comb(table.sum(1)).sum(), comb(table.sum(0)).sum()
    expected = sum_a * sum_b / comb(a.size)
    top = 0.5 * (sum_a + sum_b)
    return float((sum_ij - expected) / (top - expected)) if top != expected else 1.0


def _motif(rng, d, scale=0.5):
    basis = np.stack([np.sin((j + 1) * 2.3 * GRID + rng.uniform(0, 6)) for j in range(5)], axis=1)
    return basis @ rng.standard_normal((5, d)) * scale


def _windows(rng, spec):
    """spec: list of (motif (S,d), noise std, count) -> standardised windows (N,S,d), labels (N,)."""
    labels = np.concatenate([[k] * c for k, (_, _, c) in enumerate(spec)])
    rng.shuffle(labels)
    y = np.stack([spec[k][0] + spec[k][1] * rng.standard_normal(spec[k][0].shape) for k in labels])
    mean, std = y.mean(axis=(0, 1)), y.std(axis=(0, 1))
    return (y - mean) / std, labels, (mean, std)


def _separated(rng, d, counts, noise=0.04):
    spec = [(_motif(rng, d), noise, c) for c in counts]
    return _windows(rng, spec) + (spec,)


def test_ari_helper_is_right():
    assert ari([0, 0, 1, 1], [1, 1, 0, 0]) == pytest.approx(1.0)
    assert ari([0, 0, 1, 1], [0, 1, 0, 1]) == pytest.approx(-0.5)
    sk = pytest.importorskip("sklearn.metrics")
    rng = np.random.default_rng(0)
    a, b = rng.integers(0, 4, 60), rng.integers(0, 5, 60)
    assert ari(a, b) == pytest.approx(sk.adjusted_rand_score(a, b))


@pytest.mark.parametrize("d", [12, 32])
def test_recovers_motifs_with_different_counts(d):
    rng = np.random.default_rng(1)
    y, truth, _, _ = _separated(rng, d, [40, 30, 20, 10, 5])
    vocab = vocabulary.fit_vocabulary(y, GRID, 5, seed=0)
    assert vocab.n_clusters == 5
    assert ari(truth, vocab.labels) >= 0.9
    assert sorted(vocab.counts.tolist()) == sorted(np.bincount(vocab.labels).tolist())
    assert vocab.mean_windows.shape == (5, S, d) and vocab.thetas.shape == (5, gp.THETA_SIZE)
    # every vocabulary is pure: all its windows come from one motif
    for k in range(5):
        members = truth[vocab.labels == k]
        assert np.all(members == members[0])


def test_hard_em_separates_what_kmeans_cannot():
    # two clusters share a mean and differ only in noise; k-means splits them badly,
    # the GP predictive (and the split re-seeding) separates them
    rng = np.random.default_rng(2)
    d = 16
    m1, m2 = _motif(rng, d), _motif(rng, d)
    spec = [(m1, 0.02, 40), (m1, 0.05, 30), (m2, 0.035, 25), (np.zeros_like(m1), 0.035, 20)]
    y, truth, _ = _windows(rng, spec)
    init = vocabulary_em._initial_labels(y, 4, 0)
    vocab = vocabulary.fit_vocabulary(y, GRID, 4, seed=0)
    assert ari(truth, init) < 0.8
    assert ari(truth, vocab.labels) >= 0.9
    noise = np.exp(vocab.thetas[:, 0])
    assert noise.max() / noise.min() > 2        # a quiet and a noisy vocabulary (the bounds allow 3)


def test_same_seed_same_result_other_seed_same_partition():
    rng = np.random.default_rng(3)
    y, truth, _, _ = _separated(rng, 10, [25, 20, 15])
    a = vocabulary.fit_vocabulary(y, GRID, 3, seed=7)
    b = vocabulary.fit_vocabulary(y, GRID, 3, seed=7)
    c = vocabulary.fit_vocabulary(y, GRID, 3, seed=8)
    assert np.array_equal(a.labels, b.labels)
    assert np.array_equal(a.thetas, b.thetas) and a.log_likelihood == b.log_likelihood
    assert ari(a.labels, c.labels) == pytest.approx(1.0)


@pytest.mark.parametrize("d, counts", [(12, [30, 25, 20, 15]), (32, [20, 18, 16, 14, 12, 10])])
def test_k_selection_picks_the_true_k(d, counts):
    rng = np.random.default_rng(4)
    y, truth, _, _ = _separated(rng, d, counts)
    vocab = vocabulary.fit_vocabulary(y, GRID, None, seed=0)
    k = len(counts)
    assert vocab.criterion == "bic"
    assert vocab.n_clusters == k
    assert ari(truth, vocab.labels) >= 0.9
    cands = vocab.candidates.tolist()
    assert cands[:3] == [2, 3, 4] and len(vocab.candidate_scores) == len(cands)
    scores = vocab.candidate_scores                  # a larger K may collapse to the same fit
    assert scores[cands.index(k)] <= scores.min() + 1e-9 * abs(scores.min())
    assert np.all(scores[:cands.index(k)] > scores[cands.index(k)] + 100.0)


def test_predictive_prefers_the_right_cluster_for_held_out_windows():
    rng = np.random.default_rng(5)
    y, truth, (mean, std), spec = _separated(rng, 12, [30, 25, 20, 15])
    vocab = vocabulary.fit_vocabulary(y, GRID, 4, seed=0)
    # fresh windows of each motif, standardised like the training set
    held = np.stack([spec[k][0] + spec[k][1] * rng.standard_normal((S, 12)) for k in range(4) for _ in range(10)])
    held_truth = np.repeat(np.arange(4), 10)
    held = (held - mean) / std
    scores = vocab.log_predictive(held)
    assert scores.shape == (40, 4) and np.all(np.isfinite(scores))
    # map each vocabulary to the motif most of its training windows came from
    to_motif = np.array([np.bincount(truth[vocab.labels == k], minlength=4).argmax() for k in range(4)])
    assert np.mean(to_motif[vocab.assign(held)] == held_truth) >= 0.95


def test_leave_one_out_scores_of_training_windows():
    rng = np.random.default_rng(6)
    y, _, _, _ = _separated(rng, 8, [12, 9])
    vocab = vocabulary.fit_vocabulary(y, GRID, 2, seed=0)
    plain = vocab.log_predictive(y)
    loo = vocab.log_predictive(y, loo_labels=vocab.labels)
    own = np.arange(len(y)), vocab.labels
    other = np.arange(len(y)), 1 - vocab.labels
    assert np.all(loo[own] < plain[own])              # self-inclusion inflates the own score
    assert np.array_equal(loo[other], plain[other])
    k = int(vocab.labels[0])
    members = y[vocab.labels == k]
    idx = int(np.flatnonzero(np.flatnonzero(vocab.labels == k) == 0)[0])
    rest = np.delete(members, idx, axis=0)
    ref = gp_posterior.GridPosterior.from_windows(rest, GRID, vocab.thetas[k]).log_predictive(y[0])
    assert loo[0, k] == pytest.approx(ref, rel=1e-9)


def test_more_clusters_than_the_data_holds_leaves_no_empty_cluster():
    rng = np.random.default_rng(7)
    y, truth, _, _ = _separated(rng, 10, [20, 20, 20])
    vocab = vocabulary.fit_vocabulary(y, GRID, 12, seed=0)
    assert vocab.requested_clusters == 12
    assert 3 <= vocab.n_clusters <= 12
    assert np.all(vocab.counts >= 1)
    assert np.array_equal(np.bincount(vocab.labels, minlength=vocab.n_clusters), vocab.counts)
    assert np.all(np.isfinite(vocab.thetas))
    # every true motif is still one or more whole clusters (nothing merged)
    for k in range(vocab.n_clusters):
        assert len(np.unique(truth[vocab.labels == k])) == 1


def test_empty_cluster_is_reseeded_from_the_worst_explained_half():
    labels = np.array([0, 0, 0, 0, 0, 0, 2, 2, 2])
    scores = np.zeros((9, 3))
    scores[np.arange(9), labels] = [-1, -2, -9, -3, -8, -7, -1, -1, -1]   # own scores
    new, k, reseeds, _ = vocabulary_em._fill_empty(labels.copy(), scores, 3, np.zeros(3, int), None)
    assert k == 3 and reseeds.tolist() == [0, 1, 0]
    assert sorted(np.flatnonzero(new == 1).tolist()) == [2, 4, 5]          # the worse half of cluster 0
    # after MAX_RESEEDS the empty cluster is dropped and labels renumbered
    exhausted = np.array([0, vocabulary_em.MAX_RESEEDS, 0])
    new, k, reseeds, _ = vocabulary_em._fill_empty(labels.copy(), scores, 3, exhausted, None)
    assert k == 2 and sorted(set(new.tolist())) == [0, 1] and np.sum(new == 1) == 3


def test_a_singleton_outlier_gets_a_finite_cluster_of_its_own():
    rng = np.random.default_rng(8)
    d = 10
    spec = [(_motif(rng, d), 0.3, 30), (_motif(rng, d), 0.3, 25), (_motif(rng, d, scale=3.0), 0.3, 1)]
    y, truth, _ = _windows(rng, spec)
    vocab = vocabulary.fit_vocabulary(y, GRID, 3, seed=0)
    assert ari(truth, vocab.labels) >= 0.9
    k = int(vocab.labels[truth == 2][0])
    assert vocab.counts[k] == 1
    lo, hi = np.array(gp.THETA_BOUNDS).T
    assert np.all(np.isfinite(vocab.thetas)) and np.all(vocab.thetas >= lo) and np.all(vocab.thetas <= hi)
    assert np.all(np.isfinite(vocab.log_predictive(y)))
    # fitting a single window alone does not blow up either
    one = vocabulary.fit_vocabulary(y[:1], GRID, 1)
    assert one.n_clusters == 1 and np.all(np.isfinite(one.thetas)) and np.isfinite(one.log_likelihood)


def test_progress_is_reported_and_bad_input_rejected():
    rng = np.random.default_rng(10)
    y, _, _, _ = _separated(rng, 5, [10, 10])
    calls = []
    vocabulary.fit_vocabulary(y, GRID, None, candidates=(1, 2, 3), progress=lambda f, m: calls.append((f, m)))
    assert calls and all(0.0 <= f <= 1.0 for f, _ in calls) and calls[-1][0] == 1.0
    assert all(isinstance(m, str) and m for _, m in calls)
    with pytest.raises(ValueError):
        vocabulary.fit_vocabulary(y, GRID, len(y) + 1)
    with pytest.raises(ValueError):
        vocabulary.fit_vocabulary(y[:, :-1], GRID, 2)
    bad = y.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError):
        vocabulary.fit_vocabulary(bad, GRID, 2)


def test_reassignment_scores_a_window_leave_one_out_in_its_own_cluster():
    # window 0 sits alone in cluster 2; scored with itself included it would stay there
    # (a singleton predicts its only member almost perfectly), scored leave-one-out it
    # goes back to its motif's cluster
    rng = np.random.default_rng(11)
    y, truth, _, _ = _separated(rng, 10, [15, 15])
    labels = truth.copy()
    labels[0] = 2
    state = vocabulary_em._ClusterState(y, GRID, labels, 3)
    posteriors = state.posteriors()
    grams = gp_posterior.window_grams(y)
    honest = vocabulary_em._scores(y, grams, labels, posteriors)
    biased = np.stack([p.log_predictive(y) for p in posteriors], axis=1)
    assert np.argmax(biased[0]) == 2
    assert np.argmax(honest[0]) == truth[0]
    assert np.array_equal(np.argmax(honest, axis=1), truth)
