# SPDX-License-Identifier: GPL-3.0-or-later
"""Model commands: ``train``, ``generate``, ``info``.

    python -m machinedancing train MANIFEST_OR_DIR -o model.npz [--vocab K] [--music K] [--seed N]
    python -m machinedancing generate AUDIO -o OUT.vmd [-m MODEL] [--beats FILE | --bpm X --downbeat T]
                                        [--seed N] [--variation F] [--beat-accent A] [--fk-legs]
                                        [--npz OUT.npz]
    python -m machinedancing info [MODEL] [--json]

Bad input is one line on stderr and exit code 2 (the dispatcher in :mod:`.dispatch`);
outputs are written through a temporary file and a rename.
"""
from __future__ import annotations

import json
import sys
import time

from ..errors import UserInputError
from .direct import add_direct_arguments


def add_commands(subparsers) -> None:
    """Add ``train``, ``generate`` and ``info`` to the top-level ``subparsers``."""
    from ..model.beat_accent import DEFAULT_BEAT_ACCENT

    train = subparsers.add_parser(
        "train", help="train a model from MMD dances paired with songs",
        description="Train a MachineDancing model from a training manifest (TOML: dances, songs, "
                    "offsets, beat grids) or a folder of VMD dances with songs of the same name. "
                    "Needs at least one dance paired with its song.")
    train.add_argument("source", metavar="MANIFEST_OR_DIR", help="a training manifest (.toml) or a folder")
    train.add_argument("-o", "--output", required=True, metavar="MODEL.npz", help="where to write the model")
    train.add_argument("--vocab", type=int, default=None, metavar="K",
                       help="number of dance vocabularies (default: the manifest's n_vocab, else chosen by BIC)")
    train.add_argument("--music", type=int, default=None, metavar="K",
                       help="number of music clusters (default: the manifest's n_music, else chosen by BIC)")
    train.add_argument("--seed", type=int, default=None, help="clustering seed (default: the manifest's seed, else 0)")
    train.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    train.set_defaults(run=run_train)

    gen = subparsers.add_parser(
        "generate", help="generate a dance for a song, as a VMD",
        description="Generate a beat-synchronised dance for a song and write it as a VMD motion "
                    "(30 fps, frame 0 = the song's start), playable in MikuMikuDance on a standard model: "
                    "the feet planted (a standing foot stays where it landed, the lowest sole on the "
                    "floor) and the legs keyed as MMD dances key them, through 足ＩＫ and つま先ＩＫ with "
                    "IK on, besides rotation keys for センター and 19 bones.")
    gen.add_argument("audio", metavar="AUDIO", help="the song (wav, flac, ogg or mp3)")
    gen.add_argument("-o", "--output", default=None, metavar="OUT.vmd", help="the VMD to write")
    gen.add_argument("-m", "--model", default=None, metavar="MODEL",
                     help="a model file (default: the bundled model)")
    gen.add_argument("--beats", default=None, metavar="FILE",
                     help="a beats file (one time in seconds per line, 'bar' after bar starts) "
                          "instead of detecting beats")
    gen.add_argument("--bpm", type=float, default=None, metavar="X", help="constant tempo (with --downbeat)")
    gen.add_argument("--downbeat", type=float, default=None, metavar="T",
                     help="time in seconds of a bar start (with --bpm)")
    gen.add_argument("--seed", type=int, default=None,
                     help="seed of the variation (default 0; with --redo: the new bars' seed)")
    gen.add_argument("--variation", type=float, default=0.0, metavar="F",
                     help="0 = the most likely motion (default); > 0 adds F x a random posterior "
                          "deviation (try 0.5-1)")
    gen.add_argument("--beat-accent", type=float, default=None, metavar="A",
                     help="0-1: how much the motion slows into each beat and hurries between beats "
                          f"(a warp of time within each beat; 0 = off, 1 = a stop on every beat; "
                          f"default {DEFAULT_BEAT_ACCENT:g})")
    gen.add_argument("--no-repeats", action="store_true",
                     help="do not dance repeated music with the moves of its first occurrence, nor "
                          "contrasting sections with different moves (the song's structure is not followed)")
    gen.add_argument("--repeats", choices=("same", "mirror", "vary"), default="same",
                     help="how a repeat is danced: the same moves (default), mirrored left to right "
                          "every other time, or varied (a posterior draw of the same moves)")
    gen.add_argument("--no-energy", action="store_true",
                     help="the moves' energy does not follow the music's intensity (quiet bars calmer, "
                          "loud bars livelier)")
    gen.add_argument("--fk-legs", action="store_true",
                     help="key the legs by their rotations (FK) with leg IK switched off, as before "
                          "(the feet still planted)")
    add_key_arguments(gen, "By default the VMD has sparse bezier keys (like a hand-made dance; keys "
                           "prefer beats and half-beats) that play back within the tolerances below at "
                           "every frame (the IK bones within 0.1 units, a standing foot one held key).")
    gen.add_argument("--npz", default=None, metavar="OUT.npz",
                     help="also write the poses (T x 79), times, bars, vocabularies and beats as .npz")
    gen.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    add_direct_arguments(gen)
    gen.set_defaults(run=run_generate)

    info = subparsers.add_parser(
        "info", help="describe a model file",
        description="Print a model's format version, vocabularies, music clusters, training "
                    "data and the data's terms of use.")
    info.add_argument("model", metavar="MODEL", nargs="?", default=None,
                      help="a model file (default: the bundled model)")
    info.add_argument("--json", action="store_true", help="print the model's metadata as JSON")
    info.set_defaults(run=run_info)


class ProgressBar:
    """A progress bar on stderr: redrawn in place on a terminal, a line per 10 % otherwise.

    Used as a context manager: on a terminal the bar stays on its line when the
    work succeeds, and is wiped when it fails, so the error message stands alone.
    """

    WIDTH = 30

    def __init__(self, title: str, *, enabled: bool = True, stream=None):
        self.title = title
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.last_decile = -1
        self.t0 = time.perf_counter()
        self.drawn = False

    def __call__(self, fraction: float, message: str = "") -> None:
        if not self.enabled:
            return
        fraction = min(max(float(fraction), 0.0), 1.0)
        filled = int(round(fraction * self.WIDTH))
        bar = "#" * filled + "." * (self.WIDTH - filled)
        line = f"{self.title} [{bar}] {100 * fraction:3.0f}%  {message}"
        if self.tty:
            self.stream.write("\r" + line[:120].ljust(120))
            self.drawn = True
        else:
            decile = int(fraction * 10)
            if decile > self.last_decile:
                self.last_decile = decile
                self.stream.write(line + "\n")
        self.stream.flush()

    def __enter__(self) -> "ProgressBar":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(failed=exc_type is not None)

    def close(self, failed: bool = False) -> None:
        """End the bar: keep it on its line, or on failure wipe it so the error stands alone."""
        if self.enabled and self.drawn:
            self.stream.write("\r" + " " * 120 + "\r" if failed else "\n")
            self.stream.flush()
        self.drawn = False


def run_train(args) -> int:
    from ..pipeline import train

    with ProgressBar("train", enabled=not args.quiet) as bar:
        model, summary = train(args.source, n_vocab=args.vocab, n_music=args.music, seed=args.seed,
                               progress=bar)
        model.save(args.output)
    print(f"{args.output}: {model.n_vocab} dance vocabularies, {model.n_music} music clusters from "
          f"{summary['windows']} windows of {len(summary['dances'])} dance(s) "
          f"in {summary.get('total_seconds', summary['training_seconds'])} s")
    return 0


def direction_of(args):
    """The ``song_plan.Direction`` of ``generate``'s --no-repeats, --repeats and --no-energy."""
    from ..model.song_plan import Direction

    return Direction(follow_repeats=not args.no_repeats, repeat_mode=args.repeats,
                     follow_energy=not args.no_energy)


def run_generate(args) -> int:
    from ..fileio import all_or_none, check_output_path
    from ..pipeline import generate_dance, write_dance_npz, write_dance_vmd
    from .direct import OPERATIONS, run_planned

    if args.plan is not None or args.plan_out is not None or any(getattr(args, n) is not None for n in OPERATIONS):
        if args.npz is not None:
            raise UserInputError("--npz is not written with --plan / --plan-out; generate without them for it")
        return run_planned(args, key_tolerance, direction_of(args))
    if args.output is None:
        raise UserInputError("give the VMD to write with -o OUT.vmd")
    args.seed = 0 if args.seed is None else args.seed
    # both checked first, so that a bad --npz does not fail after the VMD is written
    check_output_path(args.output, option="-o", example="dance.vmd")
    if args.npz is not None:
        check_output_path(args.npz, option="--npz", example="dance.npz")
    tolerance = key_tolerance(args.rotation_tolerance, args.position_tolerance)
    with ProgressBar("generate", enabled=not args.quiet) as bar:
        dance = generate_dance(args.audio, beats=args.beats, bpm=args.bpm, downbeat=args.downbeat,
                               model=args.model, fps=30.0, seed=args.seed, variation=args.variation,
                               beat_accent=args.beat_accent, direction=direction_of(args),
                               progress=lambda f, m="": bar(0.9 * f, m))
        bar(0.9, "every frame's keys" if args.every_frame else "reducing keys")
        with all_or_none():                    # -o and --npz: both new, or both as they were
            written = write_dance_vmd(dance, args.output, every_frame=args.every_frame, tolerance=tolerance,
                                      ik_legs=not args.fk_legs)
            if args.npz:
                write_dance_npz(dance, args.npz)
        bar(1.0, "done")
    keys = written.bones.shape[0]
    bones = len(written.bone_tracks())
    legs = "FK legs, IK off" if args.fk_legs else "legs through 足ＩＫ / つま先ＩＫ, IK on"
    print(f"{args.output}: {dance.pose.shape[0]} frames ({dance.duration:.1f} s at 30 fps), "
          f"{dance.bars.size} bars at {dance.grid.tempo_bpm():.1f} BPM, "
          f"{len(set(dance.vocab.tolist()))} distinct vocabularies; {legs}; {keys} bone keys "
          f"({keys / bones / max(dance.duration, 1e-9):.1f} per bone per second"
          + (", every frame)" if args.every_frame else
             f", within {tolerance.rotation_deg:g}° and {tolerance.position:g} units)"))
    if dance.unsure_beats:
        from ..music.beats import format_spans

        share = sum(b - a for a, b in dance.unsure_beats) / max(dance.duration, 1e-9)
        print(f"machinedancing: warning: the detected beats are of low confidence at "
              f"{format_spans(dance.unsure_beats, 6)} ({share:.0%} of the song; music without a steady beat "
              f"is danced on a guessed grid): listen there, and correct them with `python -m machinedancing "
              f"beats {args.audio} -o beats.txt` and --beats beats.txt", file=sys.stderr)
    structure = dance.plan.structure if dance.plan is not None else None
    if structure is not None:
        first_bar = dance.grid.first_bar_from(0.0)
        copied = dance.plan.copied(dance.vocab)
        print(f"sections (bars): {structure.describe(first_bar)}; {int(copied.sum())} of {copied.size} bars "
              f"dance repeated music with its first moves" + ("" if args.repeats == "same" else f" ({args.repeats})"))
    return 0


def add_key_arguments(parser, description: str) -> None:
    """The ``keys`` options of a command that writes a dance as a VMD (``generate``, ``convert``)."""
    keys = parser.add_argument_group("keys", description)
    keys.add_argument("--every-frame", action="store_true",
                      help="key every frame on every bone instead (linear, 30 keys per bone per second)")
    keys.add_argument("--rotation-tolerance", type=float, default=1.0, metavar="DEG",
                      help="largest rotation error of any bone, degrees (default 1; larger: sparser keys)")
    keys.add_argument("--position-tolerance", type=float, default=0.02, metavar="UNITS",
                      help="largest error of the centre's position, MMD units (default 0.02, 1.6 mm)")


def key_tolerance(rotation_deg: float, position: float):
    """The :class:`..motion.keyreduce.Tolerance` of the CLI's options; bad values raise UserInputError."""
    import math

    from ..errors import UserInputError
    from ..motion.keyreduce import Tolerance

    for option, value, example in (("--rotation-tolerance", rotation_deg, "2"),
                                   ("--position-tolerance", position, "0.05")):
        if not (math.isfinite(value) and value > 0):
            raise UserInputError(f"{option} {value:g}: give a positive number, e.g. {option} {example}")
    if rotation_deg > 45:
        raise UserInputError(f"--rotation-tolerance {rotation_deg:g}: at most 45 degrees (1-5 is sensible)")
    return Tolerance(rotation_deg=float(rotation_deg), position=float(position))


def run_info(args) -> int:
    from ..pipeline import resolve_model

    model = resolve_model(args.model)
    if args.json:
        json.dump(model.metadata, sys.stdout, ensure_ascii=False, indent=2)
        sys.stdout.write("\n")
    else:
        print(model.describe())
    return 0
