# SPDX-License-Identifier: GPL-3.0-or-later
"""Changes of generation measured for key density (issue 10) against issue 8's whole-song figures.

    PYTHONPATH=addon python training/key_density_options.py [--songs NAME ...] [--options o1,o2,...]

Per song (wavefile_short and the four of ../shared/data/music, their beats files) and option:
keys / bone / s of the reduced dance (``dance_keys.reduce_pose``, 1° / 0.02 units, beats
preferred), upper-body speed over the training dances' mean (``song_checks``), and the beat
ratio (FACT + Bailando at the song's beats over the same at beats moved half a beat), always at
the song's own (beats file) beats.  Options:

- ``now``: generation as it is;
- ``slerp``: the cross-fades over beats 3-4 done per bone by slerp from the fading-out window
  towards the fading-in one (weight linear in time, as now), instead of nlerp of the sum;
- ``own_mean``: each vocabulary's GP prior mean its own mean pose (ȳ averaged over time)
  instead of the standardisation's zero (the global mean pose);
- ``speed1``: the speed balance aims at the training windows' speed ±5 % instead of ±20 %;
- ``transW``: the HMM's log transition probabilities × W (e.g. trans2, trans4), so that the
  path follows the training dances' own sequences more (fewer unrelated joins);
- ``half``: the dance on every other beat (``beat_edits.halve_tempo`` of the song's grid:
  1.5-bar windows of the half-tempo grid), scored at the song's own beats.

Figures (bundled model of 1df41fe; the machine shared):

    training dances' mean speed 5.913 u/s
    option    keys/bone/s (centre torso arms legs)  VMD / every-frame  speed x  beat ratio  vocabularies  copies
    wavefile_short (135 BPM)
      now       6.77 ( 5.24  4.28  7.74  7.83)  22.6%   0.96   4.49  39  0%
      slerp     6.77 ( 5.24  4.28  7.73  7.83)  22.6%   0.96   4.33  39  0%
      own_mean  6.78 ( 5.24  4.28  7.74  7.83)  22.6%   0.96   4.49  39  0%
      speed1    6.77 ( 5.50  4.34  7.48  8.07)  22.6%   0.99   3.33  37  0%
      half      3.78 ( 3.70  2.19  3.78  5.11)  12.6%   1.08  17.21  6  0%
    armygeddon (170 BPM)
      now       8.49 ( 6.72  5.45  9.59  9.86)  28.3%   1.22   3.88  40  0%
      slerp     8.50 ( 6.72  5.46  9.59  9.86)  28.3%   1.22   3.88  40  0%
      own_mean  8.49 ( 6.72  5.45  9.59  9.86)  28.3%   1.22   3.88  40  0%
      speed1    7.71 ( 6.40  5.09  8.44  9.16)  25.7%   1.09   2.78  39  0%
      half      5.18 ( 4.30  3.23  5.78  6.16)  17.3%   0.90   2.13  24  0%
    chaos_god (170 BPM)
      now       8.47 ( 6.69  5.44  9.54  9.87)  28.2%   1.21   3.77  45  0%
      slerp     8.47 ( 6.69  5.45  9.54  9.86)  28.2%   1.22   3.75  45  0%
      own_mean  8.47 ( 6.69  5.44  9.55  9.87)  28.2%   1.21   3.77  45  0%
      speed1    7.70 ( 6.29  5.10  8.36  9.22)  25.7%   1.09   2.80  38  0%
      half      5.43 ( 4.11  3.53  6.16  6.25)  18.1%   0.84   4.57  28  0%
    internal_degeneration (190 BPM)
      now       8.69 ( 6.98  5.81  9.48 10.31)  29.0%   1.23   2.46  39  0%
      slerp     8.69 ( 6.98  5.81  9.48 10.31)  29.0%   1.24   2.47  39  0%
      own_mean  8.69 ( 6.98  5.81  9.48 10.31)  29.0%   1.23   2.46  39  0%
      speed1    8.56 ( 6.96  5.85  9.25 10.18)  28.5%   1.10   2.36  42  0%
      half      5.68 ( 4.55  3.57  6.54  6.47)  18.9%   0.87   3.07  43  0%
    mutilated_mime (180 BPM)
      now       8.65 ( 7.02  5.69  9.61 10.11)  28.8%   1.22   2.86  40  0%
      slerp     8.65 ( 7.02  5.69  9.61 10.12)  28.8%   1.22   2.86  40  0%
      own_mean  8.65 ( 7.03  5.69  9.61 10.11)  28.8%   1.22   2.86  40  0%
      speed1    8.21 ( 6.54  5.56  8.97  9.67)  27.3%   1.09   2.90  43  0%
      half      5.59 ( 4.25  3.58  6.38  6.43)  18.6%   0.86   3.84  35  0%

And the transition weight (chaos_god, wavefile_short):

    chaos_god (170 BPM)
      now       8.47 ( 6.69  5.44  9.54  9.87)  28.2%   1.21   3.77  45  0%
      trans2    8.40 ( 6.41  5.25  9.49  9.91)  28.0%   1.20   4.89  39  0%
      trans4    7.64 ( 5.89  5.13  7.79  9.83)  25.5%   1.11   5.08  21  0%
    wavefile_short (135 BPM)
      now       6.77 ( 5.24  4.28  7.74  7.83)  22.6%   0.96   4.49  39  0%
      trans2    6.74 ( 5.15  4.26  7.75  7.72)  22.5%   0.95   4.23  39  0%
      trans4    6.45 ( 5.18  4.27  6.72  8.13)  21.5%   0.94   6.04  27  0%

What they say.  Nothing in how a window is computed or blended moves the key count: slerp
fades and each vocabulary's own prior mean are within 0.01 keys / bone / s of now (the
decomposition of ``key_density_probe.py`` said as much).  A tighter speed balance (±5 %) calms
the fast songs from 1.22× to 1.09× the training speed and takes 1.5-9 % fewer keys (7.70-8.56
/ s), at a quarter of the beat ratio and a few vocabularies: nowhere near 6.  Following the learnt
transitions harder (trans4) saves 5-10 % but halves the vocabularies a song uses (45 -> 21).  Keys follow the
moves, and the moves' keys per beat (~3) are the same for real moves (``key_density_probe``
variant d), so only fewer beats per second reach 6: danced at half tempo (what the panel's ½
tempo / ``beats --halve`` give, and what the beat tracker does above 182 BPM) the four songs
take 5.18-5.68 keys / bone / s, VMD 17-19 % of every frame, at 0.84-0.90× the training speed,
2.1-4.6× beat ratio at the songs' own (chart) beats, no copies, 24-43 vocabularies (the contact
sheets of chaos_god and armygeddon at half tempo dance).  WAVEFILE at 135 BPM halved is a
67 BPM dance of 6 vocabularies, not a fix.  The level is a choice of the music's beat, not of
the keys: left to the lead (generation is unchanged).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "addon"))
sys.path.insert(0, str(ROOT / "training"))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))

from key_density_probe import GROUPS, SONGS, load_song  # noqa: E402

FPS = 30.0


def slerp_blend_windows(num_frames, frames, window_poses):
    """``blend.blend_windows`` with each fade a per-bone slerp (positions lerped), weights as now."""
    from machinedancing.core.model import blend
    from machinedancing.core.motion import quat

    out = np.zeros((num_frames, 79))
    wsum = np.zeros(num_frames)
    for (idx, t), poses in zip(frames, window_poses):
        if idx.size == 0:
            continue
        poses = np.asarray(poses, dtype=float).copy()
        q = quat.make_continuous(quat.normalize(poses[:, 3:].reshape(-1, 19, 4)), axis=0)
        w = np.maximum(blend.crossfade_weight(t), 1e-9)
        prev = wsum[idx] > 0
        if np.any(prev):
            ref = out[idx, 3:].reshape(-1, 19, 4)
            side = np.einsum("tkc,tkc->k", q[prev], ref[prev])
            q = np.where(side[None, :, None] < 0.0, -q, q)
        share = w / (wsum[idx] + w)                         # weight of the new window
        new = np.concatenate([poses[:, :3], q.reshape(-1, 76)], axis=1)
        mixed = new.copy()
        if np.any(prev):
            old = out[idx][prev]
            mixed[prev, :3] = old[:, :3] + share[prev, None] * (new[prev, :3] - old[:, :3])
            mixed[prev, 3:] = quat.slerp(old[:, 3:].reshape(-1, 19, 4), q[prev],
                                         np.repeat(share[prev, None], 19, axis=1)).reshape(-1, 76)
        out[idx] = mixed
        wsum[idx] += w
    q = quat.make_continuous(quat.normalize(out[:, 3:].reshape(-1, 19, 4)), axis=0)
    out[:, 3:] = q.reshape(-1, 76)
    return out


def own_mean_window_poses(model):
    """``Model.window_poses`` with each vocabulary's prior mean its own time-averaged ȳ."""
    from machinedancing.core.model.gp_posterior import GridPosterior
    from machinedancing.core.motion import quat

    cache = {}

    def window_poses(v, t, variation=0.0, rng=None):
        v = int(v)
        if v not in cache:
            ybar = model.vocab.mean_window[v]
            level = ybar.mean(axis=0)
            cache[v] = (GridPosterior(model.grid_t, ybar - level, int(model.vocab.count[v]), model.vocab.theta[v]), level)
        post, level = cache[v]
        pose = model.pose_standardizer.inverse(post.mean(t) + level)
        pose[:, 3:] = quat.normalize(pose[:, 3:].reshape(-1, 19, 4)).reshape(pose.shape[0], -1)
        return pose
    return window_poses


def _vmd_bytes(tracks) -> int:
    from machinedancing.core.motion import vmd, vmd_file

    return len(vmd_file.serialize_vmd(vmd.VmdMotion.from_bone_tracks(tracks)))


def measure(model, dance, grid, reference_speed, training_joints):
    from machinedancing.core.evaluation import metrics, song_checks
    from machinedancing.core.motion import dance_keys

    pose = np.asarray(dance.pose, dtype=float)
    reduced = dance_keys.reduce_pose(pose, fps=FPS, grid=grid)
    seconds = (pose.shape[0] - 1) / FPS
    per = {n: f.size for n, f in zip(reduced.names, reduced.frames)}
    body = metrics.pose_body_joints(pose)
    at = metrics.beat_alignment(body, FPS, grid.times)
    off = metrics.beat_alignment(body, FPS, song_checks.half_beat_shifted(grid.times))
    return {"keys": reduced.keys_per_bone_per_second(),
            **{g: float(np.mean([per[n] for n in names])) / seconds for g, names in GROUPS.items()},
            "speed": song_checks.dance_speed(pose, FPS) / reference_speed,
            "beat": (at.fact + at.bailando) / max(off.fact + off.bailando, 1e-9),
            "vocabularies": len(set(dance.vocab.tolist())),
            "size": _vmd_bytes(dance_keys.reduced_bone_tracks(reduced, pose))
            / _vmd_bytes(dance_keys.every_frame_bone_tracks(pose)),
            "copies": song_checks._copies(model, dance.vocab, training_joints)}


def main(argv=None) -> None:
    from machinedancing.core import pipeline
    from machinedancing.core.evaluation import folds, song_checks
    from machinedancing.core.model import blend
    from machinedancing.core.model.model_file import load_model
    from machinedancing.core.music import beat_edits

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--songs", nargs="*", default=list(SONGS))
    ap.add_argument("--options", default="now,slerp,own_mean,speed1,half")
    ap.add_argument("--reference-speed", type=float, default=None,
                    help="the training dances' mean upper-body speed (default: computed)")
    args = ap.parse_args(argv)
    dances = folds.load_dances(ROOT / "training" / "manifest.toml")
    reference = args.reference_speed
    if reference is None:
        speeds = song_checks.training_dance_speeds(dances)
        reference = float(np.mean(list(speeds.values())))
    joints = song_checks.training_solo_joints(load_model(pipeline.BUNDLED_MODEL),
                                              np.concatenate([d.pose_windows for d in dances]))
    print(f"training dances' mean speed {reference:.3f} u/s")
    print("option    keys/bone/s (centre torso arms legs)  VMD / every-frame  speed x  beat ratio  "
          "vocabularies  copies")
    for name in args.songs:
        features, grid, duration = load_song(name)
        print(f"{name} ({grid.tempo_bpm():.0f} BPM)")
        for option in args.options.split(","):
            model = load_model(pipeline.BUNDLED_MODEL)            # a fresh one: options change it
            use_grid = grid
            saved_blend = blend.blend_windows
            if option == "slerp":
                blend.blend_windows = slerp_blend_windows
            elif option == "own_mean":
                model.window_poses = own_mean_window_poses(model)
            elif option == "speed1":
                model.speed_target = np.array([model.speed_target[0], math.log(1.05)])
            elif option.startswith("trans"):
                import dataclasses
                weight = float(option[5:])
                model._tables = dataclasses.replace(model.tables, log_transition=weight * model.tables.log_transition)
            elif option == "half":
                use_grid = beat_edits.halve_tempo(grid)
            elif option != "now":
                raise SystemExit(f"unknown option {option}")
            try:
                dance = model.generate(features, use_grid, duration)
            finally:
                blend.blend_windows = saved_blend
            r = measure(model, dance, grid, reference, joints)
            print(f"  {option:8s} {r['keys']:5.2f} ({r['centre']:5.2f} {r['torso']:5.2f} {r['arms']:5.2f} "
                  f"{r['legs']:5.2f})  {r['size']:5.1%}  {r['speed']:5.2f}  {r['beat']:5.2f}  "
                  f"{r['vocabularies']}  {r['copies']:.0%}", flush=True)


if __name__ == "__main__":
    main()
