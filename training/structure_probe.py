# SPDX-License-Identifier: GPL-3.0-or-later
"""Issue 20's measures of a model on the real songs: does the music direct the dance?

    PYTHONPATH=$PWD/addon:$PWD .venv/bin/python training/structure_probe.py [-m MODEL] [--option key=value ...]

Songs: the four of ../shared/data/music and ../shared/data/mmd/wavefile_short.mp3, each on its reference
beats (NAME.beats.txt; training/wavefile_short.beats.txt), the dance generated at the model's defaults
(``pipeline.generate_dance``; ``--option key=value`` is passed to it and to ``dance_for_samples``, values
read as Python literals, e.g. ``--option variation=0.5 --option beat_accent=0``), and the real WAVEFILE
dance on its own song (training/manifest.toml: baked with its leg IK solved, song time 0 = VMD frame 155).

Prints, per dance: the repeat AUC, the strongest repeat's percentile, the Spearman correlation of loudness
and speed per bar, and the emission's and transitions' per-bar advantage along the path (nats); between
every two generated dances: the twins (share of the row dance's bars with a bar under 0.05 u in the column
dance) and the shared consecutive vocabulary pairs; per song, the replaced-music probe (pairs kept, bars
changed).  Definitions: core/evaluation/structure_measures.py and music_replacement.py.
"""
import argparse
import ast
import time
from pathlib import Path

import numpy as np

from machinedancing.core import manifest as manifest_mod, pipeline
from machinedancing.core.evaluation import music_replacement as mr, structure_measures as sm
from machinedancing.core.model.training_data import dance_windows
from machinedancing.core.music import audio, beats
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


def real_wavefile(duration: float):
    """(DanceJoints, grid) of the real WAVEFILE dance (the manifest's entry) at its VMD frames that play
    inside its song [0, ``duration``] s."""
    spec = next(d for d in manifest_mod.load_training_set(HERE / "manifest.toml").dances if d.name == "wavefile")
    dw = dance_windows(spec)
    frames = np.arange(np.ceil(max(dw.first_frame, dw.offset_frames)), np.floor(dw.last_frame) + 1)
    times = (frames - dw.offset_frames) / 30.0
    times = times[times <= duration]
    return sm.DanceJoints.from_pose(dw.pose_at(times), times), dw.grid


def fmt(x, f="{:.2f}"):
    return "—" if x is None or not np.isfinite(x) else f.format(x)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("-m", "--model", default=None, help="a model file (default: the bundled model)")
    p.add_argument("--option", action="append", metavar="KEY=VALUE",
                   help="a generation option for generate_dance / dance_for_samples (repeatable)")
    p.add_argument("--no-replace", action="store_true", help="skip the replaced-music probe")
    args = p.parse_args()
    options = parse_options(args.option)
    model = pipeline.resolve_model(args.model)
    t0 = time.perf_counter()
    print(f"model: {model.path or 'given'}; options: {options or 'none'}", flush=True)

    songs, dances, rows = [], [], []
    for case in cases():
        y, sr = audio.load_audio(case.audio)
        grid = beats.read_beats_file(case.beats)
        dance = pipeline.generate_dance(case.audio, beats=grid, model=model, **options)
        music = mr.song_music(case.name, y, grid)
        joints = sm.DanceJoints.of_generated(dance)
        sd = sm.song_dance(f"{case.name}: model", joints, grid, music.bar_music, music.duration, labels=dance.vocab)
        row = sm.structure_row(sd)
        if dance.emission is not None:
            row["emission_advantage"], row["transition_advantage"] = sm.path_advantages(
                dance.vocab, dance.emission, model.tables.log_transition, model.generated_vocabularies)
        row["vocabularies"] = int(np.unique(dance.vocab).size)
        songs.append((case, music, dance))
        dances.append(sd)
        rows.append(row)
        if case.name == "wavefile_short":
            real, real_grid = real_wavefile(music.duration)
            rows.append(sm.structure_row(sm.song_dance("wavefile_short: real WAVEFILE", real, real_grid, music.bar_music,
                                                          music.duration)))
        print(f"  {case.name}: {time.perf_counter() - t0:.0f} s", flush=True)

    print("\n## One dance on its song (repeat AUC: 0.5 = no link; strongest repeat: % of block pairs danced "
          "more alike; ρ: Spearman loudness vs speed per bar; advantages in nats per bar)")
    print(f"{'dance':34s} {'bars':>4s} {'AUC':>5s} {'strongest %':>11s} {'(bars)':>10s} {'ρ loud-speed':>12s} "
          f"{'emission +':>10s} {'transition +':>12s} {'vocabs':>6s}")
    for r in rows:
        sb = "-".join(str(b) for b in r["strongest_repeat_bars"])
        print(f"{r['dance']:34s} {r['bars']:4d} {fmt(r['repeat_auc']):>5s} "
              f"{fmt(r['strongest_repeat_percentile'], '{:.1f}'):>11s} {sb:>10s} "
              f"{fmt(r['loudness_speed_spearman']):>12s} {fmt(r.get('emission_advantage', np.nan)):>10s} "
              f"{fmt(r.get('transition_advantage', np.nan)):>12s} {r.get('vocabularies', ''):>6}")

    names = [c.name for c, _, _ in songs]
    twins = np.full((len(dances), len(dances)), np.nan)
    pairs = np.full_like(twins, np.nan)
    for i, a in enumerate(dances):
        for j, b in enumerate(dances):
            if i != j:
                twins[i, j] = sm.twin_share(a.windows, b.windows)
                pairs[i, j] = sm.shared_pair_share(a.labels, b.labels)
    off = ~np.eye(len(dances), dtype=bool)
    for title, mat in (("twins: share of the row dance's bars with a bar under 0.05 u in the column dance", twins),
                       ("shared pairs: share of the row dance's consecutive vocabulary pairs found in the column dance",
                        pairs)):
        print(f"\n## {title}")
        print(f"{'':24s}" + "".join(f"{n[:12]:>13s}" for n in names))
        for i, n in enumerate(names):
            print(f"{n:24s}" + "".join(f"{'' if i == j else fmt(mat[i, j], '{:.0%}'):>13s}"
                                       for j in range(len(names))))
        v = mat[off]
        print(f"min {v.min():.0%}, median {np.median(v):.0%}, max {v.max():.0%} over {v.size} ordered pairs")

    if not args.no_replace:
        print("\n## Replaced music (pairs kept: share of the dance's consecutive vocabulary pairs the new dance "
              "also has; changed: share of bars with another vocabulary)")
        listen = mr.model_listener(model, options)
        print(f"{'song':24s}" + "".join(f"{r:>22s}" for r in mr.REPLACEMENTS))
        kept_all, changed_all = {r: [] for r in mr.REPLACEMENTS}, {r: [] for r in mr.REPLACEMENTS}
        for k, (case, music, dance) in enumerate(songs):
            other = songs[(k + 1) % len(songs)][1]
            res = mr.probe(listen, music, other, original=dance.vocab)
            cells = []
            for r in mr.REPLACEMENTS:
                kept_all[r].append(res[r]["pairs_kept"])
                changed_all[r].append(res[r]["bars_changed"])
                cells.append(f"kept {fmt(res[r]['pairs_kept'], '{:.0%}')} chg {fmt(res[r]['bars_changed'], '{:.0%}')}")
            print(f"{case.name:24s}" + "".join(f"{c:>22s}" for c in cells), flush=True)
            for r in mr.REPLACEMENTS:
                if "note" in res[r]:
                    print(f"  {r}: not measured: {res[r]['note']}")
        def span(values):
            v = np.asarray(values, dtype=float)
            v = v[np.isfinite(v)]
            return f"{v.min():.0%}–{v.max():.0%}" if v.size else "—"
        print(f"pairs kept over all replacements {span(sum(kept_all.values(), []))}; constant music keeps "
              f"{span(kept_all['constant'])} of the pairs and changes {span(changed_all['constant'])} of the bars "
              "(another song: the next in the list)")
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
