# SPDX-License-Identifier: GPL-3.0-or-later
"""Beat grids from motion: a synthetic dance with known beats and bars, and the shared dances' grids."""
import tomllib
from pathlib import Path

import numpy as np
import pytest

from machinedancing.core.music import audio, beats, motion_beats as mb
from machinedancing.core.motion import vmd, vmd_file

MANIFEST = Path(__file__).resolve().parents[3] / "training" / "manifest.toml"
EASE = np.array([64, 0, 64, 127], dtype=np.uint8)  # slow in, slow out: stillness on the keys
BONES = ("左腕", "右腕", "左ひじ", "右ひじ", "頭", "上半身", "左手首")


def zrot(angle):
    return np.stack([np.zeros_like(angle), np.zeros_like(angle), np.sin(angle / 2), np.cos(angle / 2)], -1)


def synthetic_dance(bpm, downbeat, bars, seed=0):
    """Every bone keyed on every beat, eased; each bar dances one of three motifs (poses per beat)."""
    rng = np.random.default_rng(seed)
    period = 1800.0 / bpm
    n_beats = 4 * bars
    frames = np.round(downbeat + period * np.arange(n_beats)).astype(int)
    # a motif = a base pose for the bar plus a beat-to-beat swing: the choreography changes
    # at bar lines (the cue the bar phase is estimated from)
    motifs = rng.uniform(-1.0, 1.0, size=(3, 1, len(BONES))) + 0.35 * rng.uniform(-1, 1, size=(3, 4, len(BONES)))
    per_bar = rng.integers(0, 3, size=bars)
    per_bar[1:][per_bar[1:] == per_bar[:-1]] = (per_bar[1:][per_bar[1:] == per_bar[:-1]] + 1) % 3
    angles = motifs[np.repeat(per_bar, 4), np.tile(np.arange(4), bars)]  # (n_beats, bones)
    tracks = {}
    for j, name in enumerate(BONES):
        t = vmd.BoneTrack.linear(name, frames, rotations=zrot(angles[:, j]))
        t.interpolation[:] = EASE
        tracks[name] = t
    centre = vmd.BoneTrack.linear("センター", frames, locations=np.stack(
        [np.zeros(n_beats), -0.4 * (np.arange(n_beats) % 2), np.zeros(n_beats)], 1))
    centre.interpolation[:] = EASE
    tracks["センター"] = centre
    # some off-beat keys on one bone, as real motions have
    extra = frames[:-1] + np.round(period / 2).astype(int)
    hand = vmd.BoneTrack.linear("右手首", np.sort(np.concatenate([frames, extra])),
                                rotations=zrot(rng.uniform(-0.3, 0.3, 2 * n_beats - 1)))
    tracks["右手首"] = hand
    return vmd.VmdMotion.from_bone_tracks(tracks)


def circular_error(a, b, period):
    return abs((a - b + period / 2) % period - period / 2)


@pytest.mark.parametrize("bpm,downbeat,seed", [(128.0, 7.3, 0), (150.0, 21.0, 1), (100.0, 3.0, 2)])
def test_synthetic_dance_tempo_beat_and_bar_phase(bpm, downbeat, seed):
    motion = synthetic_dance(bpm, downbeat, bars=40, seed=seed)
    grid = mb.estimate_motion_grid(motion)
    period = 1800.0 / bpm
    assert grid.bpm == pytest.approx(bpm, rel=0.003)
    assert circular_error(grid.downbeat_frame, downbeat, period) < 1.0
    assert circular_error(grid.downbeat_frame, downbeat, 4 * period) < 1.0  # the right beat of the bar
    assert grid.alignment > 0.3
    # given the tempo, only the phases are estimated
    fixed = mb.estimate_motion_grid(motion, bpm=bpm)
    assert circular_error(fixed.downbeat_frame, downbeat, 4 * period) < 1.0
    bg = mb.motion_beat_grid(motion)
    assert bg.tempo_bpm() == pytest.approx(grid.bpm)
    assert bg.time_to_position(grid.downbeat_frame / 30.0) == pytest.approx(
        round(float(bg.time_to_position(grid.downbeat_frame / 30.0))), abs=1e-6)


def test_beat_alignment_scale():
    beats_f = np.arange(0, 1000, 10.0)
    on = mb.beat_alignment(beats_f[1:-1], np.ones(98), beats_f)
    off = mb.beat_alignment(beats_f[1:-1] + 5.0, np.ones(98), beats_f)
    rng = np.random.default_rng(0)
    spread = mb.beat_alignment(rng.uniform(0, 990, 5000), np.ones(5000), beats_f)
    assert on == pytest.approx(1.0 - 0.1 * np.sqrt(2 * np.pi), abs=0.01)
    assert off < -0.2 and abs(spread) < 0.02


def test_short_motion_is_a_clear_error():
    from machinedancing.core.errors import TrainingDataError

    motion = synthetic_dance(120.0, 0.0, bars=2)
    with pytest.raises(TrainingDataError, match="too short"):
        mb.estimate_motion_grid(motion)


# ------------------------------------------------------------------------- the shared dances

def manifest_dances():
    with open(MANIFEST, "rb") as f:
        return {d["name"]: d for d in tomllib.load(f)["dance"]}


def shifted_alignments(ev, bpm, downbeat, shifts):
    period = 1800.0 / bpm
    frames = ev.frames[0] + ev.minima_frames
    out = []
    for s in shifts:
        b, _ = mb.grid_beat_frames(bpm, downbeat + s * period, ev.frames[0], ev.frames[-1])
        out.append(mb.beat_alignment(frames, ev.minima_weights, b))
    return np.array(out)


@pytest.mark.parametrize("name", ["galaxias", "magic_of_xyz", "suki_yuki_maji_magic", "SpringShowerL"])
def test_recorded_grids_of_unpaired_dances_beat_shifted_grids(shared_mmd, name):
    dance = manifest_dances()[name]
    ev = mb.motion_evidence(vmd_file.read_vmd(shared_mmd / dance["vmd"]))
    bpm, downbeat = dance["bpm"], dance["downbeat_frame"]
    shifts = np.array([0.0, -0.5, -0.375, -0.25, -0.125, 0.125, 0.25, 0.375])
    a = shifted_alignments(ev, bpm, downbeat, shifts)
    # the recorded beat phase: clearly best against fractions-of-a-beat shifts
    assert a[0] > 0.04 and a[0] > a[1:].max() + 0.02, dict(zip(shifts, a.round(3)))
    # and a 1 % different tempo drifts off the beats over the dance (galaxias' runner-up,
    # 123 BPM, comes closest: 0.097 against 0.113; see training/GRIDS.md)
    for factor in (0.99, 1.01):
        g = mb.estimate_motion_grid(evidence=ev, bpm=bpm * factor)
        assert g.alignment < a[0] - 0.01
    # the bar phase: the documented bar cue (novelty + key counts) is highest at the recorded
    # bar starts, ahead of the same grid shifted by 1, 2 or 3 beats (by a clear margin
    # except for SpringShowerL, whose bar phase GRIDS.md calls a best guess)
    b, k = mb.grid_beat_frames(bpm, downbeat, ev.frames[0], ev.frames[-1])
    scores = mb.bar_phase_scores(ev, b)
    by_beat_in_bar = np.array([scores[(q - k[0]) % 4] for q in range(4)])
    margin = 0.0 if name == "SpringShowerL" else 0.03
    assert np.argmax(by_beat_in_bar) == 0 and by_beat_in_bar[0] > by_beat_in_bar[1:].max() + margin, \
        by_beat_in_bar


def test_kiss_me_tempo_from_its_copied_choreography(shared_mmd):
    """Kiss me's speed minima peak at 161.9 BPM, but its copied stretches line up as whole
    windows only at the recorded 152.09 BPM (training/GRIDS.md)."""
    from machinedancing.core import manifest as manifest_mod
    from machinedancing.core.model import training_data
    from machinedancing.core.model import standardization

    def partnered_fraction(bpm, downbeat):
        spec = manifest_mod.DanceSpec(name="kiss", vmd=shared_mmd / "kiss_me_aishiteru_L.vmd", bpm=bpm,
                                      downbeat_frame=downbeat)
        w = training_data.dance_windows(spec)
        al = standardization.align_pose_windows(w.pose_windows, standardization.quaternion_reference(w.pose_windows))
        z = standardization.Standardizer.fit(al, standardization.pose_std_floor()).transform(al)
        steps = np.diff(z, axis=1).reshape(len(z), -1)
        e = np.sum(steps ** 2, axis=1)
        kept = (e[:, None] + e[None] + 2 * steps @ steps.T) / (2 * (e[:, None] + e[None]))
        kept[np.abs(w.bars[:, None] - w.bars[None]) <= 1] = -1        # itself and its overlapping neighbours
        return float(np.mean(kept.max(axis=1) > 0.9))

    dance = manifest_dances()["kiss_me_aishiteru_L"]
    at_recorded = partnered_fraction(dance["bpm"], dance["downbeat_frame"])
    assert at_recorded > 0.5 > 3 * partnered_fraction(161.91, 44.15)


def test_bar_cue_finds_wavefiles_bar_lines(shared_mmd):
    """On WAVEFILE the song fixes the bar lines; the motion's bar cue agrees with them."""
    dance = manifest_dances()["wavefile"]
    grid = beats.read_beats_file(MANIFEST.parent / dance["beats_file"])
    ev = mb.motion_evidence(vmd_file.read_vmd(shared_mmd / dance["vmd"]))
    frames = dance["audio_offset_frames"] + 30.0 * grid.times
    scores = mb.bar_phase_scores(ev, frames)
    first_bar = int(np.flatnonzero(grid.is_bar_start())[0])
    by_beat_in_bar = np.array([scores[(q + first_bar) % 4] for q in range(4)])
    assert np.argmax(by_beat_in_bar) == 0, by_beat_in_bar


def test_suki_tempo_from_repeated_choreography(shared_mmd):
    """The dance repeats stretches of choreography at lags that are whole bars at 167 BPM."""
    dance = manifest_dances()["suki_yuki_maji_magic"]
    motion = vmd_file.read_vmd(shared_mmd / dance["vmd"])
    frames = np.arange(0, mb.bone_frame_range(motion)[1] + 1, dtype=float)
    pos, _ = mb.motion_joint_positions(motion, frames)
    root = pos[:, :1].copy()
    root[..., 1] = 0
    x = (pos - root).reshape(len(pos), -1)

    def repeat_distance(lag, window=60):
        d = np.linalg.norm(x[lag:] - x[:-lag], axis=1)
        c = np.concatenate([[0.0], np.cumsum(d)])
        w = (c[window:] - c[:-window]) / window
        return np.sort(w)[: len(w) // 20].mean()

    period = 1800.0 / dance["bpm"]
    for bars in (8, 36, 40, 76):
        lag = int(round(bars * 4 * period))
        at = repeat_distance(lag)
        # a quarter bar either side the choreography no longer repeats as closely
        assert at < 0.8 * min(repeat_distance(lag - int(period)), repeat_distance(lag + int(period))), bars


def test_wavefile_offset_and_beats_file(shared_mmd):
    dance = manifest_dances()["wavefile"]
    offset = dance["audio_offset_frames"]
    grid = beats.read_beats_file(MANIFEST.parent / dance["beats_file"])
    assert 134.5 < grid.tempo_bpm() < 136.0 and grid.num_bars >= 40
    ev = mb.motion_evidence(vmd_file.read_vmd(shared_mmd / dance["vmd"]))
    # the recorded offset is the scan's best within a beat of it (the beat phase of the pairing) ...
    offsets = np.arange(offset - 6.5, offset + 6.5, 0.25)
    scan = mb.audio_offset_scan(ev, grid.times, offsets)
    assert abs(offsets[np.argmax(scan)] - offset) <= 1.5
    at = scan[np.argmin(np.abs(offsets - offset))]
    assert at > 0.08 and at > scan[np.abs(offsets - offset) >= 4.0].max() + 0.05
    # ... and the dance follows the file's beats better than a constant 135 BPM grid (the intro)
    const = beats.BeatGrid.from_bpm(135.0, grid.bar_starts()[4], 90.0)
    frames = ev.frames[0] + ev.minima_frames
    assert at > mb.beat_alignment(frames, ev.minima_weights, offset + 30 * const.times) + 0.01
    # the song's own onsets peak on the file's beats
    y, sr = audio.load_audio(shared_mmd / dance["audio"])
    tracking = beats.track_beats(y, sr)
    onset, rate = tracking.onset_envelope, tracking.frame_rate
    period = 60.0 / grid.tempo_bpm()

    def onset_at(times):
        return np.interp(times * rate, np.arange(len(onset)), onset).mean()

    on = onset_at(grid.times)
    assert all(on > 1.2 * onset_at(grid.times + s * period) for s in (-0.5, -0.25, -0.125, 0.125, 0.25))
