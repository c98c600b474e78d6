# SPDX-License-Identifier: GPL-3.0-or-later
"""Sweep of the beat accent α on the real songs: beat ratio, speed ×, jerk ratio per song.

    PYTHONPATH=addon python training/beat_accent_songs.py [alpha ...] [--figure PNG]

Songs: the four of ../shared/data/music and wavefile_short.mp3 (each with its beats file);
the bundled model at variation 0.  --figure also draws the mean joint speed of the
WAVEFILE dance over two bars at α = 0 and the default, against the beats.
"""
import argparse
from pathlib import Path

import numpy as np

from machinedancing.core.music import audio, beats
from machinedancing.core.evaluation import metrics, song_checks
from machinedancing.core import pipeline
from machinedancing.core.model.beat_accent import DEFAULT_BEAT_ACCENT

HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared" / "data"
#: the training dances' mean upper-body speed (u/s, the report's and the model card's figure)
REFERENCE_SPEED = 5.91


def cases():
    out = song_checks.song_cases(SHARED / "music")
    out.append(song_checks.SongCase("wavefile_short", SHARED / "mmd" / "wavefile_short.mp3",
                                    HERE / "wavefile_short.beats.txt"))
    return out


def song_inputs(case):
    y, sr = audio.load_audio(case.audio)
    feats = audio.compute_features(y, sr, mel_power=audio.mel_power_spectrogram(y, sr))
    return feats, beats.read_beats_file(case.beats), len(y) / sr


def measure(model, feats, grid, duration, alpha) -> dict:
    d = model.generate(feats, grid, duration, beat_accent=alpha)
    pose = np.asarray(d.pose, float)
    body = metrics.pose_body_joints(pose)
    at = metrics.beat_alignment(body, d.fps, grid.times)
    off = metrics.beat_alignment(body, d.fps, song_checks.half_beat_shifted(grid.times))
    return {"ratio": (at.fact + at.bailando) / max(off.fact + off.bailando, 1e-9), "at": at, "off": off,
            "speed_x": song_checks.dance_speed(pose, d.fps) / REFERENCE_SPEED,
            "jerk_ratio": metrics.join_jerk(body, d.fps, grid.time_to_position(d.times)).ratio,
            "body": body, "fps": d.fps}


def figure(path, model, case, bars=(20, 22)):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    feats, grid, duration = song_inputs(case)
    t0, t1 = grid.position_to_time(np.array(bars, dtype=float))
    fig, ax = plt.subplots(figsize=(8, 2.8))
    for alpha, colour in ((0.0, "C0"), (DEFAULT_BEAT_ACCENT, "C3")):
        m = measure(model, feats, grid, duration, alpha)
        speed = metrics.joint_speed(m["body"], m["fps"])
        st = metrics.speed_times(m["body"].shape[0], m["fps"])
        keep = (st >= t0) & (st <= t1)
        ax.plot(st[keep], speed[keep], color=colour, label=f"α = {alpha:g} (beat ratio {m['ratio']:.2f})")
        mb = m["at"].motion_beats_bailando
        mb = mb[(mb >= t0) & (mb <= t1)]
        ax.plot(mb, np.interp(mb, st, speed), "v", color=colour, ms=5)
    for b in grid.times[(grid.times >= t0) & (grid.times <= t1)]:
        ax.axvline(b, color="0.75", lw=0.8, zorder=0)
    ax.set_xlabel("time (s); grey: the song's beats; ▼ motion beats (Bailando)")
    ax.set_ylabel("mean joint speed (u/s)")
    ax.set_title(f"{case.name}, bars {bars[0]}–{bars[1]}: the generated dance without and with the beat accent",
                 fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("alphas", nargs="*", type=float, default=[0.0, 0.1, 0.2, 0.3, 0.5, 1.0])
    p.add_argument("--figure", type=Path, default=None)
    args = p.parse_args()
    model = pipeline.resolve_model(None)
    if args.figure:
        figure(args.figure, model, cases()[-1])
    print("song alpha beat_ratio fact bailando fact_off bailando_off speed_x jerk_ratio")
    for case in cases():
        feats, grid, duration = song_inputs(case)
        for a in args.alphas:
            m = measure(model, feats, grid, duration, a)
            print(f"{case.name} {a:.2f} {m['ratio']:.2f} {m['at'].fact:.3f} {m['at'].bailando:.3f} "
                  f"{m['off'].fact:.3f} {m['off'].bailando:.3f} {m['speed_x']:.2f} {m['jerk_ratio']:.2f}",
                  flush=True)


if __name__ == "__main__":
    main()
