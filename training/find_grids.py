# SPDX-License-Identifier: GPL-3.0-or-later
"""Find and check the beat grids of the shared dances (numbers for training/GRIDS.md).

    .venv/bin/python training/find_grids.py [--json out/grids.json]

Needs ../shared/data/mmd.  Prints, per dance: tempo candidates from the comb of
the motion's beat events, repetition lags of the choreography, the grid chosen
(tempo and beat phase maximising the beat alignment of the joint-speed minima),
its bar phase, and the alignment of the chosen grid against shifted grids.
For WAVEFILE also the audio offset scan.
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

from machinedancing.core.music import audio, beats, motion_beats as mb  # noqa: E402
from machinedancing.core.motion import vmd_file

SHIFTS_BEATS = (-0.5, -0.375, -0.25, -0.125, 0.125, 0.25, 0.375)


def data_dir() -> Path:
    env = os.environ.get("MACHINEDANCING_SHARED_DATA")
    return (Path(env) if env else ROOT.parent / "shared" / "data") / "mmd"


def comb_peaks(signal, lo=80.0, hi=200.0, n=5):
    bpms = np.arange(lo, hi, 0.02)
    mag = np.abs(mb.comb(signal, bpms))
    peaks = []
    for i in np.argsort(-mag):
        if all(abs(bpms[i] - p) > 1.5 for p, _ in peaks):
            peaks.append((float(bpms[i]), float(mag[i])))
        if len(peaks) == n:
            break
    return peaks


def repetition_lags(positions, n=8, window=60, min_lag=300):
    """Lags (frames) at which 2-s stretches of the choreography repeat most exactly."""
    p = np.asarray(positions, float)
    root = p[:, :1].copy()
    root[..., 1] = 0.0
    x = (p - root).reshape(len(p), -1)
    lags = np.arange(min_lag, int(len(x) * 0.75))
    prof = np.full(len(lags), np.inf)
    for i, L in enumerate(lags):
        d = np.linalg.norm(x[L:] - x[:-L], axis=1)
        if len(d) < window:
            continue
        c = np.concatenate([[0.0], np.cumsum(d)])
        w = (c[window:] - c[:-window]) / window
        prof[i] = np.sort(w)[:max(1, len(w) // 20)].mean()
    mins = [i for i in range(1, len(lags) - 1) if prof[i] < prof[i - 1] and prof[i] <= prof[i + 1]]
    mins = sorted(mins, key=lambda i: prof[i])[:n]
    return [(int(lags[i]), float(prof[i])) for i in mins], float(np.median(prof[np.isfinite(prof)]))


def best_grid(ev, bpm_centre, span=0.3, step=0.01, fixed=False):
    """Tempo near bpm_centre and beat phase maximising the speed minima's beat alignment."""
    frames = ev.frames[0] + ev.minima_frames
    best = (-np.inf, None, None)
    for bpm in ([bpm_centre] if fixed else np.arange(bpm_centre - span, bpm_centre + span + 1e-9, step)):
        period = 1800.0 / bpm
        for phase in np.arange(0.0, period, 0.1):
            b, _ = mb.grid_beat_frames(bpm, ev.frames[0] + phase, ev.frames[0], ev.frames[-1])
            a = mb.beat_alignment(frames, ev.minima_weights, b)
            if a > best[0]:
                best = (a, float(bpm), float(phase))
    return best


def shifted_table(ev, bpm, downbeat):
    frames = ev.frames[0] + ev.minima_frames
    period = 1800.0 / bpm
    out = {}
    for s in (0.0,) + SHIFTS_BEATS:
        b, _ = mb.grid_beat_frames(bpm, downbeat + s * period, ev.frames[0], ev.frames[-1])
        out[s] = mb.beat_alignment(frames, ev.minima_weights, b)
    return out


def bar_table(ev, bpm, downbeat):
    b, k = mb.grid_beat_frames(bpm, downbeat, ev.frames[0], ev.frames[-1])
    f0 = ev.frames[0]
    out = {}
    for name, scores in (("novelty", mb.bar_novelty_scores(ev.pose_positions, b, f0)),
                         ("keys", mb.bar_key_scores(ev.key_counts, b, f0)),
                         ("total", mb.bar_phase_scores(ev, b))):
        # by beat number mod 4 relative to the recorded downbeat: 0 = recorded, 1 = a beat later ...
        out[name] = {q: float(scores[(q - k[0]) % 4]) for q in range(4)}
    return out


def analyse(name, path, *, bpm_override=None):
    motion = vmd_file.read_vmd(path)
    ev = mb.motion_evidence(motion)
    peaks = comb_peaks(ev.event_signal())
    lags, typical = repetition_lags(ev.pose_positions)
    centre = bpm_override if bpm_override is not None else peaks[0][0]
    align, bpm, phase = best_grid(ev, centre, fixed=bpm_override is not None)
    grid = mb.estimate_motion_grid(evidence=ev, bpm=bpm)
    # keep the alignment-optimal beat phase; take the bar phase from the novelty scores
    period = 1800.0 / bpm
    beat0 = ev.frames[0] + phase
    b, k = mb.grid_beat_frames(bpm, beat0, ev.frames[0], ev.frames[-1])
    scores = mb.bar_phase_scores(ev, b)
    q = int(np.argmax([scores[(qq - k[0]) % 4] for qq in range(4)]))
    downbeat = beat0 + q * period
    downbeat -= np.floor((downbeat - ev.frames[0]) / (4 * period)) * 4 * period
    return {
        "name": name, "frames": [float(ev.frames[0]), float(ev.frames[-1])],
        "comb_peaks": peaks, "repetition_lags": lags, "typical_lag_distance": typical,
        "bpm": round(bpm, 3), "downbeat_frame": round(float(downbeat), 2), "alignment": align,
        "shifted": shifted_table(ev, bpm, downbeat), "bar_phase": bar_table(ev, bpm, downbeat),
        "comb_only_grid": {"bpm": grid.bpm, "alignment": grid.alignment},
    }, ev


def wavefile_offset(ev, song):
    y, sr = audio.load_audio(song)
    tracking = beats.track_beats(y, sr)
    bt = tracking.beat_times
    offsets = np.arange(140.0, 175.0, 0.1)
    scan = mb.audio_offset_scan(ev, bt, offsets)
    thirds = {}
    for lo, hi in ((0, 30), (30, 60), (60, 90)):
        sel = bt[(bt >= lo) & (bt < hi)]
        s = mb.audio_offset_scan(ev, sel, offsets)
        thirds[f"{lo}-{hi} s"] = float(offsets[int(np.argmax(s))])
    # the song's constant tempo: robust line fit through the tracked beats
    d = np.diff(bt)
    k = np.concatenate([[0], np.cumsum(np.round(d / np.median(d)))])
    A = np.vstack([k, np.ones_like(k)]).T
    keep = np.ones(len(bt), bool)
    for _ in range(5):
        sol = np.linalg.lstsq(A[keep], bt[keep], rcond=None)[0]
        r = bt - A @ sol
        keep = np.abs(r) < 0.04
    return {"beat_times": bt, "tracking": tracking, "offsets": offsets, "scan": scan, "thirds": thirds,
            "fit_period": float(sol[0]), "fit_t0": float(sol[1]), "fit_inliers": int(keep.sum()),
            "fit_rms_ms": float(np.std(r[keep]) * 1000), "n_beats": len(bt), "duration": len(y) / sr,
            "onset": tracking.onset_envelope, "frame_rate": tracking.frame_rate, "path": song}


def song_bar_cues(w, grid):
    """Bass-note and chroma change into each beat by position in the file's bars (an independent check)."""
    import scipy.fft

    y, sr = audio.load_audio(w["path"])
    n_fft, hop = 4096, 512
    frames = np.lib.stride_tricks.sliding_window_view(np.pad(y, n_fft // 2), n_fft)[::hop]
    power = np.abs(scipy.fft.rfft(frames * np.hanning(n_fft).astype(np.float32), axis=1)) ** 2
    freq = np.arange(power.shape[1]) * sr / n_fft
    t = np.arange(len(power)) * hop / sr
    idx = np.searchsorted(t, grid.times)
    pos = np.round(grid.positions * 4).astype(int) % 4
    for name, lo, hi in (("bass 40-160 Hz", 40.0, 160.0), ("chroma 55-2000 Hz", 55.0, 2000.0)):
        sel = (freq >= lo) & (freq <= hi)
        pc = np.round(12 * np.log2(freq[sel] / 440.0) + 69).astype(int) % 12
        chroma = np.stack([power[:, sel][:, pc == k].sum(axis=1) for k in range(12)], axis=1)
        chroma = np.log1p(1e3 * chroma / chroma.max())
        seg = np.array([chroma[idx[i]:idx[i + 1]].mean(axis=0) for i in range(len(idx) - 1)])
        seg /= np.linalg.norm(seg, axis=1, keepdims=True) + 1e-12
        change = 1.0 - (seg[1:] * seg[:-1]).sum(axis=1)
        q = pos[1:len(seg)]
        print(f"   song {name} change into a beat by position in the file's bar (0 = bar start, 1, 2, 3): "
              + ", ".join(f"{p}: {change[q == p].mean():.3f}" for p in range(4)))


def wavefile_song_grid(ev, w, *, offset, out=None):
    """Check the song's tracked grid against the dance at ``offset`` and the song's onsets; write it."""
    tracking = w["tracking"]
    grid = tracking.grid
    bt = grid.times
    frames = ev.frames[0] + ev.minima_frames
    const = w["fit_t0"] + w["fit_period"] * np.arange(-2, len(bt) + 40)
    const = const[(const >= 0) & (const <= w["duration"])]
    print(f"   song bar phase scores (beat mod 4): {np.round(tracking.phase_scores, 3).tolist()}, "
          f"chosen {tracking.bar_phase}; first bar at {grid.bar_starts()[0]:.3f} s")
    for lo, hi in ((0, 8), (8, 30), (30, 60), (60, 90), (0, 90)):
        a = [mb.beat_alignment(frames, ev.minima_weights, offset + 30 * g[(g >= lo) & (g < hi)])
             for g in (bt, const)]
        print(f"   dance vs song beats at offset {offset}, {lo}-{hi} s: tracked {a[0]:.3f}, "
              f"constant {60 / w['fit_period']:.2f} BPM grid {a[1]:.3f}")
    # the song's own onsets at the grid's beats versus shifted grids (ear-free check of the beats)
    onset, rate = w["onset"], w["frame_rate"]
    def onset_at(times):
        return float(np.interp(times * rate, np.arange(len(onset)), onset).mean() / onset.mean())
    shifts = (-0.5, -0.25, -0.125, 0.0, 0.125, 0.25)
    period = float(np.median(np.diff(bt)))
    print("   song onset strength at the beats / mean (shift in beats: ratio): "
          + ", ".join(f"{s:+.3f}: {onset_at(bt + s * period):.2f}" for s in shifts))
    # bar phase: the dance's choreography novelty at the song's bar starts mapped into frames
    b_frames = offset + 30 * bt
    start_phase = int(np.flatnonzero(grid.is_bar_start())[0] % 4)
    for name, scores in (("novelty", mb.bar_novelty_scores(ev.pose_positions, b_frames, ev.frames[0])),
                         ("keys", mb.bar_key_scores(ev.key_counts, b_frames, ev.frames[0])),
                         ("total", mb.bar_phase_scores(ev, b_frames))):
        print(f"   dance bar cue '{name}' at song beats by position in the song's bar (0 = bar start, 1, 2, 3): "
              + ", ".join(f"{q}: {scores[(q + start_phase) % 4]:+.3f}" for q in range(4)))
    song_bar_cues(w, grid)
    if out:
        beats.write_beats_file(out, grid, header=(
            "WAVEFILE (short ver., LamazeP): beats tracked by machinedancing (core/music/beats.py),\n"
            "bar starts by its 4/4 bar-phase estimate; checked against the dance wavefile_v2.vmd at\n"
            "audio_offset_frames = 155 and the song's onsets: see training/GRIDS.md.\n"
            "Times are the song's seconds; derived data, not the song."))
        print(f"   wrote {out}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json")
    ap.add_argument("--beats-out", help="write WAVEFILE's beats file here (training/wavefile_short.beats.txt)")
    args = ap.parse_args()
    mmd = data_dir()
    report = {}
    # suki: the tempo comes from the repetition lags (see GRIDS.md), the comb's peak is off
    for name, stem, override in (("wavefile", "wavefile_v2", None), ("galaxias", "galaxias_miku_v2", None),
                                 ("magic_of_xyz", "magic_of_xyz", None),
                                 ("suki_yuki_maji_magic", "suki_yuki_maji_magic", 167.0)):
        res, ev = analyse(name, mmd / f"{stem}.vmd", bpm_override=override)
        print(f"== {name}: frames {res['frames']}")
        print("   comb peaks (bpm, magnitude):", [(round(b, 2), round(m, 3)) for b, m in res["comb_peaks"]])
        lag_text = ", ".join(f"{L} ({d:.2f}; {L * res['bpm'] / 1800:.2f} beats)" for L, d in res["repetition_lags"])
        print(f"   repetition lags (frames (distance; beats at the chosen tempo)), typical distance "
              f"{res['typical_lag_distance']:.2f}: {lag_text}")
        print(f"   chosen: bpm {res['bpm']}, downbeat frame {res['downbeat_frame']}, "
              f"alignment {res['alignment']:.3f} (comb-only tempo {res['comb_only_grid']['bpm']:.3f})")
        print("   alignment vs shifted grids (shift in beats: score):",
              ", ".join(f"{s:+.3f}: {a:.3f}" for s, a in res["shifted"].items()))
        for cue, table in res["bar_phase"].items():
            print(f"   bar-phase cue '{cue}' (recorded = 0, +1 beat, +2, +3):",
                  ", ".join(f"{q}: {v:+.3f}" for q, v in table.items()))
        report[name] = {k: v for k, v in res.items()}
        if name == "wavefile":
            w = wavefile_offset(ev, mmd / "wavefile_short.mp3")
            i = int(np.argmax(w["scan"]))
            print(f"   song: {w['n_beats']} tracked beats, constant-tempo fit {60 / w['fit_period']:.3f} BPM "
                  f"(t0 {w['fit_t0']:.4f} s, {w['fit_inliers']} inliers, rms {w['fit_rms_ms']:.1f} ms)")
            print(f"   offset scan 140-175: best {w['offsets'][i]:.1f} ({w['scan'][i]:.3f}); "
                  + ", ".join(f"{o}: {w['scan'][np.argmin(np.abs(w['offsets'] - o))]:.3f}"
                              for o in (141.7, 150.0, 155.0, 157.0, 160.0, 168.3))
                  + f"; best per third {w['thirds']}")
            report[name]["offset"] = {"best": float(w["offsets"][i]), "thirds": w["thirds"],
                                      "song_bpm": 60 / w["fit_period"], "song_t0": w["fit_t0"]}
            wavefile_song_grid(ev, w, offset=155.0, out=args.beats_out)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=1, default=float))


if __name__ == "__main__":
    main()
