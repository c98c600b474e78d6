# SPDX-License-Identifier: GPL-3.0-or-later
"""``generate``'s plan and directing options: write a dance's plan, dance a plan again, and redo,
choose, lock, copy or mirror bars of a dance (``directing``).

    generate SONG -o OUT.vmd --plan-out PLAN.json              the plan of the dance generated
    generate SONG -o OUT.vmd --plan PLAN.json                  the plan danced again (the same VMD bytes)
    generate SONG --plan PLAN.json [--previous PREV.vmd] -o OUT.vmd  OPERATION [--plan-out NEW.json]
        --redo 9-16 [--seed N] | --set 12=VOCAB | --lock 1-8 | --unlock 1-8 | --copy 9-16:25 | --mirror 9-12
    generate SONG --plan PLAN.json --candidates 12            the ranked moves for bar 12

An operation splices its bars into the previous output (default: OUT.vmd itself, edited in place),
so keys outside its region, the user's own edits included, stay as they were; the plan is updated
(in place unless --plan-out).  Bars are numbered as the beat markers name them (Bar 1 = the first
bar start at or after the song's time 0).
"""
from __future__ import annotations

from pathlib import Path

from ..errors import UserInputError

OPERATIONS = ("redo", "set", "lock", "unlock", "copy", "mirror", "candidates")


def add_direct_arguments(gen) -> None:
    """The plan and directing options of ``generate``."""
    group = gen.add_argument_group(
        "plan and directing",
        "A plan holds the song's bars, the move of each bar, the settings and the locks. Bars are numbered "
        "as the beat markers name them: Bar 1 is the first bar start at or after the song's start.")
    group.add_argument("--plan-out", default=None, metavar="PLAN.json",
                       help="write the dance's plan (with an operation: the updated plan; default: --plan itself)")
    group.add_argument("--plan", default=None, metavar="PLAN.json",
                       help="dance this plan (its beats and settings) instead of choosing the moves anew; "
                            "alone it gives the same VMD again")
    group.add_argument("--previous", default=None, metavar="PREV.vmd",
                       help="the dance an operation edits (default: the -o file); keys outside the "
                            "operation's bars, your own edits included, are kept")
    group.add_argument("--redo", default=None, metavar="BARS",
                       help="new moves for these bars (e.g. 9-16, or all), the bars around them kept; "
                            "again: the next alternative; locked bars stay")
    group.add_argument("--set", default=None, metavar="BAR=VOCAB", help="dance bar BAR with vocabulary VOCAB")
    group.add_argument("--candidates", default=None, metavar="BAR",
                       help="list the vocabularies for a bar, ranked by the model's fit (music and the "
                            "moves before and after); writes nothing")
    group.add_argument("--lock", default=None, metavar="BARS", help="lock bars: kept by every later redo")
    group.add_argument("--unlock", default=None, metavar="BARS", help="unlock bars")
    group.add_argument("--copy", default=None, metavar="BARS:BAR",
                       help="dance these bars again from bar BAR on (e.g. 9-16:25)")
    group.add_argument("--mirror", default=None, metavar="BARS", help="mirror these bars left to right")


def operation_of(args) -> str | None:
    """The one operation the options ask for (UserInputError for two), or None."""
    asked = [name for name in OPERATIONS if getattr(args, name) is not None]
    if len(asked) > 1:
        raise UserInputError(f"one operation at a time: --{asked[0]} and --{asked[1]} were both given")
    if asked and args.plan is None:
        raise UserInputError(f"--{asked[0]} edits a planned dance: give its plan with --plan PLAN.json "
                             f"(write one with --plan-out)")
    return asked[0] if asked else None


def _checked_plan(args, model):
    from ..model.dance_plan import file_digest, read_plan

    plan = read_plan(args.plan)
    plan.check_song(file_digest(args.audio), where=str(args.plan))
    plan.check_model(model, where=str(args.plan))
    if args.beats is not None or args.bpm is not None:
        raise UserInputError(f"{args.plan} keeps the song's beats: leave out --beats/--bpm with --plan")
    return plan


def run_planned(args, key_tolerance, direction) -> int:
    """``generate`` with ``--plan`` or ``--plan-out`` (the module doc)."""
    from .. import directing
    from ..fileio import all_or_none, check_output_path
    from ..model.dance_plan import file_digest, write_plan
    from ..pipeline import generate_dance, resolve_model, write_dance_vmd

    op = operation_of(args)
    if op != "candidates" and args.output is None:
        raise UserInputError("give the VMD to write with -o OUT.vmd")
    if args.output is not None:
        check_output_path(args.output, option="-o", example="dance.vmd")
    if args.plan_out is not None:
        check_output_path(args.plan_out, option="--plan-out", example="plan.json")
    model = resolve_model(args.model)
    if args.plan is None:                                     # generate, and write the plan
        tolerance = key_tolerance(args.rotation_tolerance, args.position_tolerance)
        seed = 0 if args.seed is None else args.seed
        dance = generate_dance(args.audio, beats=args.beats, bpm=args.bpm, downbeat=args.downbeat, model=model,
                               fps=30.0, seed=seed, variation=args.variation, beat_accent=args.beat_accent,
                               direction=direction)
        settings = directing.settings_of(seed=seed, variation=args.variation, beat_accent=dance.beat_accent,
                                         tolerance=tolerance, ik_legs=not args.fk_legs, every_frame=args.every_frame,
                                         direction=direction)
        plan = directing.plan_of_dance(dance, model, file_digest(args.audio), settings)
        with all_or_none():                                   # the dance and its plan, or neither
            write_dance_vmd(dance, args.output, every_frame=args.every_frame, tolerance=tolerance,
                            ik_legs=not args.fk_legs)
            write_plan(plan, args.plan_out)
        print(f"{args.output}: {plan.num_bars} bars; plan {args.plan_out}")
        return 0
    plan = _checked_plan(args, model)
    if op is None:                                            # the plan danced again
        dance = directing.dance_of_plan(args.audio, plan, model)
        s = plan.settings
        with all_or_none():
            write_dance_vmd(dance, args.output, every_frame=s["every_frame"],
                            tolerance=directing.tolerance_of_settings(s), ik_legs=s["ik_legs"])
            if args.plan_out is not None:
                write_plan(plan, args.plan_out)
        print(f"{args.output}: {plan.num_bars} bars danced from {args.plan}")
        return 0
    if op == "candidates":
        return _print_candidates(args, plan, model)
    return _run_operation(args, op, plan, model)


def _print_candidates(args, plan, model) -> int:
    from .. import directing

    (index, _) = directing.parse_range(args.candidates, plan)
    music = directing.SongMusic.of_file(args.audio, plan, model)
    ranked = directing.candidates(plan, music, index)
    speed = model.vocabulary_speed_per_bar
    current = int(plan.rendering.vocab[index])
    best = ranked[0]
    print(f"bar {args.candidates}: now vocabulary {current}; the candidates, best first, in nats below the best "
          f"(music + from the bar before + to the bar after); speed in units per bar")
    for rank, c in enumerate(ranked[:20], 1):
        mark = " (now)" if c.vocab == current else ""
        print(f"{rank:3d}. vocabulary {c.vocab:4d}  {c.total - best.total:7.2f} = {c.emission - best.emission:+7.2f} "
              f"{c.from_previous - best.from_previous:+7.2f} {c.to_next - best.to_next:+7.2f}   "
              f"speed {speed[c.vocab]:5.1f}{mark}")
    print(f"({len(ranked)} candidates; dance one with --set {args.candidates}=VOCAB)")
    return 0


def _run_operation(args, op: str, plan, model) -> int:
    from .. import directing
    from ..fileio import all_or_none
    from ..model.dance_plan import write_plan
    from ..motion.vmd_file import read_vmd, write_vmd

    previous = Path(args.previous if args.previous is not None else args.output)
    if not previous.is_file():
        raise UserInputError(f"{previous}: no such file; give the dance to edit with --previous PREV.vmd "
                             f"(the VMD generated with this plan)")
    old_vmd = read_vmd(previous)
    if op == "redo":
        lo, hi = directing.parse_range(args.redo, plan)
        music = directing.SongMusic.of_file(args.audio, plan, model)
        new_plan = directing.redo(plan, music, lo, hi, seed=args.seed)
        what = f"bars {args.redo} danced anew"
    elif op == "set":
        bar, _, vocab = str(args.set).partition("=")
        try:
            vocab = int(vocab)
        except ValueError:
            raise UserInputError(f"--set {args.set}: give BAR=VOCAB, e.g. --set 12=40 (see --candidates 12)") from None
        index, _ = directing.parse_range(bar, plan)
        new_plan = directing.set_vocabulary(plan, index, vocab, model)
        what = f"bar {bar} danced with vocabulary {vocab}"
    elif op in ("lock", "unlock"):
        lo, hi = directing.parse_range(getattr(args, op), plan)
        new_plan = directing.set_lock(plan, lo, hi, op == "lock")
        what = f"bars {getattr(args, op)} {op}ed"
    elif op == "copy":
        bars, _, dest = str(args.copy).partition(":")
        if not dest:
            raise UserInputError(f"--copy {args.copy}: give BARS:BAR, e.g. --copy 9-16:25")
        lo, hi = directing.parse_range(bars, plan)
        index, _ = directing.parse_range(dest, plan)
        new_plan = directing.copy_bars(plan, lo, hi, index)
        what = f"bars {bars} danced again from bar {dest}"
    else:
        lo, hi = directing.parse_range(args.mirror, plan)
        new_plan = directing.mirror_bars(plan, lo, hi)
        what = f"bars {args.mirror} mirrored"
    motion = directing.splice(old_vmd, plan, new_plan, model)
    out_plan = args.plan_out if args.plan_out is not None else args.plan
    with all_or_none():                                       # the edited dance and its plan, or neither
        write_vmd(motion, args.output)
        write_plan(new_plan, out_plan)
    numbers = plan.numbers()
    changed = directing.bar_runs_text((numbers[a], numbers[b])
                                      for a, b in directing.changed_runs(plan.rendering, new_plan.rendering))
    changed = changed or "none"
    print(f"{args.output}: {what} (bars changed: {changed}); plan {out_plan}")
    return 0
