# SPDX-License-Identifier: GPL-3.0-or-later
"""A synthetic choreography with known structure, shared by the model tests.

Four motifs, each a distinct smooth pattern of the 79-d pose over one bar
(centre bounce + per-bone rotations about fixed axes, different bones,
amplitudes, rhythms and rest angles per motif), danced bar by bar in a random
arrangement and cross-faded over beats 3-4 like generated dances.  Motif i is
danced to synth.py's timbre i.  Like a person, never the same way twice: each
bar's motif is danced up to 1/16 bar early or late and with 80-120 % of its
motion (:func:`bar_variations`).  Not a test module (no test_ prefix).
"""
from __future__ import annotations

import functools

import numpy as np

from machinedancing.core.music import audio, beats, synth
from machinedancing.core.model import blend, windows
from machinedancing.core.motion import quat
from machinedancing.core.model.fitting import TrainingDance, fit_model
from machinedancing.core.motion.skeleton import POSE_DIM, POSE_ROTATION_BONES, pose_rotation_slice

N_MOTIFS = 4


def motif_functions(n: int = N_MOTIFS, seed: int = 0):
    """n functions t (T,) -> poses (T, 79), t the normalised time within a bar."""
    rng = np.random.default_rng(seed)
    fns = []
    for _ in range(n):
        axes = rng.normal(size=(19, 3))
        amp = rng.uniform(0.1, 0.7, 19) * (rng.random(19) < 0.5)
        freq = rng.integers(1, 4, 19)
        phase = rng.uniform(0, 2 * np.pi, 19)
        rest = rng.uniform(-0.4, 0.4, 19)
        pos_amp = rng.uniform(0.2, 1.0, 3)
        pos_phase = rng.uniform(0, 2 * np.pi, 3)

        def f(t, scale=1.0, axes=axes, amp=amp, freq=freq, phase=phase, rest=rest, pos_amp=pos_amp,
              pos_phase=pos_phase):
            t = np.asarray(t, dtype=float).reshape(-1)
            pose = np.empty((t.size, POSE_DIM))
            pose[:, :3] = scale * pos_amp * np.sin(4 * np.pi * t[:, None] + pos_phase)
            q = quat.from_axis_angle(axes, rest + scale * amp * np.sin(2 * np.pi * freq * t[:, None] + phase))
            for k in range(len(POSE_ROTATION_BONES)):
                pose[:, pose_rotation_slice(k)] = q[:, k]
            return pose
        fns.append(f)
    return fns


#: Each bar's motif is danced up to this much early or late (bars) ...
MAX_TIMING_JITTER = 1.0 / 16.0
#: ... and with its motion scaled by 1 ± this.
MAX_AMPLITUDE_JITTER = 0.2


def bar_variations(arrangement) -> tuple[np.ndarray, np.ndarray]:
    """(shift (B,) bars, scale (B,)) of each bar's motif, the same for the same arrangement."""
    a = np.asarray(arrangement)
    rng = np.random.default_rng([len(a)] + [int(v) for v in a[:32]])
    return (rng.uniform(-MAX_TIMING_JITTER, MAX_TIMING_JITTER, a.size),
            rng.uniform(1 - MAX_AMPLITUDE_JITTER, 1 + MAX_AMPLITUDE_JITTER, a.size))


def dance_poses(fns, arrangement, grid, times) -> np.ndarray:
    """The dance of ``arrangement`` (motif per bar 0..B-1) at ``times (...)`` s: (..., 79),
    each bar's motif shifted and scaled by :func:`bar_variations`."""
    times = np.asarray(times, dtype=float)
    pos = grid.time_to_position(times.reshape(-1))
    order = np.argsort(pos, kind="stable")
    frames = blend.window_frames(pos[order], np.arange(len(arrangement)))
    shift, scale = bar_variations(arrangement)
    poses = [fns[arrangement[n]](t - shift[n], scale[n]) for n, (_, t) in enumerate(frames)]
    out = np.empty((pos.size, POSE_DIM))
    out[order] = blend.blend_windows(pos.size, frames, poses)
    return out.reshape(times.shape + (POSE_DIM,))


def song(arrangement, bpm: float, seed: int):
    """(y, sr, true BeatGrid) of a synthetic song playing timbre arrangement[n] in bar n."""
    return synth.synthesize_song(bpm=bpm, bars=len(arrangement), sections=[int(a) for a in arrangement],
                                 seed=seed)


def arrangement(n_bars: int, seed: int) -> np.ndarray:
    """A random arrangement of the motifs in which every motif occurs."""
    rng = np.random.default_rng(seed)
    while True:
        a = rng.integers(0, N_MOTIFS, n_bars)
        if np.unique(a).size == N_MOTIFS:
            return a


#: (bpm, bars, seed) of the training songs: two tempos, so normalised time matters.
TRAINING_SONGS = ((120.0, 28, 1), (140.0, 28, 2))


def training_dance(fns, arr, bpm, seed, name) -> tuple[TrainingDance, np.ndarray]:
    """Windows of one synthetic dance + song, and the true motif of each window."""
    y, sr, grid = song(arr, bpm, seed)
    feats = audio.compute_features(y, sr)
    bars = windows.full_window_bars(grid, 0.0, len(y) / sr)
    times = windows.window_times(grid, bars)
    return (TrainingDance(name, bars, dance_poses(fns, arr, grid, times), windows.feature_windows(feats, grid, bars),
                          bar_seconds=windows.bar_durations(grid, bars)),
            arr[bars])


@functools.lru_cache(maxsize=None)
def training_dances():
    """(TrainingDance list, true motif per window per dance) of the training songs, built once."""
    fns = motif_functions()
    dances, truth = [], []
    for i, (bpm, n_bars, seed) in enumerate(TRAINING_SONGS):
        d, t = training_dance(fns, arrangement(n_bars, seed), bpm, seed, f"synthetic{i}")
        dances.append(d)
        truth.append(t)
    return dances, truth


@functools.lru_cache(maxsize=None)
def trained():
    """(model, truth labels per training window, motif functions), fitted once per session."""
    dances, truth = training_dances()
    model = fit_model(dances, windows.GRID_T, n_vocab=N_MOTIFS, n_music=N_MOTIFS, seed=0,
                      data_terms="synthetic test data")
    return model, np.concatenate(truth), motif_functions()


def vocab_to_motif(labels, truth) -> dict:
    """The majority true motif of each vocabulary."""
    labels, truth = np.asarray(labels), np.asarray(truth)
    return {int(v): int(np.bincount(truth[labels == v]).argmax()) for v in np.unique(labels)}


def write_song_wav(path, y, sr) -> None:
    import soundfile
    soundfile.write(str(path), y, sr, subtype="PCM_16")


def write_beats(path, grid) -> None:
    beats.write_beats_file(path, grid)


def write_dance_vmd(path, fns, arr, grid, *, offset_frames: float, num_frames: int) -> None:
    """The dance as a VMD with a key on every frame (30 fps) for the 20 pose bones, IK off.

    ``offset_frames``: the VMD frame at which the grid's time 0 plays.
    """
    from machinedancing.core.motion.skeleton import POSE_POSITION_BONE, STANDARD
    from machinedancing.core.motion.vmd import BoneTrack, VmdMotion
    from machinedancing.core.motion.vmd_file import write_vmd

    frames = np.arange(num_frames)
    pose = dance_poses(fns, arr, grid, (frames - offset_frames) / 30.0)
    tracks = [BoneTrack.linear(POSE_POSITION_BONE, frames, locations=pose[:, :3])]
    for k, name in enumerate(POSE_ROTATION_BONES):
        tracks.append(BoneTrack.linear(name, frames, rotations=pose[:, pose_rotation_slice(k)]))
    write_vmd(VmdMotion.from_bone_tracks(tracks, ik_enabled={c.ik_bone: False for c in STANDARD.ik_chains}),
              path)
