# SPDX-License-Identifier: GPL-3.0-or-later
"""Issue 20's constants, left one song out: a grid of the music direction's settings on the real songs.

    PYTHONPATH=$PWD/addon:$PWD .venv/bin/python training/music_direction_loo.py [--grid JSON] [-o results.json]

Songs: the four of ../shared/data/music and ../shared/data/mmd/wavefile_short.mp3 on their reference beats,
the bundled model's dances (posterior mean, feet as generated: `Model.generate`, unplanted, so a setting's
own effect shows). Per setting and song: the structure measure (`evaluation.structure_measures`: repeat AUC,
the strongest repeat's percentile, the emission's and the transitions' advantage along the path), the speed
against the training dances' mean, and the twins between every two songs' dances.  Then, leaving each song
out, the setting with the smallest shortfall from issue 20's targets on the other four is chosen and the
held-out song scored with it.

The grid's keys (default: occurrences 6/8/12 × recall 3/6 × intensity 16/32 × linkage 1.6/1.8):
``occurrences`` (song_structure.MAX_OCCURRENCES), ``linkage`` (LINKAGE_DISTANCE), ``recall``
(generation.RECALL_COST), ``intensity`` (music_link.INTENSITY_WEIGHT), ``contrast`` (CONTRAST_COST).
"""
import argparse
import itertools
import json
from pathlib import Path

import numpy as np

from machinedancing.core import pipeline
from machinedancing.core.evaluation import structure_measures as sm
from machinedancing.core.evaluation.song_checks import dance_speed
from machinedancing.core.model import generation, music_link
from machinedancing.core.model.generation import song_bars
from machinedancing.core.music import audio, bar_features, beats, song_structure

HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared" / "data"
SONGS = [(n, SHARED / "music" / f"{n}.ogg", SHARED / "music" / f"{n}.beats.txt")
         for n in ("armygeddon", "chaos_god", "internal_degeneration", "mutilated_mime")]
SONGS.append(("wavefile_short", SHARED / "mmd" / "wavefile_short.mp3", HERE / "wavefile_short.beats.txt"))
#: The training dances' mean upper-body speed (MODEL_CARD.md), units / s.
TRAINING_SPEED = 5.91
SETTINGS = {"occurrences": (song_structure, "MAX_OCCURRENCES"), "linkage": (song_structure, "LINKAGE_DISTANCE"),
            "recall": (generation, "RECALL_COST"), "intensity": (music_link, "INTENSITY_WEIGHT"),
            "contrast": (generation, "CONTRAST_COST")}
DEFAULT_GRID = {"occurrences": [6, 8, 12], "recall": [3.0, 6.0], "intensity": [16.0, 32.0], "linkage": [1.6, 1.8]}


def load_songs():
    out = {}
    for name, song, beats_file in SONGS:
        y, sr = audio.load_audio(song)
        mel, chroma = audio.mel_and_chroma(y, sr)
        grid = beats.read_beats_file(beats_file)
        duration = len(y) / sr
        out[name] = dict(features=audio.compute_features(y, sr, mel_power=mel), grid=grid, duration=duration,
                         music=bar_features.bar_music(mel, chroma, grid, song_bars(grid, duration)))
    return out


def measure(model, songs: dict, setting: dict) -> tuple[dict, dict]:
    defaults = {k: getattr(*SETTINGS[k]) for k in setting}
    try:
        for k, v in setting.items():
            setattr(*SETTINGS[k], v)
        rows, windows = {}, {}
        for name, s in songs.items():
            dance = model.generate(s["features"], s["grid"], s["duration"], bar_music=s["music"])
            sd = sm.song_dance(name, sm.DanceJoints.of_generated(dance), s["grid"], s["music"], s["duration"])
            row = sm.structure_row(sd)
            e, t = sm.path_advantages(dance.vocab, dance.emission, model.tables.log_transition,
                                      model.generated_vocabularies)
            rows[name] = dict(auc=row["repeat_auc"], strongest=row["strongest_repeat_percentile"], emission=e,
                              transition=t, speed=dance_speed(dance.pose) / TRAINING_SPEED)
            windows[name] = sd.windows
        twins = {f"{a}|{b}": sm.twin_share(windows[a], windows[b]) for a, b in itertools.permutations(windows, 2)}
        return rows, twins
    finally:
        for k, v in defaults.items():
            setattr(*SETTINGS[k], v)


def shortfall(rows: dict, twins: dict, songs) -> float:
    """How far the songs ``songs`` are from issue 20's targets (0: every one met)."""
    out = 0.0
    for s in songs:
        r = rows[s]
        out += 4 * max(0.0, 0.75 - r["auc"]) + 2 * max(0.0, r["strongest"] / 100 - 0.10)
        out += max(0.0, r["transition"] - r["emission"]) / 2 + 4 * max(0.0, abs(np.log(r["speed"])) - np.log(1.3))
    pair = [v for k, v in twins.items() if set(k.split("|")) <= set(songs)]
    return out + (4 * max(0.0, max(pair) - 0.20) if pair else 0.0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default=json.dumps(DEFAULT_GRID), help="JSON: setting -> list of values")
    ap.add_argument("-o", "--output", default=None, help="write every setting's figures as JSON")
    args = ap.parse_args()
    grid = json.loads(args.grid)
    model = pipeline.resolve_model(None)
    songs = load_songs()
    results = []
    for values in itertools.product(*grid.values()):
        setting = dict(zip(grid, values))
        rows, twins = measure(model, songs, setting)
        results.append((setting, rows, twins))
        print(json.dumps(setting), " | ".join(f"{s[:8]} AUC {r['auc']:.2f} {r['strongest']:.0f} % e {r['emission']:.1f} "
                                            f"t {r['transition']:.1f} ×{r['speed']:.2f}" for s, r in rows.items()),
              f"| twins ≤ {max(twins.values()):.0%}", flush=True)
    print("\nleft out | chosen on the other four | held-out AUC / strongest / emission vs transition / speed")
    for s in songs:
        others = [o for o in songs if o != s]
        setting, rows, twins = min(results, key=lambda r: shortfall(r[1], r[2], others))
        r = rows[s]
        print(f"{s} | {json.dumps(setting)} | {r['auc']:.2f} / {r['strongest']:.0f} % / {r['emission']:.1f} vs "
              f"{r['transition']:.1f} / ×{r['speed']:.2f}")
    if args.output:
        Path(args.output).write_text(json.dumps(results))


if __name__ == "__main__":
    main()
