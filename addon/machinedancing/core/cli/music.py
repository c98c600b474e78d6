# SPDX-License-Identifier: GPL-3.0-or-later
"""Audio commands.

    beats AUDIO_OR_BEATS [-o beats.txt] [--bpm X [--downbeat T]] [--halve | --double]
                         [--shift-beats ±0.5] [--shift-bars N] [--from T]
    evaluate-beats DIR [--no-peer] [--no-stress] [--no-loo] [-q]

``beats`` detects (or lays with --bpm/--downbeat) a song's beats and bars, or
reads a beats file (a ``.txt`` argument), applies the corrections asked for
(``beat_edits``: tempo halved or doubled first, then the beats moved by half a
beat, then bar starts shifted), and writes a beats file; detected beats of low
confidence are listed as time ranges (and marked in the file).
``evaluate-beats`` scores the tracker against references (``beat_evaluation``).  Bad input (unreadable or silent audio, a song shorter
than two bars, a bad tempo) is one line on stderr and exit code 2, through :mod:`.dispatch`.
"""
from __future__ import annotations

import sys
from pathlib import Path


def add_commands(subparsers) -> None:
    """Add this module's commands to the top-level ``subparsers``."""
    p = subparsers.add_parser(
        "beats", help="find a song's beats and bar starts (4/4), or correct a beats file",
        description="Detect the beats and the bar starts (4/4) of AUDIO, or lay a constant-tempo "
                    "grid with --bpm and --downbeat, and write them as a beats file: one time in "
                    "seconds per line, the word 'bar' after the times that start a bar, '#' "
                    "comments allowed. Given a beats file (.txt) instead of a song, read it. Then "
                    "--halve / --double / --shift-bars correct the grid. Edit the file to correct "
                    "the beats and pass it to 'generate --beats'.")
    p.add_argument("audio", metavar="AUDIO_OR_BEATS",
                   help="the song (wav, flac, ogg or mp3), or a beats file (.txt) to correct")
    p.add_argument("-o", "--output", metavar="BEATS.txt",
                   help="where to write the beats file (atomically; may be the file read); without it the "
                        "file's text goes to standard output and the summary to standard error")
    p.add_argument("--bpm", type=float, metavar="X",
                   help="the tempo in beats per minute (with --downbeat: a constant grid; "
                        "alone: beats tracked at this tempo, bar starts detected)")
    p.add_argument("--downbeat", type=float, metavar="T",
                   help="the time in seconds of a beat that starts a bar (needs --bpm)")
    tempo = p.add_mutually_exclusive_group()
    tempo.add_argument("--halve", action="store_true",
                       help="half the tempo: keep beats 1 and 3 of every bar, two bars become one")
    tempo.add_argument("--double", action="store_true",
                       help="double the tempo: a beat between every two, every bar becomes two")
    p.add_argument("--shift-beats", type=float, metavar="±0.5", default=0.0,
                   help="move every beat half a beat later (0.5) or earlier (-0.5), keeping the bars "
                        "(the tracker sat on the off-beat)")
    p.add_argument("--shift-bars", type=int, metavar="N", default=0,
                   help="move every bar start N beats later (N > 0) or earlier (N < 0)")
    p.add_argument("--from", dest="shift_from", type=float, metavar="T",
                   help="with --shift-beats / --shift-bars: only the beats or bar starts from T seconds on")
    p.set_defaults(run=run_beats)

    e = subparsers.add_parser(
        "evaluate-beats", help="score the beat tracker against reference beats files",
        description="For every song in DIR with a NAME.beats.txt reference beside it: the detected and the "
                    "reference tempo, beat F-measure (±70 ms) at the reference's level and at half tempo, "
                    "downbeat F-measure, and the longest run of detected beats off the reference; the same "
                    "for librosa's beat_track as the peer (when librosa is installed); each song again with "
                    "the tracker's fitted weights refitted without it (leave-one-out); how the beats of low "
                    "confidence meet the real errors; and the synthesised stress songs. Prints markdown tables.")
    e.add_argument("folder", metavar="DIR", help="a folder of songs with NAME.beats.txt references")
    e.add_argument("--no-peer", action="store_true", help="leave out librosa's beat_track")
    e.add_argument("--no-stress", action="store_true", help="leave out the synthesised stress songs (also from "
                                                          "the leave-one-out fits)")
    e.add_argument("--no-loo", action="store_true", help="leave out the leave-one-out refit (the slow part)")
    e.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    e.set_defaults(run=run_evaluate_beats)


def _is_beats_file(path: str) -> bool:
    return Path(path).suffix.lower() == ".txt"


def _read_grid(args):
    """(grid, how it was found, song duration or None, the BeatTracking or None) from the audio or beats
    file of ``args``."""
    from ..music import audio, beats
    from ..errors import AudioError, BeatGridError

    if args.downbeat is not None and args.bpm is None:
        raise BeatGridError("--downbeat needs --bpm: give both, e.g. --bpm 128 --downbeat 0.52")
    if _is_beats_file(args.audio):
        if args.bpm is not None:
            raise BeatGridError(f"{args.audio}: --bpm and --downbeat apply to a song, not to a beats file")
        return beats.read_beats_file(args.audio), f"read from {args.audio}", None, None
    if args.bpm is not None:
        beats.check_bpm(args.bpm)                     # the range generate takes too
    y, sr = audio.load_audio(args.audio)
    duration = len(y) / sr
    if args.bpm is not None and args.downbeat is not None:
        grid = beats.BeatGrid.from_bpm(args.bpm, args.downbeat, duration, source=args.audio)
        return grid, f"constant grid at {args.bpm:g} BPM, bar start at {args.downbeat:g} s", duration, None
    try:
        tracking = beats.track_beats(y, sr, bpm=args.bpm)
    except AudioError as exc:                     # the tracker does not know the file's name
        raise AudioError(f"{args.audio}: {exc}") from None
    how = "detected" if args.bpm is None else f"tracked at {args.bpm:g} BPM"
    if tracking.halved:
        how += ", half the tempo heard (a fast song)"
    return tracking.grid, how, duration, tracking


def _corrected(grid, args):
    """``grid`` with the corrections of ``args`` applied, and the words saying which."""
    from ..music import beat_edits
    from ..errors import BeatGridError

    done = []
    if args.halve:
        grid = beat_edits.halve_tempo(grid)
        done.append("tempo halved")
    elif args.double:
        grid = beat_edits.double_tempo(grid)
        done.append("tempo doubled")
    if args.shift_from is not None and not (args.shift_bars or args.shift_beats):
        raise BeatGridError("--from needs --shift-beats or --shift-bars: e.g. --shift-beats 0.5 --from 42.5")
    where = "" if args.shift_from is None else f" from {args.shift_from:g} s"
    if args.shift_beats:
        if args.shift_beats not in (0.5, -0.5):
            raise BeatGridError(f"--shift-beats {args.shift_beats:g}: the beats move by half a beat, 0.5 (later) "
                                "or -0.5 (earlier); to move the bar starts by whole beats use --shift-bars N")
        grid = beat_edits.shift_half_beat(grid, 1 if args.shift_beats > 0 else -1, from_time=args.shift_from)
        done.append(f"beats half a beat {'later' if args.shift_beats > 0 else 'earlier'}{where}")
    if args.shift_bars:
        grid = beat_edits.shift_bars(grid, args.shift_bars, from_time=args.shift_from)
        done.append(f"bar starts {abs(args.shift_bars)} beat(s) {'later' if args.shift_bars > 0 else 'earlier'}{where}")
    return grid, done


def run_beats(args) -> int:
    from ..music import audio, beats

    grid, how, duration, tracking = _read_grid(args)
    detected = grid
    grid, done = _corrected(grid, args)
    if done:
        how += "; " + ", ".join(done)
    if duration is not None:
        audio.check_covers_two_bars(duration, grid, path=args.audio)
    header = f"beats of {args.audio} ({how}); written by machinedancing beats"
    unsure, doubt = None, ""
    if tracking is not None and grid is detected and tracking.unsure.any():
        unsure = tracking.unsure                       # (corrected beats have been listened to)
        spans = tracking.unsure_spans()
        doubt = (f"; low confidence (listen there, marked '{beats.UNSURE_COMMENT[2:]}' in the file) at "
                 f"{beats.format_spans(spans)}")
        header += f"\nlow confidence (weak phase evidence or a decoded shift): {beats.format_spans(spans, 1000)}"
    length = f"{duration:.1f} s, " if duration is not None else ""
    summary = (f"{args.audio}: {length}{grid.tempo_bpm():.2f} BPM, {grid.num_beats} beats, "
               f"{grid.num_bars} bars, first bar at {grid.bar_starts()[0]:.3f} s ({how}){doubt}")
    if args.output:
        beats.write_beats_file(args.output, grid, header=header, unsure=unsure)
        print(f"{summary}; written to {args.output}")
    else:
        sys.stdout.write(beats.format_beats_text(grid, header=header, unsure=unsure))
        print(summary, file=sys.stderr)
    return 0


def run_evaluate_beats(args) -> int:
    from ..music import beat_evaluation
    from .model import ProgressBar

    with ProgressBar("tracking", enabled=not args.quiet) as bar:
        evaluation = beat_evaluation.evaluate_folder(args.folder, peer=not args.no_peer, stress=not args.no_stress,
                                                     leave_one_out=not args.no_loo, progress=bar)
    if not args.no_peer and all(r.peer is None for r in evaluation.songs):
        print("librosa is not installed: the peer columns are left out", file=sys.stderr)
    sys.stdout.write(beat_evaluation.format_report(evaluation))
    return 0
