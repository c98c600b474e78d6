# SPDX-License-Identifier: GPL-3.0-or-later
"""The planting's constants fitted together, leaving one song out (issue 21, after issue 20 made the
generated dances livelier).

    PYTHONPATH=addon python training/planting_fit.py [--quick]

On the songs of ../shared/data/music and WAVEFILE (the bundled model, each song's own beats), every
combination of

* the contact speed (``foot_contact.CONTACT_SPEED``, u/s; at most the report's own 12.5: a point
  faster than that is not in contact even by the report's measure) and height
  (``foot_contact.CONTACT_HEIGHT``, u; the report's is 0.5),
* the hold's limit (``foot_planting.MAX_HOLD_OFFSET``, u; inf = none, as before),
* the centre's smoothing where no sole point stands (``foot_planting.CENTRE_SMOOTH_FRAMES``, σ frames)

plants each song (with the centre's flight where no sole point is held, as ``generate`` plants;
``--no-flight``: without it, as the first fit of these constants did) and measures the report's
skating, the planted share, the lower toe's 5th percentile, EDGE's PFC, how far the feet are moved
off their own path (the goals' correction), how far the centre goes down for the legs to reach and
how far it is moved sideways.  The blend span
(``foot_planting.BLEND_FRAMES``) is not in the grid: under 6 frames the step test's held foot pops
(``tests/core/motion/test_foot_planting.py``), over 6 the feet skate more (see ``--blends``).

A contact speed and height that make the step test's held foot pop (the synthetic step of
``tests/core/step_builders.py``: the planted ankle moving more than 1.5 times the raw step's fastest
in a frame) are left out.  A combination is *acceptable* on a song when its report skating is at most the real dances' 0.85
u/s, its planted share is within the hand-made dances' 0.37-0.70, its lower toe p5 is at least
-0.25 u, no goal is moved more than 6.5 u off its point, the centre goes down at most 2 u for the
legs and sideways at most 1.5 u (the bounds the earlier fits used).  Left out in turn, each song is
scored with the acceptable combination of lowest mean PFC on the other four (ties: the lower
contact speed).
"""
import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "addon"))

from machinedancing.core import pipeline  # noqa: E402
from machinedancing.core.evaluation import foot_measures  # noqa: E402
from machinedancing.core.motion import foot_contact, foot_planting  # noqa: E402
from machinedancing.core.motion.skeleton import STANDARD  # noqa: E402

sys.path.insert(0, str(ROOT / "tests" / "core"))
from step_builders import step_sequence  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
SPEEDS = (8.0, 10.0, 12.5)
HEIGHTS = (0.3, 0.4, 0.5)
HOLDS = (2.0, 3.0, 4.0, float("inf"))
SIGMAS = (0.0, 3.0, 4.5, 6.0)
BLENDS = (6, 8, 10)
REAL_SKATING = 0.85
SHARE_RANGE = (0.37, 0.70)
TOE_MIN = -0.25
MAX_CORRECTION, MAX_DROP, MAX_MOVED = 6.5, 2.0, 1.5


def songs():
    music = SHARED / "music"
    out = [(p.stem, p, p.with_name(p.stem + ".beats.txt")) for p in sorted(music.glob("*.ogg"))]
    return out + [("wavefile_short", SHARED / "mmd" / "wavefile_short.mp3", ROOT / "training" / "wavefile_short.beats.txt")]


FLIGHT = True                                   # plant_feet's flight (--no-flight: off)


def planted(pose, fps, speed, height, hold, sigma, blend=foot_planting.BLEND_FRAMES):
    """``plant_feet`` of raw poses with the given constants (the module's restored afterwards)."""
    soles = foot_contact.sole_points(STANDARD.joints_from_pose(pose))
    soles[..., 1] += foot_contact.floor_offsets(soles)[:, None]
    contacts = foot_contact.detect_contacts(soles, fps, height=height, speed=speed)
    saved = foot_planting.MAX_HOLD_OFFSET, foot_planting.CENTRE_SMOOTH_FRAMES, foot_planting.BLEND_FRAMES
    foot_planting.MAX_HOLD_OFFSET, foot_planting.CENTRE_SMOOTH_FRAMES, foot_planting.BLEND_FRAMES = hold, sigma, blend
    try:
        return foot_planting.plant_feet(pose, fps, contacts=contacts, flight=FLIGHT)
    finally:
        foot_planting.MAX_HOLD_OFFSET, foot_planting.CENTRE_SMOOTH_FRAMES, foot_planting.BLEND_FRAMES = saved


def measures(pose, feet, fps) -> dict:
    soles = foot_contact.sole_points(STANDARD.joints_from_pose(pose))
    floor = foot_contact.floor_offsets(soles)
    soles[..., 1] += floor[:, None]
    m = foot_measures.joint_foot_measures(STANDARD.joints_from_pose(feet.pose), fps)
    return {"skating": m.report_skating, "share": m.planted_share, "toe": m.lower_toe_p5, "pfc": m.pfc,
            "corr": float(np.linalg.norm(feet.ankle_goals - soles[:, [0, 2]], axis=-1).max()),
            "drop": float((floor - feet.floor_offset).max()),
            "moved": float(np.linalg.norm(feet.pose[:, [0, 2]] - pose[:, [0, 2]], axis=-1).max())}


def step_pops(speed, height, hold, sigma) -> float:
    """The step test's largest planted ankle step over the raw step's largest (pops above 1.5)."""
    raw, _ = step_sequence()
    feet = planted(raw, 30.0, speed, height, hold, sigma)
    ankle = STANDARD.index("左足首")
    steps = [np.linalg.norm(np.diff(STANDARD.joints_from_pose(p)[:, ankle], axis=0), axis=-1).max()
             for p in (feet.pose, raw)]
    return float(steps[0] / steps[1])


def acceptable(r) -> bool:
    return (r["skating"] <= REAL_SKATING and SHARE_RANGE[0] <= r["share"] <= SHARE_RANGE[1] and r["toe"] >= TOE_MIN
            and r["corr"] <= MAX_CORRECTION and r["drop"] <= MAX_DROP and r["moved"] <= MAX_MOVED)


def _row(names, r) -> str:
    return " | ".join(" ".join(f"{r[n][k]:.2f}" for n in names) for k in ("skating", "pfc", "toe", "share")) + \
        f" | {max(r[n]['corr'] for n in names):.1f} | {max(r[n]['drop'] for n in names):.1f} | " \
        f"{max(r[n]['moved'] for n in names):.1f} | {sum(acceptable(r[n]) for n in names)}/{len(names)}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the shipped constants and their neighbours only")
    parser.add_argument("--blends", action="store_true", help="also the blend spans at the shipped constants")
    parser.add_argument("--no-flight", action="store_true", help="plant without the centre's flight (the first fit)")
    args = parser.parse_args()
    global FLIGHT
    FLIGHT = not args.no_flight
    raws = {name: pipeline.generate_dance(audio, beats=beats, plant=False) for name, audio, beats in songs()}
    names = list(raws)
    poses = {n: (np.asarray(raws[n].pose, dtype=float), raws[n].fps) for n in names}
    grid = list(itertools.product(SPEEDS, HEIGHTS, HOLDS, SIGMAS))
    shipped = (foot_contact.CONTACT_SPEED, foot_contact.CONTACT_HEIGHT, foot_planting.MAX_HOLD_OFFSET,
               foot_planting.CENTRE_SMOOTH_FRAMES)
    if args.quick:
        grid = [g for g in grid if sum(a != b for a, b in zip(g, shipped)) <= 1] or [shipped]
    pops = {g: step_pops(*g) for g in grid}
    print("Step test (planted ankle's largest step / the raw's; above 1.5 pops): "
          + ", ".join(f"speed {s:g} height {h:g}: {max(pops[g] for g in grid if g[:2] == (s, h)):.2f}"
                      for s, h in dict.fromkeys(g[:2] for g in grid)))
    grid = [g for g in grid if pops[g] <= 1.5]
    print()
    res = {}
    print("Per combination (songs in the order " + ", ".join(names) + "; correction, drop and sideways move "
          "the largest over the songs, u)")
    print()
    print("| speed | height | hold | σ | report skating | PFC | lower toe p5 | planted share | correction | drop "
          "| moved | acceptable |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for g in grid:
        res[g] = {n: measures(poses[n][0], planted(*poses[n], *g), poses[n][1]) for n in names}
        print(f"| {g[0]:g} | {g[1]:g} | {g[2]:g} | {g[3]:g} | " + _row(names, res[g]) + " |", flush=True)
    print()
    print("Leaving one song out (the acceptable combination of lowest mean PFC on the other four):")
    print()
    print("| left out | speed | height | hold | σ | its report skating | its PFC | its lower toe p5 | its planted share "
          "| acceptable on it |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for out in names:
        others = [n for n in names if n != out]
        fits = [g for g in grid if all(acceptable(res[g][n]) for n in others)]
        if not fits:
            print(f"| {out} | none acceptable on the other four | | | | | | | | |")
            continue
        best = min(fits, key=lambda g: (round(float(np.mean([res[g][n]["pfc"] for n in others])), 3), g[0]))
        r = res[best][out]
        print(f"| {out} | {best[0]:g} | {best[1]:g} | {best[2]:g} | {best[3]:g} | {r['skating']:.2f} | {r['pfc']:.2f} | "
              f"{r['toe']:.2f} | {r['share']:.2f} | {acceptable(r)} |")
    print()
    print(f"shipped: speed {shipped[0]:g} u/s, height {shipped[1]:g} u, hold {shipped[2]:g} u, σ {shipped[3]:g} frames")
    if args.blends:
        print()
        print("Blend spans at the shipped constants (report skating; PFC; lower toe p5; planted share):")
        print()
        for b in BLENDS:
            r = {n: measures(poses[n][0], planted(*poses[n], *shipped, blend=b), poses[n][1]) for n in names}
            print(f"| {b} | " + _row(names, r) + " |")


if __name__ == "__main__":
    main()
