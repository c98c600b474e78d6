# SPDX-License-Identifier: GPL-3.0-or-later
"""How well each vocabulary suits each bar of a song, from what needs no paired dances.

The paper's emission (eq. 11) links music to moves through P(z | v), counted on paired
dances; with one paired song it tells apart only the vocabularies that song's dance used.
This link needs no pairs: a bar's **intensity** against a vocabulary's **motion energy**,
both as quantiles, so a song's calmest bars get its calmest moves and its most intense bars
the liveliest, whatever the song's overall level and whatever the tempo.

* bar intensity ``q (N,)`` in [0, 1]: ``song_structure.bar_intensity`` (loudness, flux and
  onsets relative to the song);
* vocabulary energy ``r (K,)`` in [0, 1]: the rank of each generated vocabulary's upper-body
  speed per bar (``Model.vocabulary_speed_per_bar``) among the generated ones (the others get
  the rank of the nearest generated speed; they are never chosen);
* log compatibility ``−w_v (q_n − r_v)²`` (:func:`intensity_emission`), added to eq. (11), with
  ``w_v = W κ / (κ + n_v)``: W = :data:`INTENSITY_WEIGHT` nats (a vocabulary a quarter of the range
  away costs W / 16) for a vocabulary no paired song was danced with, less for one with ``n_v``
  bars of paired music (``cooccurrence`` counts; κ = :data:`PAIRED_EVIDENCE_BARS`): where the paper's
  mixture has evidence it leads, and the link backs it where it has none.

Shapes: N bars, K vocabularies.
"""
from __future__ import annotations

import numpy as np

__all__ = ["INTENSITY_WEIGHT", "PAIRED_EVIDENCE_BARS", "vocabulary_energy_rank", "unpaired_share",
           "intensity_emission"]

INTENSITY_WEIGHT = 32.0
#: Bars of paired music at which a vocabulary's intensity link has half its weight.
PAIRED_EVIDENCE_BARS = 2.0


def vocabulary_energy_rank(speed_per_bar: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """(K,) the quantile of each vocabulary's speed among the ``allowed (K,)`` ones (0 the calmest, 1 the
    liveliest; ties share their mean rank)."""
    speed = np.asarray(speed_per_bar, dtype=float)
    allowed = np.asarray(allowed, dtype=bool)
    ref = np.sort(speed[allowed])
    if ref.size < 2:
        return np.full(speed.shape, 0.5)
    lo = np.searchsorted(ref, speed, side="left")
    hi = np.searchsorted(ref, speed, side="right")
    rank = np.where(hi > lo, 0.5 * (lo + hi - 1), np.clip(lo - 0.5, 0, ref.size - 1))
    return rank / (ref.size - 1)


def unpaired_share(paired_bars: np.ndarray, *, evidence: float = PAIRED_EVIDENCE_BARS) -> np.ndarray:
    """(K,) κ / (κ + n_v) for ``paired_bars (K,)`` n_v (bars of paired music per vocabulary): 1 for a
    vocabulary no paired song was danced with, towards 0 for one the mixture knows well.  What needs no
    pairs (this link, the song's structure) weighs on a vocabulary by this share."""
    n = np.asarray(paired_bars, dtype=float)
    return evidence / (evidence + n)


def intensity_emission(bar_intensity: np.ndarray, vocabulary_rank: np.ndarray,
                       weights: np.ndarray | float = INTENSITY_WEIGHT) -> np.ndarray:
    """(N, K) log compatibility −w_v · (q_n − r_v)² of ``bar_intensity (N,)`` and ``vocabulary_rank (K,)``
    (``weights``: (K,) w_v or one number)."""
    q = np.asarray(bar_intensity, dtype=float)[:, None]
    r = np.asarray(vocabulary_rank, dtype=float)[None, :]
    return -np.asarray(weights, dtype=float) * (q - r) ** 2
