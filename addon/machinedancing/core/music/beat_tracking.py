# SPDX-License-Identifier: GPL-3.0-or-later
"""Beat and bar tracking (4/4): a Viterbi over tempo × beat × bar position, held to steady grids.

Evidence comes from :mod:`.beat_evidence`: ``beat (F,)`` for a beat at each
frame, ``bar (F,)`` for a bar start.

**Decoding** (:func:`viterbi_beats`): a semi-Markov dynamic programme whose
state after each beat is (frame, bar position b ∈ 0..3, tempo state k).  Tempo
states are log-spaced 3 % apart over 60-240 BPM (2 % in the second pass, near
the first pass's tempi); from one beat to the next the tempo moves by at most
one state at a cost γ per 2 % (so a tempo is held unless the music keeps asking
for another: 2/3 or 2 × the beat is 14-35 steps away),
the interval δ is the state's period rounded ± 1 frame at a cost
α ((δ - τ_k) / τ_k)², or 1.5 periods at a fixed cost (a half-beat skip: an
odd-length bar or a section displaced by an eighth, which real songs have),
and the bar position advances by one (or, at a cost, a bar ends after its
second or third beat: a 2/4 or 3/4 bar).  A path scores the beat evidence of its
beats plus the bar evidence of its bar starts; it may start and end anywhere,
so beatless intros and outros get no beats.  Beats and bars are chosen
together: the phase that puts bar starts on the kick and the chord changes also
places the beats between them.

**Holding the phase** (:func:`grid_prior`): a beat-to-beat model lets the phase
drift for free where the music gives no clue (held chords, a fade, double-bass
sixteenths that sound on every quarter of the beat).  So a first pass finds the
steady stretches (runs of beats at nearly constant tempo, joined when their
tempi agree within 1.5 % and no half-beat skip separates them); each gets the
constant grid (period to 0.01 %, phase by folding the beat evidence) that fits
the stretch best, and a second pass of the same decoding, over the tempo states
near those the first used, pays up to w per beat for leaving the grid.  A real
change of tempo ends a stretch; a real shift of phase shows as a skip in the
first pass and is kept.  Which half of the beat a grid takes is checked against
the grid half a beat away by :mod:`.beat_phase` (eighth-note chugs, off-beat
hats and pushes can make the fold peak on the off-beat).

**Holding the bar phase** (:mod:`.bar_repetition`): a second-pass path that
changes the bar phase (a 2- or 3-beat bar, a half-beat skip) is decoded once
more without such changes, and of the two the one whose bar positions agree
better with the song's repetitions is kept (music that comes back a whole
number of bars later is on the same bar position; a real odd bar shows as
repeats a number of beats apart that is not a multiple of four).

**Dancing tempo**: over 60-240 BPM the level that wins is the one with the most
beats on onsets (the evidence is centred, so a level gains only from beats that
fall on onsets; 2/3 or 4/3 of the beat put every other beat between two onsets
and lose).  A result faster than :data:`HALF_TEMPO_ABOVE_BPM` is danced at half
tempo (:func:`halve_tempo`): of the even and the odd beats, the half that
``beat_phase.better_parity`` scores higher is kept (the backbeat's), on a tie
those on bar positions 0 and 2; of every two bars the one whose bar evidence is
stronger over the song starts the new bars.

**Confidence**: each beat's phase margin (``beat_phase.phase_margins``) and the
beats near a decoded shift give :attr:`Tracked.unsure`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..runs import true_runs
from .bar_repetition import prefer_repeating
from .beat_evidence import EvidenceWeights, SongFeatures, bar_evidence, beat_evidence, rough_period
from .beat_phase import PhaseWeights, better_parity, half_beat_choice, phase_cues, phase_margins

BEATS_PER_BAR = 4
#: Tempo range searched by the tracker (beats per minute).
SEARCH_BPM = (60.0, 240.0)
#: A song tracked faster than this is danced at half tempo.
HALF_TEMPO_ABOVE_BPM = 182.0
#: ``track(bpm=X)`` searches X (1 ± this).
GIVEN_BPM_SPAN = 0.03


@dataclass(frozen=True)
class TrackerSettings:
    """Costs of the decoding and of leaving a steady grid (see the module doc)."""

    evidence: EvidenceWeights = EvidenceWeights()
    phase: PhaseWeights = PhaseWeights()
    interval_weight: float = 300.0        # α
    tempo_change_cost: float = 1.0        # γ per 2 % of tempo change
    tempo_step: float = 0.03              # between the first pass's tempo states
    fine_tempo_step: float = 0.02         # between the second pass's
    jitter: int = 1                       # frames an interval may differ from its period
    skip_cost: float = 6.0                # a half-beat skip
    short_bar_cost: float = 5.0           # a bar of two or three beats
    grid_weight: float = 3.0              # w: leaving a steady grid, per beat
    grid_width: float = 2.0               # frames off the grid at which w is paid in full
    run_tolerance: float = 0.03           # a steady run's local tempo stays within this
    run_min_beats: int = 16
    merge_tolerance: float = 0.015        # runs of tempi this close join


@dataclass(frozen=True)
class TempoStates:
    """Tempo states: ``bpm (K,)`` log-spaced, ``period (K,)`` frames per beat (fractional)."""

    bpm: np.ndarray
    period: np.ndarray

    @classmethod
    def spanning(cls, lo_bpm: float, hi_bpm: float, frame_rate: float, step: float = 0.02) -> "TempoStates":
        k = max(1, int(np.floor(np.log(hi_bpm / lo_bpm) / np.log1p(step) + 1e-9)) + 1)
        bpm = lo_bpm * (1.0 + step) ** np.arange(k)
        return cls(bpm=bpm, period=60.0 * frame_rate / bpm)

    def subset(self, states: np.ndarray, margin: int) -> "TempoStates":
        """The states within ``margin`` steps of any of ``states``."""
        near = (np.asarray(states)[:, None] + np.arange(-margin, margin + 1)[None, :]).ravel()
        near = np.unique(np.clip(near, 0, len(self.bpm) - 1))
        return TempoStates(self.bpm[near], self.period[near])


@dataclass(frozen=True)
class BeatPath:
    """Decoded beats: ``frames (B,)`` int, ``bar_positions (B,)`` 0..3, ``tempo_states (B,)``, ``score``."""

    frames: np.ndarray
    bar_positions: np.ndarray
    tempo_states: np.ndarray
    score: float


def viterbi_beats(evidence: np.ndarray, tempi: TempoStates, *, interval_weight: float = 300.0,
                  tempo_change_cost: float = 1.0, jitter: int = 1, skip_cost: float | None = None,
                  short_bar_cost: float | None = None) -> BeatPath:
    """Best beat sequence with bar positions and tempo states (see the module doc).

    Args:
        evidence: (F, P) score of a beat at frame f with bar position b (0 = bar start).
        tempi: the K tempo states (periods of at least ``jitter`` + 2 frames).
        interval_weight: α of the interval cost α ((δ - τ_k) / τ_k)².
        tempo_change_cost: γ per tempo step between consecutive beats (at most one step).
        jitter: intervals δ = round(τ_k) - jitter .. round(τ_k) + jitter frames.
        skip_cost: if given, an interval of round(1.5 τ_k) frames at this cost also (the beat's
            phase moves by half a beat: an odd-length bar, or a section displaced by an eighth).

    Returns:
        BeatPath (empty when no beat has positive evidence).
    """
    n_frames, n_pos = evidence.shape
    period = np.asarray(tempi.period, dtype=float)
    n_k = len(period)
    delta = np.round(period).astype(int)[:, None] + np.arange(-jitter, jitter + 1)[None, :]   # (K, J)
    if delta.min() < 1:
        raise ValueError("tempo states faster than the jitter allows")
    penalty = (interval_weight * ((delta - period[:, None]) / period[:, None]) ** 2).astype(np.float32)
    if skip_cost is not None:
        delta = np.concatenate([delta, np.round(1.5 * period).astype(int)[:, None]], axis=1)
        penalty = np.concatenate([penalty, np.full((n_k, 1), skip_cost, np.float32)], axis=1)
    evidence = np.asarray(evidence, dtype=np.float32)
    block = int(delta.min())                    # every predecessor of a block lies before it
    reach = int(delta.max())
    neg = np.float32(-1e30)
    slab = n_pos * n_k
    # score[f, b, k]: the best path ending with a beat at frame f, bar position b, tempo k.
    # arriving[(f * P + b) * K + k]: the best with which a beat at frame f, bar position b - 1 and
    # tempo k reaches the next beat, over tempo states k-1..k+1 less γ per step (the last slab:
    # before the song).  K is the innermost axis: every operation below runs on contiguous rows.
    score = np.empty((n_frames, n_pos, n_k), dtype=np.float32)
    arriving = np.full((n_frames + 1) * slab, neg, dtype=np.float32)
    gamma = np.float32(tempo_change_cost)
    cost = penalty.T[:, None, None, :]                                           # (J, 1, 1, K)
    offset = (np.arange(n_pos)[:, None] * n_k + np.arange(n_k)[None, :])          # (P, K)
    roll = np.r_[n_pos - 1, 0:n_pos - 1]
    n_j = delta.shape[1]
    for t0 in range(0, n_frames, block):
        t1 = min(n_frames, t0 + block)
        src = np.arange(t0, t1)[None, :, None] - delta.T[:, None, :]             # (J, nb, K)
        if t0 < reach:
            src = np.where(src >= 0, src, n_frames)
        index = (src * slab)[:, :, None, :] + offset[None, None, :, :]            # (J, nb, P, K)
        prev = arriving.take(index)
        prev -= cost
        here = np.maximum(prev[0], prev[1]) if n_j > 1 else prev[0].copy()
        for j in range(2, n_j):
            np.maximum(here, prev[j], out=here)
        if short_bar_cost is not None:                                # bar start after beat 2 or 3
            np.maximum(here[:, 0], np.maximum(here[:, 2], here[:, 3]) - np.float32(short_bar_cost), out=here[:, 0])
        np.maximum(here, 0.0, out=here)                               # or start a path here
        here += evidence[t0:t1, :, None]
        score[t0:t1] = here
        best = here[:, roll]
        np.maximum(best[:, :, 1:], here[:, roll, :-1] - gamma, out=best[:, :, 1:])
        np.maximum(best[:, :, :-1], here[:, roll, 1:] - gamma, out=best[:, :, :-1])
        arriving[t0 * slab:t1 * slab] = best.reshape(-1)
    flat = int(score.argmax())
    best_total = float(score.flat[flat])
    if best_total <= 0.0:
        empty = np.zeros(0, dtype=int)
        return BeatPath(empty, empty, empty, 0.0)
    t, b, k = (int(v) for v in np.unravel_index(flat, score.shape))
    # backtrack, recomputing each beat's choices from the stored scores
    frames, positions, states = [], [], []
    while True:
        frames.append(t)
        positions.append(b)
        states.append(k)
        src = t - delta[k]
        valid = src >= 0
        if not valid.any():
            break
        rows = (np.maximum(src, 0) * n_pos)[:, None]
        # (column of arriving, bar position of the previous beat, extra cost)
        options = [(b, (b - 1) % n_pos, 0.0)]
        if short_bar_cost is not None and b == 0:
            options += [(2, 1, short_bar_cost), (3, 2, short_bar_cost)]
        columns = np.array([o[0] for o in options])
        cand = arriving[(rows + columns[None, :]) * n_k + k] - penalty[k][:, None] \
            - np.array([o[2] for o in options], np.float32)[None, :]
        cand[~valid] = neg
        j, o = np.unravel_index(int(cand.argmax()), cand.shape)
        if cand[j, o] < 0.0:
            break                                                    # the path starts here
        t_prev = int(src[j])
        b = options[o][1]
        ks = np.arange(max(0, k - 1), min(n_k, k + 2))
        k = int(ks[np.argmax(score[t_prev, b, ks] - gamma * np.abs(ks - k))])
        t = t_prev
    return BeatPath(np.array(frames[::-1]), np.array(positions[::-1]), np.array(states[::-1]), best_total)


def refine_subframe(score: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(B,) float frames: each beat moved to the vertex of the parabola through ``score`` around it (±0.5)."""
    pos = frames.astype(float)
    inner = (frames > 0) & (frames < len(score) - 1)
    f = frames[inner]
    y0, y1, y2 = score[f - 1], score[f], score[f + 1]
    denom = y0 - 2 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = np.where(denom < 0, 0.5 * (y0 - y2) / denom, 0.0)
    pos[inner] += np.clip(shift, -0.5, 0.5)
    return pos


def steady_tempo_bpm(beat_times: np.ndarray, span: int = 8) -> float:
    """Median over windows of ``span`` intervals of their mean tempo (BPM): robust to frame jitter."""
    t = np.asarray(beat_times, dtype=float)
    if len(t) < 2:
        return float("nan")
    span = min(span, len(t) - 1)
    return float(60.0 / np.median((t[span:] - t[:-span]) / span))


def halve_tempo(path: BeatPath, bar_score: np.ndarray, cues: np.ndarray | None = None,
                weights: PhaseWeights = PhaseWeights()) -> BeatPath:
    """Every other beat in bars of four.

    Which beats: with ``cues (F, C)`` (``beat_phase.phase_cues``), the even or the odd ones, whichever
    ``beat_phase.better_parity`` scores higher; without them, or on a tie, those on bar positions 0 and 2
    (beats 1 and 3).  Which bars: if kept beats started old bars, of each two old bars the one with the
    stronger ``bar_score (F,)`` at its start, summed over the song, starts a new bar; else the kept beats
    ≡ o (mod 4) of the strongest summed bar score do.
    """
    keep = path.bar_positions % 2 == 0
    parity = None if cues is None else better_parity(cues, path.frames, weights)
    if parity is not None:
        starts0 = np.flatnonzero(path.bar_positions == 0)
        if len(starts0) == 0 or starts0[0] % 2 != parity:
            keep = np.arange(len(path.frames)) % 2 == parity
    frames, old = path.frames[keep], path.bar_positions[keep]
    starts = np.flatnonzero(old == 0)
    if len(starts) == 0:
        totals = [bar_score[frames[o::BEATS_PER_BAR]].sum() for o in range(BEATS_PER_BAR)]
        positions = (np.arange(len(frames)) - int(np.argmax(totals))) % BEATS_PER_BAR
        return BeatPath(frames, positions, path.tempo_states[keep], path.score)
    parity = np.arange(len(starts)) % 2
    totals = [bar_score[frames[starts[parity == p]]].sum() for p in (0, 1)]
    first = starts[parity == int(np.argmax(totals))]
    first = first[0] if len(first) else starts[0]
    positions = (np.arange(len(frames)) - first) % BEATS_PER_BAR
    return BeatPath(frames, positions, path.tempo_states[keep], path.score)


def changes_bar_phase(path: BeatPath) -> bool:
    """Whether the path has a bar of two or three beats or a half-beat skip."""
    return bool(np.any(np.diff(path.bar_positions) % BEATS_PER_BAR != 1) or len(half_beat_skips(path.frames)))


def half_beat_skips(frames: np.ndarray) -> np.ndarray:
    """Indices i of the beats followed by an interval over 1.3 × the local median (a half-beat skip)."""
    intervals = np.diff(frames).astype(float)
    if len(intervals) == 0:
        return np.zeros(0, dtype=int)
    local = np.median(np.lib.stride_tricks.sliding_window_view(np.pad(intervals, 8, mode="edge"), 17), axis=1)
    return np.flatnonzero(intervals > 1.3 * local)


def steady_runs(times: np.ndarray, *, tolerance: float = 0.03, min_beats: int = 16) -> list[tuple[int, int]]:
    """[(first, last)] beat index ranges (inclusive) whose local tempo (mean over ±4 beats) stays within
    ``tolerance`` of the range's median, at least ``min_beats`` long."""
    t = np.asarray(times, dtype=float)
    n = len(t)
    if n < min_beats:
        return []
    i = np.arange(n)
    lo, hi = np.clip(i - 4, 0, n - 1), np.clip(i + 4, 0, n - 1)
    local = (t[hi] - t[lo]) / np.maximum(hi - lo, 1)
    runs, start = [], 0
    while start < n:
        end, ref = start, local[start]
        while end + 1 < n and abs(local[end + 1] / ref - 1.0) <= tolerance:
            end += 1
            ref = float(np.median(local[start:end + 1]))
        if end - start + 1 >= min_beats:
            runs.append((start, end))
        start = end + 1
    return runs


def merge_runs(times: np.ndarray, runs: list[tuple[int, int]], tolerance: float, breaks=()) -> list[tuple[int, int]]:
    """Consecutive runs whose mean periods agree within ``tolerance`` joined (with the gap between them),
    unless a beat index of ``breaks`` (a half-beat skip after that beat) lies between them."""
    t = np.asarray(times, dtype=float)
    breaks = np.asarray(sorted(breaks), dtype=int)
    merged: list[tuple[int, int]] = []
    for first, last in runs:
        if merged:
            a, b = merged[-1]
            period_before = (t[b] - t[a]) / (b - a)
            period = (t[last] - t[first]) / (last - first)
            if abs(period / period_before - 1.0) <= tolerance and not np.any((breaks >= b) & (breaks < first)):
                merged[-1] = (a, last)
                continue
        merged.append((first, last))
    return merged


def _fold_peak(x: np.ndarray, frames: np.ndarray, period: float, bins_per_frame: int) -> tuple[float, float]:
    """(height, phase in frames from frames[0]) of the peak of ``x`` folded at ``period``, smoothed over a frame."""
    n_bins = max(4, int(round(period * bins_per_frame)))
    cell = (((frames - frames[0]) / period) % 1.0 * n_bins).astype(int) % n_bins
    fold = np.bincount(cell, weights=x, minlength=n_bins) / np.maximum(np.bincount(cell, minlength=n_bins), 1)
    w = bins_per_frame
    smooth = np.convolve(np.concatenate([fold[-w:], fold, fold[:w]]), np.ones(w) / w, mode="same")[w:-w]
    k = int(np.argmax(smooth))
    return float(smooth[k]), (k + 0.5) / n_bins * period


def fit_constant_grid(score: np.ndarray, first: float, last: float, period: float, *,
                      search: float = 0.015, bins_per_frame: int = 4) -> tuple[float, float]:
    """(period, phase) in frames of the grid phase + k·period that best fits ``score (F,)`` over frames
    first..last: the period within ``period`` (1 ± search) to 0.01 %, the phase by folding."""
    a, b = max(int(np.floor(first)), 0), min(int(np.ceil(last)) + 1, len(score))
    frames = np.arange(a, b, dtype=float)
    x = score[a:b] - score[a:b].mean()
    best = (-np.inf, period, 0.0)
    for step, span in ((1e-3, search), (1e-4, 1e-3)):        # coarse, then fine around the coarse best
        centre = best[1]
        for p in centre * (1.0 + np.arange(-span, span + step / 2, step)):
            height, phase = _fold_peak(x, frames, p, bins_per_frame)
            if height > best[0]:
                best = (height, float(p), a + phase)
    return best[1], best[2]


def grid_prior(score: np.ndarray, beat_times: np.ndarray, skips: np.ndarray, frame_rate: float,
               settings: TrackerSettings = TrackerSettings(), cues: np.ndarray | None = None) -> np.ndarray:
    """(F,) score of a beat at each frame for lying on the steady stretches' grids (see the module doc):
    within a stretch, a frame d frames from its grid's nearest beat scores -w min(1, (d / width)²).
    With ``cues (F, C)`` each grid's half-beat phase is checked (``beat_phase.half_beat_choice``)."""
    prior = np.zeros(len(score))
    runs = steady_runs(beat_times, tolerance=settings.run_tolerance, min_beats=settings.run_min_beats)
    frames = np.arange(len(score), dtype=float)
    for first, last in merge_runs(beat_times, runs, settings.merge_tolerance, breaks=skips):
        period = (beat_times[last] - beat_times[first]) / (last - first) * frame_rate
        lo, hi = beat_times[first] * frame_rate - period / 2, beat_times[last] * frame_rate + period / 2
        fit_period, phase = fit_constant_grid(score, lo, hi, period)
        a, b = max(0, int(lo)), min(len(score), int(hi) + 1)
        if cues is not None:
            phase = half_beat_choice(cues, phase, fit_period, a, b, settings.phase)
        d = np.abs(((frames[a:b] - phase) / fit_period + 0.5) % 1.0 - 0.5) * fit_period
        prior[a:b] = -settings.grid_weight * np.minimum(1.0, (d / settings.grid_width) ** 2)
    return prior


@dataclass(frozen=True)
class Tracked:
    """What :func:`track` found.

    Attributes:
        times: (B,) beat times in seconds (sub-frame).
        bar_positions: (B,) 0..3; 0 = the beat starts a bar.
        tempo_bpm: the steady tempo of the beats (:func:`steady_tempo_bpm`).
        halved: the beats are every other beat of a faster level (:data:`HALF_TEMPO_ABOVE_BPM`).
        beat_score: (F,) beat evidence; bar_score: (F,) bar-start evidence.
        phase_margin: (B,) each beat's phase margin (``beat_phase.phase_margins``).
        unsure: (B,) the beats of low confidence: runs of :data:`MIN_UNSURE_RUN` or more with a phase margin
            below ``PhaseWeights.confidence``, and those within :data:`SHIFT_REACH` beats of a decoded shift (a
            half-beat skip, a bar of two or three beats).
    """

    times: np.ndarray
    bar_positions: np.ndarray
    tempo_bpm: float
    halved: bool
    beat_score: np.ndarray
    bar_score: np.ndarray
    phase_margin: np.ndarray
    unsure: np.ndarray


#: Beats on either side of a decoded shift that are reported unsure.
SHIFT_REACH = 2
#: Fewest consecutive beats of a low phase margin reported unsure (shorter dips are the window's noise).
MIN_UNSURE_RUN = 4


def decoded_shifts(path: BeatPath) -> np.ndarray:
    """(S,) indices of the beats after which the path shifts: a half-beat skip, or a bar that ends after
    two or three beats."""
    odd_bar = np.flatnonzero(np.diff(path.bar_positions) % BEATS_PER_BAR != 1)
    return np.union1d(half_beat_skips(path.frames), odd_bar).astype(int)


def unsure_beats(margins: np.ndarray, shifts: np.ndarray, threshold: float) -> np.ndarray:
    """(B,) bool: runs of at least :data:`MIN_UNSURE_RUN` beats of ``margins (B,)`` below ``threshold``, and
    the beats within :data:`SHIFT_REACH` beats of a beat of ``shifts`` (the shift lies between s and s + 1)."""
    low = np.asarray(margins) < threshold
    out = np.zeros(len(low), dtype=bool)
    for a, b in zip(*true_runs(low)):
        if b - a >= MIN_UNSURE_RUN:
            out[a:b] = True
    for s in np.asarray(shifts, dtype=int):
        out[max(0, s + 1 - SHIFT_REACH):s + 1 + SHIFT_REACH] = True
    return out


def track(features: SongFeatures, settings: TrackerSettings = TrackerSettings(), *,
          bpm: float | None = None) -> Tracked | None:
    """Beats and bars of a song (see the module doc); None when no beat has positive evidence.

    Args:
        features: the song's frame features.
        bpm: track at this tempo (± :data:`GIVEN_BPM_SPAN`) instead of searching :data:`SEARCH_BPM`;
            the result is then never halved.
    """
    rate = features.frame_rate
    beat = beat_evidence(features, settings.evidence)
    period = rough_period(features.onset, rate) if bpm is None else 60.0 * rate / bpm
    bar = bar_evidence(features, period, settings.evidence)
    cues = phase_cues(features, beat)
    evidence = np.repeat(beat[:, None], BEATS_PER_BAR, axis=1)
    evidence[:, 0] += bar
    lo, hi = SEARCH_BPM if bpm is None else (bpm / (1 + GIVEN_BPM_SPAN), bpm * (1 + GIVEN_BPM_SPAN))
    tempi = TempoStates.spanning(lo, hi, rate, settings.tempo_step)
    decode = dict(interval_weight=settings.interval_weight, jitter=settings.jitter, skip_cost=settings.skip_cost,
                  short_bar_cost=settings.short_bar_cost)
    path = viterbi_beats(evidence, tempi, tempo_change_cost=settings.tempo_change_cost * settings.tempo_step / 0.02,
                         **decode)
    if len(path.frames) < 2:
        return None
    times = refine_subframe(beat, path.frames) / rate
    prior = grid_prior(beat, times, half_beat_skips(path.frames), rate, settings, cues)
    used = tempi.bpm[path.tempo_states]
    near = TempoStates.spanning(used.min() / (1 + 3 * settings.tempo_step), used.max() * (1 + 3 * settings.tempo_step),
                                rate, settings.fine_tempo_step)
    near = near.subset(np.unique(np.round(np.log(used / near.bpm[0]) / np.log1p(settings.fine_tempo_step)).astype(int)),
                       int(np.ceil(3 * settings.tempo_step / settings.fine_tempo_step)))
    held = evidence + prior[:, None]
    fine = dict(decode, tempo_change_cost=settings.tempo_change_cost * settings.fine_tempo_step / 0.02)
    path = viterbi_beats(held, near, **fine)
    if len(path.frames) < 2:
        return None
    if changes_bar_phase(path):
        steady = viterbi_beats(held, near, **dict(fine, skip_cost=None, short_bar_cost=None))
        path = prefer_repeating(features.timbre, rate, path, steady)
    refined = refine_subframe(beat, path.frames)
    margins = phase_margins(cues, refined, settings.phase)       # at the level tracked, before any halving
    unsure = unsure_beats(margins, decoded_shifts(path), settings.phase.confidence)
    halved = False
    if bpm is None and steady_tempo_bpm(refined / rate) > HALF_TEMPO_ABOVE_BPM:
        fast = path.frames
        path, halved = halve_tempo(path, bar, cues, settings.phase), True
        kept = np.searchsorted(fast, path.frames)
        after = np.minimum(kept + 1, len(fast) - 1)
        refined = refine_subframe(beat, path.frames)
        # the fast level's phase (kept beats and the dropped ones after them), and which half was kept
        margins = np.minimum(np.minimum(margins[kept], margins[after]), phase_margins(cues, refined, settings.phase))
        unsure = unsure[kept] | unsure[after] | unsure_beats(margins, np.zeros(0, int), settings.phase.confidence)
    return Tracked(times=refined / rate, bar_positions=path.bar_positions, tempo_bpm=steady_tempo_bpm(refined / rate),
                   halved=halved, beat_score=beat, bar_score=bar, phase_margin=margins, unsure=unsure)
