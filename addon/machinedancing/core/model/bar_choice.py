# SPDX-License-Identifier: GPL-3.0-or-later
"""Choosing the moves of a few bars again, the bars around them fixed: redo and ranked candidates.

* :func:`redo_path`: the best vocabulary sequence for bars ``lo .. hi`` (indices into the song's
  bars) given the fixed bars before and after them: ``hmm.varied_viterbi`` over the range and its two
  neighbours, the neighbours forced to their vocabularies, the vocabularies the range had in
  ``excluded`` sequences (its earlier tries) forbidden bar by bar, and a vocabulary the song uses
  within ``no_repeat_bars`` bars around the range costing ``repeat_cost`` (as in generation).
  Locked bars inside the range keep theirs (they split the range into runs).
* :func:`ranked_candidates`: for one bar, every vocabulary generation may use, ranked by the
  model's fit there: the music emission plus the transitions from the bar before and to the bar after.

Shapes: N bars, K vocabularies; ``emission (N, K)`` the log music emission of every bar
(``Model.music_emissions``), ``path (N,)`` the current vocabularies.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..runs import true_runs
from . import hmm

__all__ = ["FORBIDDEN", "Candidate", "redo_path", "ranked_candidates"]

#: The log score of a vocabulary a bar may not take (fixed neighbours, earlier tries).
FORBIDDEN = -1e9


@dataclass(frozen=True)
class Candidate:
    """A vocabulary for one bar: ``total`` = ``emission`` + ``from_previous`` + ``to_next`` (nats)."""

    vocab: int
    total: float
    emission: float
    from_previous: float
    to_next: float




def redo_path(model, emission: np.ndarray, path: np.ndarray, lo: int, hi: int, *, locked=None,
              excluded=()) -> np.ndarray:
    """(N,) ``path`` with the unlocked bars of ``lo .. hi`` chosen again (module doc).

    ``excluded``: sequences (hi − lo + 1,) the range had before (the current one is always excluded);
    a bar left with no vocabulary is excluded only its current one.
    """
    tables = model.tables
    emission = np.asarray(emission, dtype=float)
    path = np.asarray(path, dtype=np.int64)
    n_bars, k = emission.shape
    allowed = model.generated_vocabularies
    locked = np.zeros(n_bars, dtype=bool) if locked is None else np.asarray(locked, dtype=bool)
    free = np.zeros(n_bars, dtype=bool)
    free[lo:hi + 1] = True
    free &= ~locked
    banned = np.zeros((hi - lo + 1, k), dtype=bool)
    for seq in list(excluded) + [path[lo:hi + 1]]:
        banned[np.arange(hi - lo + 1), np.asarray(seq, dtype=np.int64)] = True
    empty = ~np.any(allowed[None, :] & ~banned, axis=1)
    banned[empty] = False
    banned[empty, path[lo:hi + 1][empty]] = True
    out = path.copy()
    starts, stops = true_runs(free)
    for r0, r1 in zip(starts.tolist(), (stops - 1).tolist()):
        s0, s1 = max(r0 - 1, 0), min(r1 + 1, n_bars - 1)
        e = emission[s0:s1 + 1].copy()
        inner = slice(r0 - s0, r1 - s0 + 1)
        e[inner][banned[r0 - lo:r1 - lo + 1]] = FORBIDDEN
        near = np.r_[out[max(0, r0 - model.no_repeat_bars):r0], out[r1 + 1:r1 + 1 + model.no_repeat_bars]]
        near = np.unique(near)
        e[inner, near] -= model.repeat_cost
        for row, bar in ((0, s0), (s1 - s0, s1)):
            if not r0 <= bar <= r1:                       # a fixed neighbour
                keep = e[row, out[bar]]
                e[row] = FORBIDDEN
                e[row, out[bar]] = keep
        initial = tables.log_initial if s0 == r0 else np.zeros(k)
        sub = hmm.varied_viterbi(initial, tables.log_transition, e, no_repeat=model.no_repeat_bars,
                                 repeat_cost=model.repeat_cost, horizon=model.viterbi_horizon,
                                 allowed=allowed | (np.arange(k) == out[s0]) | (np.arange(k) == out[s1]))
        out[r0:r1 + 1] = sub[inner]
    return out


def ranked_candidates(model, emission: np.ndarray, path: np.ndarray, n: int) -> list[Candidate]:
    """Every vocabulary generation may use at bar ``n``, best first (module doc)."""
    tables = model.tables
    path = np.asarray(path, dtype=np.int64)
    states = np.flatnonzero(model.generated_vocabularies)
    e = np.asarray(emission, dtype=float)[n, states]
    before = tables.log_initial[states] if n == 0 else tables.log_transition[path[n - 1], states]
    after = np.zeros(states.size) if n == path.size - 1 else tables.log_transition[states, path[n + 1]]
    total = e + before + after
    order = np.lexsort((states, -total))
    return [Candidate(int(states[i]), float(total[i]), float(e[i]), float(before[i]), float(after[i]))
            for i in order]
