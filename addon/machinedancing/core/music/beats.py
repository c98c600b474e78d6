# SPDX-License-Identifier: GPL-3.0-or-later
"""Beat grids: beat times and their positions in bars; beats files; beat + downbeat tracking.

A :class:`BeatGrid` holds beat times ``times (B,)`` in seconds and their
positions ``positions (B,)`` in bars (bar starts are integers; in 4/4 the beats
of a bar sit at +0, .25, .5, .75).  Time ↔ position is piecewise linear through
the beats and extrapolated linearly by the tempo of the first / last interval,
so tempo may change anywhere.

Beats file (``read_beats_file`` / ``write_beats_file``)::

    # comments and blank lines are ignored
    0.482 bar        # a time in seconds; "bar" marks a beat that starts a bar
    0.923
    1.364
    1.805
    2.246 bar
    ...

Beats between two bar starts get evenly spaced positions (4 beats → quarters,
3 beats → thirds); beats before the first bar start continue the first bar's
spacing backwards (negative positions), beats after the last one the last bar's.

Beat and bar tracking (:func:`track_beats`, :func:`detect_beats`) is
``beat_tracking.track`` over the cues of ``beat_evidence``: numpy only, no
numba start-up (importing ``librosa.beat`` costs 3-4 s in every new process).
Corrections a user asks for (``beat_edits``) work on a BeatGrid.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import BeatGridError
from ..runs import true_runs

BEATS_PER_BAR = 4
#: Shortest bar a grid may have anywhere (seconds): 0.2 s is 1200 BPM in 4/4.  Shorter bars
#: are a mistake (times in the wrong unit, a typo) and would make a song span millions of
#: bars (windows are allocated per bar), so they are refused.
MIN_BAR_SECONDS = 0.2
#: Tempi (beats per minute) a user may give (``generate --bpm``, ``beats --bpm``): slower or
#: faster is a typo or a number in another unit, not a song's tempo.
BPM_RANGE = (20.0, 400.0)
_MAX_BEATS_FILE_BYTES = 16 * 1024 * 1024
_POSITION_TOL = 1e-6


def _extrapolating_interp(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation through (xp, fp), linear beyond both ends."""
    x = np.asarray(x, dtype=float)
    out = np.interp(x, xp, fp)
    lo_slope = (fp[1] - fp[0]) / (xp[1] - xp[0])
    hi_slope = (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
    out = np.where(x < xp[0], fp[0] + (x - xp[0]) * lo_slope, out)
    out = np.where(x > xp[-1], fp[-1] + (x - xp[-1]) * hi_slope, out)
    return out


def check_bpm(bpm) -> float:
    """``bpm`` as a float; BeatGridError unless it is a number within :data:`BPM_RANGE`."""
    lo, hi = BPM_RANGE
    try:
        value = float(bpm)
    except (TypeError, ValueError):
        value = math.nan
    if not lo <= value <= hi:                     # NaN too
        raise BeatGridError(f"the tempo {bpm} BPM is not a usable tempo (outside {lo:g}–{hi:g} beats per "
                            f"minute); give the song's tempo, e.g. --bpm 128")
    return value


class BeatGrid:
    """Beat times and their positions in bars.

    Attributes:
        times: (B,) float64 beat times in seconds, strictly increasing.
        positions: (B,) float64 positions in bars, strictly increasing; bar starts are integers.

    Raises:
        BeatGridError: fewer than two whole bars, non-finite or non-increasing values.
    """

    def __init__(self, times, positions, *, source: str | None = None):
        where = f"{source}: " if source else ""
        times = np.asarray(times, dtype=float).reshape(-1)
        positions = np.asarray(positions, dtype=float).reshape(-1)
        if times.shape != positions.shape:
            raise BeatGridError(f"{where}beat times ({len(times)}) and positions ({len(positions)}) "
                                "differ in number")
        if len(times) < 2:
            raise BeatGridError(f"{where}a beat grid needs at least two bars of beats; give more beats")
        if not (np.isfinite(times).all() and np.isfinite(positions).all()):
            raise BeatGridError(f"{where}beat times or positions are not finite numbers")
        if np.any(np.diff(times) <= 0):
            k = int(np.argmax(np.diff(times) <= 0)) + 1
            raise BeatGridError(f"{where}beat times must increase, but beat {k + 1} ({times[k]:.3f} s) "
                                f"does not come after beat {k} ({times[k - 1]:.3f} s); fix or remove it")
        if np.any(np.diff(positions) <= 0):
            raise BeatGridError(f"{where}beat positions must increase")
        bar_seconds = np.diff(times) / np.diff(positions)
        if np.any(bar_seconds < MIN_BAR_SECONDS):
            k = int(np.argmax(bar_seconds < MIN_BAR_SECONDS))
            raise BeatGridError(f"{where}beats {k + 1} and {k + 2} ({times[k]:.6g} s, {times[k + 1]:.6g} s) "
                                f"make a bar of {bar_seconds[k]:.3g} s, faster than any dance (a bar must "
                                f"last at least {MIN_BAR_SECONDS:g} s); check that the times are in seconds")
        self.times = times
        self.positions = positions
        self.source = source
        if self.num_bars < 2:
            raise BeatGridError(f"{where}the beats cover {self.num_bars} whole bar(s); a beat grid needs "
                                "at least two bars (give more beats, or mark bar starts with 'bar')")

    # -- constructors -------------------------------------------------------------------
    @classmethod
    def from_beats(cls, times, bar_starts, *, source: str | None = None) -> "BeatGrid":
        """Grid from beat times and which of them start bars.

        Args:
            times: (B,) beat times in seconds, increasing.
            bar_starts: (B,) bool mask, or indices of the beats that start bars.
        """
        where = f"{source}: " if source else ""
        times = np.asarray(times, dtype=float).reshape(-1)
        flags = np.asarray(bar_starts)
        if flags.dtype == bool:
            if flags.shape != times.shape:
                raise BeatGridError(f"{where}bar-start flags and beat times differ in number")
            starts = np.flatnonzero(flags)
        else:
            starts = np.unique(flags.astype(int).reshape(-1))
            if len(starts) and (starts[0] < 0 or starts[-1] >= len(times)):
                raise BeatGridError(f"{where}bar-start index out of range")
        if len(starts) == 0:
            raise BeatGridError(f"{where}no beat is marked as a bar start; mark the beats that start "
                                "bars (the word 'bar' after their times in a beats file)")
        positions = np.empty(len(times))
        for k, (a, b) in enumerate(zip(starts[:-1], starts[1:])):
            positions[a:b] = k + np.arange(b - a) / (b - a)
        first_len = starts[1] - starts[0] if len(starts) > 1 else BEATS_PER_BAR
        last_len = starts[-1] - starts[-2] if len(starts) > 1 else BEATS_PER_BAR
        a = starts[0]
        positions[:a] = -(a - np.arange(a)) / first_len
        b = starts[-1]
        positions[b:] = (len(starts) - 1) + np.arange(len(times) - b) / last_len
        return cls(times, positions, source=source)

    @classmethod
    def from_bpm(cls, bpm: float, downbeat_time: float, duration: float, *,
                 beats_per_bar: int = BEATS_PER_BAR, source: str | None = None) -> "BeatGrid":
        """Constant-tempo grid: a bar starts at ``downbeat_time`` s; beats cover [0, duration].

        Args:
            bpm: beats per minute (> 0).
            downbeat_time: time in seconds of any bar start (may lie outside [0, duration]).
            duration: length of the song in seconds.
        """
        where = f"{source}: " if source else ""
        if not (np.isfinite(bpm) and bpm > 0):
            raise BeatGridError(f"{where}the tempo must be a positive number of beats per minute, got {bpm}")
        if not (np.isfinite(downbeat_time) and np.isfinite(duration)):
            raise BeatGridError(f"{where}the downbeat time and duration must be finite")
        beat = 60.0 / bpm
        k0 = int(np.floor((0.0 - downbeat_time) / beat + 1e-9))
        k1 = int(np.ceil((duration - downbeat_time) / beat - 1e-9))
        if k1 - k0 > 10_000_000:
            raise BeatGridError(f"{where}{bpm} BPM over {duration} s gives too many beats")
        k = np.arange(k0, max(k1, k0 + 1) + 1)
        return cls(downbeat_time + k * beat, k / beats_per_bar, source=source)

    # -- mapping ------------------------------------------------------------------------
    def time_to_position(self, t):
        """Position in bars of times ``t`` (any shape) in seconds."""
        return _extrapolating_interp(t, self.times, self.positions)

    def position_to_time(self, p):
        """Times in seconds of positions ``p`` (any shape) in bars."""
        return _extrapolating_interp(p, self.positions, self.times)

    def time_to_beat(self, t):
        """Beat coordinates of times ``t`` (any shape) in seconds: beat k at k, linear between beats and
        beyond both ends."""
        return _extrapolating_interp(t, self.times, np.arange(self.times.size, dtype=float))

    def beat_to_position(self, u):
        """Positions in bars of beat coordinates ``u`` (any shape; see :meth:`time_to_beat`)."""
        return _extrapolating_interp(u, np.arange(self.times.size, dtype=float), self.positions)

    # -- bars ---------------------------------------------------------------------------
    def bar_numbers(self) -> np.ndarray:
        """(K,) int: the bars whose start lies within the beats (first..last beat)."""
        lo = int(np.ceil(self.positions[0] - _POSITION_TOL))
        hi = int(np.floor(self.positions[-1] + _POSITION_TOL))
        return np.arange(lo, hi + 1)

    def first_bar_from(self, t: float = 0.0) -> int:
        """The first bar that starts at or after time ``t`` (s): the song's "Bar 1" for ``t`` = 0, as the
        beat markers and the sections number bars."""
        return int(np.ceil(float(self.time_to_position(t)) - 1e-6))

    def bar_starts(self) -> np.ndarray:
        """(K,) times in seconds of the bar starts within the beats."""
        return self.position_to_time(self.bar_numbers().astype(float))

    @property
    def num_bars(self) -> int:
        """Number of whole bars (bar start to next bar start) within the beats."""
        return max(0, len(self.bar_numbers()) - 1)

    def is_bar_start(self) -> np.ndarray:
        """(B,) bool: which beats start a bar."""
        return np.abs(self.positions - np.round(self.positions)) < _POSITION_TOL

    @property
    def num_beats(self) -> int:
        return len(self.times)

    def tempo_bpm(self) -> float:
        """Median tempo in beats per minute (a beat = a quarter bar in 4/4)."""
        seconds_per_bar = np.diff(self.times) / np.diff(self.positions)
        return float(60.0 * BEATS_PER_BAR / np.median(seconds_per_bar))

    def shifted(self, seconds: float) -> "BeatGrid":
        """The same grid ``seconds`` later."""
        return BeatGrid(self.times + seconds, self.positions, source=self.source)

    def __repr__(self) -> str:
        return (f"BeatGrid({self.num_beats} beats, {self.num_bars} bars, {self.tempo_bpm():.2f} BPM, "
                f"{self.times[0]:.3f}-{self.times[-1]:.3f} s)")


# ----------------------------------------------------------------------------- beats files

def parse_beats_text(text: str, *, source: str = "beats") -> BeatGrid:
    """Grid from the text of a beats file (see the module doc); errors name ``source`` and the line."""
    times: list[float] = []
    flags: list[bool] = []
    lines: list[int] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        bad = len(parts) > 2 or (len(parts) == 2 and parts[1].lower() != "bar")
        try:
            value = float(parts[0])
        except ValueError:
            bad = True
            value = float("nan")
        if bad or not np.isfinite(value):
            shown = raw.strip()
            shown = shown if len(shown) <= 40 else shown[:37] + "..."
            raise BeatGridError(f"{source}, line {number}: cannot read {shown!r}; each line must be a "
                                "time in seconds, optionally followed by 'bar' (e.g. '1.234 bar')")
        if times and value <= times[-1]:
            raise BeatGridError(f"{source}, line {number}: time {value:g} s does not come after the "
                                f"previous beat ({times[-1]:g} s, line {lines[-1]}); beat times must increase")
        times.append(value)
        flags.append(len(parts) == 2)
        lines.append(number)
    if sum(flags) == 0:
        raise BeatGridError(f"{source}: no beat is marked 'bar'; write 'bar' after the times that start "
                            "a bar (at least two bars are needed)")
    try:
        return BeatGrid.from_beats(np.array(times), np.array(flags, dtype=bool))
    except BeatGridError as exc:
        raise BeatGridError(f"{source}: {exc}") from None


def read_beats_file(path) -> BeatGrid:
    """Read a beats file (one time in seconds per line, 'bar' after bar starts)."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise BeatGridError(f"{path}: no such beats file; check the path") from None
    if not path.is_file():
        raise BeatGridError(f"{path}: is not a file; give a beats text file")
    if size > _MAX_BEATS_FILE_BYTES:
        raise BeatGridError(f"{path}: {size} bytes is far too large for a beats file; give a text file "
                            "with one beat time per line")
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError:
        raise BeatGridError(f"{path}: is not a text file; a beats file has one time in seconds per line") from None
    grid = parse_beats_text(text, source=str(path))
    grid.source = str(path)
    return grid


#: The comment after a beat of low confidence in a beats file.
UNSURE_COMMENT = "# unsure: listen here"


def format_beats_text(grid: BeatGrid, *, header: str | None = None, unsure=None) -> str:
    """Text of a beats file for ``grid`` (times to 0.1 ms; 'bar' on bar starts; :data:`UNSURE_COMMENT`
    after the beats flagged in ``unsure (B,)``, if given)."""
    out = []
    if header:
        out.extend(f"# {line}" for line in header.splitlines())
    out.append(f"# {grid.num_beats} beats, {grid.num_bars} bars, about {grid.tempo_bpm():.2f} BPM; "
               "one time in seconds per line, 'bar' marks a bar start")
    flags = np.zeros(grid.num_beats, bool) if unsure is None else np.asarray(unsure, dtype=bool)
    for t, is_bar, doubt in zip(grid.times, grid.is_bar_start(), flags):
        line = f"{t:.4f} bar" if is_bar else f"{t:.4f}"
        out.append(f"{line}  {UNSURE_COMMENT}" if doubt else line)
    return "\n".join(out) + "\n"


def write_beats_file(path, grid: BeatGrid, *, header: str | None = None, unsure=None) -> None:
    """Write ``grid`` as a beats file atomically (``unsure``: see :func:`format_beats_text`).

    Never a file :func:`read_beats_file` would refuse: one over its size limit raises
    :class:`BeatGridError` (e.g. ``beats --double`` of a huge grid), and the text is read back first.
    """
    from ..fileio import write_bytes_atomic

    text = format_beats_text(grid, header=header, unsure=unsure)
    data = text.encode("utf-8")
    if len(data) > _MAX_BEATS_FILE_BYTES:
        raise BeatGridError(f"{path}: {grid.num_beats} beats would make a {len(data) / 2 ** 20:.0f} MB beats file, "
                            f"over the {_MAX_BEATS_FILE_BYTES // 2 ** 20} MB a beats file may hold; this is not "
                            "one song's grid (check the input beats, or do not double them)")
    parse_beats_text(text, source=str(path))       # what the reader would say, before anything is written
    write_bytes_atomic(path, data)


def check_beats_overlap_song(grid: BeatGrid, duration: float, *, source: str = "beats") -> None:
    """Refuse beats that do not overlap the song (``duration`` s): fewer than two of them within it.

    Beats all after the song's end, before its start or at 10¹² s were danced on a grid extrapolated
    into the song; the CLI and Blender's markers share this check (``pipeline``).
    """
    inside = int(np.count_nonzero((grid.times >= 0.0) & (grid.times <= duration)))
    if inside < 2:
        raise BeatGridError(f"{source}: the beats run from {grid.times[0]:.4g} s to {grid.times[-1]:.4g} s, outside "
                            f"the song (it plays from 0 to {duration:.1f} s); give this song's beats (seconds from "
                            "its start), or detect them")


# ----------------------------------------------------------------------------- tracking

@dataclass(frozen=True)
class BeatTracking:
    """What :func:`track_beats` found.

    Attributes:
        grid: the beat grid (beats and 4/4 bar starts).
        tempo_bpm: the steady tempo of the beats (the dancing level: see ``beat_tracking``).
        beat_times: (B,) seconds.
        halved: the beats are every other beat of a faster level the tracker heard.
        phase_scores: (4,) mean bar-start evidence at the beats ≡ φ (mod 4) counted from the first beat.
        bar_phase: which beat (mod 4, from the first) starts the bars.
        onset_envelope: (F,) onset strength at the analysis frames.
        frame_rate: analysis frames per second.
        unsure: (B,) bool, the beats of low confidence (weak phase evidence or a decoded shift:
            ``beat_tracking.Tracked.unsure``); :func:`unsure_spans` gives them as time ranges.
    """

    grid: BeatGrid
    tempo_bpm: float
    beat_times: np.ndarray
    halved: bool
    phase_scores: np.ndarray
    bar_phase: int
    onset_envelope: np.ndarray
    frame_rate: float
    unsure: np.ndarray

    def unsure_spans(self) -> list[tuple[float, float]]:
        """(first, last) beat times in seconds of each run of unsure beats (:func:`unsure_spans`)."""
        return unsure_spans(self.beat_times, self.unsure)


def unsure_spans(times, unsure) -> list[tuple[float, float]]:
    """(first, last) times of each run of consecutive True in ``unsure (B,)`` over ``times (B,)``."""
    flags = np.asarray(unsure, dtype=bool)
    times = np.asarray(times, dtype=float)
    return [(float(times[a]), float(times[b - 1])) for a, b in zip(*true_runs(flags))]


def format_spans(spans: list[tuple[float, float]], limit: int = 8) -> str:
    """Time ranges as ``12.3–18.9 s, 45.0 s, ...`` (at most ``limit``, then how many more)."""
    shown = [f"{a:.1f} s" if b - a < 0.05 else f"{a:.1f}–{b:.1f} s" for a, b in spans[:limit]]
    more = len(spans) - limit
    return ", ".join(shown) + (f" and {more} more" if more > 0 else "")


def song_features(y: np.ndarray, sr: int = 22050, *, mel_power: np.ndarray | None = None):
    """The tracker's ``beat_evidence.SongFeatures`` of samples ``y (n,)`` (``mel_power (F, 128)`` if computed)."""
    from . import audio
    from .beat_evidence import SongFeatures

    if mel_power is None:
        mel_power = audio.mel_power_spectrogram(y, sr)
    return SongFeatures.from_mel_db(audio.power_to_db(mel_power), sr / audio.HOP_LENGTH)


def track_beats(y: np.ndarray, sr: int = 22050, *, mel_power: np.ndarray | None = None,
                bpm: float | None = None) -> BeatTracking:
    """Beats and 4/4 bar starts of a song (``beat_tracking.track``); see :func:`detect_beats`.

    Args:
        y: (n,) mono samples.
        mel_power: (F, 128) mel power spectrogram (``audio.mel_power_spectrogram``) if computed.
        bpm: track at this tempo (± 3 %) instead of finding it; never halved.

    Raises:
        AudioError: no onsets, no steady beat, or fewer than two bars of beats.
    """
    from . import audio
    from .beat_tracking import track
    from ..errors import AudioError

    frame_rate = sr / audio.HOP_LENGTH
    duration = len(y) / sr
    features = song_features(y, sr, mel_power=mel_power)
    hint = "give the beats with --bpm X --downbeat T or a beats file"
    if len(features) < 8 or features.onset.std() < 1e-9:
        raise AudioError(f"no beat can be found in {duration:.1f} s of audio (no onsets); {hint}")
    found = track(features, bpm=bpm)
    n_bars = 0 if found is None else int(np.sum(found.bar_positions == 0))
    if found is None or n_bars < 3:
        n = 0 if found is None else len(found.times)
        raise AudioError(f"only {n} beats in {n_bars} bar(s) found in {duration:.1f} s of audio; two bars "
                         f"are needed (give a longer song, or {hint})")
    flags = found.bar_positions == 0
    grid = BeatGrid.from_beats(found.times, flags, source="detected beats")
    index = np.arange(len(found.times))
    frames = np.clip(np.round(found.times * frame_rate).astype(int), 0, len(features) - 1)
    phase_scores = np.array([found.bar_score[frames[index % BEATS_PER_BAR == phase]].mean()
                             for phase in range(BEATS_PER_BAR)])
    return BeatTracking(grid=grid, tempo_bpm=found.tempo_bpm, beat_times=found.times, halved=found.halved,
                        phase_scores=phase_scores, bar_phase=int(np.flatnonzero(flags)[0] % BEATS_PER_BAR),
                        onset_envelope=features.onset, frame_rate=frame_rate, unsure=found.unsure)


def detect_beats(y: np.ndarray, sr: int = 22050, *, mel_power: np.ndarray | None = None) -> BeatGrid:
    """Beats and 4/4 bar starts of a song.

    Args:
        y: (n,) mono samples at ``sr``.
        mel_power: (F, 128) mel power spectrogram if already computed (shared with the features).

    Returns:
        BeatGrid of the detected beats and bar starts.

    Raises:
        AudioError: no steady beat, or fewer than two bars of beats.
    """
    return track_beats(y, sr, mel_power=mel_power).grid
