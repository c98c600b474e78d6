# SPDX-License-Identifier: GPL-3.0-or-later
"""The steps of hard EM over GP vocabularies (:mod:`.vocabulary` runs them and describes why):
k-means++ initialisation on principal coordinates, leave-one-out scoring, one EM run with
re-seeding of empty clusters, and split-merge proposals.

Shapes: N windows, S grid samples, d dims, K clusters.
"""
from __future__ import annotations

import math

import numpy as np

from . import gp, gp_posterior

__all__ = ["MIN_FIT_COUNT", "MAX_RESEEDS", "kmeans_plus_plus"]


#: Clusters smaller than this take the median θ of the others instead of their own fit.
MIN_FIT_COUNT = 3


#: How often one cluster index may be re-seeded before it is dropped when empty.
MAX_RESEEDS = 2


_SM_PAIRS = 6


_SM_SPLITS = 6


_KMEANS_RESTARTS = 10


_INIT_COMPONENTS = 64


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


def _data_start(stats: gp.GridStatistics, bounds=gp.THETA_BOUNDS) -> tuple[float, float, float]:
    """A start for θ from the data: σ² the within-cluster variance, lengthscale 0.2 bar,
    a² the mean square of the cluster's mean window."""
    s, d = stats.mean_window.shape
    var = stats.residual_ss / max(1, (stats.count - 1) * s * d)
    signal = float(np.mean(stats.mean_window ** 2))
    (lo, hi), _, (alo, ahi) = bounds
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

    def __init__(self, y, t, labels, k, previous_thetas=None, min_fit: int = MIN_FIT_COUNT,
                 bounds=gp.THETA_BOUNDS):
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
                    start = _data_start(st, bounds)
                fit = gp.fit_theta_grid(st, starts=(start,), bounds=bounds)
                self.thetas[j] = fit.theta
                fitted[j] = True
        if np.any(fitted):
            pooled = np.median(self.thetas[fitted], axis=0)
        else:
            pooled = gp.fit_theta_grid(gp.GridStatistics.from_windows(y, t), bounds=bounds).theta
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


def _em_run(y, t, grams, labels, k, thetas, reseeds, max_iter, report, done, bounds=gp.THETA_BOUNDS):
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
        state = _ClusterState(y, t, labels, k, thetas, bounds=bounds)           # (a)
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
        state = _ClusterState(y, t, labels, k, thetas, bounds=bounds)
        value = _objective(state, n)
        if value > best[0]:
            best = (value, labels, k, state, _scores(y, grams, labels, state.posteriors()), reseeds.copy())
    return best + (iterations, converged)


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
