# SPDX-License-Identifier: GPL-3.0-or-later
"""The half-beat phase on the stress songs: the tracker with and without the phase score, and whether the
low-confidence report finds the off-beat beats of the tracker without it (numbers for ARCHITECTURE / issue 19).

    .venv/bin/python training/beat_phase_probe.py [--seeds 1,2,3]

For every song of ``synth.STRESS_SONGS`` and seed: beat F, downbeat F and the longest off run of the
tracker with its phase weights set to 0 (the tracker before the phase score) and with the defaults; and,
on the beats of the tracker without the phase score, how many are errors (more than 70 ms from every true
beat) and how many of those the default confidence (runs of ``beat_phase.phase_margins`` below
``PhaseWeights.confidence``: ``beat_tracking.unsure_beats``) calls unsure.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "addon"))

from machinedancing.core.music import beat_evaluation, beat_phase, beat_tracking, beats, synth  # noqa: E402
from machinedancing.core.music.beat_phase import PhaseWeights  # noqa: E402


def scores(found, truth):
    grid = beats.BeatGrid.from_beats(found.times, found.bar_positions == 0)
    return beat_evaluation.score_beats(grid.times, grid.bar_starts(), found.tempo_bpm, truth)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1")
    args = ap.parse_args()
    without = beat_tracking.TrackerSettings(phase=PhaseWeights(beat=0.0, backbeat=0.0))
    pooled = None
    print("| song | seed | without: beat F / downbeat F / off run | with | without: errors, of them unsure |")
    print("|---|---|---|---|---|")
    for name in synth.STRESS_SONGS:
        for seed in (int(s) for s in args.seeds.split(",")):
            y, sr, truth = synth.stress_song(name, seed=seed)
            features = beats.song_features(y, sr)
            old = beat_tracking.track(features, without)
            new = beat_tracking.track(features)
            a, b = scores(old, truth), scores(new, truth)
            margins = beat_phase.phase_margins(beat_phase.phase_cues(features), old.times * features.frame_rate,
                                               PhaseWeights())
            unsure = beat_tracking.unsure_beats(margins, [], PhaseWeights().confidence)
            c = beat_evaluation.confidence_of(old.times, unsure, truth.times)
            pooled = c if pooled is None else pooled + c
            print(f"| {name} | {seed} | {a.beat_f:.2f} / {a.downbeat_f:.2f} / {a.longest_off_run} | "
                  f"{b.beat_f:.2f} / {b.downbeat_f:.2f} / {b.longest_off_run} | {c.errors}, {c.errors_unsure} |")
    print(f"\nwithout the phase score: {pooled.errors} of {pooled.beats} beats off; {pooled.errors_unsure} of them "
          f"({pooled.errors_unsure / max(pooled.errors, 1):.0%}) unsure; {pooled.unsure} unsure, "
          f"{pooled.errors_unsure / max(pooled.unsure, 1):.0%} of them errors")
    return 0


if __name__ == "__main__":
    sys.exit(main())
