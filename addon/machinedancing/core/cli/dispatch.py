# SPDX-License-Identifier: GPL-3.0-or-later
"""Command line: ``python -m machinedancing COMMAND …``.

This module only dispatches.  Each module of :data:`COMMAND_MODULES` (one per
stage: ``motion``, ``mocap``, ``music``, ``model``, ``evaluation`` in this package)
contributes its commands through ``add_commands(subparsers)``, setting
``run=function(args) -> int`` as a parser default; heavy imports (librosa, scipy)
happen inside those functions so that ``--help`` and quick commands start fast.
Every listed module must exist: a missing one is an import error, not a command
quietly left out.

Exit codes: 0 success, 2 bad input (one line on stderr saying what to do),
130 interrupted.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from ..errors import UserInputError

#: Modules contributing subcommands, in the order ``--help`` lists them.
COMMAND_MODULES = ("motion", "mocap", "music", "model", "evaluation")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m machinedancing",
        description="MachineDancing: learn dance from MMD motions paired with music, "
                    "and generate beat-synchronised dances for new songs.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f".{name}", __package__).add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except UserInputError as exc:
        print(f"machinedancing: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader went away (e.g. `| head`): not our error. Point stdout at
        # devnull so the interpreter's flush at exit stays quiet too.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"machinedancing: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("machinedancing: interrupted", file=sys.stderr)
        return 130
