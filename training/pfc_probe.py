# SPDX-License-Identifier: GPL-3.0-or-later
"""What drives a generated dance's PFC (EDGE's physical foot contact score) and what the planting
does about it (issue 21).

    PYTHONPATH=addon python training/pfc_probe.py

On the songs of ../shared/data/music and WAVEFILE (the bundled model, each song's own beats):

1. where the planted dance's PFC comes from: frames on which no sole point stands against the rest,
   how fast the lower foot moves there and how low it is; the hand-made dances the same way;
2. the centre's horizontal path smoothed where no sole point stands (a Gaussian of σ frames,
   ``foot_planting.CENTRE_SMOOTH_FRAMES``): per σ the PFC, the report's skating, planted share,
   lower toe p5, how far the feet are moved off their own path (goal correction), how far the
   centre goes down for the legs to reach and how far it is moved sideways;
3. σ fitted alone leaving one song out (the first fit, 6 frames; since issue 20's livelier dances σ is
   fitted with the contact speed and the hold's limit by ``training/planting_fit.py``): on the other
   songs, the σ of lowest mean PFC that a user would
   accept on every one of them (against the planting without it: goal correction at most 6.5 u or
   the plain's, centre drop at most 2 u or the plain's, the centre moved sideways at most 1.5 u, the
   lower toe at least -0.25 u or the plain's, the report's skating at most 0.05 u/s above the
   plain's), and what it gives on the song left out;
4. what ``generate`` writes with the shipped settings, per song (the README's "Feet on the floor"
   table): the feet measures planted and not, the upper body against the unplanted dance, the IK
   bones' keys per second, and the same measures of the hand-made dances.

Tried and not shipped (the README's "Feet on the floor"): holding the lowest sole point too where
none stands (up to 16-24 u/s).  It lowered the PFC (0.35 to 0.28 on the mean) only by holding feet
where the motion moves them on, so that the foot's next stance moved too (up to 5 u off its path);
kept from moving any stance, it gained 0.01.
"""
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "addon"))

from machinedancing.core import pipeline  # noqa: E402
from machinedancing.core.evaluation import foot_measures  # noqa: E402
from machinedancing.core.motion import bake, foot_contact, foot_planting, vmd_file  # noqa: E402
from machinedancing.core.motion.skeleton import STANDARD  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
SMOOTHING = (0.0, 3.0, 6.0, 9.0, 12.0)                  # σ, frames at 30 fps


def songs():
    music = SHARED / "music"
    out = [(p.stem, p, p.with_name(p.stem + ".beats.txt")) for p in sorted(music.glob("*.ogg"))]
    return out + [("wavefile_short", SHARED / "mmd" / "wavefile_short.mp3", ROOT / "training" / "wavefile_short.beats.txt")]


def pfc_terms(soles, root) -> np.ndarray:
    """(T,) each frame's share of :func:`foot_measures.pfc` (the clips' normalisation kept)."""
    s, r = soles * foot_measures.METRES_PER_UNIT, root * foot_measures.METRES_PER_UNIT
    clip = int(round(foot_measures.PFC_CLIP_SECONDS * foot_measures.PFC_FPS))
    starts = range(0, max(s.shape[0] - clip + 1, 1), clip)
    out = np.zeros(s.shape[0])
    for start in starts:
        ss, rr = s[start:start + clip], r[start:start + clip]
        a = np.diff(rr, 2, axis=0) * foot_measures.PFC_FPS ** 2
        a[:, 1] = np.maximum(a[:, 1], 0.0)
        a = np.linalg.norm(a, axis=-1)
        a = a / a.max() if a.max() > 0 else a
        v = np.hypot(*(ss[2:, :, c] - ss[1:-1, :, c] for c in (0, 2)))
        out[start + 1:start + ss.shape[0] - 1] = (np.minimum(v[:, 0], v[:, 1]) * np.minimum(v[:, 2], v[:, 3]) * a
                                                  / (ss.shape[0] - 2) * 10000.0 / len(starts))
    return out


def where_it_comes_from(name, soles, root, contacts, fps) -> None:
    t = pfc_terms(soles, root)
    none = ~contacts.any(axis=1)
    h = foot_contact.sole_heights(soles)
    speed = foot_contact.point_speeds(soles, fps)[np.arange(h.shape[0]), np.argmin(h, axis=1)]
    print(f"| {name} | {foot_measures.pfc(soles, root, fps):.2f} | {none.mean():.3f} | "
          f"{t[none].sum() / max(t.sum(), 1e-12):.2f} | {np.median(h[none].min(axis=1)) if none.any() else 0:.2f} | "
          f"{np.median(speed[none]) if none.any() else 0:.1f} |")


def planted_with(raw, sigma):
    """``plant_feet`` of a generated dance with the centre smoothed by ``sigma`` (the module constant)."""
    saved = foot_planting.CENTRE_SMOOTH_FRAMES
    foot_planting.CENTRE_SMOOTH_FRAMES = sigma
    try:
        return foot_planting.plant_feet(raw.pose, raw.fps)
    finally:
        foot_planting.CENTRE_SMOOTH_FRAMES = saved


def measures(raw, planted) -> dict:
    pose = np.asarray(raw.pose, dtype=float)
    soles = foot_contact.sole_points(STANDARD.joints_from_pose(pose))
    floor = foot_contact.floor_offsets(soles)
    soles[..., 1] += floor[:, None]
    m = foot_measures.joint_foot_measures(STANDARD.joints_from_pose(planted.pose), raw.fps)
    return {"pfc": m.pfc, "skating": m.report_skating, "planted": m.planted_share, "toe": m.lower_toe_p5,
            "corr": float(np.linalg.norm(planted.ankle_goals - soles[:, [0, 2]], axis=-1).max()),
            "drop": float((floor - planted.floor_offset).max()),
            "moved": float(np.linalg.norm(planted.pose[:, [0, 2]] - pose[:, [0, 2]], axis=-1).max())}


def acceptable(r, plain) -> bool:
    return (r["corr"] <= max(6.5, plain["corr"]) and r["drop"] <= max(2.0, plain["drop"]) and r["moved"] <= 1.5
            and r["toe"] >= min(-0.25, plain["toe"]) and r["skating"] <= plain["skating"] + 0.05)


def main() -> None:
    print("1. Where PFC comes from (frames with no standing sole point: their share of the frames and of the PFC,")
    print("   the lowest sole's height and the lower foot's speed there, medians)")
    print()
    print("| dance | PFC | frames with no contact | their share of PFC | lowest sole there (u) | its speed (u/s) |")
    print("|---|---|---|---|---|---|")
    raws = {}
    for name, audio, beats in songs():
        raws[name] = raw = pipeline.generate_dance(audio, beats=beats, plant=False)
        planted = planted_with(raw, 0.0)
        joints = STANDARD.joints_from_pose(planted.pose)
        where_it_comes_from(f"{name} (planted, not smoothed)", joints[:, foot_contact.sole_indices()],
                            joints[:, 0], planted.contacts, raw.fps)
    for path in sorted((SHARED / "mmd").glob("*.vmd")):
        baked = bake.bake_motion(vmd_file.read_vmd(path))
        soles = baked.joints[:, foot_contact.sole_indices()].copy()
        shifted = soles.copy()
        shifted[..., 1] += foot_contact.floor_offsets(shifted)[:, None]
        where_it_comes_from(f"{path.stem} (hand-made)", soles, baked.joints[:, 0],
                            foot_contact.detect_contacts(shifted, 30.0), 30.0)
    print()
    print("2. The centre smoothed where no sole point stands (σ frames): PFC per song; the worst goal correction,")
    print("   centre drop and sideways move (u); skating and the lower toe p5 at their worst")
    names = list(raws)
    res = {g: {n: measures(raws[n], planted_with(raws[n], g)) for n in names} for g in SMOOTHING}
    plain = res[0.0]
    print()
    print("| σ | PFC (" + ", ".join(names) + ") | mean | correction | drop | moved | skating | toe p5 | acceptable on |")
    print("|---|---|---|---|---|---|---|---|---|")
    for g in SMOOTHING:
        r = res[g]
        print(f"| {g:g} | " + " ".join(f"{r[n]['pfc']:.2f}" for n in names)
              + f" | {np.mean([r[n]['pfc'] for n in names]):.2f} | {max(r[n]['corr'] for n in names):.2f} | "
              f"{max(r[n]['drop'] for n in names):.2f} | {max(r[n]['moved'] for n in names):.2f} | "
              + " ".join(f"{r[n]['skating']:.2f}" for n in names) + f" | {min(r[n]['toe'] for n in names):.2f} | "
              f"{sum(acceptable(r[n], plain[n]) for n in names)}/{len(names)} |")
    print()
    print("3. σ fitted leaving one song out (lowest mean PFC acceptable on every other song):")
    for out in names:
        others = [n for n in names if n != out]
        fits = [g for g in SMOOTHING if all(acceptable(res[g][n], plain[n]) for n in others)]
        best = min(fits, key=lambda g: np.mean([res[g][n]["pfc"] for n in others]))
        r = res[best][out]
        print(f"  without {out}: σ {best:g}; on {out}: PFC {r['pfc']:.2f} (not smoothed {plain[out]['pfc']:.2f}), "
              f"acceptable: {acceptable(r, plain[out])}")
    print(f"shipped: σ {foot_planting.CENTRE_SMOOTH_FRAMES:g} frames")
    shipped(raws)


def shipped(raws) -> None:
    from machinedancing.core.motion import quat
    from machinedancing.core.motion.skeleton import POSE_ROTATION_BONES, pose_rotation_slice

    upper = [k for k, n in enumerate(POSE_ROTATION_BONES) if n not in foot_planting.LEG_BONES]
    print()
    print("4. As generate writes it (bundled model, each song's own beats):")
    print()
    print("| dance | skating (report's, u/s) | planted share | skating while planted (u/s) | lower toe p5 (u) | PFC "
          "| upper body vs unplanted (°, largest) | 足ＩＫ keys / s | つま先ＩＫ keys / s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, raw in raws.items():
        dance = pipeline.plant_dance(raw)
        m = foot_measures.joint_foot_measures(STANDARD.joints_from_pose(np.asarray(dance.pose, dtype=float)), dance.fps)
        u = foot_measures.joint_foot_measures(STANDARD.joints_from_pose(np.asarray(raw.pose, dtype=float)), raw.fps)
        angle = max(float(np.degrees(quat.angle_between(dance.pose[:, pose_rotation_slice(k)].astype(float),
                                                        raw.pose[:, pose_rotation_slice(k)].astype(float))).max())
                    for k in upper)
        tracks = pipeline.dance_to_vmd(dance).bone_tracks()
        rate = [np.mean([len(tracks[s + n]) for s in "左右"]) / dance.duration for n in ("足ＩＫ", "つま先ＩＫ")]
        print(f"| {name} | {m.report_skating:.2f} | {m.planted_share:.2f} | {m.skating:.2f} | {m.lower_toe_p5:.2f} | "
              f"{m.pfc:.2f} | {angle:.4f} | {rate[0]:.2f} | {rate[1]:.2f} |")
        print(f"| {name}, unplanted | {u.report_skating:.2f} | {u.planted_share:.2f} | {u.skating:.2f} | "
              f"{u.lower_toe_p5:.2f} | {u.pfc:.2f} | — | — | — |")
    for path in sorted((SHARED / "mmd").glob("*.vmd")):
        motion = vmd_file.read_vmd(path)
        baked = bake.bake_motion(motion)
        m = foot_measures.joint_foot_measures(baked.joints, 30.0)
        tracks = motion.bone_tracks()
        seconds = baked.frames[-1] / 30.0
        rate = [np.mean([len(tracks[s + n]) if s + n in tracks else 0 for s in "左右"]) / seconds
                for n in ("足ＩＫ", "つま先ＩＫ")]
        print(f"| {path.stem} (hand-made) | {m.report_skating:.2f} | {m.planted_share:.2f} | {m.skating:.2f} | "
              f"{m.lower_toe_p5:.2f} | {m.pfc:.2f} | — | {rate[0]:.2f} | {rate[1]:.2f} |")


if __name__ == "__main__":
    main()
