# SPDX-License-Identifier: GPL-3.0-or-later
"""What drives a generated dance's PFC (EDGE's physical foot contact score) and what the planting
does about it (issue 21).

    PYTHONPATH=addon python training/pfc_probe.py

On the songs of ../shared/data/music and WAVEFILE (the bundled model, each song's own beats):

1. where the planted dance's PFC comes from, planted without the centre's flight
   (``plant_feet(flight=False)``, what ``generate`` wrote before) and with it: frames on which no sole
   point is held against the rest, the PFC of the root's upward acceleration alone and of its
   horizontal acceleration alone, the PFC's share on runs of free frames by their length; the
   hand-made dances the same way;
2. the alternatives against each other: no flight; a free run bridged by holding its slowest low sole
   point (the more planted foot kept standing while both are briefly up, runs up to 6, 12 or 24
   frames; the hold's limit still ends a stance that drifts 3 u off); the flight's vertical part
   only, its horizontal part only, both (shipped).  Per alternative and song: PFC, the report's
   skating, planted share, lower toe p5, how far the centre is lifted and moved sideways at most, and
   how often the lowest sole is above 0.21 u and 0.5 u (the hand-made dances leave the floor too);
3. what ``generate`` writes with the shipped settings, per song (the README's "Feet on the floor"
   table): the feet measures planted and not, the upper body against the unplanted dance, the IK
   bones' keys per second, the beat ratio planted with and without the flight, and the same measures
   of the hand-made dances.

The centre's smoothing σ was first fitted alone leaving one song out by an earlier version of this
probe (its sections 2-3 at c94411f); it is fitted with the other planting constants by
``training/planting_fit.py``.  Tried and not shipped before the flight: holding the lowest sole point
too where none stands (up to 16-24 u/s): it lowered the PFC (0.35 to 0.28 on the mean) only by
holding feet where the motion moves them on, so that the foot's next stance moved too (up to 5 u off
its path); kept from moving any stance, it gained 0.01.
"""
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "addon"))

from machinedancing.core import pipeline  # noqa: E402
from machinedancing.core.evaluation import foot_measures  # noqa: E402
from machinedancing.core.motion import bake, centre_flight, foot_contact, foot_planting, vmd_file  # noqa: E402
from machinedancing.core.motion.skeleton import STANDARD  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"


def songs():
    music = SHARED / "music"
    out = [(p.stem, p, p.with_name(p.stem + ".beats.txt")) for p in sorted(music.glob("*.ogg"))]
    return out + [("wavefile_short", SHARED / "mmd" / "wavefile_short.mp3", ROOT / "training" / "wavefile_short.beats.txt")]


def pfc_terms(soles, root, part=None) -> np.ndarray:
    """(T,) each frame's share of :func:`foot_measures.pfc` (the clips' normalisation kept); ``part``
    "up" or "horizontal" keeps only that part of the root's acceleration (still over the clip's
    largest whole one)."""
    s, r = soles * foot_measures.METRES_PER_UNIT, root * foot_measures.METRES_PER_UNIT
    clip = int(round(foot_measures.PFC_CLIP_SECONDS * foot_measures.PFC_FPS))
    starts = range(0, max(s.shape[0] - clip + 1, 1), clip)
    out = np.zeros(s.shape[0])
    for start in starts:
        ss, rr = s[start:start + clip], r[start:start + clip]
        a = np.diff(rr, 2, axis=0) * foot_measures.PFC_FPS ** 2
        a[:, 1] = np.maximum(a[:, 1], 0.0)
        whole = np.linalg.norm(a, axis=-1)
        kept = {"up": a[:, 1], "horizontal": np.hypot(a[:, 0], a[:, 2])}.get(part, whole)
        kept = kept / whole.max() if whole.max() > 0 else kept
        v = np.hypot(*(ss[2:, :, c] - ss[1:-1, :, c] for c in (0, 2)))
        out[start + 1:start + ss.shape[0] - 1] = (np.minimum(v[:, 0], v[:, 1]) * np.minimum(v[:, 2], v[:, 3]) * kept
                                                  / (ss.shape[0] - 2) * 10000.0 / len(starts))
    return out


def _runs(mask):
    edges = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


RUN_LENGTHS = ((1, 6), (7, 12), (13, 10 ** 6))


def where_it_comes_from(name, soles, root, contacts, fps) -> None:
    t = pfc_terms(soles, root)
    none = ~contacts.any(axis=1)
    by_length = []
    for lo, hi in RUN_LENGTHS:
        frames = [f for a, b in _runs(none) if lo <= b - a <= hi for f in range(a, b)]
        by_length.append(t[frames].sum() / max(t.sum(), 1e-12))
    print(f"| {name} | {foot_measures.pfc(soles, root, fps):.2f} | {none.mean():.3f} | "
          f"{t[none].sum() / max(t.sum(), 1e-12):.2f} | {pfc_terms(soles, root, 'up').sum():.2f} | "
          f"{pfc_terms(soles, root, 'horizontal').sum():.2f} | " + " / ".join(f"{x:.2f}" for x in by_length) + " |")


def bridged(raw, longest):
    """``plant_feet`` with each run of free frames up to ``longest`` long bridged by holding its slowest
    low sole point (mean height at most ``foot_contact.CONTACT_HEIGHT``), no flight."""
    pose = np.asarray(raw.pose, dtype=float)
    soles = foot_contact.sole_points(STANDARD.joints_from_pose(pose))
    soles[..., 1] += foot_contact.floor_offsets(soles)[:, None]
    contacts = foot_contact.detect_contacts(soles, raw.fps)
    held = foot_planting.plant_feet(pose, raw.fps, contacts=contacts, flight=False).contacts
    speed = np.linalg.norm(np.gradient(soles[..., [0, 2]], axis=0), axis=-1)
    height = foot_contact.sole_heights(soles)
    for a, b in _runs(~held.any(axis=1)):
        low = [p for p in range(4) if height[a:b, p].mean() <= foot_contact.CONTACT_HEIGHT]
        if b - a <= longest and low:
            held[a:b, min(low, key=lambda p: speed[a:b, p].mean())] = True
    return foot_planting.plant_feet(pose, raw.fps, contacts=held, flight=False)


def flown(raw, vertical=True, horizontal=True):
    """``plant_feet`` with the flight's vertical and / or horizontal part only."""
    plain = foot_planting.plant_feet(raw.pose, raw.fps, flight=False)
    lift = centre_flight.flight_offsets(plain.ik_start[:, :3], ~plain.contacts.any(axis=1))
    lift[:, 1] *= vertical
    lift[:, [0, 2]] *= horizontal
    pose = plain.ik_start.copy()
    pose[:, :3] += lift
    planted, _, _ = foot_planting.solve_legs(pose, plain.ankle_goals + lift[:, None], plain.toe_goals + lift[:, None])
    return planted


def lowest_above(soles) -> tuple[float, float]:
    """The share of frames whose lowest sole point is above 0.21 u and above 0.5 u."""
    low = foot_contact.sole_heights(soles).min(axis=1)
    return float(np.mean(low > 0.21)), float(np.mean(low > 0.5))


ALTERNATIVES = {
    "no flight (before)": lambda raw: foot_planting.plant_feet(raw.pose, raw.fps, flight=False).pose,
    "bridged, runs ≤ 6": lambda raw: bridged(raw, 6).pose,
    "bridged, runs ≤ 12": lambda raw: bridged(raw, 12).pose,
    "bridged, runs ≤ 24": lambda raw: bridged(raw, 24).pose,
    "flight, vertical only": lambda raw: flown(raw, horizontal=False),
    "flight, horizontal only": lambda raw: flown(raw, vertical=False),
    "flight (shipped)": lambda raw: foot_planting.plant_feet(raw.pose, raw.fps).pose,
}


def main() -> None:
    print("1. Where PFC comes from: frames with no held sole point (their share of the frames and of the PFC),")
    print("   the PFC of the root's upward / horizontal acceleration alone, the PFC's share on free runs of")
    print("   1-6 / 7-12 / 13+ frames")
    print()
    print("| dance | PFC | frames with no contact | their share of PFC | PFC, upward part | PFC, horizontal part "
          "| share on runs of 1-6 / 7-12 / 13+ |")
    print("|---|---|---|---|---|---|---|")
    raws = {}
    for name, audio, beats in songs():
        raws[name] = raw = pipeline.generate_dance(audio, beats=beats, plant=False)
        for flight in (False, True):
            planted = foot_planting.plant_feet(raw.pose, raw.fps, flight=flight)
            joints = STANDARD.joints_from_pose(planted.pose)
            where_it_comes_from(f"{name} ({'flight' if flight else 'no flight'})", joints[:, foot_contact.sole_indices()],
                                joints[:, 0], planted.contacts, raw.fps)
    for path in sorted((SHARED / "mmd").glob("*.vmd")):
        baked = bake.bake_motion(vmd_file.read_vmd(path))
        soles = baked.joints[:, foot_contact.sole_indices()].copy()
        shifted = soles.copy()
        shifted[..., 1] += foot_contact.floor_offsets(shifted)[:, None]
        where_it_comes_from(f"{path.stem} (hand-made)", soles, baked.joints[:, 0],
                            foot_contact.detect_contacts(shifted, 30.0), 30.0)
    names = list(raws)
    print()
    print("2. The alternatives (songs in the order " + ", ".join(names) + "; lift and sideways: the largest")
    print("   over the songs, u; lowest sole above 0.21 u / 0.5 u: the share of frames, the range over the songs)")
    print()
    print("| planting | PFC | report skating | planted share | lower toe p5 | lift | sideways | lowest sole > 0.21 u "
          "| > 0.5 u |")
    print("|---|---|---|---|---|---|---|---|---|")
    for label, plant in ALTERNATIVES.items():
        rows = {}
        for n in names:
            raw = raws[n]
            pose = plant(raw)
            joints = STANDARD.joints_from_pose(pose)
            plain = foot_planting.plant_feet(raw.pose, raw.fps, flight=False).pose
            rows[n] = (foot_measures.joint_foot_measures(joints, raw.fps),
                       float((pose[:, 1] - plain[:, 1]).max()),
                       float(np.hypot(*(pose - plain)[:, [0, 2]].T).max()),
                       lowest_above(joints[:, foot_contact.sole_indices()]))
        m = {n: r[0] for n, r in rows.items()}
        above = np.array([r[3] for r in rows.values()])
        print(f"| {label} | " + " ".join(f"{m[n].pfc:.2f}" for n in names) + " | "
              + " ".join(f"{m[n].report_skating:.2f}" for n in names) + " | "
              + " ".join(f"{m[n].planted_share:.2f}" for n in names) + " | "
              + " ".join(f"{m[n].lower_toe_p5:.2f}" for n in names) + " | "
              f"{max(r[1] for r in rows.values()):.2f} | {max(r[2] for r in rows.values()):.2f} | "
              f"{above[:, 0].min():.3f}-{above[:, 0].max():.3f} | {above[:, 1].min():.3f}-{above[:, 1].max():.3f} |",
              flush=True)
    hand = np.array([lowest_above(bake.bake_motion(vmd_file.read_vmd(p)).joints[:, foot_contact.sole_indices()])
                     for p in sorted((SHARED / "mmd").glob("*.vmd"))])
    print(f"| the hand-made dances | | | | | | | {hand[:, 0].min():.3f}-{hand[:, 0].max():.3f} | "
          f"{hand[:, 1].min():.3f}-{hand[:, 1].max():.3f} |")
    print(f"shipped: flight on, σ {foot_planting.CENTRE_SMOOTH_FRAMES:g} frames")
    shipped(raws)


def beat_ratio(pose, fps, grid) -> float:
    """(FACT + Bailando) at the song's beats over the same at the beats moved half a beat."""
    from machinedancing.core.evaluation import metrics, song_checks

    body = metrics.pose_body_joints(pose)
    at = metrics.beat_alignment(body, fps, grid.times)
    off = metrics.beat_alignment(body, fps, song_checks.half_beat_shifted(grid.times))
    return (at.fact + at.bailando) / max(off.fact + off.bailando, 1e-9)


def shipped(raws) -> None:
    from machinedancing.core.motion import quat
    from machinedancing.core.motion.skeleton import POSE_ROTATION_BONES, pose_rotation_slice

    upper = [k for k, n in enumerate(POSE_ROTATION_BONES) if n not in foot_planting.LEG_BONES]
    print()
    print("3. As generate writes it (bundled model, each song's own beats):")
    print()
    print("| dance | skating (report's, u/s) | planted share | skating while planted (u/s) | lower toe p5 (u) | PFC "
          "| upper body vs unplanted (°, largest) | 足ＩＫ keys / s | つま先ＩＫ keys / s | beat ratio (no flight) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, raw in raws.items():
        dance = pipeline.plant_dance(raw)
        m = foot_measures.joint_foot_measures(STANDARD.joints_from_pose(np.asarray(dance.pose, dtype=float)), dance.fps)
        u = foot_measures.joint_foot_measures(STANDARD.joints_from_pose(np.asarray(raw.pose, dtype=float)), raw.fps)
        angle = max(float(np.degrees(quat.angle_between(dance.pose[:, pose_rotation_slice(k)].astype(float),
                                                        raw.pose[:, pose_rotation_slice(k)].astype(float))).max())
                    for k in upper)
        tracks = pipeline.dance_to_vmd(dance).bone_tracks()
        rate = [np.mean([len(tracks[s + n]) for s in "左右"]) / dance.duration for n in ("足ＩＫ", "つま先ＩＫ")]
        no_flight = foot_planting.plant_feet(raw.pose, raw.fps, flight=False).pose
        ratios = [beat_ratio(np.asarray(p, dtype=float), raw.fps, raw.grid) for p in (dance.pose, no_flight)]
        print(f"| {name} | {m.report_skating:.2f} | {m.planted_share:.2f} | {m.skating:.2f} | {m.lower_toe_p5:.2f} | "
              f"{m.pfc:.2f} | {angle:.4f} | {rate[0]:.2f} | {rate[1]:.2f} | {ratios[0]:.2f} ({ratios[1]:.2f}) |")
        print(f"| {name}, unplanted | {u.report_skating:.2f} | {u.planted_share:.2f} | {u.skating:.2f} | "
              f"{u.lower_toe_p5:.2f} | {u.pfc:.2f} | — | — | — | — |")
    for path in sorted((SHARED / "mmd").glob("*.vmd")):
        motion = vmd_file.read_vmd(path)
        baked = bake.bake_motion(motion)
        m = foot_measures.joint_foot_measures(baked.joints, 30.0)
        tracks = motion.bone_tracks()
        seconds = baked.frames[-1] / 30.0
        rate = [np.mean([len(tracks[s + n]) if s + n in tracks else 0 for s in "左右"]) / seconds
                for n in ("足ＩＫ", "つま先ＩＫ")]
        print(f"| {path.stem} (hand-made) | {m.report_skating:.2f} | {m.planted_share:.2f} | {m.skating:.2f} | "
              f"{m.lower_toe_p5:.2f} | {m.pfc:.2f} | — | {rate[0]:.2f} | {rate[1]:.2f} | — |")


if __name__ == "__main__":
    main()
