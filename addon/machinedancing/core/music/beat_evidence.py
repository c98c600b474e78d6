# SPDX-License-Identifier: GPL-3.0-or-later
"""What the beat tracker listens to: onset envelopes, timbre change, and the evidence built from them.

All from the song's mel dB spectrogram (``audio.mel_power_spectrogram`` → ``power_to_db``;
F frames at 22050 / 512 ≈ 43 per second):

* ``onset``: the mean over the 128 mel bands of the positive dB difference to
  the previous frame (spectral flux; librosa's ``onset_strength``, placed one
  frame earlier), and ``low_onset``: the same over the bands below ~160 Hz
  (kick drum and bass notes), ``snare_onset`` over ~1.1-2.4 kHz (a snare's crack;
  ``beat_phase`` reads it);
* ``timbre``: bands 4-59 (~100 Hz - 1.6 kHz) minus each frame's mean: the shape
  of the spectrum (chords, instrumentation), not its loudness.

Evidence of a beat at a frame (:func:`beat_evidence`): log(1 + flux / median
flux) of the full-band and of the low-band onset, each standardised over the
song, added (the low band with :attr:`EvidenceWeights.low_beat`: a kick on the
beat outweighs off-beat accents).  The log keeps one loud hit from outweighing
many ordinary beats; standardising over the whole song (not a moving window)
keeps quiet, beatless passages from being read as full of beats.

Evidence of a bar start (:func:`bar_evidence`): the low-band onset (kick and
bass on beat 1) plus the *timbre change* into the frame: the distance between
the mean timbre of the beat period from the frame on and of one period ending
half a period before it (the gap lets a chord pushed an eighth early still
count for the bar line it belongs to), each standardised, added and limited
to ±3 (a bar cue chooses which beat is 1; one striking change must not pull the
beats themselves).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Mel bands of the low-band onset (below ~160 Hz at 22050 Hz, 128 bands).
LOW_BANDS = slice(0, 6)
#: Mel bands of the snare-band onset (~1.1 - 2.4 kHz: a snare's crack, above a guitar's body).
SNARE_BANDS = slice(40, 70)
#: Mel bands of the timbre features (~100 Hz - 1.6 kHz).
TIMBRE_BANDS = slice(4, 60)


@dataclass(frozen=True)
class EvidenceWeights:
    """Weights of the cues (see the module doc)."""

    low_beat: float = 1.0
    bar_low: float = 1.0
    bar_timbre: float = 1.0
    bar_limit: float = 3.0


def onset_envelope_from_mel(mel_db: np.ndarray, *, n_fft: int = 2048, hop_length: int = 512,
                            bands: slice = slice(None), align_librosa: bool = False) -> np.ndarray:
    """Onset strength (F,) from a mel dB spectrogram (F, n_mels).

    Mean over ``bands`` of max(0, dB[f] - dB[f-1]) placed at frame f - 1 + n_fft // (2 hop)
    (``align_librosa=False``, the default) or at f + n_fft // (2 hop) like ``librosa.onset.
    onset_strength``: on sharp attacks (synthesised kicks) librosa's placement is one frame
    (23 ms) late and ours is unbiased (measured: +25 ms vs +2 ms mean beat error).
    """
    diff = np.maximum(0.0, mel_db[1:, bands] - mel_db[:-1, bands]).mean(axis=1)
    pad = n_fft // (2 * hop_length) + (1 if align_librosa else 0)
    return np.concatenate([np.zeros(pad, dtype=diff.dtype), diff])[:len(mel_db)].astype(float)


@dataclass(frozen=True)
class SongFeatures:
    """Frame features of a song (F frames at ``frame_rate`` per second).

    Attributes:
        onset: (F,) full-band spectral flux.
        low_onset: (F,) spectral flux below ~160 Hz.
        snare_onset: (F,) spectral flux over ~1.1 - 2.4 kHz.
        timbre: (F, 56) mid-band dB minus each frame's mean.
        frame_rate: frames per second.
    """

    onset: np.ndarray
    low_onset: np.ndarray
    snare_onset: np.ndarray
    timbre: np.ndarray
    frame_rate: float

    @classmethod
    def from_mel_db(cls, mel_db: np.ndarray, frame_rate: float) -> "SongFeatures":
        """Features of a mel dB spectrogram ``(F, 128)``."""
        mel_db = np.asarray(mel_db, dtype=float)
        timbre = mel_db[:, TIMBRE_BANDS]
        return cls(onset=onset_envelope_from_mel(mel_db), low_onset=onset_envelope_from_mel(mel_db, bands=LOW_BANDS),
                   snare_onset=onset_envelope_from_mel(mel_db, bands=SNARE_BANDS),
                   timbre=timbre - timbre.mean(axis=1, keepdims=True), frame_rate=float(frame_rate))

    def __len__(self) -> int:
        return len(self.onset)


def smooth3(x: np.ndarray) -> np.ndarray:
    """``x (F,)`` smoothed by [1/4, 1/2, 1/4] (a beat collects the onset of the frames beside it)."""
    return np.convolve(x, [0.25, 0.5, 0.25], mode="same")


def standardised(x: np.ndarray) -> np.ndarray:
    """``x`` minus its mean over its s.d. (zeros when it is constant)."""
    s = x.std()
    return (x - x.mean()) / s if s > 1e-12 else np.zeros_like(x)


def compressed_z(x: np.ndarray) -> np.ndarray:
    """log(1 + x / median x), standardised over the song."""
    scale = float(np.median(x))
    if scale <= 0:
        scale = float(np.mean(x)) + 1e-12
    return standardised(np.log1p(np.maximum(x, 0.0) / scale))


def beat_evidence(features: SongFeatures, weights: EvidenceWeights = EvidenceWeights()) -> np.ndarray:
    """(F,) evidence of a beat at each frame (see the module doc)."""
    return compressed_z(smooth3(features.onset)) + weights.low_beat * compressed_z(smooth3(features.low_onset))


def timbre_change(timbre: np.ndarray, period: float) -> np.ndarray:
    """(F,) RMS difference of the mean timbre over [f, f + P) and over [f - 1.5 P, f - 0.5 P).

    Args:
        timbre: (F, d) frame features.
        period: P, frames per beat.
    """
    n, d = timbre.shape
    width = max(1, int(round(period)))
    gap = int(round(period / 2))
    c = np.vstack([np.zeros((1, d)), np.cumsum(timbre, axis=0)])
    i = np.arange(n)
    a_hi = np.clip(i - gap, 0, n)
    a_lo = np.clip(a_hi - width, 0, n)
    b_hi = np.clip(i + width, 0, n)
    before = (c[a_hi] - c[a_lo]) / np.maximum(a_hi - a_lo, 1)[:, None]
    after = (c[b_hi] - c[i]) / np.maximum(b_hi - i, 1)[:, None]
    out = np.sqrt(((after - before) ** 2).mean(axis=1))
    out[((a_hi - a_lo) < width) | ((b_hi - i) < width)] = 0.0          # windows cut by the song's ends
    return out


def bar_evidence(features: SongFeatures, period: float, weights: EvidenceWeights = EvidenceWeights()) -> np.ndarray:
    """(F,) evidence of a bar start at each frame (see the module doc); ``period``: frames per beat."""
    raw = (weights.bar_low * compressed_z(smooth3(features.low_onset))
           + weights.bar_timbre * standardised(timbre_change(features.timbre, period)))
    return weights.bar_limit * np.tanh(raw / weights.bar_limit)


def rough_period(onset: np.ndarray, frame_rate: float, lo_bpm: float = 80.0, hi_bpm: float = 180.0) -> float:
    """Frames per beat of the strongest autocorrelation lag of ``onset (F,)`` within lo..hi BPM
    (only the width of the timbre-change windows depends on it)."""
    x = onset - onset.mean()
    n = len(x)
    spec = np.fft.rfft(x, 2 * n)
    ac = np.fft.irfft(spec.real ** 2 + spec.imag ** 2)[:n]
    lo = int(np.floor(60.0 * frame_rate / hi_bpm))
    hi = min(n - 1, int(np.ceil(60.0 * frame_rate / lo_bpm)))
    if hi <= lo:
        return 60.0 * frame_rate / 120.0
    return float(lo + int(np.argmax(ac[lo:hi + 1])))
