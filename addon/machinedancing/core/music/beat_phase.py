# SPDX-License-Identifier: GPL-3.0-or-later
"""The beat's phase: which of two grids half a beat apart carries the beat, and where that is unsure.

A tempo found from onsets fixes the beats up to half a beat.  Rock and metal
make the other half tempting: guitar and bass chug eighth notes that sound
alike on and off the beat, hi-hats may sound only off it, and a syncopated
push (the next bar's chord on the "and" of 4, held over the bar line) leaves
the beat itself without an attack.  What stays on the beat are the drums' two
alternating strokes: the kick on 1 and 3, the snare on 2 and 4.

**Cues** (:func:`phase_cues`, ``(F, 3)``): the beat evidence
(``beat_evidence.beat_evidence``), the snare-band onset (the crack of a snare,
1.1-2.6 kHz) and the low-band onset (kick and bass), each as
``beat_evidence.compressed_z``.

**Alternate-beat score** of beat frames (:func:`alternate_max`): per cue, the
larger of its means over the even and over the odd beats.  A backbeat (or a
kick on 1 and 3) counts in full even where every other beat is masked by a
held chord, and it needs no bar phase: a snare on beat 3 of a fast chart level
counts alike.  The phase score is Σ w_c alternate_max_c (:class:`PhaseWeights`).

Where it decides:

* **steady stretches** (:func:`half_beat_choice`, from ``beat_tracking.grid_prior``):
  the stretch's grid, folded from the beat evidence, is moved by half a beat
  when the grid half a beat away scores more than ``margin`` higher;
* **halving** (:func:`better_parity`): of the even and the odd beats of a level
  too fast to dance, the better-scoring set is kept;
* **confidence** (:func:`phase_margins`): per beat, over the
  :data:`CONFIDENCE_BEATS` beats around it, the score of the beats minus that of
  the points half-way between them; where it is below ``confidence``, the beats
  are reported as unsure (``beats.low_confidence_spans``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .beat_evidence import SongFeatures, beat_evidence, compressed_z, smooth3

#: Beats around each beat over which its phase margin is measured (two bars of 4/4).
CONFIDENCE_BEATS = 8


@dataclass(frozen=True)
class PhaseWeights:
    """Weights of the phase score's cues (beat evidence, snare band, low band), the margin by which the
    other half-beat phase must score higher to be taken, and the phase margin below which beats are unsure."""

    beat: float = 1.0
    backbeat: float = 1.0
    low: float = 0.0
    margin: float = 0.0
    confidence: float = 0.1

    def vector(self) -> np.ndarray:
        """(3,) the cue weights in the order of :func:`phase_cues`."""
        return np.array([self.beat, self.backbeat, self.low])


def phase_cues(features: SongFeatures, evidence=None) -> np.ndarray:
    """(F, 3) beat evidence, snare-band and low-band onset (see the module doc); ``evidence`` (F,): the beat
    evidence if already computed."""
    beat = beat_evidence(features) if evidence is None else evidence
    return np.stack([beat, compressed_z(smooth3(features.snare_onset)), compressed_z(smooth3(features.low_onset))],
                    axis=1)


def alternate_max(cues: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(C,) per cue of ``cues (F, C)``: the larger of its means over ``frames[0::2]`` and ``frames[1::2]``
    (zeros for fewer than two frames)."""
    frames = np.clip(np.asarray(frames, dtype=int), 0, len(cues) - 1)
    if len(frames) < 2:
        return np.zeros(cues.shape[1])
    return np.maximum(cues[frames[0::2]].mean(axis=0), cues[frames[1::2]].mean(axis=0))


def phase_score(cues: np.ndarray, frames: np.ndarray, weights: PhaseWeights) -> float:
    """The alternate-beat score of beats at ``frames`` (see the module doc)."""
    return float(alternate_max(cues, frames) @ weights.vector())


def grid_frames(phase: float, period: float, first: int, last: int) -> np.ndarray:
    """(K,) int frames of the grid phase + k·period within [first, last)."""
    k0 = int(np.ceil((first - phase) / period))
    k1 = int(np.floor((last - 1 - phase) / period))
    return np.round(phase + np.arange(k0, k1 + 1) * period).astype(int)


def half_beat_choice(cues: np.ndarray, phase: float, period: float, first: int, last: int,
                     weights: PhaseWeights) -> float:
    """``phase`` or ``phase + period / 2`` (frames): the grid over frames [first, last) whose alternate-beat
    score is higher, the other one only if by more than ``weights.margin``."""
    here = phase_score(cues, grid_frames(phase, period, first, last), weights)
    other = phase_score(cues, grid_frames(phase + period / 2, period, first, last), weights)
    return phase + period / 2 if other > here + weights.margin else phase


def better_parity(cues: np.ndarray, frames: np.ndarray, weights: PhaseWeights) -> int | None:
    """0 or 1: which of ``frames[0::2]`` and ``frames[1::2]`` scores higher (None: a tie)."""
    even = phase_score(cues, frames[0::2], weights)
    odd = phase_score(cues, frames[1::2], weights)
    if abs(even - odd) <= 1e-9:
        return None
    return 0 if even > odd else 1


def phase_margins(cues: np.ndarray, frames: np.ndarray, weights: PhaseWeights,
                  span: int = CONFIDENCE_BEATS) -> np.ndarray:
    """(B,) per beat of ``frames (B,)``: the alternate-beat score of the ``span`` beats around it minus the
    score of the points half-way between them (+∞ for fewer than two beats)."""
    frames = np.asarray(frames, dtype=float)
    n = len(frames)
    if n < 2:
        return np.full(n, np.inf)
    mid = np.r_[(frames[:-1] + frames[1:]) / 2, frames[-1] + (frames[-1] - frames[-2]) / 2]
    on = np.round(frames).astype(int)
    off = np.round(mid).astype(int)
    w = weights.vector()
    out = np.empty(n)
    half = span // 2
    for i in range(n):
        a, b = max(0, i - half), min(n, i - half + span)
        a = max(0, min(a, b - span))
        out[i] = (alternate_max(cues, on[a:b]) - alternate_max(cues, off[a:b])) @ w
    return out
