#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Beat grids of the shared CMU salsa takes, from their motion: the grid fields of
``training/manifest_salsa.toml`` and the table in ``training/MOCAP_GRIDS.md``.

    .venv/bin/python training/find_mocap_grids.py [--json out/salsa_grids.json] [--manifest-entries]

Each take is retargeted onto the standard skeleton (core/motion/bvh_retarget.py) and its
beat evidence taken as training takes it (core/motion_beats.pose_evidence: the
body's speed minima + the feet's steps).  The two partners of a take (60_NN lead,
61_NN follow) were captured together to one song, so their evidence is pooled:
the tempo is the one with the strongest comb magnitude summed over both (80-240
BPM), the beat phase the comb's of their summed events, the bar phase the one with
the most novelty evidence summed over both dancers.  Reported per
take: its own estimate (what a manifest without ``bpm`` gets), the pair's, the
comb's peak over the strongest other tempo (further than 3 % away; >= 1.5 = clear),
the beat alignment of the dancer's speed minima with the pair grid, the comb at half
the tempo over the comb at the tempo, and how much the limbs' rotations differ after
3, 4, 6 and 8 beats (a dip at 4 = the motion repeats every 4-beat bar).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "addon"))

from machinedancing.core.music import motion_beats as mb  # noqa: E402
from machinedancing.core.motion.bvh_retarget import load_capture  # noqa: E402

FPS = 30.0


def shared_salsa() -> Path:
    env = os.environ.get("MACHINEDANCING_SHARED_DATA")
    return (Path(env) if env else ROOT.parent / "shared" / "data") / "mocap" / "cmu_salsa"


def evidence(path: Path) -> tuple[mb.MotionBeatEvidence, np.ndarray]:
    """The take's beat evidence and its poses (T, 79) at every VMD frame."""
    capture = load_capture(path)
    frames = np.arange(0.0, np.floor(capture.motion.duration * FPS) + 1.0)
    pose = capture.poses_at(frames / FPS)
    return mb.pose_evidence(pose, frames), pose


def repetition_deg(pose: np.ndarray, bpm: float, beats: int) -> float:
    """Mean angle (degrees) between each limb's local rotation now and ``beats`` beats later
    (上半身 and 下半身 left out: they carry the dancer's turning): low = the motion repeats."""
    from machinedancing.core.motion import quat
    from machinedancing.core.motion.skeleton import POSE_ROTATION_BONES, pose_rotation_slice

    lag = int(round(beats * 60.0 * FPS / bpm))
    limbs = [k for k, n in enumerate(POSE_ROTATION_BONES) if n not in ("上半身", "下半身")]
    q = np.stack([pose[:, pose_rotation_slice(k)] for k in limbs], axis=1)
    return float(np.degrees(quat.angle_between(q[lag:], q[:-lag])).mean())


def comb_strength(signals, bpm) -> np.ndarray:
    """Sum over the signals of the comb's magnitude at ``bpm (K,)``: tempo evidence that does not
    need the partners' events to fall in phase."""
    return sum(np.abs(mb.comb(sig, bpm)) for sig in signals)


def peak_ratio(signals, bpm: float) -> tuple[float, float]:
    """(strength at bpm / the strongest further than 3 % from it, that tempo)."""
    grid = np.arange(80.0, mb.CAPTURE_MAX_BPM, 0.05)
    c = comb_strength(signals, grid)
    at = float(comb_strength(signals, [bpm])[0])
    far = np.abs(grid - bpm) > 0.03 * bpm
    k = int(np.argmax(np.where(far, c, -1.0)))
    return at / max(float(c[k]), 1e-12), float(grid[k])


def pair_tempo(signals) -> float:
    """The tempo (80-240 BPM, 0.005 BPM) of the strongest summed comb magnitude."""
    coarse = np.arange(80.0, mb.CAPTURE_MAX_BPM, 0.05)
    b0 = coarse[int(np.argmax(comb_strength(signals, coarse)))]
    fine = np.arange(b0 - 0.1, b0 + 0.1, 0.005)
    return float(fine[int(np.argmax(comb_strength(signals, fine)))])


def pair_grid(ev_a: mb.MotionBeatEvidence, ev_b: mb.MotionBeatEvidence) -> dict:
    """Tempo (summed comb magnitudes), beat phase (the summed events') and bar phase (the summed
    novelty evidence) of two dancers dancing to one song (same frames)."""
    signals = (ev_a.event_signal(), ev_b.event_signal())
    bpm = pair_tempo(signals)
    phase = mb.beat_phase(signals[0] + signals[1], bpm)
    beats, numbers = mb.grid_beat_frames(bpm, phase, ev_a.frames[0], ev_a.frames[-1])
    scores = mb.bar_phase_scores(ev_a, beats) + mb.bar_phase_scores(ev_b, beats)
    by_number = np.array([scores[(q - numbers[0]) % 4] for q in range(4)])
    best = int(np.argmax(by_number))
    period = 60.0 * FPS / bpm
    downbeat = phase + best * period
    downbeat -= np.floor(downbeat / (4 * period)) * 4 * period
    ordered = np.sort(by_number)[::-1]
    ratio, runner_up = peak_ratio(signals, bpm)
    return {"bpm": round(float(bpm), 2), "downbeat_frame": round(float(downbeat), 2),
            "peak_ratio": round(ratio, 2), "runner_up_bpm": round(runner_up, 1),
            "bar_margin": round(float(ordered[0] - ordered[1]), 3)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="write the figures here")
    ap.add_argument("--manifest-entries", action="store_true", help="print the [[dance]] entries")
    args = ap.parse_args()
    folder = shared_salsa()
    if not folder.is_dir():
        print(f"{folder} is absent (the shared data are not part of a clone)", file=sys.stderr)
        return 2
    takes = sorted({p.name[3:5] for p in folder.glob("6?_??_scaled.bvh")})
    rows = {}
    for take in takes:
        both = {who: evidence(folder / f"{who}_{take}_scaled.bvh") for who in ("60", "61")}
        evs = {who: ev for who, (ev, _) in both.items()}
        pair = pair_grid(evs["60"], evs["61"])
        signals = tuple(ev.event_signal() for ev in evs.values())
        half = float(comb_strength(signals, [pair["bpm"] / 2])[0] / comb_strength(signals, [pair["bpm"]])[0])
        for who, ev in evs.items():
            pose = both[who][1]
            own = mb.estimate_motion_grid(evidence=ev, max_bpm=mb.CAPTURE_MAX_BPM)
            own_ratio, _ = peak_ratio((ev.event_signal(),), own.bpm)
            beats, _ = mb.grid_beat_frames(pair["bpm"], pair["downbeat_frame"], ev.frames[0], ev.frames[-1])
            rows[f"{who}_{take}"] = {
                "seconds": round(float(ev.frames[-1] / FPS), 1), "own_bpm": round(own.bpm, 2),
                "own_peak_ratio": round(own_ratio, 2), **pair,
                "alignment": round(mb.beat_alignment(ev.frames[0] + ev.minima_frames, ev.minima_weights, beats), 3),
                "half_tempo_strength": round(half, 2),
                **{f"repeat_{n}_beats_deg": round(repetition_deg(pose, pair["bpm"], n), 1) for n in (3, 4, 6, 8)}}
            print(f"{who}_{take}: {rows[f'{who}_{take}']}", flush=True)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    if args.manifest_entries:
        for name, r in rows.items():
            sure = "clear" if r["peak_ratio"] >= 1.5 else ("likely" if r["peak_ratio"] >= 1.2 else "unsure")
            print(f'\n[[dance]]\nname = "salsa_{name}"\nbvh = "{name}_scaled.bvh"\nbpm = {r["bpm"]}\n'
                  f'downbeat_frame = {r["downbeat_frame"]}   # pair estimate, tempo {sure} '
                  f'(peak {r["peak_ratio"]}x the next, {r["runner_up_bpm"]}); own estimate {r["own_bpm"]}')
    return 0


if __name__ == "__main__":
    sys.exit(main())
