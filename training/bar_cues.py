# SPDX-License-Identifier: GPL-3.0-or-later
"""Which cues of a charted song say "bar start", by the chart's beat position (numbers for README / issue 9).

    .venv/bin/python training/bar_cues.py ../shared/data/music [--from 24] [--training]

For every ``NAME.ogg`` with ``NAME.beats.txt`` beside it (``--training``: also
WAVEFILE with training/wavefile_short.beats.txt), at the reference's beats from
``--from`` seconds on, per beat position of the chart's bars (0 = the chart's
bar start): the mean of the low-band onset and the high-band (cymbal) onset,
the timbre change at the chart's beat period, the tracker's bar evidence and
(with librosa) the chroma and bass-chroma change into the beat;
where our tracker puts its bar starts; over the whole song, the top 20 structural boundaries (peaks
of a checkerboard novelty of 2 × 8 beats on the beat-synchronous mel dB) by
position; and the lags, mod 4 beats, at which 4-bar windows repeat
(``bar_repetition.repeated_windows``).  The songs of ../shared/data/music are
by Muldjord (CC BY-SA 3.0).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "addon"))

from machinedancing.core.music import audio, bar_repetition, beats  # noqa: E402
from machinedancing.core.music.beat_evidence import (SongFeatures, bar_evidence, compressed_z,  # noqa: E402
                                               onset_envelope_from_mel, rough_period, smooth3, standardised,
                                               timbre_change)

HIGH_BANDS = slice(94, 128)                  # mel bands above ~5 kHz at 22050 Hz
NOVELTY_BEATS = 8


def novelty_peaks(mel_db: np.ndarray, frames: np.ndarray, count: int = 20) -> np.ndarray:
    """Beat indices of the ``count`` strongest peaks of a Gaussian-tapered checkerboard novelty (2 × 8 beats)."""
    x = bar_repetition.beat_means(mel_db, frames)
    x = (x - x.mean(axis=0)) / (x.std(axis=0) + 1e-9)
    x /= np.linalg.norm(x, axis=1, keepdims=True) + 1e-12
    sim = x @ x.T
    k = NOVELTY_BEATS
    sign = np.r_[-np.ones(k), np.ones(k)]
    taper = np.exp(-0.5 * ((np.arange(2 * k) - k + 0.5) / (k / 2)) ** 2)
    kernel = np.outer(sign * taper, sign * taper)
    n = len(x)
    nov = np.zeros(n)
    for i in range(k, n - k):
        nov[i] = (sim[i - k:i + k, i - k:i + k] * kernel).sum()
    peaks = np.flatnonzero((nov[1:-1] >= nov[:-2]) & (nov[1:-1] > nov[2:])) + 1
    return peaks[np.argsort(-nov[peaks])][:count]


def harmonic_change(y: np.ndarray, sr: int, frames: np.ndarray) -> dict[str, np.ndarray]:
    """{label: (B,)} cosine distance of each beat's mean chroma (librosa ``chroma_stft``, n_fft 4096; and of the
    bass below 300 Hz) to the previous beat's, standardised over the beats; {} without librosa."""
    try:
        import librosa
    except ImportError:
        return {}
    power = np.abs(librosa.stft(y, n_fft=4096, hop_length=audio.HOP_LENGTH)) ** 2
    bass = power * (librosa.fft_frequencies(sr=sr, n_fft=4096) <= 300.0)[:, None]
    out = {}
    for label, spectrum in (("chroma change", power), ("bass chroma change", bass)):
        chroma = bar_repetition.beat_means(librosa.feature.chroma_stft(S=spectrum, sr=sr, n_fft=4096).T, frames)
        unit = chroma / (np.linalg.norm(chroma, axis=1, keepdims=True) + 1e-9)
        change = np.r_[0.0, 1.0 - (unit[1:] * unit[:-1]).sum(axis=1)]
        change[-1] = change[0] = change[1:-1].mean()
        out[label] = standardised(change)
    return out


def song_report(name: str, song: Path, reference_file: Path, start: float) -> None:
    y, sr = audio.load_audio(song)
    mel = audio.mel_power_spectrogram(y, sr)
    mel_db = audio.power_to_db(mel)
    rate = sr / audio.HOP_LENGTH
    features = SongFeatures.from_mel_db(mel_db, rate)
    reference = beats.read_beats_file(reference_file)
    times = reference.times
    frames = np.clip(np.round(times * rate).astype(int), 0, len(features) - 1)
    position = (np.arange(len(times)) - np.flatnonzero(reference.is_bar_start())[0]) % 4
    period = 60.0 * rate / reference.tempo_bpm()
    cues = {
        "low-band onset": compressed_z(smooth3(features.low_onset)),
        "high-band onset": compressed_z(smooth3(onset_envelope_from_mel(mel_db, bands=HIGH_BANDS))),
        "timbre change (1 beat)": standardised(timbre_change(features.timbre, period)),
        "tracker's bar evidence": bar_evidence(features, rough_period(features.onset, rate)),
    }
    scored = times >= start
    print(f"== {name}: {reference.tempo_bpm():.1f} BPM; means from {start:g} s by the chart's beat position 0 1 2 3")
    for label, cue in cues.items():
        at = np.max(np.stack([cue[np.clip(frames + d, 0, len(cue) - 1)] for d in (-1, 0, 1)]), axis=0)
        means = [at[scored & (position == p)].mean() for p in range(4)]
        print(f"  {label:24s}", " ".join(f"{m:+.2f}" for m in means))
    for label, change in harmonic_change(y, sr, frames).items():
        means = [change[scored & (position == p)].mean() for p in range(4)]
        print(f"  {label:24s}", " ".join(f"{m:+.2f}" for m in means))
    tracked = beats.track_beats(y, sr, mel_power=mel).grid.bar_starts()
    tracked = tracked[tracked >= start]
    nearest = np.abs(times[None, :] - tracked[:, None]).argmin(axis=1)
    print("  tracker's bar starts      ", np.bincount(position[nearest], minlength=4))
    peaks = novelty_peaks(mel_db, frames)
    print("  top-20 boundaries         ", np.bincount(position[peaks], minlength=4))
    starts, lags, _ = bar_repetition.repeated_windows(bar_repetition.beat_means(features.timbre, frames))
    print(f"  repeated 4-bar windows: {len(starts)}, lags mod 4 beats:", np.bincount(lags % 4, minlength=4))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--from", dest="start", type=float, default=24.0, help="score beats from this time (s)")
    ap.add_argument("--training", action="store_true", help="also WAVEFILE (../shared/data/mmd/wavefile_short.mp3)")
    args = ap.parse_args()
    for reference in sorted(args.folder.glob("*.beats.txt")):
        name = reference.name[:-len(".beats.txt")]
        song_report(name, reference.with_name(name + ".ogg"), reference, args.start)
    if args.training:
        song_report("wavefile_short", args.folder.parent / "mmd" / "wavefile_short.mp3",
                    ROOT / "training" / "wavefile_short.beats.txt", args.start)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
