# SPDX-License-Identifier: GPL-3.0-or-later
"""``evaluate-beats``: detected beats and bar starts scored against reference beats files.

:func:`evaluate_folder` runs our tracker (and ``librosa.beat.beat_track`` as the
peer, when librosa is installed) on every song of a folder that has a
``NAME.beats.txt`` beside it, and :func:`format_table` prints the results.

All times are seconds.  Events before :data:`SKIP_SECONDS` are ignored in both
lists, as ``mir_eval`` does (a song's first seconds often have no beat to hear).

* **F-measure** (:func:`f_measure`): detected and reference events are paired
  one to one when within ±:data:`TOLERANCE_S` (a greedy left-to-right matching,
  which is a maximum matching for events on a line); F = 2PR / (P + R).
* **Beat F at half tempo** (:func:`beat_f_half`): against every other
  reference beat, the better of the two phases.
* **Level** (:func:`metrical_level`): the detected median tempo over the
  reference's, snapped to 1 (the chart's level) or 1/2 (half tempo) when within
  10 %, else its plain ratio.  **Downbeat F** compares bar starts at the detected
  level: at half tempo a bar of four half-tempo beats spans two reference bars,
  so the reference bar starts are every other one (the better phase).
* **Longest off run** (:func:`longest_off_run`): the most consecutive detected
  beats farther than the tolerance from every reference beat (a section locked
  between the real beats: the off-beat, or a 2/3 level).  Detected beats beyond
  the reference's first and last beat (± the tolerance) are not scored: a
  reference that stops early says nothing about the beats after it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TOLERANCE_S = 0.070
SKIP_SECONDS = 5.0


def _trim(times, skip: float = SKIP_SECONDS) -> np.ndarray:
    times = np.sort(np.asarray(times, dtype=float).reshape(-1))
    return times[times >= skip]


def _within(times, reference, tolerance: float = TOLERANCE_S) -> np.ndarray:
    """``times`` inside the reference's span (first - tolerance .. last + tolerance)."""
    times = np.asarray(times, dtype=float)
    if len(reference) == 0:
        return times
    return times[(times >= np.min(reference) - tolerance) & (times <= np.max(reference) + tolerance)]


def matched_count(detected, reference, tolerance: float = TOLERANCE_S) -> int:
    """Number of one-to-one pairs of sorted ``detected (D,)`` and ``reference (R,)`` within ``tolerance``."""
    i = j = hits = 0
    while i < len(detected) and j < len(reference):
        d = detected[i] - reference[j]
        if abs(d) <= tolerance:
            hits += 1
            i += 1
            j += 1
        elif d < 0:
            i += 1
        else:
            j += 1
    return hits


def f_measure(detected, reference, tolerance: float = TOLERANCE_S, skip: float = SKIP_SECONDS) -> float:
    """F-measure of event times ``detected (D,)`` against ``reference (R,)`` (0 when either is empty)."""
    det, ref = _trim(_within(detected, reference, tolerance), skip), _trim(reference, skip)
    if len(det) == 0 or len(ref) == 0:
        return 0.0
    hits = matched_count(det, ref, tolerance)
    return 0.0 if hits == 0 else 2.0 * hits / (len(det) + len(ref))


def beat_f_half(detected, reference, tolerance: float = TOLERANCE_S, skip: float = SKIP_SECONDS) -> float:
    """F-measure against every other reference beat, the better of the two phases."""
    reference = np.sort(np.asarray(reference, dtype=float))
    return max(f_measure(detected, reference[phase::2], tolerance, skip) for phase in (0, 1))


def metrical_level(detected_bpm: float, reference_bpm: float) -> float:
    """1.0 or 0.5 when the detected tempo is within 10 % of the reference's or its half, else the ratio."""
    ratio = detected_bpm / reference_bpm
    for level in (1.0, 0.5):
        if abs(ratio / level - 1.0) < 0.10:
            return level
    return ratio


def downbeat_f(detected_bars, reference_bars, level: float, tolerance: float = TOLERANCE_S,
               skip: float = SKIP_SECONDS) -> float:
    """Bar-start F-measure at the detected ``level`` (see the module doc; 0.0 at other levels)."""
    reference_bars = np.sort(np.asarray(reference_bars, dtype=float))
    if level == 1.0:
        return f_measure(detected_bars, reference_bars, tolerance, skip)
    if level == 0.5:
        return max(f_measure(detected_bars, reference_bars[phase::2], tolerance, skip) for phase in (0, 1))
    return 0.0


def longest_off_run(detected, reference, tolerance: float = TOLERANCE_S, skip: float = SKIP_SECONDS) -> int:
    """Most consecutive detected beats farther than ``tolerance`` from every reference beat."""
    ref = np.sort(np.asarray(reference, dtype=float))
    det = _trim(_within(detected, ref, tolerance), skip)
    if len(det) < 2 or len(ref) < 2:
        return len(det)
    k = np.clip(np.searchsorted(ref, det), 1, len(ref) - 1)
    distance = np.minimum(np.abs(det - ref[k - 1]), np.abs(det - ref[k]))
    off = distance > tolerance
    best = run = 0
    for flag in off:
        run = run + 1 if flag else 0
        best = max(best, run)
    return best


@dataclass(frozen=True)
class BeatScores:
    """One tracker's scores on one song (see the module doc)."""

    tempo_bpm: float
    reference_bpm: float
    level: float
    beat_f: float
    beat_f_half: float
    downbeat_f: float | None
    longest_off_run: int

    @property
    def beat_f_best(self) -> float:
        """The better of the beat F at the reference's level and at half tempo."""
        return max(self.beat_f, self.beat_f_half)


def score_beats(beat_times, bar_times, tempo_bpm: float, reference_grid) -> BeatScores:
    """Scores of detected ``beat_times (B,)`` and ``bar_times (K,)`` (None: no bars) against a BeatGrid."""
    ref_beats = reference_grid.times
    ref_bars = reference_grid.bar_starts()
    reference_bpm = reference_grid.tempo_bpm()
    level = metrical_level(tempo_bpm, reference_bpm)
    return BeatScores(
        tempo_bpm=float(tempo_bpm), reference_bpm=float(reference_bpm), level=float(level),
        beat_f=f_measure(beat_times, ref_beats), beat_f_half=beat_f_half(beat_times, ref_beats),
        downbeat_f=None if bar_times is None else downbeat_f(bar_times, ref_bars, level),
        longest_off_run=longest_off_run(beat_times, ref_beats))


# ----------------------------------------------------------------------------- the command's runner

@dataclass(frozen=True)
class SongResult:
    """One song of ``evaluate-beats``: our scores, the peer's (None without librosa), seconds taken."""

    name: str
    duration: float
    ours: BeatScores
    peer: BeatScores | None
    seconds: float


def songs_with_references(folder) -> list[tuple["Path", "Path"]]:
    """(audio file, NAME.beats.txt) pairs of ``folder``, sorted by name.

    Raises:
        UserInputError: not a folder, or no song with a reference beside it.
    """
    from pathlib import Path

    from .audio import AUDIO_SUFFIXES
    from ..errors import UserInputError

    folder = Path(folder)
    if not folder.is_dir():
        raise UserInputError(f"{folder}: no such folder; give a folder of songs with NAME.beats.txt beside them")
    pairs = []
    for path in sorted(folder.iterdir()):
        reference = path.with_name(path.stem + ".beats.txt")
        if path.suffix.lower() in AUDIO_SUFFIXES and reference.is_file():
            pairs.append((path, reference))
    if not pairs:
        raise UserInputError(f"{folder}: no song (wav, flac, ogg, mp3) with a NAME.beats.txt reference beside it; "
                             "write references with 'beats SONG -o NAME.beats.txt' and correct them")
    return pairs


def peer_beats(y: np.ndarray, sr: int) -> tuple[np.ndarray, float] | None:
    """(beat times (B,), tempo BPM) of ``librosa.beat.beat_track`` with its defaults, or None without librosa."""
    from . import audio

    audio.ensure_numba_cache()
    try:
        import librosa
    except ImportError:
        return None
    tempo, frames = librosa.beat.beat_track(y=y, sr=sr)
    return librosa.frames_to_time(frames, sr=sr), float(np.atleast_1d(tempo)[0])


def evaluate_folder(folder, *, peer: bool = True, progress=None) -> list[SongResult]:
    """Scores of our tracker (and librosa's, if ``peer`` and installed) on every referenced song of ``folder``.

    Args:
        progress: ``progress(fraction, message)`` or None.
    """
    import time

    from . import audio, beats

    results = []
    pairs = songs_with_references(folder)
    for i, (song, reference_path) in enumerate(pairs):
        if progress is not None:
            progress(i / len(pairs), song.name)
        reference = beats.read_beats_file(reference_path)
        y, sr = audio.load_audio(song)
        started = time.perf_counter()
        tracking = beats.track_beats(y, sr)
        seconds = time.perf_counter() - started
        grid = tracking.grid
        ours = score_beats(grid.times, grid.bar_starts(), tracking.tempo_bpm, reference)
        theirs = peer_beats(y, sr) if peer else None
        peer_scores = None if theirs is None else score_beats(theirs[0], None, theirs[1], reference)
        results.append(SongResult(song.stem, len(y) / sr, ours, peer_scores, seconds))
    if progress is not None:
        progress(1.0, "done")
    return results


def _level(level: float) -> str:
    return {1.0: "chart", 0.5: "½"}.get(level, f"×{level:.2f}")


def format_table(results: list[SongResult]) -> str:
    """A markdown table of the results, a mean row, and the definitions in one line."""
    with_peer = any(r.peer is not None for r in results)
    head = ["song", "reference BPM", "ours: BPM (level)", "beat F", "beat F ½", "best", "downbeat F", "off run"]
    if with_peer:
        head += ["librosa: BPM (level)", "beat F", "beat F ½", "best", "off run"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def cells(s: BeatScores, bars: bool) -> list[str]:
        out = [f"{s.tempo_bpm:.1f} ({_level(s.level)})", f"{s.beat_f:.2f}", f"{s.beat_f_half:.2f}",
               f"**{s.beat_f_best:.2f}**"]
        if bars:
            out.append("—" if s.downbeat_f is None else f"{s.downbeat_f:.2f}")
        return out + [str(s.longest_off_run)]

    for r in results:
        row = [r.name, f"{r.ours.reference_bpm:.1f}"] + cells(r.ours, True)
        if with_peer:
            row += cells(r.peer, False) if r.peer is not None else ["—"] * 5
        rows.append("| " + " | ".join(row) + " |")
    if len(results) > 1:
        def mean(values):
            return f"{np.mean(values):.2f}"
        ours = [r.ours for r in results]
        row = ["mean", "", "", mean([s.beat_f for s in ours]), mean([s.beat_f_half for s in ours]),
               f"**{mean([s.beat_f_best for s in ours])}**", mean([s.downbeat_f for s in ours]),
               f"{max(s.longest_off_run for s in ours)} (max)"]
        peers = [r.peer for r in results if r.peer is not None]
        if with_peer:
            row += ["", mean([s.beat_f for s in peers]), mean([s.beat_f_half for s in peers]),
                    f"**{mean([s.beat_f_best for s in peers])}**", f"{max(s.longest_off_run for s in peers)} (max)"]
        rows.append("| " + " | ".join(row) + " |")
    rows.append("")
    rows.append(f"Beat F: F-measure at ±{TOLERANCE_S * 1000:.0f} ms against the reference's beats, and (½) against "
                f"every other one (the better phase); best: the better of the two; beats before {SKIP_SECONDS:g} s are not scored. Downbeat F: "
                "bar starts at the detected level (at half tempo, against every other reference bar). Off run: the "
                "most consecutive detected beats more than "
                f"{TOLERANCE_S * 1000:.0f} ms from every reference beat.")
    return "\n".join(rows) + "\n"
