# SPDX-License-Identifier: GPL-3.0-or-later
"""A training dance (VMD or BVH capture, with its song) as the model's windows.

:func:`dance_windows` reads one manifest entry (``manifest.DanceSpec``): the motion (a VMD
baked, or a capture retargeted: :func:`dance_poses`), its beat grid (given, from a beats
file, BPM + downbeat, detected in the song, or estimated from the motion), and cuts the
1.5-bar windows of poses (N, S, 79) and of music features (N, S, 32) on the shared grid
(``windows``).  :func:`prepare_dance` gives them as a ``fitting.TrainingDance``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import AudioError, TrainingDataError
from ..motion.vmd_layout import VMD_FPS
from .fitting import TrainingDance
from .generation import Progress, _no_progress


#: Longest span of one training dance, in VMD frames (one hour at 30 fps).
MAX_TRAINING_FRAMES = 108_000


def _last_bone_frame(motion) -> int:
    frames = motion.bones["frame"]
    return int(frames.max()) if frames.shape[0] else 0


def _read_dance_motion(spec):
    """(motion, its last VMD frame): a ``vmd.VmdMotion``, or for a ``bvh`` dance its
    :class:`..motion.bvh_retarget.CaptureRetarget` (frames count 1/30 s from the capture's first frame)."""
    if spec.bvh is not None:
        from ..motion.bvh_retarget import load_capture

        capture = load_capture(spec.bvh, spec.joint_map)
        return capture, capture.motion.duration * VMD_FPS
    from ..motion.vmd_file import read_vmd

    motion = read_vmd(spec.vmd)
    return motion, float(_last_bone_frame(motion))


def dance_poses(motion, frames) -> np.ndarray:
    """``(K, 79)`` poses of a dance's motion at VMD ``frames (K,)`` (fractional): a VMD baked
    (:func:`..motion.bake.bake_poses`), a capture retargeted (:meth:`..motion.bvh_retarget.CaptureRetarget.poses_at`)."""
    from ..motion.bvh_retarget import CaptureRetarget

    frames = np.asarray(frames, dtype=float).reshape(-1)
    if isinstance(motion, CaptureRetarget):
        return motion.poses_at(frames / VMD_FPS)
    from ..motion.bake import bake_poses

    return np.asarray(bake_poses(motion, frames), dtype=float)


@dataclass
class DanceWindows:
    """A manifest dance cut into its whole windows: what training and evaluation share.

    Attributes:
        name: the dance's name.
        motion: its :class:`..motion.vmd.VmdMotion`, or a capture's :class:`..motion.bvh_retarget.CaptureRetarget`.
        grid: its beat grid on the time axis of :meth:`pose_at`: seconds from the song's
            time 0 for a dance with a song, else the dance's own seconds (VMD frame / 30).
        offset_frames: the VMD frame at which ``grid`` time 0 plays (``audio_offset_frames``
            for a dance with a song, else 0).
        first_frame, last_frame: the VMD frames used (``start_frame`` .. ``end_frame``).
        bars: (N,) bars whose whole window lies inside those frames (and the song).
        pose_windows: (N, S, 79) float64 poses on the window grid.
        music_windows: (N, S, 32) feature windows, or None (no song).
        info: facts for the training summary (grid source, tempo, offset, bars).
        bar_music: the song's ``music.bar_features.BarMusic`` of ``bars``, or None (no song).
    """

    name: str
    motion: object
    grid: object
    offset_frames: float
    first_frame: float
    last_frame: float
    bars: np.ndarray
    pose_windows: np.ndarray
    music_windows: np.ndarray | None
    info: dict
    bar_music: object = None

    def pose_at(self, times) -> np.ndarray:
        """``times (K,)`` seconds on ``grid``'s axis -> ``(K, 79)`` float64 poses, baked exactly at
        VMD frames ``offset_frames + 30 · times`` (the real dance at any time, e.g. output frames)."""
        from ..motion.skeleton import POSE_DIM

        times = np.asarray(times, dtype=float).reshape(-1)
        if times.size == 0:
            return np.zeros((0, POSE_DIM))
        return dance_poses(self.motion, self.offset_frames + VMD_FPS * times)

    def training_dance(self) -> TrainingDance:
        from .windows import bar_durations

        return TrainingDance(name=self.name, bars=self.bars, pose_windows=self.pose_windows,
                             music_windows=self.music_windows, info=self.info,
                             bar_seconds=bar_durations(self.grid, self.bars))


def prepare_dance(spec, *, progress: Progress | None = None) -> TrainingDance:
    """One manifest dance → its pose windows (and music windows when it has audio).

    See :func:`dance_windows`, which also keeps the motion and grid.

    Raises:
        UserInputError: unreadable VMD / audio / beats file, or no whole window.
    """
    return dance_windows(spec, progress=progress).training_dance()


def dance_windows(spec, *, progress: Progress | None = None) -> DanceWindows:
    """One manifest dance → its grid and whole windows of poses (and music when it has audio).

    The beat grid comes from the beats file, the detected beats of the song
    (shifted by ``audio_offset_frames``), BPM + downbeat frame, or the motion.
    A ``bvh`` dance is retargeted onto the standard skeleton (its frames count
    1/30 s from the capture's first frame, as a VMD's).
    Only whole windows are used: inside the dance's frames (``start_frame`` ..
    ``end_frame``, default its keys) and, with audio, inside the song.

    Raises:
        UserInputError: unreadable VMD / audio / beats file, a dance too short or
        spanning more than :data:`MAX_TRAINING_FRAMES`, or no whole window.
    """
    from ..music import audio, bar_features, beats
    from . import windows

    progress = progress or _no_progress
    motion, last_frame = _read_dance_motion(spec)
    first = spec.start_frame if spec.start_frame is not None else 0.0
    last = spec.end_frame if spec.end_frame is not None else last_frame
    if last - first < 30:
        raise TrainingDataError(f"{spec.motion_file}: the dance {spec.name!r} has no motion to learn from "
                                f"(bone keys span frames {first:g}-{last:g}); give a dance at least a few bars long")
    if last - first > MAX_TRAINING_FRAMES:
        # e.g. a stray key far after the dance: the motion analysis allocates per frame
        raise TrainingDataError(f"{spec.motion_file}: the dance {spec.name!r} spans frames {first:g}-{last:g} "
                                f"({(last - first) / VMD_FPS / 3600:.1f} h), more than the {MAX_TRAINING_FRAMES} "
                                "frames (1 h) a training dance may have; list it in a manifest with "
                                "start_frame / end_frame around the dance")
    info: dict = {}
    music = None
    offset_frames = 0.0
    if spec.audio is not None:
        y, sr = audio.load_audio(spec.audio)
        duration = len(y) / sr
        mel, chroma = audio.mel_and_chroma(y, sr)
        feats = audio.compute_features(y, sr, mel_power=mel)
        if spec.beats_file is not None:
            song_grid = beats.read_beats_file(spec.beats_file)
        else:
            try:
                song_grid = beats.detect_beats(y, sr, mel_power=mel)
            except AudioError as exc:                 # the tracker does not know the file's name
                raise AudioError(f"{spec.audio}: {exc}") from None
        offset_frames = float(spec.audio_offset_frames)
        motion_grid = song_grid.shifted(spec.audio_offset_frames / VMD_FPS)
        bars_song = windows.full_window_bars(song_grid, 0.0, duration)
        bars_motion = windows.full_window_bars(motion_grid, first / VMD_FPS, last / VMD_FPS)
        bars = np.intersect1d(bars_song, bars_motion)
        grid = song_grid
        info.update(grid=spec.grid_source, tempo_bpm=round(song_grid.tempo_bpm(), 2),
                    audio_offset_frames=spec.audio_offset_frames)
    elif spec.bpm is not None:
        motion_grid = grid = beats.BeatGrid.from_bpm(spec.bpm, spec.downbeat_frame / VMD_FPS, last / VMD_FPS,
                                                     source=f"{spec.name}: bpm {spec.bpm:g}")
        bars = windows.full_window_bars(motion_grid, first / VMD_FPS, last / VMD_FPS)
        info.update(grid="bpm", tempo_bpm=spec.bpm, downbeat_frame=spec.downbeat_frame)
    else:
        motion_grid = grid = _grid_from_motion(motion, first, last, spec)
        bars = windows.full_window_bars(motion_grid, first / VMD_FPS, last / VMD_FPS)
        info.update(grid="estimated from motion", tempo_bpm=round(motion_grid.tempo_bpm(), 2))
    if bars.size == 0:
        raise TrainingDataError(f"{spec.motion_file}: no whole 1.5-bar window of the dance {spec.name!r} fits "
                                f"(check its grid, offset and start/end frames)")
    progress(0.3, f"{spec.name}: baking {bars.size} windows")
    frames = windows.window_vmd_frames(motion_grid, bars, fps=VMD_FPS)            # (N, S)
    # any number of windows (a one-hour dance at a fast tempo has more samples than one bake_motion)
    pose_windows = dance_poses(motion, frames.reshape(-1)).reshape(frames.shape + (-1,))
    bar_music = None
    if spec.audio is not None:
        music = windows.feature_windows(feats, song_grid, bars)
        bar_music = bar_features.bar_music(mel, chroma, song_grid, bars)
    info.update(bars=int(bars.size), first_bar=int(bars[0]), last_bar=int(bars[-1]))
    progress(1.0, f"{spec.name}: {bars.size} windows")
    return DanceWindows(name=spec.name, motion=motion, grid=grid, offset_frames=offset_frames,
                        first_frame=float(first), last_frame=float(last), bars=bars, pose_windows=pose_windows,
                        music_windows=music, info=info, bar_music=bar_music)


def _grid_from_motion(motion, first: float, last: float, spec):
    """The beat grid of a dance without audio, estimated from its motion (``motion_beats``; for a
    capture from its retargeted poses at every VMD frame, :func:`..music.motion_beats.pose_evidence`)."""
    from ..music import motion_beats
    from ..motion.bvh_retarget import CaptureRetarget

    if isinstance(motion, CaptureRetarget):
        frames = np.arange(np.ceil(first), np.floor(last) + 1.0)
        evidence = motion_beats.pose_evidence(dance_poses(motion, frames), frames)
        grid = motion_beats.estimate_motion_grid(evidence=evidence, max_bpm=motion_beats.CAPTURE_MAX_BPM)
        return grid.beat_grid(last, fps=VMD_FPS)
    return motion_beats.motion_beat_grid(motion, start_frame=first, end_frame=last, fps=VMD_FPS)
