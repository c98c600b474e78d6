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
- **Small clusters**: a cluster with fewer than ``MIN_FIT_COUNT`` (3) windows does
  not fit its own θ (one or two windows say little about the noise); it takes the
  elementwise median θ of the clusters that do (or, if none does, the θ fitted on
  all windows as one cluster).  All fits are bounded (``gp.THETA_BOUNDS``).
- **Empty clusters** are re-seeded by splitting: the cluster holding the
  worst-explained window (lowest leave-one-out score under its own cluster, among
  clusters of ≥ 2) gives the worse-explained half of its members (own score below
  its median) to the empty cluster.  A merged pair of vocabularies splits this way
  along the seam even when their means agree and only their noise differs, where a
  Euclidean split would not.  A cluster index that empties again after
  ``MAX_RESEEDS`` (2) re-seeds is dropped, so a vocabulary may end with fewer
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

__all__ = ["Vocabulary", "fit_vocabulary", "DEFAULT_CANDIDATES", "MIN_FIT_COUNT", "MAX_RESEEDS",
           "kmeans_plus_plus", "SELECTION_PATIENCE"]

#: Candidate K for K selection (those above N // 3 are skipped).
DEFAULT_CANDIDATES: tuple[int, ...] = (2, 3, 4, 5, 6, 8, 10, 12, 16, 20, 24, 32)
#: Clusters smaller than this take the median θ of the others instead of their own fit.
MIN_FIT_COUNT = 3
#: How often one cluster index may be re-seeded before it is dropped when empty.
MAX_RESEEDS = 2
#: K selection stops once BIC has not improved for this many larger candidates.
SELECTION_PATIENCE = 2
#: At most this many accepted split-merge moves after the first hard-EM run.
MAX_SPLIT_MERGE_MOVES = 10
_SM_PAIRS = 6
_SM_SPLITS = 6
_KMEANS_RESTARTS = 10
_INIT_COMPONENTS = 64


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
                   min_energy_kept: float | None = None) -> Vocabulary:
    """Cluster ``windows (N,S,d)`` (standardised) on grid ``t (S,)`` into GP vocabularies.

    ``n_clusters``: K, or None to choose K by BIC over ``candidates`` (those ≤ N // 3,
    at least one; increasing, stopping once BIC stops improving); ``seed`` fixes the
    k-means++ initialisation (same seed, same result); ``max_iter`` caps the hard-EM
    iterations; ``progress(fraction, message)`` is called as the work advances.
    ``min_energy_kept``: after hard EM, split every cluster whose posterior-mean window
    keeps less than this fraction of its members' energy
    (:func:`.vocabulary_energy.enforce_energy_kept`; the dance vocabularies use
    ``MIN_ENERGY_KEPT``), so K may end above ``n_clusters``; None leaves hard EM's result.
    Returns a :class:`Vocabulary`.
    """
    with gp.single_threaded_blas():   # S×S work: one BLAS thread is faster
        vocab = _fit_vocabulary(windows, t, n_clusters, seed=seed, max_iter=max_iter,
                                candidates=candidates, progress=progress)
        if min_energy_kept is not None:
            vocab = _split_still_vocabularies(vocab, np.asarray(windows, dtype=float), min_energy_kept)
        return vocab


def _split_still_vocabularies(vocab: Vocabulary, y: np.ndarray, min_kept: float) -> Vocabulary:
    """``vocab`` with every cluster that keeps too little energy split (θ refitted)."""
    from .vocabulary_energy import enforce_energy_kept, shift_windows

    def fit_theta(members):
        stats = gp.GridStatistics.from_windows(members, vocab.t)
        return gp.fit_theta_grid(stats, starts=(_data_start(stats),)).theta

    labels, judged, shifts = enforce_energy_kept(y, vocab.t, vocab.labels, fit_theta, min_kept=min_kept)
    k = int(labels.max()) + 1
    # every cluster fits its own θ now, pairs and single windows too: a vocabulary of a
    # move is as smooth as its own mean, not as the median cluster (σ² stays bounded);
    # clusters of two or more keep the θ they were judged at, on their registered members
    state = _ClusterState(shift_windows(y, shifts), vocab.t, labels, k, judged, min_fit=1)
    return replace(
        vocab, labels=labels, thetas=state.thetas.copy(),
        counts=np.array([st.count for st in state.stats], dtype=np.int64),
        mean_windows=np.stack([st.mean_window for st in state.stats]),
        residual_ss=np.array([st.residual_ss for st in state.stats]),
        log_likelihood=float(np.sum(state.log_likelihoods)), energy_splits=k - vocab.n_clusters, shifts=shifts,
        _posteriors={})


def _fit_vocabulary(windows, t, n_clusters, *, seed, max_iter, candidates, progress) -> Vocabulary:
    t = np.asarray(t, dtype=float).reshape(-1)
    y = _check_windows(windows, t.shape[0], None)
    n = y.shape[0]
    report = progress if progress is not None else (lambda fraction, message: None)
    if n_clusters is not None:
        k = int(n_clusters)
        if not 1 <= k <= n:
            raise ValueError(f"n_clusters must be in 1..{n} (the number of windows), got {n_clusters}")
        vocab = _hard_em(y, t, k, seed, max_iter, lambda f, m: report(f, m))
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
        vocab = _hard_em(y, t, k, seed, max_iter, sub)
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


def kmeans_plus_plus(x, k: int, rng: np.random.Generator, *, n_iter: int = 50) -> tuple[np.ndarray, float]:
    """k-means++ seeding then Lloyd iterations on ``x (N,F)`` -> (labels (N,), inertia).

    Deterministic given ``rng``'s state; a cluster that empties takes the point
    farthest from its centre.
    """
    n = x.shape[0]
    sq = np.einsum("nf,nf->n", x, x)
    centres = np.empty((k, x.shape[1]))
    first = int(rng.integers(n))
    centres[0] = x[first]
    d2 = np.maximum(sq - 2 * x @ centres[0] + sq[first], 0.0)
    for j in range(1, k):
        total = float(d2.sum())
        idx = int(rng.choice(n, p=d2 / total)) if total > 0 else int(rng.integers(n))
        centres[j] = x[idx]
        d2 = np.minimum(d2, np.maximum(sq - 2 * x @ centres[j] + sq[idx], 0.0))
    labels = np.full(n, -1)
    for _ in range(n_iter):
        dist = sq[:, None] - 2 * x @ centres.T + np.einsum("kf,kf->k", centres, centres)[None]
        new = np.argmin(dist, axis=1)
        for j in range(k):
            if not np.any(new == j):   # empty: take the point worst served by its centre
                far = int(np.argmax(dist[np.arange(n), new]))
                new[far] = j
                dist[far] = -np.inf
        if np.array_equal(new, labels):
            break
        labels = new
        for j in range(k):
            centres[j] = x[labels == j].mean(axis=0)
    dist = sq[:, None] - 2 * x @ centres.T + np.einsum("kf,kf->k", centres, centres)[None]
    inertia = float(np.sum(np.maximum(dist[np.arange(n), labels], 0.0)))
    return labels, inertia


def _initial_labels(y, k, seed) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = _principal_coordinates(y.reshape(y.shape[0], -1), _INIT_COMPONENTS)
    best = None
    for _ in range(_KMEANS_RESTARTS):
        labels, inertia = kmeans_plus_plus(x, k, rng)
        if best is None or inertia < best[1]:
            best = (labels, inertia)
    return best[0]


def _data_start(stats: gp.GridStatistics) -> tuple[float, float, float]:
    """A start for θ from the data: σ² the within-cluster variance, lengthscale 0.2 bar,
    a² the mean square of the cluster's mean window."""
    s, d = stats.mean_window.shape
    var = stats.residual_ss / max(1, (stats.count - 1) * s * d)
    signal = float(np.mean(stats.mean_window ** 2))
    (lo, hi), _, (alo, ahi) = gp.THETA_BOUNDS
    return (float(np.clip(math.log(max(var, 1e-12)), lo, hi)), math.log(25.0),
            float(np.clip(math.log(max(signal, 1e-12)), alo, ahi)))


def _principal_coordinates(x, n_components: int) -> np.ndarray:
    """Coordinates of ``x (N,F)`` (centred) on its top principal directions -> (N, ≤ n_components).

    From the eigenvectors of the N×N Gram matrix (cheap when N ≪ F = S·d); keeping all
    min(N, F) components would preserve every pairwise distance exactly, the top ones
    keep the structure that k-means needs at a fraction of the cost.
    """
    xc = x - x.mean(axis=0)
    gram = xc @ xc.T
    w, u = np.linalg.eigh(gram)
    order = np.argsort(w)[::-1][:n_components]
    w = np.clip(w[order], 0.0, None)
    u = u[:, order]
    # fix each eigenvector's sign (largest entry positive) so the result is deterministic
    signs = np.sign(u[np.argmax(np.abs(u), axis=0), np.arange(u.shape[1])])
    signs[signs == 0] = 1.0
    return u * (signs * np.sqrt(w))[None]


class _ClusterState:
    """Statistics and θ of the clusters for one labelling."""

    def __init__(self, y, t, labels, k, previous_thetas=None, min_fit: int = MIN_FIT_COUNT):
        self.k = k
        self.stats = []
        fitted = np.full(k, False)
        self.thetas = np.zeros((k, gp.THETA_SIZE))
        self.log_likelihoods = np.zeros(k)
        for j in range(k):
            members = y[labels == j]
            self.stats.append(gp.GridStatistics.from_windows(members, t))
        for j in range(k):
            st = self.stats[j]
            if st.count >= min_fit:
                if previous_thetas is not None and np.all(np.isfinite(previous_thetas[j])):
                    start = tuple(previous_thetas[j])               # warm start in later iterations
                else:
                    start = _data_start(st)
                fit = gp.fit_theta_grid(st, starts=(start,))
                self.thetas[j] = fit.theta
                fitted[j] = True
        if np.any(fitted):
            pooled = np.median(self.thetas[fitted], axis=0)
        else:
            pooled = gp.fit_theta_grid(gp.GridStatistics.from_windows(y, t)).theta
        self.thetas[~fitted] = pooled
        for j in range(k):
            self.log_likelihoods[j] = gp.log_likelihood_grid(self.thetas[j], self.stats[j])

    def posteriors(self):
        return [gp_posterior.GridPosterior(st.t, st.mean_window, st.count, th) for st, th in zip(self.stats, self.thetas)]


def _scores(y, grams, labels, posteriors) -> np.ndarray:
    """(N,K) predictive log densities; each window's own cluster leave-one-out."""
    out = gp_posterior.log_predictive_many(posteriors, y, grams)
    for j, post in enumerate(posteriors):
        idx = np.flatnonzero(labels == j)
        if idx.size:
            out[idx, j] = post.log_predictive_loo(y[idx], grams[idx])
    return out


def _objective(state: _ClusterState, n: int) -> float:
    """J = Σ_k log p(Y_k | θ_k) + Σ_k M_k log(M_k / N): the classification log-likelihood
    that hard EM, the split-merge moves and BIC all use."""
    counts = np.array([st.count for st in state.stats], dtype=float)
    return float(np.sum(state.log_likelihoods) + np.sum(counts * np.log(counts / n)))


def _em_run(y, t, grams, labels, k, thetas, reseeds, max_iter, report, done):
    """Hard-EM iterations from ``labels`` until a fixed point, a repeated state or
    ``max_iter``.  Returns the state of highest objective J met on the way (hard EM
    with leave-one-out scoring is not guaranteed to increase J at every step):
    (J, labels, k, state, scores, reseeds, iterations, converged)."""
    n = y.shape[0]
    seen = {labels.tobytes()}
    best = None
    converged = False
    iterations = 0
    for it in range(max_iter):
        iterations = it + 1
        state = _ClusterState(y, t, labels, k, thetas)                          # (a)
        thetas = state.thetas.copy()
        scores = _scores(y, grams, labels, state.posteriors())                    # (b)
        value = _objective(state, n)
        if best is None or value > best[0]:
            best = (value, labels, k, state, scores, reseeds.copy())
        new = np.argmax(scores, axis=1)
        new, k, reseeds, thetas = _fill_empty(new, scores, k, reseeds, thetas)
        report(min(1.0, (done + iterations) / (2 * max_iter)),
               f"hard EM iteration {done + iterations}, {int(np.sum(new != labels))} windows moved")
        if np.array_equal(new, labels):
            converged = True
            break
        key = new.tobytes()
        labels = new
        if key in seen:        # a cycle of reassignments: stop
            break
        seen.add(key)
    else:
        state = _ClusterState(y, t, labels, k, thetas)
        value = _objective(state, n)
        if value > best[0]:
            best = (value, labels, k, state, _scores(y, grams, labels, state.posteriors()), reseeds.copy())
    return best + (iterations, converged)


def _hard_em(y, t, k, seed, max_iter, report) -> Vocabulary:
    """Hard EM from the k-means++ start, then split-merge moves while they raise J."""
    n = y.shape[0]
    requested = k
    grams = gp_posterior.window_grams(y)
    labels = _initial_labels(y, k, seed) if k > 1 else np.zeros(n, dtype=np.int64)
    value, labels, k, state, scores, reseeds, iterations, converged = _em_run(
        y, t, grams, labels, k, None, np.zeros(k, dtype=int), max_iter, report, 0)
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
                         iterations)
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


def _cluster_term(y, t, members, thetas, pooled) -> float:
    """One cluster's share of J at the best of the given θs (no fit: proposals are
    cheap lower bounds; the hard-EM run after a move fits θ and decides) or at the
    pooled θ when the cluster is small."""
    st = gp.GridStatistics.from_windows(y[members], t)
    if st.count < MIN_FIT_COUNT:
        thetas = (pooled,)
    ll = max(gp.log_likelihood_grid(th, st) for th in thetas)
    return ll + st.count * math.log(st.count / y.shape[0])


def _split_merge_proposal(y, t, labels, k, state, scores, rng, grow=False):
    """The best split-merge move for fixed K (after Ueda et al.'s SMEM, scored by J):
    merge the pair of clusters whose union loses least J, split another cluster the
    way that gains most.  Merge pairs are the ``_SM_PAIRS`` most similar by how well
    each explains the other's windows; splits are tried on the ``_SM_SPLITS`` clusters
    with the largest residual sums of squares, each by 2-means and by its
    worse-explained half.  Gains are evaluated at the parents' θ (a lower bound on
    the gain after refitting).  With ``grow`` (clusters were dropped below the K asked
    for) a pure split that gains J, adding cluster k, competes too.  Returns
    (labels, changed cluster indices) or None when no move gains J."""
    if k < (2 if grow else 3):
        return None
    n = y.shape[0]
    counts = np.bincount(labels, minlength=k)
    terms = state.log_likelihoods + counts * np.log(counts / n)
    fitted = counts >= MIN_FIT_COUNT
    pooled = np.median(state.thetas[fitted], axis=0) if np.any(fitted) else state.thetas[0]
    own = scores[np.arange(n), labels]
    # merges
    mean_score = np.stack([scores[labels == j].mean(axis=0) for j in range(k)])   # (K,K)
    affinity = mean_score - np.diag(mean_score)[:, None]
    affinity = affinity + affinity.T
    iu = np.triu_indices(k, 1)
    order = np.argsort(-affinity[iu], kind="stable")[:_SM_PAIRS]
    merges = []
    for o in order:
        a, b = int(iu[0][o]), int(iu[1][o])
        union = np.flatnonzero((labels == a) | (labels == b))
        gain = _cluster_term(y, t, union, (state.thetas[a], state.thetas[b]), pooled) - terms[a] - terms[b]
        merges.append((gain, a, b))
    # splits
    candidates = np.argsort(-np.array([st.residual_ss for st in state.stats]), kind="stable")
    splits = []
    for c in [int(j) for j in candidates if counts[j] >= 2 * MIN_FIT_COUNT][:_SM_SPLITS]:
        members = np.flatnonzero(labels == c)
        halves = []
        sub, _ = kmeans_plus_plus(_principal_coordinates(y[members].reshape(members.size, -1), 16), 2, rng)
        halves.append(sub == 1)
        halves.append(own[members] < np.median(own[members]))
        for half in halves:
            if 0 < half.sum() < members.size:
                gain = (_cluster_term(y, t, members[half], (state.thetas[c],), pooled)
                        + _cluster_term(y, t, members[~half], (state.thetas[c],), pooled) - terms[c])
                splits.append((gain, c, members[half]))
    best = None
    for gm, a, b in merges:
        for gs, c, part in splits:
            if c in (a, b):
                continue
            if best is None or gm + gs > best[0]:
                best = (gm + gs, a, b, c, part)
    if grow:                                    # a pure split adds cluster k
        for gs, c, part in splits:
            if best is None or gs > best[0]:
                best = (gs, None, k, c, part)
    if best is None or best[0] <= 1e-9 * abs(float(np.sum(terms))):
        return None
    _, a, b, c, part = best
    new = labels.copy()
    if a is not None:
        new[new == b] = a
    new[part] = b
    return new, tuple(j for j in (a, b, c) if j is not None)


def _fill_empty(labels, scores, k, reseeds, thetas):
    """Re-seed empty clusters by splitting the cluster of the worst-explained window;
    drop a cluster that empties after MAX_RESEEDS re-seeds.  Returns the new
    (labels, k, reseeds, thetas) with clusters renumbered 0..k-1 if any was dropped."""
    labels = labels.copy()
    counts = np.bincount(labels, minlength=k)
    keep = np.ones(k, dtype=bool)
    for j in np.flatnonzero(counts == 0):
        own = scores[np.arange(labels.size), labels]
        donors_ok = counts[labels] >= 2
        if reseeds[j] >= MAX_RESEEDS or not np.any(donors_ok):
            keep[j] = False
            continue
        worst = int(np.flatnonzero(donors_ok)[np.argmin(own[donors_ok])])
        donor = labels[worst]
        members = np.flatnonzero(labels == donor)
        # the worse-explained half of the donor (its own, leave-one-out scores) moves
        move = members[own[members] < np.median(own[members])]
        move = np.union1d(move, [worst])
        if move.size >= members.size:       # never empty the donor
            move = np.array([worst])
        labels[move] = j
        counts = np.bincount(labels, minlength=k)
        reseeds[j] += 1
        if thetas is not None:
            thetas[j] = np.nan             # its θ is refitted from the default starts
    if np.all(keep):
        return labels, k, reseeds, thetas
    remap = np.cumsum(keep) - 1
    labels = remap[labels]
    thetas = None if thetas is None else thetas[keep]
    return labels, int(keep.sum()), reseeds[keep], thetas
