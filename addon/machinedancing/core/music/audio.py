# SPDX-License-Identifier: GPL-3.0-or-later
"""Audio: loading songs as mono 22050 Hz, and the paper's 32-d MFCC + ΔMFCC frames.

Loading uses soundfile (libsndfile reads wav, flac, ogg and mp3) and soxr for
resampling, which is ~10x faster than ``librosa.load`` here.  Other containers
(m4a, aac, wma, mka, ...) are decoded, when they can be, by Blender's own audio
library ``aud`` (its FFmpeg; there inside Blender, and beside the ``bpy``
module once bpy is imported), else by ``librosa.load`` (audioread) when librosa
is installed: neither is needed for wav, flac, ogg or mp3.  The add-on does
not ship librosa; it is a development dependency (the oracle our MFCC is tested
against, the peer of ``evaluate-beats``).

The spectral front end is our own numpy/scipy code that reproduces
``librosa.feature.mfcc`` with librosa's defaults (n_fft 2048, hop 512, centred
zero-padded frames, periodic Hann window, 128 Slaney mel bands over 0..sr/2,
power → dB with ref 1, amin 1e-10, top_db 80, orthonormal DCT-II; a test checks
the agreement).  It exists because importing librosa's feature/beat modules
costs 2-4 s in every new process (numba compiles gufuncs at import time, with
or without a cache), which alone would blow the 3 s budget of ``generate``.

Feature frames (:func:`compute_features`): ``values (F, 32)`` = MFCC 1..16
(coefficient 0 included, librosa's ``n_mfcc=16``) followed by ΔMFCC, where
ΔMFCC[f] = MFCC[f] - MFCC[f-1] is the difference to the previous analysis
frame as in the paper (ΔMFCC[0] = 0; *not* librosa's smoothed
``feature.delta``); ``times (F,)`` are frame centres f * 512 / sr seconds.
"""
from __future__ import annotations

import contextlib
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import AudioError

SAMPLE_RATE = 22050
N_FFT = 2048
HOP_LENGTH = 512
N_MELS = 128
N_MFCC = 16
FEATURE_DIM = 2 * N_MFCC
#: Peak level below which a song counts as silent (dBFS).
SILENCE_DBFS = -60.0
#: Frequency range of the chroma filters (Hz): E2 .. about D#8.
CHROMA_FMIN = 80.0
CHROMA_FMAX = 5000.0
AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".oga", ".mp3", ".aif", ".aiff")


def default_numba_cache_dir() -> Path:
    """The per-user cache folder for numba's compiled code (librosa's kernels)."""
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA", Path.home() / "AppData" / "Local"))
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "machinedancing" / "numba"


def ensure_numba_cache(dir=None) -> Path:
    """Make numba cache compiled code on disk so librosa's first-call compile is paid once.

    If ``NUMBA_CACHE_DIR`` is already set it is kept (and returned); otherwise it
    is set to ``dir`` or :func:`default_numba_cache_dir`.  Call before importing
    librosa; if numba is already imported its config is updated too.
    """
    current = os.environ.get("NUMBA_CACHE_DIR")
    if current:
        return Path(current)
    path = Path(dir) if dir is not None else default_numba_cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:  # read-only home: numba then falls back to __pycache__ or no cache
        return path
    os.environ["NUMBA_CACHE_DIR"] = str(path)
    config = sys.modules.get("numba.core.config")
    if config is not None:
        config.CACHE_DIR = str(path)
    return path


# ----------------------------------------------------------------------------- loading

@contextlib.contextmanager
def _silenced_stderr_fd():
    """Send C-level writes to fd 2 to /dev/null (libmpg123 prints "Note: ..." lines on bad mp3s)."""
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _read_with_soundfile(path: Path):
    import soundfile

    with _silenced_stderr_fd():
        data, sr = soundfile.read(str(path), dtype="float32", always_2d=True)
    return data, int(sr)


def _read_with_aud(path: Path):
    """Decode with Blender's audio library (``aud``, FFmpeg inside); ImportError outside Blender."""
    import aud

    with _silenced_stderr_fd():                  # FFmpeg's notes on a file it cannot decode
        sound = aud.Sound(str(path))
        rate, _channels = sound.specs
        data = np.asarray(sound.data(), dtype=np.float32)
    return data.reshape(len(data), -1), int(round(rate))


def _read_with_librosa(path: Path):
    import warnings

    ensure_numba_cache()
    import librosa

    # librosa retries with audioread after libsndfile fails: keep its warnings and the
    # decoders' C-level notes off the terminal (a failure is reported as one line)
    with warnings.catch_warnings(), _silenced_stderr_fd():
        warnings.simplefilter("ignore")
        data, sr = librosa.load(str(path), sr=None, mono=False)
    data = np.atleast_2d(np.asarray(data, dtype=np.float32)).T
    return data, int(sr)


#: Longest song danced (minutes).  Time and memory grow linearly with the length: 45 minutes took
#: 31 s and 1.7 GB at its peak; a longer file is a DJ mix or a recording left running, not a song.
MAX_SONG_MINUTES = 20


def load_audio(path, sr: int = SAMPLE_RATE, *, require_sound: bool = True) -> tuple[np.ndarray, int]:
    """Read an audio file as mono float32 at ``sr`` Hz.

    Args:
        path: a wav / flac / ogg / mp3 file (others through Blender's ``aud`` or librosa, when there).
        sr: target sample rate.
        require_sound: raise :class:`AudioError` if the song is silent.

    Returns:
        y (n,) float32 in [-1, 1], sr.

    Raises:
        AudioError: missing, unreadable or non-audio file, no samples, or silence.
    """
    path = Path(path)
    if not path.exists():
        raise AudioError(f"{path}: no such audio file; check the path")
    if not path.is_file():
        raise AudioError(f"{path}: is not a file; give an audio file (wav, flac, ogg or mp3)")
    if path.stat().st_size == 0:
        raise AudioError(f"{path}: the file is empty; give an audio file (wav, flac, ogg or mp3)")
    try:
        data, file_sr = _read_with_soundfile(path)
    except Exception as first:  # libsndfile: unknown format, truncated, not audio
        reason = str(first).splitlines()[0] if str(first) else type(first).__name__
        if "does not exist" in reason or "Error opening" in reason:  # libsndfile's generic text
            reason = "not a valid audio stream"
        if path.suffix.lower() in AUDIO_SUFFIXES:
            raise AudioError(f"{path}: cannot be read as audio ({reason}); "
                             "re-export it as wav, flac, ogg or mp3") from None
        data = None
        for reader in (_read_with_aud, _read_with_librosa):
            try:
                data, file_sr = reader(path)
                break
            except Exception:        # not installed here, or it cannot decode the file either
                continue
        if data is None:
            raise AudioError(f"{path}: is not an audio file this add-on can read ({reason}); "
                             "convert it to wav, flac, ogg or mp3")
    if data.size == 0 or data.shape[0] < 2:
        raise AudioError(f"{path}: contains no audio samples; give a song with sound")
    if not np.isfinite(data).all():
        raise AudioError(f"{path}: contains invalid (NaN or infinite) samples; re-export the song")
    minutes = data.shape[0] / file_sr / 60.0
    if minutes > MAX_SONG_MINUTES:
        raise AudioError(f"{path}: the song is {minutes:.1f} minutes long; MachineDancing dances songs of up to "
                         f"{MAX_SONG_MINUTES} minutes (time and memory grow with the length); cut it into songs")
    y = np.array(data[:, 0], dtype=np.float32)  # channel mean, without numpy's slow strided reduce
    for c in range(1, data.shape[1]):
        y += data[:, c]
    if data.shape[1] > 1:
        y *= np.float32(1.0 / data.shape[1])
    if file_sr != sr:
        import soxr

        y = soxr.resample(y, file_sr, sr, quality="HQ").astype(np.float32, copy=False)
    y = np.ascontiguousarray(y, dtype=np.float32)
    if require_sound:
        check_not_silent(y, path=path)
    return y, sr


def peak_dbfs(y: np.ndarray) -> float:
    """Peak level of samples ``y (n,)`` in dB relative to full scale (-inf for all zeros)."""
    peak = float(np.max(np.abs(y))) if len(y) else 0.0
    return 20.0 * np.log10(peak) if peak > 0 else -np.inf


def check_not_silent(y: np.ndarray, *, path=None) -> None:
    """Raise :class:`AudioError` if ``y (n,)`` peaks below :data:`SILENCE_DBFS`."""
    level = peak_dbfs(y)
    if level < SILENCE_DBFS:
        name = f"{path}: " if path is not None else "audio: "
        shown = "-inf" if not np.isfinite(level) else f"{level:.0f}"
        raise AudioError(f"{name}the audio is silent (peak {shown} dBFS); "
                         "give a song with sound, or check that the right track was exported")


def check_covers_two_bars(duration: float, grid, *, path=None) -> None:
    """Raise :class:`AudioError` if fewer than two whole bars of ``grid`` fit in ``duration`` s.

    Args:
        duration: length of the song in seconds (``len(y) / sr``).
        grid: a :class:`beats.BeatGrid`.
    """
    starts = grid.position_to_time(np.arange(np.floor(grid.time_to_position(0.0)),
                                             np.ceil(grid.time_to_position(duration)) + 1))
    whole = int(np.sum((starts[:-1] >= -1e-9) & (starts[1:] <= duration + 1e-9)))
    if whole < 2:
        name = f"{path}: " if path is not None else "audio: "
        bar = float(np.median(np.diff(starts))) if len(starts) > 1 else float("nan")
        shown = f"{bar:.2f}" if bar < 1e4 else f"{bar:.3g}"
        raise AudioError(f"{name}the song is {duration:.1f} s long, shorter than two bars "
                         f"(one bar is {shown} s at its tempo); give a longer song")


# ----------------------------------------------------------------------------- spectra

def mel_frequencies(n: int, fmin: float, fmax: float) -> np.ndarray:
    """(n,) frequencies in Hz evenly spaced on the Slaney mel scale (as librosa, htk=False)."""
    f_sp = 200.0 / 3
    min_log_hz = 1000.0
    min_log_mel = min_log_hz / f_sp
    logstep = np.log(6.4) / 27.0

    def hz_to_mel(f):
        f = np.asarray(f, dtype=float)
        return np.where(f >= min_log_hz, min_log_mel + np.log(np.maximum(f, 1e-12) / min_log_hz) / logstep,
                        f / f_sp)

    mels = np.linspace(hz_to_mel(fmin), hz_to_mel(fmax), n)
    return np.where(mels >= min_log_mel, min_log_hz * np.exp(logstep * (mels - min_log_mel)), f_sp * mels)


def mel_filterbank(sr: int = SAMPLE_RATE, n_fft: int = N_FFT, n_mels: int = N_MELS) -> np.ndarray:
    """(n_mels, 1 + n_fft // 2) float32 Slaney-normalised triangular mel filters over 0..sr/2."""
    fft_freqs = np.linspace(0.0, sr / 2.0, 1 + n_fft // 2)
    mel_f = mel_frequencies(n_mels + 2, 0.0, sr / 2.0)
    fdiff = np.diff(mel_f)
    ramps = mel_f[:, None] - fft_freqs[None, :]
    lower = -ramps[:-2] / fdiff[:-1, None]
    upper = ramps[2:] / fdiff[1:, None]
    weights = np.maximum(0.0, np.minimum(lower, upper))
    weights *= (2.0 / (mel_f[2:n_mels + 2] - mel_f[:n_mels]))[:, None]
    return weights.astype(np.float32)


def num_frames(n_samples: int, hop_length: int = HOP_LENGTH) -> int:
    """Number of centred analysis frames of a signal of ``n_samples``."""
    return 1 + n_samples // hop_length


def frame_times(n_frames: int, sr: int = SAMPLE_RATE, hop_length: int = HOP_LENGTH) -> np.ndarray:
    """(F,) centre times in seconds of centred analysis frames."""
    return np.arange(n_frames) * (hop_length / sr)


def chroma_filterbank(sr: int = SAMPLE_RATE, n_fft: int = N_FFT, *, fmin: float = CHROMA_FMIN,
                      fmax: float = CHROMA_FMAX) -> np.ndarray:
    """(12, 1 + n_fft // 2) float32 weights mapping FFT bins to pitch classes C, C#, ..., B.

    A bin of frequency f in [fmin, fmax] has the pitch p = 69 + 12 log2(f / 440) (MIDI numbers);
    it feeds the two pitch classes nearest p, linearly (weight 1 - circular distance in
    semitones).  Bins outside [fmin, fmax] feed none: below ~80 Hz a bin of a 2048-point FFT at
    22050 Hz (10.8 Hz wide) spans several semitones, above ~5 kHz the partials are noise.
    """
    freqs = np.linspace(0.0, sr / 2.0, 1 + n_fft // 2)
    weights = np.zeros((12, freqs.size), dtype=np.float32)
    keep = (freqs >= fmin) & (freqs <= fmax)
    pitch = 69.0 + 12.0 * np.log2(freqs[keep] / 440.0)
    d = (pitch[None, :] - np.arange(12)[:, None]) % 12.0          # (12, bins) semitones above each class
    d = np.minimum(d, 12.0 - d)
    weights[:, keep] = np.maximum(0.0, 1.0 - d)
    return weights


def power_spectrogram_bands(y: np.ndarray, filterbanks, *, n_fft: int = N_FFT, hop_length: int = HOP_LENGTH,
                            chunk_frames: int = 256) -> list[np.ndarray]:
    """Power spectra of centred, zero-padded, Hann-windowed frames, summed by each filter bank.

    Args:
        y: (n,) mono samples.
        filterbanks: a sequence of (B_i, 1 + n_fft // 2) weights (dense or scipy.sparse).

    Returns:
        per filter bank, (F, B_i) float32, F = 1 + n // hop_length (frame f centred on sample f * hop).
    """
    import scipy.fft
    import scipy.sparse

    y = np.ascontiguousarray(y, dtype=np.float32)
    pad = n_fft // 2
    padded = np.pad(y, (pad, pad), mode="constant")
    frames = np.lib.stride_tricks.sliding_window_view(padded, n_fft)[::hop_length]
    n = num_frames(len(y), hop_length)
    frames = frames[:n]
    window = (0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n_fft) / n_fft)).astype(np.float32)
    # the filters are sparse (each FFT bin feeds at most two bands): a sparse product
    # is ~25x faster than the dense (frames, 1025) @ (1025, 128) one here
    banks = [scipy.sparse.csr_matrix(fb) for fb in filterbanks]
    outs = [np.empty((n, fb.shape[0]), dtype=np.float32) for fb in banks]
    for start in range(0, n, chunk_frames):
        block = frames[start:start + chunk_frames] * window
        spec = scipy.fft.rfft(block, axis=1, overwrite_x=True)
        power = np.square(spec.real)
        power += np.square(spec.imag)
        for fb, out in zip(banks, outs):
            out[start:start + chunk_frames] = (fb @ power.T).T
    return outs


def mel_power_spectrogram(y: np.ndarray, sr: int = SAMPLE_RATE, *, n_fft: int = N_FFT,
                          hop_length: int = HOP_LENGTH, n_mels: int = N_MELS,
                          chunk_frames: int = 256) -> np.ndarray:
    """Mel power spectrogram of centred, zero-padded, Hann-windowed frames.

    Args:
        y: (n,) mono samples.

    Returns:
        (F, n_mels) float32, F = 1 + n // hop_length (frame f centred on sample f * hop).
    """
    return power_spectrogram_bands(y, [mel_filterbank(sr, n_fft, n_mels)], n_fft=n_fft,
                                   hop_length=hop_length, chunk_frames=chunk_frames)[0]


def mel_and_chroma(y: np.ndarray, sr: int = SAMPLE_RATE) -> tuple[np.ndarray, np.ndarray]:
    """The mel power spectrogram (F, 128) and the chroma power (F, 12) of one STFT pass
    (:func:`chroma_filterbank`; pitch classes C .. B, not normalised)."""
    mel, chroma = power_spectrogram_bands(y, [mel_filterbank(sr), chroma_filterbank(sr)])
    return mel, chroma


def power_to_db(power: np.ndarray, *, amin: float = 1e-10, top_db: float = 80.0) -> np.ndarray:
    """10 log10(power) with floor ``amin`` and the result clipped to ``top_db`` below its maximum."""
    db = 10.0 * np.log10(np.maximum(power, amin))
    return np.maximum(db, db.max() - top_db) if db.size else db


@dataclass(frozen=True)
class FeatureFrames:
    """Audio feature frames of a song.

    Attributes:
        values: (F, 32) float32, MFCC(16) then ΔMFCC(16) (difference to the previous frame).
        times: (F,) float64 frame centre times in seconds.
    """

    values: np.ndarray
    times: np.ndarray

    @property
    def frame_period(self) -> float:
        """Seconds between consecutive frames."""
        return float(self.times[1] - self.times[0]) if len(self.times) > 1 else HOP_LENGTH / SAMPLE_RATE


def mfcc_from_mel(mel_power: np.ndarray, n_mfcc: int = N_MFCC) -> np.ndarray:
    """(F, n_mfcc) MFCC from a mel power spectrogram (F, n_mels): dB, then orthonormal DCT-II."""
    import scipy.fft

    db = power_to_db(mel_power)
    return scipy.fft.dct(db, type=2, norm="ortho", axis=1)[:, :n_mfcc].astype(np.float32)


def compute_features(y: np.ndarray, sr: int = SAMPLE_RATE, *, mel_power: np.ndarray | None = None
                     ) -> FeatureFrames:
    """The paper's 32-d audio frames: MFCC(16) + ΔMFCC(16).

    Args:
        y: (n,) mono samples at ``sr``.
        mel_power: (F, 128) from :func:`mel_power_spectrogram` if already computed.

    Returns:
        FeatureFrames(values (F, 32) float32, times (F,) s), F = 1 + n // 512.
    """
    if mel_power is None:
        mel_power = mel_power_spectrogram(y, sr)
    mfcc = mfcc_from_mel(mel_power)
    delta = np.zeros_like(mfcc)
    delta[1:] = mfcc[1:] - mfcc[:-1]
    values = np.concatenate([mfcc, delta], axis=1).astype(np.float32)
    return FeatureFrames(values=values, times=frame_times(len(values), sr))
