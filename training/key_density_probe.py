# SPDX-License-Identifier: GPL-3.0-or-later
"""Where the key reducer's keys of a generated dance come from (issue 10, key density): a decomposition.

    PYTHONPATH=addon python training/key_density_probe.py [--songs NAME ...] [--variants a,b,...]

For the bundled model on wavefile_short and the four songs of ../shared/data/music (each with
its beats file), the Viterbi path is decoded once, as ``generate`` does, and the dance is
rendered in several ways from that same path; each is reduced as the add-on reduces it
(``dance_keys.reduce_pose`` at 1° / 0.02 units, beats preferred), and its keys per bone per
second are printed overall and per bone group (centre = センター's position; torso = 上半身,
上半身2, 首, 頭, 下半身; arms = shoulders, arms, elbows, wrists; legs = 足, ひざ, 足首):

- ``a``: as generated now (GP posterior mean, beat accent, linear cross-fades over beats 3-4);
- ``b``: the fades replaced by a hard cut in the middle of each overlap (t = 0.75 of window n);
  the keys within ±2 frames of a cut are counted apart (a cut is a jump: ~2 keys per bone),
  ``away`` is the rate of the others;
- ``c``: the posterior mean replaced by the vocabulary's plain (registered) member average ȳ,
  a cubic spline through its 48 grid samples;
- ``c2``: the plain average of the members' own motion, baked at the frames (unregistered);
- ``d``: cut-and-paste of one member window of the chosen vocabulary (the k-th use of a
  vocabulary takes its k-th member, in turn): real hand-made moves on the same path, the
  same accent warp and fades: what real moves cost at the song's tempo;
- ``d_cut``: as d with hard cuts (the moves themselves, joins aside);
- ``e``: as a, beat accent off (α = 0);
- ``a@T`` / ``d@T``: a and d on the same path at a training tempo (T BPM) instead of the song's;
- ``h`` / ``h_shuffle``: a hand-made dance (``--dance``, default suki, 167 BPM) on the song's
  grid, its bars in order / shuffled (no beat accent, fades as now): the cost of joining
  unrelated moves every bar.

Labels of the members come from re-fitting the model from training/manifest.toml (same data,
K and seed: the same model; the check is printed); they are cached in .cache/.

Figures (bundled model of 1df41fe, keys / bone / s; all / centre / torso / arms / legs; the
machine shared):

    wavefile_short (135 BPM, 52 bars, 39 vocabularies)
      a       6.77   5.24  4.28  7.74  7.83  (3.01/beat at 135)
      b       7.03   5.79  4.43  7.95  8.18  [6.15]  (3.12/beat at 135)
      c       7.01   5.33  4.22  7.62  8.79  (3.11/beat at 135)
      c2      7.05   5.13  4.28  7.53  9.02  (3.13/beat at 135)
      d       6.66   5.23  3.99  6.26  9.65  (2.96/beat at 135)
      d_cut   6.61   5.39  3.99  5.85 10.01  [5.67]  (2.93/beat at 135)
      e       6.76   5.08  4.29  7.70  7.85  (3.00/beat at 135)
      a@T     6.68   5.12  4.27  7.63  7.69  (2.97/beat at 135)
      d@T     6.60   5.33  3.92  6.21  9.57  (2.93/beat at 135)
    armygeddon (170 BPM, 142 bars, 40 vocabularies)
      a       8.49   6.72  5.45  9.59  9.86  (3.00/beat at 170)
      b       8.75   7.16  5.56  9.80 10.28  [7.46]  (3.09/beat at 170)
      c       8.80   6.75  5.38  9.53 11.03  (3.11/beat at 170)
      c2      8.78   6.72  5.34  9.34 11.23  (3.10/beat at 170)
      d       8.45   6.76  5.12  8.05 12.05  (2.98/beat at 170)
      d_cut   8.40   6.93  5.20  7.62 12.37  [7.02]  (2.97/beat at 170)
      e       8.47   6.66  5.42  9.57  9.83  (2.99/beat at 170)
      a@T     6.73   5.45  4.32  7.60  7.78  (2.99/beat at 135)
      d@T     6.76   5.44  4.00  6.38  9.78  (3.00/beat at 135)
    chaos_god (170 BPM, 132 bars, 45 vocabularies)
      a       8.47   6.69  5.44  9.54  9.87  (2.99/beat at 170)
      b       8.74   7.27  5.58  9.73 10.28  [7.43]  (3.08/beat at 170)
      c       8.76   6.64  5.41  9.45 10.97  (3.09/beat at 170)
      c2      8.75   6.72  5.42  9.28 11.16  (3.09/beat at 170)
      d       8.42   6.70  5.17  7.96 12.02  (2.97/beat at 170)
      d_cut   8.33   6.79  5.19  7.49 12.33  [6.96]  (2.94/beat at 170)
      e       8.45   6.65  5.47  9.51  9.81  (2.98/beat at 170)
      a@T     6.71   5.33  4.37  7.57  7.74  (2.98/beat at 135)
      d@T     6.76   5.39  4.08  6.33  9.79  (3.00/beat at 135)
    internal_degeneration (190 BPM, 179 bars, 39 vocabularies)
      a       8.69   6.97  5.81  9.48 10.31  (2.74/beat at 190)
      b       9.01   7.54  6.02  9.74 10.78  [7.52]  (2.85/beat at 190)
      c       8.98   6.87  5.71  9.36 11.56  (2.84/beat at 190)
      c2      8.96   6.91  5.74  9.20 11.68  (2.83/beat at 190)
      d       8.75   6.92  5.55  8.18 12.47  (2.76/beat at 190)
      d_cut   8.70   7.19  5.60  7.71 12.84  [7.17]  (2.75/beat at 190)
      e       8.70   6.93  5.83  9.46 10.36  (2.75/beat at 190)
      a@T     6.21   4.99  4.17  6.79  7.34  (2.76/beat at 135)
      d@T     6.30   5.05  3.87  5.79  9.21  (2.80/beat at 135)
    mutilated_mime (180 BPM, 147 bars, 40 vocabularies)
      a       8.65   7.02  5.69  9.61 10.11  (2.88/beat at 180)
      b       8.95   7.54  5.85  9.85 10.57  [7.54]  (2.98/beat at 180)
      c       8.95   6.73  5.62  9.57 11.27  (2.98/beat at 180)
      c2      8.90   6.85  5.56  9.34 11.46  (2.97/beat at 180)
      d       8.67   6.93  5.42  8.18 12.33  (2.89/beat at 180)
      d_cut   8.60   7.07  5.43  7.72 12.67  [7.17]  (2.87/beat at 180)
      e       8.63   6.83  5.65  9.54 10.19  (2.88/beat at 180)
      a@T     6.49   5.30  4.29  7.24  7.53  (2.89/beat at 135)
      d@T     6.57   5.33  3.96  6.12  9.56  (2.92/beat at 135)

Variants h / h_shuffle, per hand-made dance (--dance), on chaos_god and wavefile_short (a dance
shorter than the song starts again from its first bar):

    [suki_yuki_maji_magic] chaos_god (170 BPM, 132 bars, 45 vocabularies)
    [suki_yuki_maji_magic]   h       7.36   5.45  4.65  5.89 11.90  (2.60/beat at 170)
    [suki_yuki_maji_magic]   h_shuffle  8.26   6.33  5.47  7.54 11.86  (2.91/beat at 170)
    [suki_yuki_maji_magic] wavefile_short (135 BPM, 52 bars, 39 vocabularies)
    [suki_yuki_maji_magic]   h       5.75   4.32  3.67  4.28  9.66  (2.55/beat at 135)
    [suki_yuki_maji_magic]   h_shuffle  6.75   5.12  4.45  6.00  9.93  (3.00/beat at 135)
    [kiss_me_aishiteru_L] chaos_god (170 BPM, 132 bars, 45 vocabularies)
    [kiss_me_aishiteru_L]   h       6.82   5.48  3.78  7.03  9.29  (2.41/beat at 170)
    [kiss_me_aishiteru_L]   h_shuffle  7.91   6.36  4.74  8.89  9.49  (2.79/beat at 170)
    [kiss_me_aishiteru_L] wavefile_short (135 BPM, 52 bars, 39 vocabularies)
    [kiss_me_aishiteru_L]   h       5.35   4.32  2.93  5.43  7.41  (2.37/beat at 135)
    [kiss_me_aishiteru_L]   h_shuffle  6.33   5.10  3.73  7.19  7.56  (2.81/beat at 135)
    [wavefile] chaos_god (170 BPM, 132 bars, 45 vocabularies)
    [wavefile]   h       6.49   5.90  3.34  6.21  9.59  (2.29/beat at 170)
    [wavefile]   h_shuffle  7.56   6.78  3.98  8.15  9.90  (2.67/beat at 170)
    [wavefile] wavefile_short (135 BPM, 52 bars, 39 vocabularies)
    [wavefile]   h       5.22   5.11  2.55  5.09  7.63  (2.32/beat at 135)
    [wavefile]   h_shuffle  6.07   5.38  3.17  6.47  8.06  (2.69/beat at 135)

What they say: real moves cost what the model's dance costs.  Pasting one member window of
each chosen vocabulary (d) takes 8.42-8.75 keys / bone / s on the four songs (2.76-2.98 per
beat) against the model's 8.47-8.69 (a); at the songs' 170-190 BPM, 6 keys / s is 1.9-2.1
keys per beat, below what these real moves need at any tempo (d@T: the same windows at 135
BPM take 2.80-3.00 per beat, 6.3-6.8 / s).  Keys per beat stay put when the tempo changes
(a vs a@T, d vs d@T): the rate is the tempo times ~3 keys per bone per beat.  None of the
generator's steps adds more than 4 %: the GP's smoothing and shrinkage against the plain
member average (c, c2: the posterior mean is 3 % *cheaper*), the beat accent (e: 0.2 %), the
cross-fades (b: a hard cut adds ~2 keys per bone at every join; away from the joins a cut
dance takes 7.4-7.5 / s, but the keys a fade needs at a join are mostly keys the move needs
there anyway: d_cut vs d is 1 % apart).  Joining *unrelated* moves every bar is what costs:
a hand-made dance pasted bar by bar in order takes 2.29-2.60 keys / bone / beat on the songs'
grids (6.5-7.4 / s at 170 BPM, already above 6: the bench's 1.9-2.4 per beat for the whole
files counts their still intros), its bars shuffled 2.67-3.00 (+15-18 %, most of it in the
arms and in the fades over beats 3-4): the model, whose every bar is a new vocabulary, and
real members on its path pay that too.  By group, the mean of several moves bends the arms
(9.5-9.6 / s against a real member's 8.0-8.2) and smooths the legs (9.9-10.3 against
12.0-12.5: the baked IK legs of real dances step at every frame): the two cancel.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "addon"))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))

SHARED = Path(os.environ.get("MACHINEDANCING_SHARED_DATA", ROOT.parent / "shared" / "data"))
SONGS = ("wavefile_short", "armygeddon", "chaos_god", "internal_degeneration", "mutilated_mime")
GROUPS = {
    "centre": ("センター",),
    "torso": ("上半身", "上半身2", "首", "頭", "下半身"),
    "arms": ("左肩", "左腕", "左ひじ", "左手首", "右肩", "右腕", "右ひじ", "右手首"),
    "legs": ("左足", "左ひざ", "左足首", "右足", "右ひざ", "右足首"),
}
CUT_T = 0.75                  # hard cut: the middle of the overlap (window n's t)
NEAR_CUT_FRAMES = 2
FPS = 30.0


def song_paths(name: str) -> tuple[Path, Path]:
    if name == "wavefile_short":
        return SHARED / "mmd" / "wavefile_short.mp3", ROOT / "training" / "wavefile_short.beats.txt"
    return SHARED / "music" / f"{name}.ogg", SHARED / "music" / f"{name}.beats.txt"


def load_song(name: str):
    """(feature frames, beat grid from its beats file, duration in s) of one of :data:`SONGS`."""
    from machinedancing.core.music import audio, beats

    song, beats_file = song_paths(name)
    y, sr = audio.load_audio(song)
    features = audio.compute_features(y, sr, mel_power=audio.mel_power_spectrogram(y, sr))
    return features, beats.read_beats_file(beats_file), len(y) / sr


# ----------------------------------------------------------------------------- members

def member_labels(model, dances) -> list[np.ndarray]:
    """Per dance (N_i,) the vocabulary of each training window (re-fitted; cached)."""
    from machinedancing.core.model import fitting
    from machinedancing.core.model.windows import GRID_T

    cache = ROOT / ".cache" / "key_density_labels.npz"
    digest = float(np.sum(model.vocab.mean_window))
    if cache.is_file():
        z = np.load(cache)
        if float(z["digest"]) == digest:
            return [z[f"d{i}"] for i in range(len(dances))]
    tr = model.metadata["training"]
    fitted = fitting.fit_model([d.training_dance() for d in dances], GRID_T, n_vocab=tr["n_vocab_requested"],
                               n_music=tr["n_music_requested"], seed=tr["seed"])
    same = (fitted.n_vocab == model.n_vocab
            and np.allclose(fitted.vocab.mean_window, model.vocab.mean_window, atol=1e-4))
    print(f"refit: K = {fitted.n_vocab} (bundled {model.n_vocab}); same vocabularies: {same}")
    if not same:
        raise SystemExit("the refit differs from the bundled model: retrain it (python build.py train) first")
    labels = [np.asarray(v) for v in fitted.training_labels.vocab]
    cache.parent.mkdir(exist_ok=True)
    np.savez(cache, digest=digest, **{f"d{i}": v for i, v in enumerate(labels)})
    return labels


def members_by_vocab(model, dances, labels) -> dict[int, list[tuple[int, int]]]:
    """{v: [(dance index, bar), ...]} ordered by distance of the window to ȳ (nearest first)."""
    from machinedancing.core.model import standardization

    out: dict[int, list] = {}
    for di, (d, lab) in enumerate(zip(dances, labels)):
        z = model.pose_standardizer.transform(standardization.align_pose_windows(d.pose_windows, model.quat_reference))
        for m, (bar, v) in enumerate(zip(d.bars, lab)):
            dist = float(np.mean((z[m] - model.vocab.mean_window[v]) ** 2))
            out.setdefault(int(v), []).append((dist, di, int(bar)))
    return {v: [(di, bar) for _, di, bar in sorted(items)] for v, items in out.items()}


# ----------------------------------------------------------------------------- rendering

def hard_cut_frames(frames):
    """``blend.window_frames`` output with each window cut to t ∈ [CUT_T - 1, CUT_T) (ends kept)."""
    out = []
    last = len(frames) - 1
    for n, (idx, t) in enumerate(frames):
        keep = np.ones(idx.size, dtype=bool)
        if n > 0:
            keep &= t >= CUT_T - 1.0
        if n < last:
            keep &= t < CUT_T
        out.append((idx[keep], t[keep]))
    return out


def cut_frames(frames) -> np.ndarray:
    """Output frame indices where a hard cut starts a new window."""
    return np.array([idx[0] for idx, _ in frames[1:] if idx.size], dtype=int)


def average_window_poses(model, v: int, t: np.ndarray) -> np.ndarray:
    """The registered member average ȳ of vocabulary v (cubic spline through the grid) as poses (T, 79)."""
    from scipy.interpolate import CubicSpline
    from machinedancing.core.motion import quat

    z = CubicSpline(model.grid_t, model.vocab.mean_window[v], axis=0, extrapolate=True)(t)
    pose = model.pose_standardizer.inverse(z)
    pose[:, 3:] = quat.normalize(pose[:, 3:].reshape(-1, 19, 4)).reshape(pose.shape[0], -1)
    return pose


def source_poses(dances, di: int, bar: int, t: np.ndarray) -> np.ndarray:
    d = dances[di]
    return np.asarray(d.pose_at(np.asarray(d.grid.position_to_time(bar + t), dtype=float)), dtype=float)


def member_average_poses(dances, members, t: np.ndarray) -> np.ndarray:
    """Plain (unregistered) average of the members' motion at normalised times t, as poses."""
    from machinedancing.core.motion import quat

    acc = None
    for di, bar in members:
        p = source_poses(dances, di, bar, t)
        q = quat.make_continuous(quat.normalize(p[:, 3:].reshape(-1, 19, 4)), axis=0)
        if acc is not None:
            ref = acc[:, 3:].reshape(-1, 19, 4)
            flip = np.einsum("tkc,tkc->k", q, ref) < 0
            q = np.where(flip[None, :, None], -q, q)
        p = np.concatenate([p[:, :3], q.reshape(p.shape[0], -1)], axis=1)
        acc = p if acc is None else acc + p
    acc /= len(members)
    acc[:, 3:] = quat.normalize(acc[:, 3:].reshape(-1, 19, 4)).reshape(acc.shape[0], -1)
    return acc


def render(model, dances, members, path, bars, positions, *, source: str, cut: bool, dance: int = 0):
    """(T, 79) poses and the cut frames (empty without cuts) of one variant (``dance``: the
    training dance of the sources "order" and "shuffle")."""
    from machinedancing.core.model import blend

    frames = blend.window_frames(positions, bars)
    if cut:
        frames = hard_cut_frames(frames)
    uses: dict[int, int] = {}
    poses = []
    own = np.asarray(dances[dance].bars)
    if source == "shuffle":
        own = np.random.default_rng(0).permutation(own)
    for n, (v, (_, t)) in enumerate(zip(path, frames)):
        v = int(v)
        if t.size == 0:
            poses.append(np.zeros((0, 79)))
        elif source == "gp":
            poses.append(model.window_poses(v, t))
        elif source == "average":
            poses.append(average_window_poses(model, v, t))
        elif source == "member_average":
            poses.append(member_average_poses(dances, members[v], t))
        elif source in ("order", "shuffle"):
            poses.append(source_poses(dances, dance, int(own[n % own.size]), t))
        elif source == "member":
            k = uses.get(v, 0)
            uses[v] = k + 1
            di, bar = members[v][k % len(members[v])]
            poses.append(source_poses(dances, di, bar, t))
        else:
            raise ValueError(source)
    pose = blend.blend_windows(positions.size, frames, poses)
    return pose, (cut_frames(frames) if cut else np.zeros(0, dtype=int))


def key_rates(pose, grid, cuts) -> dict[str, float]:
    """keys / bone / s overall, per group, and (with cuts) away from the cuts."""
    from machinedancing.core.motion import dance_keys

    reduced = dance_keys.reduce_pose(pose, fps=FPS, grid=grid)
    seconds = (pose.shape[0] - 1) / FPS
    per = {n: f for n, f in zip(reduced.names, reduced.frames)}
    out = {"all": reduced.keys_per_bone_per_second()}
    for g, names in GROUPS.items():
        out[g] = float(np.mean([per[n].size for n in names])) / seconds
    if cuts.size:
        near = [np.sum(np.min(np.abs(f[:, None] - cuts[None, :]), axis=1) <= NEAR_CUT_FRAMES) for f in per.values()]
        out["away"] = out["all"] - float(np.mean(near)) / seconds
    out["err"] = reduced.max_rotation_error_deg
    return out


def retimed(grid, bars, bpm: float):
    """A constant-tempo grid at ``bpm`` over the same bars, its frame positions, and its duration."""
    from machinedancing.core.music.beats import BeatGrid

    p0, p1 = float(bars[0]) - 0.5, float(bars[-1]) + 1.0
    bar_s = 240.0 / bpm
    beat_pos = np.arange(np.floor(p0), np.ceil(p1) + 1.0, 0.25)
    g = BeatGrid((beat_pos - p0) * bar_s, beat_pos)
    times = np.arange(int((p1 - p0) * bar_s * FPS) + 1) / FPS
    return g, np.asarray(g.time_to_position(times), dtype=float)


def main(argv=None) -> None:
    from machinedancing.core import pipeline
    from machinedancing.core.evaluation import folds
    from machinedancing.core.model import beat_accent

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--songs", nargs="*", default=list(SONGS))
    ap.add_argument("--variants", default="a,b,c,c2,d,d_cut,e,a@T,d@T")
    ap.add_argument("--dance", default="suki_yuki_maji_magic", help="the training dance of variants h, h_shuffle")
    ap.add_argument("--tempo", type=float, default=135.0, help="the training tempo of a@T, d@T (BPM)")
    ap.add_argument("--model", default=None)
    args = ap.parse_args(argv)
    variants = args.variants.split(",")
    model = pipeline.resolve_model(args.model)
    dances = folds.load_dances(ROOT / "training" / "manifest.toml")
    members = members_by_vocab(model, dances, member_labels(model, dances))
    specs = {"a": ("gp", False, None), "b": ("gp", True, None), "c": ("average", False, None),
             "c2": ("member_average", False, None), "d": ("member", False, None),
             "d_cut": ("member", True, None), "e": ("gp", False, 0.0),
             "a@T": ("gp", False, "T"), "d@T": ("member", False, "T"),
             "h": ("order", False, 0.0), "h_shuffle": ("shuffle", False, 0.0)}
    dance_index = [d.name for d in dances].index(args.dance)
    print("variant: keys/bone/s  all  centre torso arms legs  [away from cuts]  (keys/bone/beat)")
    for name in args.songs:
        features, grid, duration = load_song(name)
        dance = model.generate(features, grid, duration)
        bpm = grid.tempo_bpm()
        print(f"{name} ({bpm:.0f} BPM, {dance.bars.size} bars, {len(set(dance.vocab.tolist()))} vocabularies)")
        times = dance.times
        for var in variants:
            source, cut, mode = specs[var]
            g, tempo = grid, bpm
            if mode == "T":
                g, positions = retimed(grid, dance.bars, args.tempo)
                tempo = args.tempo
                positions = np.asarray(g.beat_to_position(beat_accent.warp_beat_phase(
                    g.time_to_beat(np.arange(positions.size) / FPS), model.beat_accent)), dtype=float)
            else:
                alpha = model.beat_accent if mode is None else mode
                positions = beat_accent.accented_positions(grid, times, alpha)
            pose, cuts = render(model, dances, members, dance.vocab, dance.bars, positions, source=source, cut=cut,
                                dance=dance_index)
            if var == "a":
                assert np.allclose(pose, dance.pose, atol=1e-4), "variant a must be the generated dance"
            r = key_rates(pose, g, cuts)
            away = f"  [{r['away']:.2f}]" if "away" in r else ""
            print(f"  {var:6s} {r['all']:5.2f}  {r['centre']:5.2f} {r['torso']:5.2f} {r['arms']:5.2f} "
                  f"{r['legs']:5.2f}{away}  ({r['all'] * 60 / tempo:.2f}/beat at {tempo:.0f})", flush=True)


if __name__ == "__main__":
    main()
