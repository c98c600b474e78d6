# SPDX-License-Identifier: GPL-3.0-or-later
"""The HMM over dance vocabularies: counts, the mixture-GP music emission, Viterbi.

Hidden state: the dance vocabulary v of each bar's window (K states).  The
tables come from counts over the training dances' vocabulary labels (paper
§2.3.2, §2.4.1), each with additive (Laplace/Lidstone) smoothing:

- initial ``P(v)``: how often each vocabulary occurs over all training windows
  (the paper's "語彙の出現回数"; with a handful of dances the first windows
  alone would be a few counts);
- transition ``P(v_n | v_{n-1})``: consecutive windows within one dance;
- ``P(z | v)``: co-occurrence of the dance vocabulary v and the music cluster z
  on the same bar, counted only for dances that have audio.  Dances without
  audio add to the vocabularies and the transitions, not to ``P(z | v)``.

Music emission, eq. (11), in log space::

    log P(M_n | v) = logsumexp_z [ log P(M_n | z) + log P(z | v) ]

and eq. (13) is solved by :func:`viterbi` in log space.

Shapes: N windows (bars), K dance vocabularies, Kz music clusters.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

__all__ = [
    "SMOOTHING_INITIAL", "SMOOTHING_TRANSITION", "SMOOTHING_MUSIC",
    "HmmCounts", "HmmTables", "count_sequences", "tables_from_counts",
    "log_normalize_counts", "music_emission", "viterbi", "varied_viterbi", "balanced_speed_path",
    "sequence_log_probability",
]

#: Additive smoothing (pseudo-counts per cell).  Transitions and P(z|v) are
#: learnt from a few hundred bars spread over K×K (or K×Kz) cells, so a count
#: of 0 must not forbid a path outright; 0.1 keeps unseen cells about one tenth
#: as likely as a single observed count, so observed structure still dominates.
SMOOTHING_INITIAL = 1.0
SMOOTHING_TRANSITION = 0.1
SMOOTHING_MUSIC = 0.1


@dataclass(frozen=True)
class HmmCounts:
    """Raw counts the tables are made from.

    Attributes:
        occurrence: (K,) windows labelled v, over all dances.
        transition: (K, K) ``[a, b]`` = times window v=a is followed by v=b in one dance.
        cooccurrence: (K, Kz) ``[v, z]`` = bars of dances with audio labelled v and z.
    """

    occurrence: np.ndarray
    transition: np.ndarray
    cooccurrence: np.ndarray


@dataclass(frozen=True)
class HmmTables:
    """Log probabilities of the HMM.

    Attributes:
        log_initial: (K,) log P(v_1).
        log_transition: (K, K) ``[a, b]`` = log P(v_n = b | v_{n-1} = a); rows sum to 1.
        log_music_given_vocab: (K, Kz) ``[v, z]`` = log P(z | v); rows sum to 1.
    """

    log_initial: np.ndarray
    log_transition: np.ndarray
    log_music_given_vocab: np.ndarray

    @property
    def num_states(self) -> int:
        return int(self.log_initial.shape[0])


def count_sequences(vocab_sequences: Sequence[np.ndarray],
                    music_sequences: Sequence[np.ndarray | None],
                    n_vocab: int, n_music: int) -> HmmCounts:
    """Count occurrences, transitions and co-occurrences over training dances.

    Args:
        vocab_sequences: per dance, (N_i,) int vocabulary labels of consecutive bars.
        music_sequences: per dance, (N_i,) int music-cluster labels of the same
            bars, or None for a dance without audio (it adds no co-occurrences).
            A label < 0 marks a bar without usable music (not counted).
        n_vocab: K.  n_music: Kz (≥ 1).

    Returns:
        :class:`HmmCounts` (float64 arrays).
    """
    if len(vocab_sequences) != len(music_sequences):
        raise ValueError("one music sequence (or None) per vocabulary sequence is needed")
    occurrence = np.zeros(n_vocab)
    transition = np.zeros((n_vocab, n_vocab))
    cooccurrence = np.zeros((n_vocab, n_music))
    for v, z in zip(vocab_sequences, music_sequences):
        v = np.asarray(v, dtype=np.int64)
        if v.ndim != 1 or (v.size and (v.min() < 0 or v.max() >= n_vocab)):
            raise ValueError(f"vocabulary labels must be (N,) in [0, {n_vocab})")
        np.add.at(occurrence, v, 1.0)
        if v.size > 1:
            np.add.at(transition, (v[:-1], v[1:]), 1.0)
        if z is not None:
            z = np.asarray(z, dtype=np.int64)
            if z.shape != v.shape:
                raise ValueError("music labels must have the shape of the vocabulary labels")
            ok = z >= 0
            if np.any(z[ok] >= n_music):
                raise ValueError(f"music labels must be in [0, {n_music})")
            np.add.at(cooccurrence, (v[ok], z[ok]), 1.0)
    return HmmCounts(occurrence, transition, cooccurrence)


def log_normalize_counts(counts: np.ndarray, smoothing: float) -> np.ndarray:
    """log((counts + smoothing) / row sum) along the last axis; ``smoothing`` > 0.

    Args:
        counts: (..., K) non-negative counts.

    Returns:
        (..., K) log probabilities whose exponentials sum to 1 along the last axis.
    """
    if not smoothing > 0:
        raise ValueError("additive smoothing must be positive")
    c = np.asarray(counts, dtype=float) + smoothing
    return np.log(c) - np.log(c.sum(axis=-1, keepdims=True))


def tables_from_counts(counts: HmmCounts, *, initial_smoothing: float = SMOOTHING_INITIAL,
                       transition_smoothing: float = SMOOTHING_TRANSITION,
                       music_smoothing: float = SMOOTHING_MUSIC) -> HmmTables:
    """Smoothed log-probability tables from counts (see the module docstring)."""
    return HmmTables(
        log_initial=log_normalize_counts(counts.occurrence, initial_smoothing),
        log_transition=log_normalize_counts(counts.transition, transition_smoothing),
        log_music_given_vocab=log_normalize_counts(counts.cooccurrence, music_smoothing),
    )


def music_emission(log_music_likelihood: np.ndarray, log_music_given_vocab: np.ndarray) -> np.ndarray:
    """Eq. (11) in log space: log P(M_n | v) = logsumexp_z log P(M_n|z) + log P(z|v).

    Args:
        log_music_likelihood: (N, Kz) log P(M_n | z) (GP predictive densities).
        log_music_given_vocab: (K, Kz) log P(z | v).

    Returns:
        (N, K) log emission.
    """
    a = np.asarray(log_music_likelihood, dtype=float)[:, None, :] + \
        np.asarray(log_music_given_vocab, dtype=float)[None, :, :]
    peak = np.max(a, axis=-1, keepdims=True)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    with np.errstate(divide="ignore"):
        return np.log(np.sum(np.exp(a - peak), axis=-1)) + peak[..., 0]


def viterbi(log_initial: np.ndarray, log_transition: np.ndarray,
            log_emission: np.ndarray) -> tuple[np.ndarray, float]:
    """The most likely state sequence, eq. (13), in log space.

    argmax over v_1..v_N of log P(v_1) + Σ_{n>1} log P(v_n|v_{n-1}) + Σ_n log P(M_n|v_n).
    Ties go to the lowest state index (deterministic).

    Args:
        log_initial: (K,).  log_transition: (K, K) ``[from, to]``.
        log_emission: (N, K), N ≥ 1.

    Returns:
        path (N,) int64, and its log probability.
    """
    log_initial = np.asarray(log_initial, dtype=float)
    log_transition = np.asarray(log_transition, dtype=float)
    log_emission = np.asarray(log_emission, dtype=float)
    N, K = log_emission.shape
    if N == 0:
        return np.zeros(0, dtype=np.int64), 0.0
    if log_initial.shape != (K,) or log_transition.shape != (K, K):
        raise ValueError(f"tables must be ({K},) and ({K}, {K})")
    back = np.zeros((N, K), dtype=np.int64)
    score = log_initial + log_emission[0]
    for n in range(1, N):
        cand = score[:, None] + log_transition          # (from, to)
        back[n] = np.argmax(cand, axis=0)
        score = cand[back[n], np.arange(K)] + log_emission[n]
    path = np.empty(N, dtype=np.int64)
    path[-1] = int(np.argmax(score))
    for n in range(N - 1, 0, -1):
        path[n - 1] = back[n, path[n]]
    return path, float(score[path[-1]])


def varied_viterbi(log_initial: np.ndarray, log_transition: np.ndarray, log_emission: np.ndarray, *,
                   no_repeat: int = 8, repeat_cost: float = 4.0, horizon: int = 4,
                   allowed: np.ndarray | None = None, copy_of: np.ndarray | None = None,
                   groups: np.ndarray | None = None, contrast_cost: float = 0.0,
                   recall: np.ndarray | None = None, state_distance: np.ndarray | None = None,
                   recall_cost: float = 0.0, copy_bonus: float = 0.0,
                   prior_scale: np.ndarray | None = None) -> np.ndarray:
    """The most likely state sequence with a cost on recurring states, by receding-horizon Viterbi.

    Plain Viterbi (:func:`viterbi`) returns the single most probable path, and when
    the emissions hardly tell bars apart (a song unlike the training music) that
    path is the chain's most probable cycle: a vocabulary that repeats itself, or a
    few that follow each other, over and over.  Here a state that the path used in
    the last ``no_repeat`` bars costs ``repeat_cost`` nats more.  Bar n takes the
    first state of the best path from bar n − 1's state over bars n .. n + H − 1
    (H = ``horizon``) with the states of bars n − ``no_repeat`` .. n − 1 penalised,
    plus, from bar n + H − 1 on, the best unpenalised continuation to the song's end
    (one backward Viterbi pass gives it for every bar and state).  Evidence stronger
    than the cost (music that asks for the same move again) still repeats a state.
    ``no_repeat`` = 0 gives :func:`viterbi`'s path.

    The song's structure, when given:

    * ``copy_of (N,)``: bar n with ``copy_of[n]`` = m ≥ 0 (m < n) repeats bar m's music: bar m's
      state gains ``copy_bonus`` nats there (the same move; the bars before it know it within
      their horizon and lead into it), and neither the recurring-state cost nor the contrast
      applies to it (they apply to new music).
    * ``groups (N,)``: a group per bar (a section's letter); a state the path used in a bar
      of another group costs ``contrast_cost`` more (contrasting sections, different moves).
    * ``recall (N, N)`` ≥ 0: ``[n, m]`` how much bar n's music repeats the earlier bar m's; with
      ``state_distance (K, K)`` (how different two states' moves are, about 1 for typical
      pairs), a state at bar n costs ``recall_cost`` × its recall-weighted mean distance to the
      states of the bars it recalls: similar music, similar moves (the recurring-state cost still
      applies, so a recalled move is a relative of the earlier one, not a copy).
    * ``prior_scale (K,)`` in [0, 1] (default 1) scales the copy bonus, the contrast and the recall
      costs per state (a state the emission knows well from paired music is not pushed by the
      structure).

    With none of them, the path is the one above.

    Args:
        log_initial: (K,).  log_transition: (K, K) ``[from, to]``.  log_emission: (N, K).
        allowed: (K,) bool, the states the path may use (default all; at least one).

    Returns:
        path (N,) int64.  Deterministic (ties go to the lowest state index).
    """
    log_emission = np.asarray(log_emission, dtype=float)
    n_bars, k = log_emission.shape
    allowed = np.ones(k, dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool)
    if allowed.shape != (k,) or not np.any(allowed):
        raise ValueError(f"allowed must be ({k},) with at least one state")
    copy_of = np.full(n_bars, -1, dtype=np.int64) if copy_of is None else np.asarray(copy_of, dtype=np.int64)
    if copy_of.shape != (n_bars,) or np.any(copy_of >= np.arange(n_bars)):
        raise ValueError(f"copy_of must be ({n_bars},) with each copy of an earlier bar (or -1)")
    states = np.flatnonzero(allowed)              # decode over the allowed states only
    log_initial = np.asarray(log_initial, dtype=float)[states]
    log_transition = np.asarray(log_transition, dtype=float)[np.ix_(states, states)]
    emission = log_emission[:, states]
    k = states.size
    to_go = np.zeros((n_bars, k))                 # best continuation after bar n from each state
    for n in range(n_bars - 2, -1, -1):
        to_go[n] = np.max(log_transition + (emission[n + 1] + to_go[n + 1])[None, :], axis=1)
    scale = np.ones(k) if prior_scale is None else np.asarray(prior_scale, dtype=float)[states]
    if recall is not None and recall_cost:
        recall = np.asarray(recall, dtype=float)
        distance = np.asarray(state_distance, dtype=float)[np.ix_(states, states)] * scale[:, None]
    else:
        recall = None
    used_by_group: dict = {}                      # group -> set of states its bars used
    path = np.empty(n_bars, dtype=np.int64)
    cols = np.arange(k)
    for n in range(n_bars):
        span = min(horizon, n_bars - n)
        e = emission[n:n + span].copy()
        recent = np.unique(path[max(0, n - no_repeat):n]) if no_repeat > 0 and n > 0 else np.zeros(0, int)
        for h in range(span):
            exempt = []                           # states this bar may take again without the recurring cost
            if recall is not None and n > 0:
                w = recall[n + h, :n]
                m = np.flatnonzero(w > 0)
                if m.size:
                    e[h] -= recall_cost * (distance[:, path[m]] @ w[m]) / w[m].sum()
            source = copy_of[n + h]
            if 0 <= source < n:                   # repeated music: the move of its first occurrence
                v = path[source]
                e[h, v] += copy_bonus * scale[v]
                exempt.append(int(v))
            if groups is not None and contrast_cost:
                other = [st for g, used in used_by_group.items() if g != groups[n + h] for st in used]
                if other:
                    other = np.setdiff1d(np.unique(other), exempt)
                    e[h, other] -= contrast_cost * scale[other]
            e[h, np.setdiff1d(recent, exempt)] -= repeat_cost
        score = (log_initial if n == 0 else log_transition[path[n - 1]]) + e[0]
        first = cols
        for h in range(1, e.shape[0]):
            cand = score[:, None] + log_transition
            best = np.argmax(cand, axis=0)
            score = cand[best, cols] + e[h]
            first = first[best]
        path[n] = first[int(np.argmax(score + to_go[n + e.shape[0] - 1]))]
        if groups is not None:
            used_by_group.setdefault(groups[n], set()).add(int(path[n]))
    return states[path]


def balanced_speed_path(decode, log_speed: np.ndarray, target_log_speed: float, tolerance: float, *,
                        max_tilt: float = 20.0, iterations: int = 12) -> tuple[np.ndarray, float]:
    """A decoded path whose mean speed lies within ``tolerance`` of the target, by tilting.

    ``decode(tilt (N, K)) -> path (N,)`` decodes with ``tilt`` added to the emission;
    ``log_speed (N, K)`` is the log speed (units / s) each state would move at in each
    bar.  The tilt is μ · log_speed: μ > 0 favours livelier states, μ < 0 calmer ones.
    With μ = 0 the decoder's own path is kept when its mean speed (the mean of the
    chosen states' speeds) is within ``tolerance`` (in log) of ``exp(target_log_speed)``;
    otherwise μ is found by bisection to bring it to the nearer edge of that band, so
    the dance as a whole moves like real dances while each bar still follows the music.

    Returns:
        (path (N,), μ).
    """
    log_speed = np.asarray(log_speed, dtype=float)
    rows = np.arange(log_speed.shape[0])

    def off_target(path) -> float:          # log of the path's mean speed minus the target
        return float(np.log(np.mean(np.exp(log_speed[rows, path])))) - target_log_speed

    path = decode(np.zeros_like(log_speed))
    error = off_target(path)
    if abs(error) <= tolerance or log_speed.shape[0] == 0:
        return path, 0.0
    goal = np.sign(error) * tolerance                  # the nearer edge of the band
    lo, hi = (-max_tilt, 0.0) if error > 0 else (0.0, max_tilt)
    best = (abs(error) - tolerance, path, 0.0)         # (distance outside the band, path, μ)
    for _ in range(iterations):
        mu = 0.5 * (lo + hi)
        candidate = decode(mu * log_speed)
        err = off_target(candidate)
        outside = max(abs(err) - tolerance, 0.0)
        if outside < best[0] or (outside == 0.0 and abs(mu) < abs(best[2])):
            best = (outside, candidate, mu)
        if err > goal:
            hi = mu
        else:
            lo = mu
    return best[1], best[2]


def sequence_log_probability(path: Iterable[int], log_initial: np.ndarray,
                             log_transition: np.ndarray, log_emission: np.ndarray) -> float:
    """log P of one state sequence (N,) under the tables (for checks and tests)."""
    path = np.asarray(list(path), dtype=np.int64)
    total = log_initial[path[0]] + log_emission[0, path[0]]
    if path.size > 1:
        total += np.sum(log_transition[path[:-1], path[1:]]) + \
            np.sum(log_emission[np.arange(1, path.size), path[1:]])
    return float(total)
