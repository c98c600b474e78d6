# SPDX-License-Identifier: GPL-3.0-or-later
"""What each bar of a song sounds like, beat by beat: the music side of song structure and intensity.

From one STFT pass (``audio.mel_and_chroma``) and the song's beat grid, per bar n of ``bars (N,)``
(the four beats at bar positions n, n + 1/4, n + 1/2, n + 3/4; a frame belongs to the beat its
centre time falls in):

* ``chroma (N, 4, 12)``: the mean chroma of each beat, each frame's chroma first divided by its
  largest class (librosa's ``chroma_stft`` norm), so a beat's chroma says which pitch classes
  sound, not how loud;
* ``mfcc (N, 4, 13)``: the mean MFCC 1..13 of each beat (timbre; coefficient 0, the loudness, is
  left out);
* ``loudness (N,)``: 10 log10 of the bar's mean mel power (dB, full scale 0);
* ``flux (N,)``: the bar's mean spectral flux (the onset envelope of ``beat_evidence``, dB per frame);
* ``onsets (N,)``: onsets per beat (peaks of the onset envelope above the song's median plus one
  median absolute deviation, at least 50 ms apart);
* ``accents (N, 8)``: the mean onset envelope over each eighth of the bar (cells centred on the
  eighths), on-beats at 0, 2, 4, 6;
* ``coverage (N,)``: the fraction of the bar's time that lies inside the song (0 for bars wholly
  outside, whose other fields are 0).

:func:`music_distance` is the distance of two bars the structure measures and analysis use: the
mean over the four beats of the chroma cosine distance plus the Euclidean distance of the
(4 × 13) MFCC, each divided by its median over all pairs of bars; :func:`block_distance` averages
it over aligned bars of two blocks.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import audio
from .beat_evidence import onset_envelope_from_mel

BEATS_PER_BAR = 4
#: MFCC coefficients of a bar's timbre (1..13: not coefficient 0, the loudness).
MFCC_TIMBRE = slice(1, 14)
#: Onset peaks closer than this (s) count once.
MIN_ONSET_GAP = 0.05


@dataclass(frozen=True)
class BarMusic:
    """Per-bar music descriptors of a song (see the module doc); N bars."""

    bars: np.ndarray
    chroma: np.ndarray
    mfcc: np.ndarray
    loudness: np.ndarray
    flux: np.ndarray
    onsets: np.ndarray
    accents: np.ndarray
    coverage: np.ndarray

    def __len__(self) -> int:
        return int(self.bars.size)

    @property
    def inside(self) -> np.ndarray:
        """(N,) bool: bars at least half inside the song."""
        return self.coverage >= 0.5


def _cell_means(values: np.ndarray, cells: np.ndarray, n_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """(n_cells, d) mean of ``values (F, d)`` per cell index ``cells (F,)`` (−1 = none), and (n_cells,) counts."""
    ok = (cells >= 0) & (cells < n_cells)
    counts = np.bincount(cells[ok], minlength=n_cells).astype(float)
    sums = np.zeros((n_cells, values.shape[1]))
    np.add.at(sums, cells[ok], values[ok])
    return sums / np.maximum(counts, 1.0)[:, None], counts


def onset_peaks(onset: np.ndarray, frame_rate: float) -> np.ndarray:
    """(F,) bool: local maxima of ``onset (F,)`` above median + MAD, at least :data:`MIN_ONSET_GAP` apart."""
    x = np.asarray(onset, dtype=float)
    if x.size < 3:
        return np.zeros(x.size, dtype=bool)
    med = np.median(x)
    floor = med + np.median(np.abs(x - med))
    peak = np.zeros(x.size, dtype=bool)
    peak[1:-1] = (x[1:-1] >= x[:-2]) & (x[1:-1] > x[2:]) & (x[1:-1] > floor)
    gap = max(1, int(round(MIN_ONSET_GAP * frame_rate)))
    idx = np.flatnonzero(peak)
    keep = np.ones(idx.size, dtype=bool)
    last = -gap
    for k, i in enumerate(idx):          # few peaks per second: a plain loop is cheap
        if i - last < gap:
            keep[k] = False
        else:
            last = i
    out = np.zeros(x.size, dtype=bool)
    out[idx[keep]] = True
    return out


def bar_music(mel_power: np.ndarray, chroma: np.ndarray, grid, bars, *, sr: int = audio.SAMPLE_RATE,
              hop_length: int = audio.HOP_LENGTH) -> BarMusic:
    """Per-bar descriptors of a song (see the module doc).

    Args:
        mel_power: (F, 128) mel power spectrogram; chroma: (F, 12) chroma power (``audio.mel_and_chroma``).
        grid: the song's ``beats.BeatGrid`` (seconds from the song's time 0).
        bars: (N,) int bar numbers on ``grid``.

    Returns:
        :class:`BarMusic`.
    """
    bars = np.asarray(bars, dtype=np.int64).reshape(-1)
    n = bars.size
    frame_rate = sr / hop_length
    n_frames = mel_power.shape[0]
    times = np.arange(n_frames) / frame_rate
    positions = np.asarray(grid.time_to_position(times), dtype=float)
    first = int(bars[0]) if n else 0
    rel = positions - first                                      # bar positions from bars[0]
    beat_cell = np.where(rel >= 0, np.floor(rel * BEATS_PER_BAR), -1).astype(np.int64)
    # accents: cells centred on the eighths (an attack a frame early still counts for its eighth)
    eighth_cell = np.where(rel >= -0.5 / (2 * BEATS_PER_BAR),
                           np.floor(rel * 2 * BEATS_PER_BAR + 0.5), -1).astype(np.int64)
    n_beats = n * BEATS_PER_BAR
    if n and np.any(np.diff(bars) != 1):
        raise ValueError("bars must be consecutive")

    mel_db = audio.power_to_db(mel_power)
    mfcc = audio.mfcc_from_mel(mel_power, n_mfcc=MFCC_TIMBRE.stop)[:, MFCC_TIMBRE]
    c = np.asarray(chroma, dtype=float)
    c = c / np.maximum(c.max(axis=1, keepdims=True), 1e-12)
    onset = onset_envelope_from_mel(mel_db)
    onset = np.concatenate([onset, np.zeros(max(0, n_frames - onset.size))])[:n_frames]
    peaks = onset_peaks(onset, frame_rate).astype(float)
    power = np.asarray(mel_power, dtype=float).mean(axis=1)

    per_beat, beat_counts = _cell_means(np.column_stack([c, mfcc]), beat_cell, n_beats)
    per_eighth, _ = _cell_means(onset[:, None], eighth_cell, 2 * n_beats)
    bar_cell = np.where(rel >= 0, np.floor(rel), -1).astype(np.int64)
    per_bar, bar_counts = _cell_means(np.column_stack([power, onset, peaks]), bar_cell, n)

    expected = np.asarray(grid.position_to_time(bars + 1.0) - grid.position_to_time(bars.astype(float)),
                          dtype=float) * frame_rate
    coverage = np.clip(bar_counts / np.maximum(expected, 1e-9), 0.0, 1.0)
    per_beat = per_beat.reshape(n, BEATS_PER_BAR, -1)
    beats_per_second = BEATS_PER_BAR / np.maximum(expected / frame_rate, 1e-9)
    return BarMusic(
        bars=bars,
        chroma=per_beat[:, :, :12],
        mfcc=per_beat[:, :, 12:],
        loudness=np.where(bar_counts > 0, 10.0 * np.log10(np.maximum(per_bar[:, 0], 1e-10)), -100.0),
        flux=per_bar[:, 1],
        onsets=per_bar[:, 2] * frame_rate / beats_per_second,
        accents=per_eighth.reshape(n, 2 * BEATS_PER_BAR),
        coverage=coverage,
    )


def _median_off_diagonal(d: np.ndarray) -> float:
    n = d.shape[0]
    if n < 2:
        return 1.0
    m = float(np.median(d[~np.eye(n, dtype=bool)]))
    return m if m > 1e-12 else 1.0


def music_distance(music: BarMusic) -> np.ndarray:
    """(N, N) distance of every two bars (see the module doc): chroma cosine distance (mean over the
    four beats) / its median + MFCC Euclidean distance / its median; the diagonal is 0."""
    c = music.chroma / np.maximum(np.linalg.norm(music.chroma, axis=2, keepdims=True), 1e-12)   # (N, 4, 12)
    chroma_d = 1.0 - np.einsum("akc,bkc->ab", c, c) / BEATS_PER_BAR
    m = music.mfcc.reshape(len(music), -1)
    sq = np.sum(m * m, axis=1)
    mfcc_d = np.sqrt(np.maximum(sq[:, None] + sq[None, :] - 2.0 * (m @ m.T), 0.0))
    d = chroma_d / _median_off_diagonal(chroma_d) + mfcc_d / _median_off_diagonal(mfcc_d)
    np.fill_diagonal(d, 0.0)
    return d


def block_distance(bar_distance: np.ndarray, block: int = 4) -> np.ndarray:
    """(N − block + 1, N − block + 1) mean of ``bar_distance (N, N)`` over the aligned bars of two
    blocks of ``block`` consecutive bars (entry [i, j]: the blocks starting at bars i and j)."""
    d = np.asarray(bar_distance, dtype=float)
    n = d.shape[0] - block + 1
    if n <= 0:
        return np.zeros((0, 0))
    out = np.zeros((n, n))
    for k in range(block):
        out += d[k:k + n, k:k + n]
    return out / block
