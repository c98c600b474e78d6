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
* **Low confidence** (:func:`confidence_of`): of the scored beats, how many the
  tracker called unsure, how many are errors (farther than the tolerance from
  every reference beat), and how the two meet: the errors it flagged, and the
  flagged beats that are errors.
* **Leave-one-out** (``beat_refit.leave_one_out``): each song tracked with the
  fitted weights refitted on the folder's other songs and the stress songs.
* **Stress songs** (``synth.STRESS_SONGS``): synthesised rock songs whose beats
  are known, scored like the folder's songs.
"""
from __future__ import annotations

from dataclasses import dataclass, field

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
class Confidence:
    """How the unsure beats of one song meet its errors (counts over the scored beats)."""

    beats: int
    unsure: int
    errors: int
    errors_unsure: int

    def __add__(self, other: "Confidence") -> "Confidence":
        return Confidence(self.beats + other.beats, self.unsure + other.unsure, self.errors + other.errors,
                          self.errors_unsure + other.errors_unsure)


def confidence_of(beat_times, unsure, reference, tolerance: float = TOLERANCE_S,
                  skip: float = SKIP_SECONDS) -> Confidence:
    """Counts of the detected beats ``beat_times (B,)`` within the reference's span from ``skip`` s on: all,
    flagged in ``unsure (B,)``, farther than ``tolerance`` from every time of ``reference (R,)``, both."""
    t = np.asarray(beat_times, dtype=float)
    ref = np.sort(np.asarray(reference, dtype=float))
    scored = (t >= skip) & (t >= ref[0] - tolerance) & (t <= ref[-1] + tolerance)
    k = np.clip(np.searchsorted(ref, t), 1, len(ref) - 1)
    error = np.minimum(np.abs(t - ref[k - 1]), np.abs(t - ref[k])) > tolerance
    flags = np.asarray(unsure, dtype=bool)
    return Confidence(int(scored.sum()), int((flags & scored).sum()), int((error & scored).sum()),
                      int((error & flags & scored).sum()))


@dataclass(frozen=True)
class SongResult:
    """One song of ``evaluate-beats``: our scores, the peer's (None without librosa), seconds taken, how its
    unsure beats meet its errors, and its scores with the weights refitted without it (``beat_refit.HeldOut``)."""

    name: str
    duration: float
    ours: BeatScores
    peer: BeatScores | None
    seconds: float
    confidence: Confidence | None = None
    loo: object | None = None


@dataclass(frozen=True)
class Evaluation:
    """What ``evaluate-beats`` found: the folder's songs, the stress songs, the weights fitted on all of them
    (None without a leave-one-out refit)."""

    songs: list[SongResult]
    stress: list[SongResult] = field(default_factory=list)
    fitted: object | None = None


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


def evaluate_song(name: str, y: np.ndarray, sr: int, reference, *, peer: bool = True):
    """(SongResult, its SongFeatures) of our tracker (and librosa's, if ``peer``) on samples ``y (n,)``."""
    import time

    from . import beats

    started = time.perf_counter()
    tracking = beats.track_beats(y, sr)
    seconds = time.perf_counter() - started
    grid = tracking.grid
    ours = score_beats(grid.times, grid.bar_starts(), tracking.tempo_bpm, reference)
    theirs = peer_beats(y, sr) if peer else None
    peer_scores = None if theirs is None else score_beats(theirs[0], None, theirs[1], reference)
    confidence = confidence_of(grid.times, tracking.unsure, reference.times)
    return (SongResult(name, len(y) / sr, ours, peer_scores, seconds, confidence), beats.song_features(y, sr))


def evaluate_folder(folder, *, peer: bool = True, stress: bool = True, leave_one_out: bool = True,
                    progress=None) -> Evaluation:
    """Our tracker (and librosa's, if ``peer`` and installed) on every referenced song of ``folder`` and (with
    ``stress``) on the stress songs; with ``leave_one_out`` (two songs or more), each song of the folder also
    with the weights refitted without it.

    Args:
        progress: ``progress(fraction, message)`` or None.
    """
    from dataclasses import replace

    from . import audio, beat_refit, beats, synth

    pairs = songs_with_references(folder)
    names = list(synth.STRESS_SONGS) if stress else []
    refit = leave_one_out and len(pairs) >= 2
    share = 0.3 if refit else 1.0
    total = len(pairs) + len(names)

    def report(i, message):
        if progress is not None:
            progress(share * i / total, message)

    results, cases = [], []
    for i, (song, reference_path) in enumerate(pairs):
        report(i, song.name)
        reference = beats.read_beats_file(reference_path)
        y, sr = audio.load_audio(song)
        result, features = evaluate_song(song.stem, y, sr, reference, peer=peer)
        results.append(result)
        cases.append(beat_refit.Case(song.stem, features, reference))
    stressed, stress_cases = [], []
    for j, name in enumerate(names):
        report(len(pairs) + j, f"stress song {name}")
        y, sr, truth = synth.stress_song(name)
        result, features = evaluate_song(name, y, sr, truth, peer=peer)
        stressed.append(result)
        stress_cases.append(beat_refit.Case(name, features, truth))
    fitted = None
    if refit:
        def refit_progress(fraction, message):
            if progress is not None:
                progress(share + (1.0 - share) * fraction, message)

        held, fitted = beat_refit.leave_one_out(cases, stress_cases, refit_progress)
        results = [replace(r, loo=h) for r, h in zip(results, held)]
    if progress is not None:
        progress(1.0, "done")
    return Evaluation(results, stressed, fitted)


def _level(level: float) -> str:
    return {1.0: "chart", 0.5: "½"}.get(level, f"×{level:.2f}")


def format_table(results: list[SongResult]) -> str:
    """A markdown table of the results, a mean row, and the definitions in one line."""
    with_peer = any(r.peer is not None for r in results)
    with_loo = any(r.loo is not None for r in results)
    head = ["song", "reference BPM", "ours: BPM (level)", "beat F", "beat F ½", "best", "downbeat F", "off run"]
    if with_loo:
        head += ["leave-one-out: best", "downbeat F"]
    if with_peer:
        head += ["librosa: BPM (level)", "beat F", "beat F ½", "best", "off run"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def cells(s: BeatScores, bars: bool) -> list[str]:
        out = [f"{s.tempo_bpm:.1f} ({_level(s.level)})", f"{s.beat_f:.2f}", f"{s.beat_f_half:.2f}",
               f"**{s.beat_f_best:.2f}**"]
        if bars:
            out.append("—" if s.downbeat_f is None else f"{s.downbeat_f:.2f}")
        return out + [str(s.longest_off_run)]

    def loo_cells(r) -> list[str]:
        if r.loo is None:
            return ["—", "—"]
        return [f"**{r.loo.scores.beat_f_best:.2f}**", f"{r.loo.scores.downbeat_f or 0.0:.2f}"]

    for r in results:
        row = [r.name, f"{r.ours.reference_bpm:.1f}"] + cells(r.ours, True)
        if with_loo:
            row += loo_cells(r)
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
        if with_loo:
            held = [r.loo.scores for r in results if r.loo is not None]
            row += [f"**{mean([s.beat_f_best for s in held])}**", mean([s.downbeat_f or 0.0 for s in held])]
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
                f"{TOLERANCE_S * 1000:.0f} ms from every reference beat."
                + (" Leave-one-out: the song tracked with the fitted weights refitted without it (the fits "
                   "below)." if with_loo else ""))
    return "\n".join(rows) + "\n"


def format_confidence(results: list[SongResult]) -> str:
    """A markdown table of how each song's unsure beats meet its errors, and the songs pooled."""
    rows = ["| song | beats scored | unsure | errors | errors unsure | unsure that are errors |", "|---|---|---|---|---|---|"]

    def line(name: str, c: Confidence) -> str:
        caught = f"{c.errors_unsure} ({c.errors_unsure / c.errors:.0%})" if c.errors else "—"
        right = f"{c.errors_unsure / c.unsure:.0%}" if c.unsure else "—"
        return f"| {name} | {c.beats} | {c.unsure} ({c.unsure / max(c.beats, 1):.0%}) | {c.errors} | {caught} | {right} |"

    scored = [r for r in results if r.confidence is not None]
    rows += [line(r.name, r.confidence) for r in scored]
    if len(scored) > 1:
        pooled = scored[0].confidence
        for r in scored[1:]:
            pooled = pooled + r.confidence
        rows.append(line("all", pooled))
    rows.append("")
    rows.append(f"Unsure: beats the tracker reports as of low confidence (weak phase evidence or a decoded shift); "
                f"errors: scored beats more than {TOLERANCE_S * 1000:.0f} ms from every reference beat.")
    return "\n".join(rows) + "\n"


def format_report(evaluation: Evaluation) -> str:
    """Every table of ``evaluate-beats``: the folder's songs, their confidence, the stress songs, the fits."""
    from .beat_refit import describe

    out = [format_table(evaluation.songs)]
    held = [r for r in evaluation.songs if r.loo is not None]
    if held:
        on = "the other songs" + (" and the stress songs" if evaluation.stress else "")
        out.append(f"Leave-one-out fits on {on} (" + "; ".join(f"without {r.name}: {describe(r.loo.settings)}" for r in held)
                   + f"); fitted on every song: {describe(evaluation.fitted)}.\n")
    out.append("Low confidence:\n\n" + format_confidence(evaluation.songs + evaluation.stress))
    if evaluation.stress:
        out.append("Synthesised stress songs (eighth-note chugs; kick on 1 and 3, snare on 2 and 4; "
                   "`synth.STRESS_SONGS`):\n\n" + format_table(evaluation.stress))
    return "\n".join(out)
