# SPDX-License-Identifier: GPL-3.0-or-later
"""The ``evaluate`` command: the model against cut-and-paste, retrieval and real dance.

    python -m machinedancing evaluate MANIFEST_OR_DIR -o OUTDIR [--seeds N] [--vocab K | --bic]
                                      [--music K] [--variation F] [--fps F] [--no-time-split]
                                      [--songs DIR ...] [--model MODEL]

Writes ``OUTDIR/report.md`` (tables, targets, definitions), ``OUTDIR/results.json``
and the PNG figures (matplotlib, Agg backend).  With ``--songs``, also the whole-song
checks (``song_checks``) of MODEL (default: the bundled one) on every song with a
beats file in those folders, on the manifest's songs and on two synthesised songs.
``python build.py report`` runs it on ``training/manifest.toml`` into ``out/report``.
"""
from __future__ import annotations

import sys

#: K of every fold's model when neither --vocab nor --bic is given and there is no bundled model.
FALLBACK_VOCAB = 12


def add_commands(subparsers) -> None:
    """Add ``evaluate`` to the top-level ``subparsers``."""
    ev = subparsers.add_parser(
        "evaluate", help="evaluate the model against baselines and write a report",
        description="Leave-one-dance-out (and, for dances with a song, a time split) evaluation of "
                    "the model against random cut-and-paste, music-similarity retrieval and the real "
                    "dance: beat alignment, foot skating, jerk at joins, novelty, diversity and "
                    "FID-style distribution distances. Writes OUTDIR/report.md with tables and PNG figures.")
    ev.add_argument("source", metavar="MANIFEST_OR_DIR", help="a training manifest (.toml) or a folder of dances")
    ev.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder for report.md and the figures")
    ev.add_argument("--seeds", type=int, default=3, metavar="N", help="runs per fold, seeds 0..N-1 (default 3)")
    group = ev.add_mutually_exclusive_group()
    group.add_argument("--vocab", type=int, default=None, metavar="K",
                       help="the K hard EM starts from in every fold's model (default: the bundled "
                            f"model's, else {FALLBACK_VOCAB})")
    group.add_argument("--bic", action="store_true", help="choose K by BIC in every fold (much slower)")
    ev.add_argument("--music", type=int, default=None, metavar="K",
                    help="music clusters (default: the bundled model's, else chosen by BIC)")
    ev.add_argument("--variation", type=float, default=None, metavar="F",
                    help="posterior-sample scale of the 'model (variation)' row; 0 drops the row (default 0.5)")
    ev.add_argument("--fps", type=float, default=None, metavar="F", help="frame rate of the measures (default 30)")
    ev.add_argument("--no-time-split", action="store_true", help="leave-one-dance-out folds only")
    ev.add_argument("--songs", nargs="+", default=None, metavar="DIR",
                    help="also check the dance MODEL generates on every song with a NAME.beats.txt in DIR "
                         "(and on the manifest's songs and two synthesised ones): speed, beat, copies")
    ev.add_argument("--model", default=None, metavar="MODEL",
                    help="the model of the whole-song checks (default: the bundled one)")
    ev.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(run=run_evaluate)


def _bundled_sizes() -> tuple[int | None, int | None]:
    """(the K hard EM started from, Kz) of the bundled model, or (None, None) when there is none or
    it cannot be read (its K after the energy splits is larger)."""
    try:
        from ..pipeline import BUNDLED_MODEL
        from ..model.model_file import load_model

        if not BUNDLED_MODEL.is_file():
            return None, None
        m = load_model(BUNDLED_MODEL)
        start = m.metadata.get("training", {}).get("n_vocab_requested")
        return (int(start) if start else m.n_vocab), m.n_music
    except Exception:  # no usable bundled model: fall back to the defaults
        return None, None


def run_evaluate(args) -> int:
    from ..evaluation import folds, protocol, report, song_checks
    from .model import ProgressBar
    from ..errors import UserInputError

    if args.seeds < 1:
        raise UserInputError(f"--seeds must be at least 1, got {args.seeds}")
    if args.vocab is not None and args.vocab < 1:
        raise UserInputError(f"--vocab must be at least 1, got {args.vocab}")
    variation = folds.DEFAULT_VARIATION if args.variation is None else args.variation
    if not variation >= 0:
        raise UserInputError(f"--variation must be >= 0, got {args.variation}")
    fps = folds.EVAL_FPS if args.fps is None else args.fps
    if not 10.0 <= fps <= 240.0:
        raise UserInputError(f"--fps must be between 10 and 240, got {args.fps}")
    n_vocab, n_music = args.vocab, args.music
    if not args.bic and (n_vocab is None or n_music is None):
        k, kz = _bundled_sizes()
        if n_vocab is None:
            n_vocab = k if k is not None else FALLBACK_VOCAB
        if n_music is None:
            n_music = kz
    elif args.bic:
        n_vocab = None
    with ProgressBar("loading", enabled=not args.quiet) as bar:
        dances = folds.load_dances(args.source, progress=bar)
    with ProgressBar("evaluating", enabled=not args.quiet) as bar:
        result = protocol.evaluate(dances, seeds=args.seeds, fps=fps, variation=variation, n_vocab=n_vocab,
                                     n_music=n_music, time_split=not args.no_time_split, progress=bar)
    songs = None
    if args.songs:
        with ProgressBar("whole songs", enabled=not args.quiet) as bar:
            songs = song_checks.whole_song_checks(dances, args.source, args.songs, args.output, args.model,
                                                  bar)
    command = "python -m machinedancing evaluate " + " ".join(sys.argv[2:] if sys.argv[1:2] == ["evaluate"]
                                                            else [str(args.source), "-o", str(args.output)])
    report_path = report.write_report(result, args.output, command=command, songs=songs)
    targets = protocol.check_targets(result, songs)
    print(f"report: {report_path} ({result.seconds:.0f} s)")
    for t in targets:
        print(f"  [{'ok' if t['holds'] else 'MISSED'}] {t['target']}: {t['detail']}")
    return 0

