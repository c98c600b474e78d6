# SPDX-License-Identifier: GPL-3.0-or-later
"""Hard-EM clustering of windows into GP vocabularies (dance v, d = 79; music z, d = 32).

The paper's procedure (section 2.3.1), over N windows on the shared grid t (S,):

(a) for every cluster fit θ_v = (log σ_v², log λ_v) by maximising the exact stacked
    marginal likelihood of its windows (``gp.fit_theta_grid``, L-BFGS-B);
(b) reassign every window to the vocabulary of highest predictive density
    (eq. (7)–(10), corrected: ``gp_posterior.GridPosterior``);

repeated until the assignment stops changing (or a state repeats, or ``max_iter``).
Everything is scored by one objective, the classification log-likelihood

    J = Σ_k log p(Y_k | θ_k) + Σ_k M_k log(M_k / N)

(stacked marginal likelihood of each cluster, plus the labels' likelihood under the
cluster proportions).  Each hard-EM run returns the state of highest J it met.

Choices, and why:

- **Leave-one-out scoring** in (b): a window is scored against its *own* cluster by
  the posterior of the cluster without it (``GridPosterior.log_predictive_loo``),
  against every other cluster by that cluster's full posterior.  Scoring a window
  against a posterior that already contains it rewards small clusters (a singleton
  predicts its only member almost perfectly), so members would never leave them.
  θ_v is not refitted per left-out window (two numbers fitted on all M windows).
- **Initialisation**: k-means++ seeding plus Lloyd iterations on the flattened
  windows (N, S·d) (on their top 64 principal coordinates, for speed), best of 10
  restarts, all from ``numpy.random.default_rng(seed)``: the same seed gives the
  same vocabulary.
- **Small clusters**: a cluster with fewer than ``vocabulary_em.MIN_FIT_COUNT`` (3) windows does
  not fit its own θ (one or two windows say little about the noise); it takes the
  elementwise median θ of the clusters that do (or, if none does, the θ fitted on
  all windows as one cluster).  All fits are bounded (``gp.THETA_BOUNDS``).
- **Empty clusters** are re-seeded by splitting: the cluster holding the
  worst-explained window (lowest leave-one-out score under its own cluster, among
  clusters of ≥ 2) gives the worse-explained half of its members (own score below
  its median) to the empty cluster.  A merged pair of vocabularies splits this way
  along the seam even when their means agree and only their noise differs, where a
  Euclidean split would not.  A cluster index that empties again after
  ``vocabulary_em.MAX_RESEEDS`` (2) re-seeds is dropped, so a vocabulary may end with fewer
  clusters than asked for (``Vocabulary.requested_clusters`` keeps the number asked).
- **Split-merge moves** (after Ueda et al.'s SMEM) escape the local optima of hard
  EM (two motifs merged while another is cut in two): after a run, merge the pair
  of clusters whose union loses least J and split another cluster the way that
  gains most (2-means or its worse-explained half), run hard EM from there and keep
  the result if J rose; at most ``MAX_SPLIT_MERGE_MOVES`` (10) accepted moves.  When
  clusters were dropped below the K asked for, a pure split that raises J may add
  one back.
- **K selection** when ``n_clusters`` is None: by BIC over ``candidates``, on J (the
  stacked marginal likelihoods already integrate out each cluster's f, so each
  extra f pays its own Occam factor) with 3K − 1 free parameters (θ per cluster and
  the mixing weights) and log N (windows): BIC = −2 log L + (3K − 1) log N, lowest
  wins.  Candidates are tried in increasing order and the search stops once BIC has
  not improved for ``SELECTION_PATIENCE`` (2) candidates in a row.  K is that of the
  final vocabulary: a candidate whose clusters were dropped counts with fewer.

The data must be standardised by the caller (see ``gp``); A2's model does it per
dimension over the training set.  Shapes: N windows, S grid samples, d dims, K clusters.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from . import gp, gp_posterior
from .vocabulary_em import _ClusterState, _data_start, _em_run, _initial_labels, _split_merge_proposal

__all__ = ["Vocabulary", "fit_vocabulary", "DEFAULT_CANDIDATES", "SELECTION_PATIENCE"]

#: Candidate K for K selection (those above N // 3 are skipped).
DEFAULT_CANDIDATES: tuple[int, ...] = (2, 3, 4, 5, 6, 8, 10, 12, 16, 20, 24, 32)
#: K selection stops once BIC has not improved for this many larger candidates.
SELECTION_PATIENCE = 2
#: At most this many accepted split-merge moves after the first hard-EM run.
MAX_SPLIT_MERGE_MOVES = 10


@dataclass
class Vocabulary:
    """K GP vocabularies fitted to N windows on grid ``t (S,)``.

    ``labels (N,)`` cluster of each training window (0..K-1); ``thetas (K,2)`` per
    cluster θ = (log σ², log λ, log a²); ``counts (K,)`` windows per cluster (all ≥ 1);
    ``mean_windows (K,S,d)`` mean of each cluster's windows; ``residual_ss (K,)``
    Σ‖Y − ȳ‖² per cluster; ``log_likelihood`` Σ_k stacked marginal log-likelihood at
    θ_k (J without the labels' term); ``iterations`` hard-EM iterations run in all;
    ``converged`` whether the last run reached a fixed point; ``criterion`` "given"
    or "bic"; ``candidates (C,)`` and ``candidate_scores (C,)`` the K tried and their
    BIC (empty when K was given); ``requested_clusters`` the K asked for (or the
    candidate chosen) before any cluster was dropped; ``split_merge_moves`` accepted;
    ``energy_splits`` clusters added by splitting vocabularies that kept too little energy;
    ``single_window_pairs`` pairs the windows those splits left alone then formed (each one
    cluster fewer);
    ``shifts (N,)`` each window's time shift in its vocabulary's registration (grid samples,
    ``vocabulary_energy.shift_windows``; None: not registered), ``mean_windows`` being the
    means of the registered windows.
    """

    t: np.ndarray
    labels: np.ndarray
    thetas: np.ndarray
    counts: np.ndarray
    mean_windows: np.ndarray
    residual_ss: np.ndarray
    log_likelihood: float
    iterations: int
    converged: bool
    criterion: str = "given"
    candidates: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    candidate_scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    requested_clusters: int = 0
    split_merge_moves: int = 0
    energy_splits: int = 0
    single_window_pairs: int = 0
    shifts: np.ndarray | None = None
    _posteriors: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_clusters(self) -> int:
        return int(self.counts.shape[0])

    @property
    def n_dims(self) -> int:
        return int(self.mean_windows.shape[2])

    def posterior(self, k: int) -> gp_posterior.GridPosterior:
        """The GP posterior of vocabulary ``k`` (cached)."""
        k = int(k)
        if not 0 <= k < self.n_clusters:
            raise IndexError(f"vocabulary {k} out of range 0..{self.n_clusters - 1}")
        if k not in self._posteriors:
            self._posteriors[k] = gp_posterior.GridPosterior(self.t, self.mean_windows[k], int(self.counts[k]),
                                                   self.thetas[k])
        return self._posteriors[k]

    def log_predictive(self, windows, *, loo_labels=None) -> np.ndarray:
        """Predictive log density of ``windows (N,S,d)`` under every vocabulary -> (N,K).

        ``loo_labels (N,)``: the windows are training windows with these labels; the
        entry of each window's own cluster is then scored leave-one-out.
        """
        y = _check_windows(windows, self.t.shape[0], self.n_dims)
        grams = gp_posterior.window_grams(y)
        out = gp_posterior.log_predictive_many([self.posterior(k) for k in range(self.n_clusters)], y, grams)
        if loo_labels is not None:
            loo_labels = np.asarray(loo_labels)
            if loo_labels.shape != (y.shape[0],):
                raise ValueError("loo_labels must be (N,)")
            for k in range(self.n_clusters):
                idx = np.flatnonzero(loo_labels == k)
                if idx.size:
                    out[idx, k] = self.posterior(k).log_predictive_loo(y[idx], grams[idx])
        return out

    def assign(self, windows) -> np.ndarray:
        """Most likely vocabulary of each of ``windows (N,S,d)`` -> (N,) int."""
        return np.argmax(self.log_predictive(windows), axis=1)


# --------------------------------------------------------------------------- fitting


def fit_vocabulary(windows, t, n_clusters: int | None = None, *, seed: int = 0, max_iter: int = 30,
                   candidates=DEFAULT_CANDIDATES, progress=None,
                   min_energy_kept: float | None = None, noise_var_max: float | None = None) -> Vocabulary:
    """Cluster ``windows (N,S,d)`` (standardised) on grid ``t (S,)`` into GP vocabularies.

    ``n_clusters``: K, or None to choose K by BIC over ``candidates`` (those ≤ N // 3,
    at least one; increasing, stopping once BIC stops improving); ``seed`` fixes the
    k-means++ initialisation (same seed, same result); ``max_iter`` caps the hard-EM
    iterations; ``progress(fraction, message)`` is called as the work advances.
    ``min_energy_kept``: after hard EM, split every cluster whose posterior-mean window
    keeps less than this fraction of its members' energy
    (:func:`.vocabulary_energy.enforce_energy_kept`; the dance vocabularies use
    ``MIN_ENERGY_KEPT``), so K may end above ``n_clusters``; None leaves hard EM's result.
    ``noise_var_max``: every fit's σ² bound (:func:`gp.theta_bounds`; None: ``gp.NOISE_VAR_MAX``;
    the dance vocabularies use ``gp.DANCE_NOISE_VAR_MAX``).
    Returns a :class:`Vocabulary`.
    """
    bounds = gp.theta_bounds(noise_var_max)
    with gp.single_threaded_blas():   # S×S work: one BLAS thread is faster
        vocab = _fit_vocabulary(windows, t, n_clusters, seed=seed, max_iter=max_iter,
                                candidates=candidates, progress=progress, bounds=bounds)
        if min_energy_kept is not None:
            vocab = _split_still_vocabularies(vocab, np.asarray(windows, dtype=float), min_energy_kept, bounds)
        return vocab


def _split_still_vocabularies(vocab: Vocabulary, y: np.ndarray, min_kept: float, bounds) -> Vocabulary:
    """``vocab`` with every cluster that keeps too little energy split (θ refitted)."""
    from .vocabulary_energy import enforce_energy_kept, pair_single_windows, shift_windows

    def fit_theta(members):
        stats = gp.GridStatistics.from_windows(members, vocab.t)
        return gp.fit_theta_grid(stats, starts=(_data_start(stats, bounds),), bounds=bounds).theta

    labels, judged, shifts = enforce_energy_kept(y, vocab.t, vocab.labels, fit_theta, min_kept=min_kept)
    split_k = judged.shape[0]
    # windows the splits left alone pair up where a pair keeps min_kept (vocabulary_energy)
    labels, judged, shifts = pair_single_windows(y, vocab.t, labels, judged, shifts, fit_theta, min_kept=min_kept)
    k = int(labels.max()) + 1
    # every cluster of two or more fits its own θ now: a vocabulary of a move is as smooth
    # as its own mean, not as the median cluster (σ² stays bounded); they keep the θ they
    # were judged at, on their registered members.  A single window cannot tell its motion
    # from its noise (fitted alone, a window that barely moves got the floor amplitude and a
    # flat mean): single windows, never generated, take the median θ of the others.
    state = _ClusterState(shift_windows(y, shifts), vocab.t, labels, k, judged, min_fit=2, bounds=bounds)
    return replace(
        vocab, labels=labels, thetas=state.thetas.copy(),
        counts=np.array([st.count for st in state.stats], dtype=np.int64),
        mean_windows=np.stack([st.mean_window for st in state.stats]),
        residual_ss=np.array([st.residual_ss for st in state.stats]),
        log_likelihood=float(np.sum(state.log_likelihoods)), energy_splits=split_k - vocab.n_clusters,
        single_window_pairs=split_k - k, shifts=shifts,
        _posteriors={})


def _fit_vocabulary(windows, t, n_clusters, *, seed, max_iter, candidates, progress, bounds) -> Vocabulary:
    t = np.asarray(t, dtype=float).reshape(-1)
    y = _check_windows(windows, t.shape[0], None)
    n = y.shape[0]
    report = progress if progress is not None else (lambda fraction, message: None)
    if n_clusters is not None:
        k = int(n_clusters)
        if not 1 <= k <= n:
            raise ValueError(f"n_clusters must be in 1..{n} (the number of windows), got {n_clusters}")
        vocab = _hard_em(y, t, k, seed, max_iter, lambda f, m: report(f, m), bounds)
        report(1.0, f"vocabulary: {vocab.n_clusters} clusters")
        return vocab

    cands = sorted({int(c) for c in candidates if 1 <= int(c) <= max(1, n // 3)})
    if not cands:
        cands = [1]
    fits, scores = [], []
    best = 0
    for i, k in enumerate(cands):
        def sub(f, m, i=i):
            report((i + f) / len(cands), f"K = {k}: {m}")
        vocab = _hard_em(y, t, k, seed, max_iter, sub, bounds)
        fits.append(vocab)
        scores.append(_bic(vocab, n))
        # an improvement must beat rounding: equal BIC (e.g. a larger K that collapsed
        # to the same vocabulary) keeps the smaller K
        if scores[i] < scores[best] - 1e-9 * abs(scores[best]):
            best = i
        if i - best >= SELECTION_PATIENCE:
            break                     # BIC has not improved for SELECTION_PATIENCE candidates
    vocab = fits[best]
    vocab.criterion = "bic"
    vocab.candidates = np.array(cands[:len(scores)], dtype=np.int64)
    vocab.candidate_scores = np.array(scores, dtype=float)
    report(1.0, f"vocabulary: K = {cands[best]} chosen by BIC ({vocab.n_clusters} clusters)")
    return vocab


def _bic(vocab: Vocabulary, n: int) -> float:
    k = vocab.n_clusters
    counts = vocab.counts.astype(float)
    log_l = vocab.log_likelihood + float(np.sum(counts * np.log(counts / n)))
    return -2.0 * log_l + (3 * k - 1) * math.log(n)


def _check_windows(windows, s, d) -> np.ndarray:
    y = np.asarray(windows, dtype=float)
    if y.ndim != 3 or y.shape[1] != s or y.shape[0] < 1 or (d is not None and y.shape[2] != d):
        want = f"(N, {s}, {d if d is not None else 'd'})"
        raise ValueError(f"windows must have shape {want} with N >= 1, got {np.shape(windows)}")
    if not np.all(np.isfinite(y)):
        raise ValueError("windows contain NaN or infinite values")
    return y


def _hard_em(y, t, k, seed, max_iter, report, bounds=gp.THETA_BOUNDS) -> Vocabulary:
    """Hard EM from the k-means++ start, then split-merge moves while they raise J."""
    n = y.shape[0]
    requested = k
    grams = gp_posterior.window_grams(y)
    labels = _initial_labels(y, k, seed) if k > 1 else np.zeros(n, dtype=np.int64)
    value, labels, k, state, scores, reseeds, iterations, converged = _em_run(
        y, t, grams, labels, k, None, np.zeros(k, dtype=int), max_iter, report, 0, bounds)
    rng = np.random.default_rng([seed, 1])
    moves = 0
    for _ in range(MAX_SPLIT_MERGE_MOVES):
        proposal = _split_merge_proposal(y, t, labels, k, state, scores, rng, grow=k < requested)
        if proposal is None:
            break
        k_new = int(proposal[0].max()) + 1
        thetas = np.vstack([state.thetas, np.full((k_new - k, gp.THETA_SIZE), np.nan)])
        reseeds_new = np.concatenate([reseeds, np.zeros(k_new - k, dtype=int)])
        thetas[list(proposal[1])] = np.nan      # changed clusters start their θ afresh
        result = _em_run(y, t, grams, proposal[0], k_new, thetas, reseeds_new, max_iter, report,
                         iterations, bounds)
        iterations += result[6]
        if result[0] <= value + 1e-9 * abs(value):
            break
        value, labels, k, state, scores, reseeds, _, converged = result
        moves += 1
    return Vocabulary(
        t=t.copy(), labels=labels.astype(np.int64), thetas=state.thetas.copy(),
        counts=np.array([st.count for st in state.stats], dtype=np.int64),
        mean_windows=np.stack([st.mean_window for st in state.stats]),
        residual_ss=np.array([st.residual_ss for st in state.stats]),
        log_likelihood=float(np.sum(state.log_likelihoods)), iterations=iterations,
        converged=converged, requested_clusters=int(requested), split_merge_moves=moves)
