# SPDX-License-Identifier: GPL-3.0-or-later
"""Issue 20's measures of a model on the real songs: does the music direct the dance?

    PYTHONPATH=$PWD/addon:$PWD .venv/bin/python training/structure_probe.py [-m MODEL] [--option key=value ...]

Songs: the four of ../shared/data/music and ../shared/data/mmd/wavefile_short.mp3, each on its reference
beats (NAME.beats.txt; training/wavefile_short.beats.txt), the dance generated at the model's defaults
(``pipeline.generate_dance``; ``--option key=value`` is passed to it and to ``dance_for_samples``, values
read as Python literals, e.g. ``--option variation=0.5 --option beat_accent=0``), and the real WAVEFILE
dance on its own song (training/manifest.toml: baked with its leg IK solved, song time 0 = VMD frame 155).

Prints the report's structure section (``structure_checks``: the model, random cut-and-paste and music
retrieval of the manifest's training windows, and the real dance; ``--no-baselines``: the model and the
real dance) and, between every two generated dances, the twins (share of the row dance's bars with a bar
under 0.05 u in the column dance) and the shared consecutive vocabulary pairs.  Definitions:
core/evaluation/structure_measures.py, music_replacement.py, structure_checks.py.
"""
import argparse
import ast
import time
from pathlib import Path

import numpy as np

from machinedancing.core import pipeline
from machinedancing.core.evaluation import folds, structure_checks
from machinedancing.core.evaluation.song_checks import SongCase, song_cases

HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared" / "data"


def cases() -> list[SongCase]:
    out = song_cases(SHARED / "music")
    out.append(SongCase("wavefile_short", SHARED / "mmd" / "wavefile_short.mp3", HERE / "wavefile_short.beats.txt"))
    return out


def parse_options(items) -> dict:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise SystemExit(f"--option {item!r}: give key=value, e.g. --option variation=0.5")
        try:
            out[key.strip()] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key.strip()] = value              # a bare word: a string
    return out


def print_matrix(title, names, matrix):
    m = np.asarray(matrix, dtype=float)
    print(f"\n{title}")
    print(f"{'':24s}" + "".join(f"{n[:12]:>13s}" for n in names))
    for i, n in enumerate(names):
        print(f"{n:24s}" + "".join(f"{'' if i == j else format(m[i, j], '.0%'):>13s}" for j in range(len(names))))


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("-m", "--model", default=None, help="a model file (default: the bundled model)")
    p.add_argument("--option", action="append", metavar="KEY=VALUE",
                   help="a generation option for generate_dance / dance_for_samples (repeatable)")
    p.add_argument("--no-baselines", action="store_true", help="the model and the real dance only")
    p.add_argument("--no-replace", action="store_true", help="skip the replaced-music probe")
    args = p.parse_args()
    options = parse_options(args.option)
    model = pipeline.resolve_model(args.model)
    t0 = time.perf_counter()
    print(f"model: {model.path or 'given'}; options: {options or 'none'}", flush=True)
    dances = folds.load_dances(HERE / "manifest.toml")
    last = [""]

    def progress(fraction, message=""):
        if message != last[0]:
            last[0] = message
            print(f"  {time.perf_counter() - t0:4.0f} s  {message}", flush=True)
    result = structure_checks.structure_checks(cases(), model, dances=dances, options=options,
                                               baselines_too=not args.no_baselines, replace=not args.no_replace,
                                               progress=progress)
    print()
    print("\n".join(structure_checks.markdown_section(result)))
    print("Targets (issue 20):")
    for t in structure_checks.structure_targets(result):
        print(f"  [{'ok' if t['holds'] else 'MISSED'}] {t['target']}: {t['detail']}")
    across = result["across"]["model"]
    print_matrix("model twins: share of the row dance's bars with a bar under 0.05 u in the column dance",
                 result["songs"], across["twins"])
    print_matrix("model shared pairs: share of the row dance's consecutive vocabulary pairs found in the column dance",
                 result["songs"], across["pairs"])
    for song, res in result["replaced"].get("model", {}).items():
        for r, v in res.items():
            if "note" in v:
                print(f"{song}, {r}: not measured: {v['note']}")
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
