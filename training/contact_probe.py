# SPDX-License-Identifier: GPL-3.0-or-later
"""Which contacts to plant a generated dance's feet on (issue 21): the vocabularies' own, carried
from their training windows, or the generated motion's own height and speed.

    PYTHONPATH=addon python training/contact_probe.py [--manifest training/manifest.toml]

(a) **vocabulary**: the model is fitted as the bundled one is (the same labels); each training
    window's sole points stand where they are low and slow in the real dance (after the lowest
    sole is put on the floor: within 0.3 u of the floor and under 5 u/s, the issue's measure), its
    samples registered in time as its vocabulary registers its members; each vocabulary's contact
    probability over normalised bar time is its members' mean.  A generated frame takes the
    cross-faded probability of the windows it plays, a point standing where it is over 0.5
    (and, variant (a+low), also low in the generated motion).
(b) **motion**: ``foot_contact.detect_contacts`` on the generated motion (low and slow, at the
    speeds below).

Each is planted (``foot_planting.plant_feet``) on the songs of ../shared/data/music and
WAVEFILE and measured: the report's skating, the issue's planted share, how far the feet are
moved off their own path (the goals' correction, p99 and largest), how far the centre had to go
down for the legs to reach, and how often the two ways agree (intersection over union); then the
contact speed fitted leaving one song out (the first fit, 8 u/s; since issue 20's livelier dances the
contact speed is fitted with the hold's limit and the centre's smoothing by ``training/planting_fit.py``),
and what ``generate`` writes with the shipped settings
(the README's "Feet on the floor" table: the feet measures, the upper body against the unplanted
dance, the IK bones' keys per second).
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "addon"))

from machinedancing.core import manifest as manifest_mod, pipeline  # noqa: E402
from machinedancing.core.evaluation import foot_measures  # noqa: E402
from machinedancing.core.model import blend, fitting, vocabulary_energy  # noqa: E402
from machinedancing.core.model.beat_accent import accented_positions  # noqa: E402
from machinedancing.core.model.windows import GRID_T, window_times  # noqa: E402
from machinedancing.core.motion import foot_contact, foot_planting  # noqa: E402
from machinedancing.core.motion.skeleton import STANDARD  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
#: Contact speeds (u/s) of way (b) tried.
SPEEDS = (6.0, 7.0, 8.0, 9.0, 10.0)
#: The report's skating of the real dances over the folds (u/s): the target.
REAL_SKATING = 0.85


def _speed_of(way: str):
    return float(way.split(",")[1].split()[0]) if way.startswith("(b)") else None


def songs():
    music = SHARED / "music"
    out = [(p.stem, p, p.with_name(p.stem + ".beats.txt")) for p in sorted(music.glob("*.ogg"))]
    return out + [("wavefile_short", SHARED / "mmd" / "wavefile_short.mp3", ROOT / "training" / "wavefile_short.beats.txt")]


def window_contacts(dw) -> np.ndarray:
    """(N, S, 4) bool: each training window's sole points standing at its samples (the issue's measure)."""
    joints = STANDARD.joints_from_pose(dw.pose_windows.reshape(-1, 79)).reshape(dw.pose_windows.shape[:2] + (-1, 3))
    soles = joints[:, :, foot_contact.sole_indices()]                                   # (N, S, 4, 3)
    soles[..., 1] += foot_contact.floor_offsets(soles.reshape(-1, 4, 3)).reshape(soles.shape[:2])[..., None]
    seconds = window_times(dw.grid, dw.bars)                                            # (N, S)
    step = np.gradient(soles, axis=1) / np.gradient(seconds, axis=1)[:, :, None, None]
    speed = np.linalg.norm(step, axis=-1)
    return (foot_contact.sole_heights(soles.reshape(-1, 4, 3)).reshape(speed.shape) <= 0.3) & (speed <= 5.0)


def vocabulary_contacts(model, dances, contacts) -> np.ndarray:
    """(K, S, 4) each vocabulary's contact probability over its grid (members registered in time)."""
    labels = np.concatenate(model.training_labels.vocab)
    poses = np.concatenate([d.pose_windows for d in dances]).astype(float)
    from machinedancing.core.model import standardization

    z = model.pose_standardizer.transform(standardization.align_pose_windows(poses, model.quat_reference))
    out = np.full((model.n_vocab, GRID_T.size, 4), np.nan)
    for k in range(model.n_vocab):
        idx = np.flatnonzero(labels == k)
        if idx.size == 0:
            continue
        _, shifts = vocabulary_energy.register_members(z[idx])
        moved = vocabulary_energy.shift_windows(contacts[idx].astype(float), shifts)
        out[k] = moved.mean(axis=0)
    return out


def frame_probability(model, dance, probs) -> np.ndarray:
    """(T, 4) the cross-faded contact probability of the windows a generated dance plays."""
    positions = accented_positions(dance.grid, dance.times, model.beat_accent)
    acc = np.zeros((dance.times.size, 4))
    wsum = np.zeros(dance.times.size)
    for v, (idx, t) in zip(dance.vocab, blend.window_frames(positions, dance.bars)):
        w = np.maximum(blend.crossfade_weight(t), 1e-9)
        p = np.stack([np.interp(t, GRID_T, probs[v, :, c]) for c in range(4)], axis=1)
        acc[idx] += w[:, None] * p
        wsum[idx] += w
    return acc / np.maximum(wsum, 1e-9)[:, None]


def measure(dance, planted, soles, floor) -> dict:
    """The measures of one planting: ``soles (T, 4, 3)`` the motion's own, put on the floor by ``floor (T,)``."""
    joints = STANDARD.joints_from_pose(planted.pose)
    m = foot_measures.joint_foot_measures(joints, dance.fps)
    corr = np.linalg.norm(planted.ankle_goals - soles[:, [0, 2]], axis=-1)
    drop = floor - planted.floor_offset                     # how far the legs' reach took the centre down
    return {"skating": m.report_skating, "planted": m.planted_share, "pfc": m.pfc, "toe_p5": m.lower_toe_p5,
            "corr_p99": float(np.percentile(corr, 99)), "corr_max": float(corr.max()),
            "drop_p99": float(np.percentile(drop, 99)), "drop_max": float(drop.max()),
            "contact": float(planted.contacts.mean())}


def leave_one_song_out(rows) -> None:
    """The contact speed of way (b) fitted on all songs but one (the lowest whose report skating is at
    most the real dances' on each of them), and what it gives on the song left out."""
    songs_ = list(dict.fromkeys(r["song"] for r in rows))
    by = {(r["song"], r["speed"]): r for r in rows if r["speed"] is not None}
    print()
    print("Contact speed fitted leaving one song out (the lowest speed with skating <= "
          f"{REAL_SKATING} on every other song):")
    for out in songs_:
        ok = [v for v in SPEEDS if all(by[(s, v)]["skating"] <= REAL_SKATING for s in songs_ if s != out)]
        if not ok:
            print(f"  without {out}: no speed tried meets it")
            continue
        r = by[(out, ok[0])]
        print(f"  without {out}: {ok[0]:g} u/s; on {out}: skating {r['skating']:.2f}, planted {r['planted']:.2f}, "
              f"PFC {r['pfc']:.2f}")


def shipped(model) -> None:
    """What ``generate`` writes with the shipped settings, per song: the feet measures, the upper
    body against the unplanted dance, the IK bones' keys per second."""
    from machinedancing.core.motion import quat
    from machinedancing.core.motion.skeleton import POSE_ROTATION_BONES, pose_rotation_slice

    upper = [k for k, n in enumerate(POSE_ROTATION_BONES) if n not in foot_planting.LEG_BONES]
    print()
    print("As generate writes it (contacts at", f"{foot_contact.CONTACT_SPEED:g} u/s):")
    print("| song | report skating (u/s) | planted share | skating while planted (u/s) | lower toe p5 (u) | PFC "
          "| upper body vs unplanted (°, largest) | 足ＩＫ keys/s | つま先ＩＫ keys/s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, audio, beats in songs():
        raw = pipeline.generate_dance(audio, beats=beats, model=model, plant=False)
        dance = pipeline.plant_dance(raw)
        m = foot_measures.joint_foot_measures(STANDARD.joints_from_pose(dance.pose), dance.fps)
        angle = max(float(np.degrees(quat.angle_between(dance.pose[:, pose_rotation_slice(k)].astype(float),
                                                        raw.pose[:, pose_rotation_slice(k)].astype(float))).max())
                    for k in upper)
        tracks = {t.name: t for t in pipeline.dance_to_vmd(dance).bone_tracks().values()}
        rate = [np.mean([len(tracks[s + n]) for s in "左右"]) / dance.duration for n in ("足ＩＫ", "つま先ＩＫ")]
        print(f"| {name} | {m.report_skating:.2f} | {m.planted_share:.2f} | {m.skating:.2f} | {m.lower_toe_p5:.2f} | "
              f"{m.pfc:.2f} | {angle:.4f} | {rate[0]:.2f} | {rate[1]:.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--manifest", default=str(ROOT / "training" / "manifest.toml"))
    args = ap.parse_args()
    t0 = time.perf_counter()
    from machinedancing.core.model.training_data import dance_windows

    specs = manifest_mod.load_training_set(args.manifest)
    windows = [dance_windows(spec) for spec in specs.dances]
    dances = [w.training_dance() for w in windows]
    print(f"{len(dances)} dances prepared in {time.perf_counter() - t0:.0f} s; fitting the model as bundled ...",
          flush=True)
    model = fitting.fit_model(dances, GRID_T, n_vocab=specs.n_vocab, n_music=specs.n_music, seed=specs.seed or 0,
                              data_terms="probe")
    probs = vocabulary_contacts(model, dances, np.concatenate([window_contacts(w) for w in windows]))
    gen = model.generated_vocabularies
    print(f"model fitted ({time.perf_counter() - t0:.0f} s): {model.n_vocab} vocabularies; the generated ones' "
          f"members stand {np.nanmean(probs[gen]):.2f} of the time, their probability is decisive "
          f"(< 0.2 or > 0.8) on {np.nanmean((probs[gen] < 0.2) | (probs[gen] > 0.8)):.2f} of the samples")
    rows = []
    for name, audio, beats in songs():
        dance = pipeline.generate_dance(audio, beats=beats, model=model, plant=False)
        soles = foot_contact.sole_points(STANDARD.joints_from_pose(dance.pose))
        floor = foot_contact.floor_offsets(soles)
        soles[..., 1] += floor[:, None]
        p = frame_probability(model, dance, probs)
        low = foot_contact.sole_heights(soles) <= foot_contact.CONTACT_HEIGHT
        clean = dict(min_frames=foot_contact.MIN_CONTACT_FRAMES, max_gap=foot_contact.MAX_GAP_FRAMES)
        ways = {"(a) vocabulary": foot_contact.clean_runs(p > 0.5, **clean),
                "(a+low) vocabulary and low": foot_contact.clean_runs((p > 0.5) & low, **clean)}
        for speed in SPEEDS:
            ways[f"(b) motion, {speed:g} u/s"] = foot_contact.detect_contacts(soles, dance.fps, speed=speed)
        for way, contacts in ways.items():
            planted = foot_planting.plant_feet(dance.pose, dance.fps, contacts=contacts)
            row = {"song": name, "way": way, "speed": _speed_of(way), **measure(dance, planted, soles, floor)}
            ref = ways["(a) vocabulary"]
            row["iou_vocabulary"] = float((contacts & ref).sum() / max((contacts | ref).sum(), 1))
            rows.append(row)
    print()
    print("| contacts | song | contact share | planted share | report skating (u/s) | PFC | goal correction p99 / max (u) "
          "| centre drop p99 / max (u) | IoU with (a) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['way']} | {r['song']} | {r['contact']:.2f} | {r['planted']:.2f} | {r['skating']:.2f} | {r['pfc']:.2f} | "
              f"{r['corr_p99']:.2f} / {r['corr_max']:.2f} | {r['drop_p99']:.2f} / {r['drop_max']:.2f} | "
              f"{r['iou_vocabulary']:.2f} |")
    print()
    for way in dict.fromkeys(r["way"] for r in rows):
        sel = [r for r in rows if r["way"] == way]
        print(f"{way}: mean over songs: planted {np.mean([r['planted'] for r in sel]):.2f}, skating "
              f"{np.mean([r['skating'] for r in sel]):.2f}, correction p99 {np.mean([r['corr_p99'] for r in sel]):.2f}, "
              f"drop p99 {np.mean([r['drop_p99'] for r in sel]):.2f}, PFC {np.mean([r['pfc'] for r in sel]):.2f}, "
              f"IoU with (a) {np.mean([r['iou_vocabulary'] for r in sel]):.2f}")
    leave_one_song_out(rows)
    shipped(model)
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
