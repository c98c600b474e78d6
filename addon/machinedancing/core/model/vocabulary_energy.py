# SPDX-License-Identifier: GPL-3.0-or-later
"""Vocabularies that are moves: split any cluster whose mean window does not move.

A vocabulary generates its GP posterior mean window.  When its members do not
dance the same move, their motions cancel in the mean (two unrelated windows
keep about half of their energy, M of them about 1/M: see :mod:`.energy`) and the
vocabulary generates a near-still pose however much its members moved.  Hard EM
cannot see this: its predictive densities reward being near a cluster's mean,
and a mean of different moves is near many windows.

:func:`enforce_energy_kept` therefore splits, after hard EM, every cluster whose
posterior-mean window keeps less than ``min_kept`` of its members' mean energy,
until none does.  A split cuts the cluster in two by its members' *motion* (the
steps between grid samples, so the pose a move stands in does not matter): a
2-means on the stepped windows seeded by the two members whose motions agree
least.  A window whose motion agrees with no other member's ends up alone: a
vocabulary of one, which generation never uses (its mean would be a copy of it;
see ``model``), rather than a still mean shared by many.

The splits are greedy, and in dances that rarely repeat a move they leave most
windows alone: the WAVEFILE time split of the report (30 windows) ended with two
vocabularies generation could use, and danced one of them for all 16 bars.  So
:func:`pair_single_windows` then pairs windows left alone whose motions agree,
wherever the pair's posterior-mean window keeps ``min_kept`` of their energy (the
same rule as every other vocabulary).

Members that dance the same move a little early or late still cancel each
other's accents: a move with three accents per bar danced 1/16 bar off keeps
only about 60 % of its energy in the plain mean.  So a cluster's members are
first **registered in time** (:func:`register_members`): each is shifted by a
whole number of grid samples, at most :data:`MAX_SHIFT_SAMPLES` (1/16 bar), to
the shift that best matches the others' mean, the shifts centred on zero.  The
vocabulary's GP is fitted to the registered windows; generation plays it on the
song's own beats (the mean shift, zero).

Shapes: N windows, S grid samples, d dims, K clusters, M members.
"""
from __future__ import annotations

import numpy as np

from . import gp, gp_posterior
from .energy import window_energy

__all__ = ["MIN_ENERGY_KEPT", "MAX_SHIFT_SAMPLES", "MAX_PAIR_TRIES", "shift_windows", "register_members",
           "posterior_energy_kept", "judge_cluster", "mean_energy_kept", "plain_pair_kept", "split_by_motion",
           "enforce_energy_kept", "pair_single_windows"]

#: Every vocabulary of two or more windows keeps at least this fraction of its
#: members' mean energy in its posterior-mean window.  Two windows whose motions are
#: unrelated keep about half; two windows of *different dances*, registered, keep more
#: than 0.55 in only 5 % of pairs (0.551, ``training/energy_bound_probe.py``), so a
#: vocabulary that keeps 0.55 agrees more than chance does (0.5 until 2026-12-18).
MIN_ENERGY_KEPT = 0.55
_LLOYD_STEPS = 10
#: Largest time shift of a member in registration, in grid samples (2 × 1/32 bar).
MAX_SHIFT_SAMPLES = 2
_REGISTRATION_ROUNDS = 3
#: A window left alone is tried with at most this many partners (its best by the plain mean).
MAX_PAIR_TRIES = 3


def shift_windows(windows, shifts) -> np.ndarray:
    """``windows (M,S,d)`` played ``shifts (M,)`` grid samples later (int; the edge sample is
    held where a shift runs past the window): out[m, s] = windows[m, clip(s − shift_m)]."""
    w = np.asarray(windows, dtype=float)
    shifts = np.asarray(shifts, dtype=np.int64).reshape(-1)
    s = w.shape[1]
    index = np.clip(np.arange(s)[None, :] - shifts[:, None], 0, s - 1)          # (M, S)
    return np.take_along_axis(w, index[:, :, None], axis=1)


def register_members(members, *, max_shift: int = MAX_SHIFT_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """Align ``members (M,S,d)`` in time: (registered (M,S,d), shifts (M,) int samples).

    Each round, every member takes the shift in −max_shift..max_shift that brings it
    closest (squared distance over the samples no shift runs past) to the mean of the
    others as registered so far; the shifts are then centred (their median subtracted,
    so the vocabulary stays on the beat).  One member, or ``max_shift`` 0: unchanged.
    """
    y = np.asarray(members, dtype=float)
    m, s, _ = y.shape
    shifts = np.zeros(m, dtype=np.int64)
    if m < 2 or max_shift <= 0:
        return y.copy(), shifts
    inner = slice(max_shift, s - max_shift)
    candidates = np.arange(-max_shift, max_shift + 1)
    # every member at every candidate shift: (C, M, S, d)
    moved = np.stack([shift_windows(y, np.full(m, c)) for c in candidates])
    for _ in range(_REGISTRATION_ROUNDS):
        current = moved[shifts + max_shift, np.arange(m)]                          # (M, S, d)
        total = current.sum(axis=0)
        others = (total[None] - current) / (m - 1)                                 # (M, S, d)
        cost = np.sum((moved[:, :, inner] - others[None, :, inner]) ** 2, axis=(2, 3))   # (C, M)
        new = candidates[np.argmin(cost, axis=0)]
        new = np.clip(new - int(np.round(np.median(new))), -max_shift, max_shift)
        if np.array_equal(new, shifts):
            break
        shifts = new
    return moved[shifts + max_shift, np.arange(m)], shifts


def posterior_energy_kept(members, t, theta, *, danced=None) -> float:
    """Energy of the posterior-mean window of ``members (M,S,d)`` at θ over the mean energy of
    ``danced (M,S,d)`` (default the members themselves): the windows as danced, before
    registration shifted them (a shift holds an edge sample, which does not move)."""
    post = gp_posterior.GridPosterior.from_windows(members, t, theta)
    reference = members if danced is None else danced
    return float(window_energy(post.mean_window_posterior()) / max(float(np.mean(window_energy(reference))), 1e-12))


def judge_cluster(members, t, fit_theta) -> tuple[np.ndarray, np.ndarray, float]:
    """How a cluster of ``members (M,S,d)`` (M ≥ 2, as danced) is judged: registered
    (:func:`register_members`), θ fitted to the registered members (``fit_theta``), and the
    energy its posterior-mean window keeps of theirs as danced -> (shifts (M,), θ, kept)."""
    registered, shifts = register_members(members)
    theta = np.asarray(fit_theta(registered), dtype=float)
    return shifts, theta, posterior_energy_kept(registered, t, theta, danced=members)


def mean_energy_kept(members) -> float:
    """Energy of the mean of ``members (M,S,d)`` over their mean energy (1 for one member).

    The posterior mean of f is this mean shrunk by at most σ²/M (``gp.DANCE_NOISE_VAR_MAX``) and
    smoothed at the cluster's own lengthscale, which the θ refitted after a split sets.
    """
    members = np.asarray(members, dtype=float)
    return float(window_energy(members.mean(axis=0)) / max(float(np.mean(window_energy(members))), 1e-12))


def plain_pair_kept(steps, other=None) -> np.ndarray:
    """What the plain mean of each pair of windows keeps of their energy, from their flattened
    steps Δ ``steps (N, F)``: (N, N) 0.5 + ⟨Δ_i, Δ'_j⟩ / (|Δ_i|² + |Δ_j|²), Δ' = ``other (N, F)``
    (the same windows' steps played otherwise, e.g. shifted; default ``steps``: the exact
    figure, how far two motions agree)."""
    gram = steps @ steps.T
    energy = np.diag(gram)
    cross = gram if other is None else steps @ other.T
    return 0.5 + cross / np.maximum(energy[:, None] + energy[None, :], 1e-12)


def split_by_motion(members) -> np.ndarray:
    """Cut ``members (M,S,d)`` (M ≥ 2) in two by motion -> (M,) bool (True: the second part).

    2-means on the flattened steps Δ (M, (S−1)·d), seeded by the pair with the least
    inner product of steps (the two motions that agree least); both parts non-empty.
    """
    m = members.shape[0]
    steps = np.diff(np.asarray(members, dtype=float), axis=1).reshape(m, -1)
    gram = steps @ steps.T
    a, b = np.unravel_index(int(np.argmin(gram + np.diag(np.full(m, np.inf)))), gram.shape)
    centre_a, centre_b = steps[a].copy(), steps[b].copy()
    side = np.zeros(m, dtype=bool)
    for _ in range(_LLOYD_STEPS):
        new = (steps @ centre_b - 0.5 * centre_b @ centre_b) > (steps @ centre_a - 0.5 * centre_a @ centre_a)
        new[a], new[b] = False, True
        if np.array_equal(new, side):
            break
        side = new
        centre_a, centre_b = steps[~side].mean(axis=0), steps[side].mean(axis=0)
    return side


def enforce_energy_kept(windows, t, labels, fit_theta, *, min_kept: float = MIN_ENERGY_KEPT):
    """Register every cluster's members and split clusters until the posterior-mean
    window of every cluster of ≥ 2 (fitted to the registered members) keeps ``min_kept``
    of its members' mean energy as danced (:func:`register_members`,
    :func:`posterior_energy_kept`).

    Args:
        windows: (N, S, d) standardised windows.
        t: (S,) the grid.
        labels: (N,) cluster of each window, 0..K-1, every cluster non-empty.
        fit_theta: ``members (M,S,d) -> θ`` the hyperparameters a cluster of these
            members gets (each part of a split is judged at its own θ).

    Returns:
        (labels (N,), thetas (K', 3), shifts (N,)): the new labels 0..K'-1 (old clusters
        keep their index, new ones are appended), the θ every cluster of ≥ 2 was judged at
        (NaN rows for clusters of one, which are not judged) and every window's shift in
        its cluster's registration (grid samples, :func:`shift_windows`).
    """
    y = np.asarray(windows, dtype=float)
    labels = np.asarray(labels, dtype=np.int64).copy()
    shifts = np.zeros(labels.size, dtype=np.int64)
    k0 = int(labels.max()) + 1
    thetas: list = [None] * k0
    queue = list(range(k0))
    while queue:
        k = queue.pop()
        idx = np.flatnonzero(labels == k)
        shifts[idx] = 0
        if idx.size < 2:
            continue
        shifts[idx], thetas[k], kept = judge_cluster(y[idx], t, fit_theta)
        if kept >= min_kept:
            continue
        side = split_by_motion(y[idx])
        labels[idx[side]] = len(thetas)
        thetas.append(None)
        queue.extend([k, len(thetas) - 1])
    out = np.full((len(thetas), gp.THETA_SIZE), np.nan)
    for k, th in enumerate(thetas):
        if th is not None:
            out[k] = th
    return labels, out, shifts


def pair_single_windows(windows, t, labels, thetas, shifts, fit_theta, *, min_kept: float = MIN_ENERGY_KEPT):
    """Pair windows left alone by the splits, where the pair keeps ``min_kept`` of their energy.

    Candidate pairs of single windows are taken in decreasing order of the energy their
    plain mean keeps (:func:`plain_pair_kept`: how far their motions agree); a pair whose members are both still alone is registered, fitted
    (``fit_theta``) and kept as a vocabulary when its posterior-mean window keeps
    ``min_kept`` of their energy as danced (:func:`posterior_energy_kept`).  Each window
    is tried with at most :data:`MAX_PAIR_TRIES` partners, which bounds the θ fits (the
    bundled data: 271 fits, about 2 s).

    Args / returns as :func:`enforce_energy_kept` (``labels (N,)``, ``thetas (K, 3)``,
    ``shifts (N,)`` in, the same out, the clusters left renumbered 0..K'-1 in order).
    """
    y = np.asarray(windows, dtype=float)
    labels = np.asarray(labels, dtype=np.int64).copy()
    shifts = np.asarray(shifts, dtype=np.int64).copy()
    thetas = np.asarray(thetas, dtype=float).copy()
    counts = np.bincount(labels, minlength=thetas.shape[0])
    single = np.flatnonzero(counts[labels] == 1)
    if single.size >= 2:
        kept = plain_pair_kept(np.diff(y[single], axis=1).reshape(single.size, -1))
        iu = np.triu_indices(single.size, 1)
        order = np.argsort(-kept[iu], kind="stable")
        alone = np.ones(single.size, dtype=bool)
        tries = np.zeros(single.size, dtype=np.int64)
        for a, b in zip(iu[0][order], iu[1][order]):
            if kept[a, b] < min_kept:
                break
            if not (alone[a] and alone[b]) or max(tries[a], tries[b]) >= MAX_PAIR_TRIES:
                continue
            tries[[a, b]] += 1
            pair = single[[a, b]]
            pair_shifts, theta, pair_kept = judge_cluster(y[pair], t, fit_theta)
            if pair_kept < min_kept:
                continue
            alone[a] = alone[b] = False
            thetas[labels[pair[0]]] = theta
            labels[pair[1]] = labels[pair[0]]
            shifts[pair] = pair_shifts
    used = np.unique(labels)
    new = np.full(thetas.shape[0], -1, dtype=np.int64)
    new[used] = np.arange(used.size)
    return new[labels], thetas[used], shifts

