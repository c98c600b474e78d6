# SPDX-License-Identifier: GPL-3.0-or-later
"""Beat grids estimated from the motion itself, for dances without audio.

MMD dances move on the beat: a dancer's hits are moments of (near) stillness,
so the summed joint speed has minima on the beats, and the motion's author
keys many bones at once on those frames ("pose keys").  From these two event
trains we estimate a constant tempo and phase, then the bar phase:

1. **Joint speed** ``joint_speed (T,)``: the sum over joints of |Δ position| per
   frame (central differences) of the upper body, head, arms and the IK foot
   targets, by forward kinematics of the keyed rotations on the standard
   skeleton (:func:`motion_joint_positions`; legs come from the IK targets,
   so no IK solve is needed for this).
2. **Beat events**: every local minimum of the (lightly smoothed) speed,
   weighted by its prominence relative to the local mean speed; and every frame
   where at least :data:`POSE_KEY_MIN_BONES` of the main bones are keyed,
   weighted by that count.  Each train is normalised to unit total weight and
   the two are added.
3. **Tempo and phase**: the comb (first Fourier component) of the events,
   |Σ w exp(-2πi f / P)|, over 80-200 BPM, refined to 0.01 BPM; the phase is
   its argument.  (Half- and double-tempo peaks are weaker here because the
   pose keys mark every beat.)
4. **Bar phase**: of the four beats a bar may start on, the one with the most
   evidence from two cues, each z-scored over the beats and averaged per phase
   (:func:`bar_phase_scores`): the choreography changes at bar lines (distance
   between the mean pose of the four beats after and the four before), and the
   author keys more bones at bar starts.  Both are weak; see training/GRIDS.md.

A motion capture (or any pose sequence without keyframes) has no pose keys:
:func:`pose_evidence` takes the body's speed minima as for a VMD (the FK legs
count too, there being no IK targets) and, in place of the pose keys, the feet's
own speed minima (the steps), and the tempo range reaches
:data:`CAPTURE_MAX_BPM` (salsa's steps come at up to about 220 a minute).

:func:`beat_alignment` is the check: how close, in units of a beat, the speed
minima fall to a grid's beats (1 = on the beats, 0 = no better than chance);
:func:`audio_offset_scan` aligns a dance with a song's beats over candidate
offsets.  ``training/GRIDS.md`` records how the shared dances' grids were found.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .beats import BEATS_PER_BAR, BeatGrid

FPS = 30.0
#: A frame where at least this many of the main bones are keyed is a "pose key".
POSE_KEY_MIN_BONES = 6
#: Joints whose speed counts: all standard joints except the FK leg chain (IK targets stand for it).
_SPEED_EXCLUDED = ("センター", "左足", "左ひざ", "左足首", "左つま先", "右足", "右ひざ", "右足首", "右つま先")
_TRANSLATED = ("センター", "左足ＩＫ", "右足ＩＫ", "左つま先ＩＫ", "右つま先ＩＫ")
_MAIN_EXTRA = ("グルーブ", "全ての親", "腰")
#: Joints a pose sequence's speed leaves out: the centre (a point below the hips) and the IK targets (at rest).
_POSE_SPEED_EXCLUDED = ("センター", "左足ＩＫ", "右足ＩＫ", "左つま先ＩＫ", "右つま先ＩＫ")
#: Joints whose speed minima are a pose sequence's steps.
_FEET = ("左足首", "右足首", "左つま先", "右つま先")
#: Fastest tempo looked for in a motion capture's own beat (for a VMD: 200).
CAPTURE_MAX_BPM = 240.0


def motion_joint_positions(motion, frames, skeleton=None) -> tuple[np.ndarray, tuple[str, ...]]:
    """Joint positions of a VMD motion by FK of its keys (no IK solve).

    グルーブ's translation is added to センター's.  The FK leg chain is left out;
    the IK targets (whose translations the dance keys) stand for the feet.

    Args:
        motion: a :class:`vmd.VmdMotion`.
        frames: (T,) VMD frames (fractional allowed).

    Returns:
        positions (T, J', 3) in MMD units and the J' joint names.
    """
    from ..motion import curves
    from ..motion.skeleton import STANDARD

    skeleton = skeleton or STANDARD
    frames = np.asarray(frames, dtype=float).reshape(-1)
    tracks = motion.bone_tracks()
    names = skeleton.names
    loc, rot = curves.sample_tracks([tracks.get(n) for n in names], frames)
    trans = np.zeros_like(loc)
    for name in _TRANSLATED:
        if name in names:
            trans[:, names.index(name)] = loc[:, names.index(name)]
    if "グルーブ" in tracks and "センター" in names:
        groove, _ = curves.sample_track(tracks["グルーブ"], frames)
        trans[:, names.index("センター")] += groove
    pos, _ = skeleton.forward_kinematics(rot, trans)
    keep = [i for i, n in enumerate(names) if n not in _SPEED_EXCLUDED]
    return pos[:, keep], tuple(names[i] for i in keep)


def joint_speed(positions: np.ndarray) -> np.ndarray:
    """(T,) summed joint speed (MMD units per frame) of positions (T, J, 3), central differences."""
    p = np.asarray(positions, dtype=float)
    speed = np.zeros(len(p))
    if len(p) >= 3:
        speed[1:-1] = 0.5 * np.linalg.norm(p[2:] - p[:-2], axis=2).sum(axis=1)
        speed[0], speed[-1] = speed[1], speed[-2]
    return speed


def pose_key_counts(motion, n_frames: int) -> np.ndarray:
    """(n_frames,) how many main bones (the standard skeleton's + グルーブ etc.) are keyed at each frame."""
    from ..motion.skeleton import STANDARD

    main = set(STANDARD.names) | set(_MAIN_EXTRA)
    counts = np.zeros(n_frames)
    for name, track in motion.bone_tracks().items():
        if name in main:
            f = np.asarray(track.frames, dtype=int)
            f = f[(f >= 0) & (f < n_frames)]
            np.add.at(counts, f, 1)
    return counts


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    half = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    return np.convolve(x, k / k.sum(), mode="same")


def speed_minima(speed: np.ndarray, *, reach: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Local minima of the joint speed and their weights.

    Weight = prominence (the lower of the maxima within ``reach`` frames on either side,
    minus the minimum) divided by the mean speed within 2 ``reach`` frames.

    Returns:
        frames (M,) int, weights (M,) float ≥ 0.
    """
    s = _smooth(np.asarray(speed, dtype=float), 1.0)
    n = len(s)
    if n < 3:
        return np.zeros(0, dtype=int), np.zeros(0)
    idx = np.flatnonzero((s[1:-1] < s[:-2]) & (s[1:-1] <= s[2:])) + 1
    weights = np.empty(len(idx))
    for k, i in enumerate(idx):
        left = s[max(0, i - reach):i].max()
        right = s[i + 1:i + reach + 1].max()
        local = s[max(0, i - 2 * reach):i + 2 * reach + 1].mean() + 1e-9
        weights[k] = max(0.0, min(left, right) - s[i]) / local
    keep = weights > 0
    return idx[keep], weights[keep]


@dataclass(frozen=True)
class MotionBeatEvidence:
    """What the motion says about its beats.

    Attributes:
        frames: (T,) VMD frames analysed (integers first..last).
        speed: (T,) joint speed.
        minima_frames, minima_weights: (M,) speed minima and weights.
        key_counts: (T,) main bones keyed per frame.
        pose_positions: (T, J', 3) joints (for the bar phase).
        step_events: (T,) weights of the feet's speed minima (a pose sequence without keys), or None.
    """

    frames: np.ndarray
    speed: np.ndarray
    minima_frames: np.ndarray
    minima_weights: np.ndarray
    key_counts: np.ndarray
    pose_positions: np.ndarray
    step_events: np.ndarray | None = None

    def event_signal(self) -> np.ndarray:
        """(T,) beat events: speed minima (unit total weight) + pose keys, or steps (unit total weight)."""
        sig = np.zeros(len(self.frames))
        if self.minima_weights.sum() > 0:
            np.add.at(sig, self.minima_frames, self.minima_weights / self.minima_weights.sum())
        keys = np.where(self.key_counts >= POSE_KEY_MIN_BONES, self.key_counts, 0.0)
        if self.step_events is not None:
            keys = self.step_events
        if keys.sum() > 0:
            sig += keys / keys.sum()
        return sig


def bone_frame_range(motion) -> tuple[int, int] | None:
    """(first, last) frame of the motion's bone keys (morphs, camera etc. may run longer), or None."""
    frames = motion.bones["frame"]
    return (int(frames.min()), int(frames.max())) if len(frames) else None


def motion_evidence(motion, *, start_frame: float | None = None, end_frame: float | None = None
                    ) -> MotionBeatEvidence:
    """Joint speed, its minima and the pose keys of a motion over [start_frame, end_frame]."""
    from ..errors import TrainingDataError

    rng = bone_frame_range(motion)
    if rng is None:
        raise TrainingDataError("the motion has no bone keys; a beat grid cannot be estimated from it")
    f0 = int(np.ceil(start_frame)) if start_frame is not None else int(rng[0])
    f1 = int(np.floor(end_frame)) if end_frame is not None else int(rng[1])
    frames = np.arange(f0, f1 + 1, dtype=float)
    if len(frames) < 8 * 30:
        raise TrainingDataError(f"frames {f0}-{f1} are too short to estimate a beat grid from (under 8 s); "
                                "give bpm and downbeat_frame in the manifest")
    positions, _ = motion_joint_positions(motion, frames)
    speed = joint_speed(positions)
    mf, mw = speed_minima(speed)
    counts = pose_key_counts(motion, int(f1) + 1)[f0:]
    return MotionBeatEvidence(frames=frames, speed=speed, minima_frames=mf, minima_weights=mw,
                              key_counts=counts, pose_positions=positions)


def pose_evidence(pose: np.ndarray, frames: np.ndarray) -> MotionBeatEvidence:
    """Beat evidence of a pose sequence without keyframes (a motion capture on the standard skeleton).

    Args:
        pose: (T, 79) poses at ``frames``.
        frames: (T,) consecutive VMD frames (integers, first..last; at least 8 s).

    Raises:
        TrainingDataError: under 8 s of motion.
    """
    from ..errors import TrainingDataError
    from ..motion.skeleton import STANDARD

    frames = np.asarray(frames, dtype=float)
    if len(frames) < 8 * 30:
        raise TrainingDataError(f"frames {frames[0]:g}-{frames[-1]:g} are too short to estimate a beat grid from "
                                "(under 8 s); give bpm and downbeat_frame in the manifest")
    joints = STANDARD.joints_from_pose(pose)
    body = [i for i, n in enumerate(STANDARD.names) if n not in _POSE_SPEED_EXCLUDED]
    speed = joint_speed(joints[:, body])
    mf, mw = speed_minima(speed)
    feet_frames, feet_weights = speed_minima(joint_speed(joints[:, [STANDARD.index(n) for n in _FEET]]))
    steps = np.zeros(len(frames))
    np.add.at(steps, feet_frames, feet_weights)
    return MotionBeatEvidence(frames=frames, speed=speed, minima_frames=mf, minima_weights=mw,
                              key_counts=np.zeros(len(frames)), pose_positions=joints[:, body], step_events=steps)


def comb(signal: np.ndarray, bpm, *, fps: float = FPS) -> np.ndarray:
    """First Fourier component of ``signal (T,)`` at tempos ``bpm (K,)``: complex (K,), per unit weight."""
    x = np.asarray(signal, dtype=float)
    x = x - x.mean()
    f = np.arange(len(x))
    bpm = np.atleast_1d(np.asarray(bpm, dtype=float))
    out = np.empty(len(bpm), dtype=complex)
    for start in range(0, len(bpm), 256):
        b = bpm[start:start + 256]
        out[start:start + 256] = np.exp(-2j * np.pi * np.outer(b / (60.0 * fps), f)) @ x
    return out / max(np.abs(x).sum(), 1e-12)


def estimate_tempo_and_phase(signal: np.ndarray, *, fps: float = FPS, min_bpm: float = 80.0,
                             max_bpm: float = 200.0) -> tuple[float, float]:
    """Tempo (BPM) and beat phase (frame offset in [0, period) of the first beat) of an event signal."""
    coarse = np.arange(min_bpm, max_bpm, 0.05)
    c = np.abs(comb(signal, coarse, fps=fps))
    b0 = coarse[int(np.argmax(c))]
    fine = np.arange(b0 - 0.1, b0 + 0.1, 0.005)
    h = comb(signal, fine, fps=fps)
    k = int(np.argmax(np.abs(h)))
    bpm = float(fine[k])
    return bpm, beat_phase(signal, bpm, fps=fps)


def beat_phase(signal: np.ndarray, bpm: float, *, fps: float = FPS) -> float:
    """Frame in [0, period) where the comb at ``bpm`` puts a beat (period = 60 fps / bpm)."""
    period = 60.0 * fps / bpm
    h = comb(signal, [bpm], fps=fps)[0]
    return float((-np.angle(h) / (2 * np.pi) * period) % period)


def beat_alignment(event_frames: np.ndarray, event_weights: np.ndarray, beat_frames: np.ndarray,
                   *, sigma_beats: float = 0.1) -> float:
    """How well events fall on beats: weighted mean of exp(-d²/2σ²) - its chance level.

    d is each event's distance to the nearest beat in units of the local beat
    period, σ = ``sigma_beats``.  Chance level = the same mean for events spread
    uniformly (σ √(2π) for small σ).  1 - chance means every event is on a beat.

    Args:
        event_frames: (M,) frames of events (e.g. speed minima); only those within the beats count.
        event_weights: (M,) weights.
        beat_frames: (B,) increasing beat frames (B ≥ 2).
    """
    beat_frames = np.asarray(beat_frames, dtype=float)
    ev = np.asarray(event_frames, dtype=float)
    w = np.asarray(event_weights, dtype=float)
    inside = (ev >= beat_frames[0]) & (ev <= beat_frames[-1])
    ev, w = ev[inside], w[inside]
    if len(ev) == 0 or w.sum() <= 0:
        return 0.0
    k = np.clip(np.searchsorted(beat_frames, ev) - 1, 0, len(beat_frames) - 2)
    period = beat_frames[k + 1] - beat_frames[k]
    u = (ev - beat_frames[k]) / period
    d = np.minimum(u, 1.0 - u)
    chance = float(np.mean(np.exp(-0.5 * (np.linspace(0, 0.5, 501) / sigma_beats) ** 2)))
    return float((w * np.exp(-0.5 * (d / sigma_beats) ** 2)).sum() / w.sum()) - chance


def _per_phase_means(values: np.ndarray) -> np.ndarray:
    """(4,) mean of per-beat values z-scored over all beats, for beats ≡ φ (mod 4); NaNs skipped."""
    v = np.asarray(values, dtype=float)
    valid = np.isfinite(v)
    z = np.zeros(len(v))
    if valid.sum() > 1 and np.std(v[valid]) > 0:
        z[valid] = (v[valid] - v[valid].mean()) / v[valid].std()
    return np.array([z[phase::BEATS_PER_BAR][valid[phase::BEATS_PER_BAR]].mean()
                     if valid[phase::BEATS_PER_BAR].any() else 0.0 for phase in range(BEATS_PER_BAR)])


def bar_novelty_scores(pose_positions: np.ndarray, beat_frames: np.ndarray, frame0: float = 0.0
                       ) -> np.ndarray:
    """(4,) choreography change at beats ≡ φ (mod 4): the mean pose of the 4 beats after vs the 4 before.

    Per beat the distance between the two means (joints relative to the centre's floor
    position, at the beat frames), z-scored over beats, averaged per phase.

    Args:
        pose_positions: (T, J, 3) joints at frames frame0 + 0..T-1.
        beat_frames: (B,) beat frames; beat b's phase is b mod 4.
    """
    p = np.asarray(pose_positions, dtype=float)
    root = p[:, :1].copy()
    root[..., 1] = 0.0  # keep height, drop the floor position
    desc_all = (p - root).reshape(len(p), -1)
    idx = np.clip(np.round(np.asarray(beat_frames) - frame0).astype(int), 0, len(p) - 1)
    desc = desc_all[idx]
    nb = len(desc)
    csum = np.vstack([np.zeros((1, desc.shape[1])), np.cumsum(desc, axis=0)])
    novelty = np.full(nb, np.nan)
    for b in range(BEATS_PER_BAR, nb - BEATS_PER_BAR + 1):
        before = (csum[b] - csum[b - BEATS_PER_BAR]) / BEATS_PER_BAR
        after = (csum[b + BEATS_PER_BAR] - csum[b]) / BEATS_PER_BAR
        novelty[b] = np.linalg.norm(after - before)
    return _per_phase_means(novelty)


def bar_key_scores(key_counts: np.ndarray, beat_frames: np.ndarray, frame0: float = 0.0) -> np.ndarray:
    """(4,) how many main bones are keyed at beats ≡ φ (mod 4) (max within ±1 frame), z-scored over beats.

    Args:
        key_counts: (T,) main bones keyed at frames frame0 + 0..T-1.
        beat_frames: (B,) beat frames.
    """
    k = np.asarray(key_counts, dtype=float)
    idx = np.round(np.asarray(beat_frames) - frame0).astype(int)
    near = np.stack([k[np.clip(idx + d, 0, len(k) - 1)] for d in (-1, 0, 1)]).max(axis=0)
    near[(idx < 0) | (idx >= len(k))] = np.nan
    return _per_phase_means(near)


def bar_phase_scores(evidence: "MotionBeatEvidence", beat_frames: np.ndarray) -> np.ndarray:
    """(4,) bar-phase evidence: :func:`bar_novelty_scores` + :func:`bar_key_scores` (same units).

    On WAVEFILE, whose bar lines its song fixes (bass and chord changes), the key cue
    picks the right beat and the novelty cue alone one beat early; the sum picks the
    right one (training/GRIDS.md).
    """
    frame0 = float(evidence.frames[0])
    return (bar_novelty_scores(evidence.pose_positions, beat_frames, frame0)
            + bar_key_scores(evidence.key_counts, beat_frames, frame0))


@dataclass(frozen=True)
class MotionGrid:
    """A constant-tempo grid found in a dance's own frames.

    Attributes:
        bpm: beats per minute at 30 fps.
        downbeat_frame: a VMD frame (fractional) on which a bar starts.
        beat_phase_frame: the first beat's frame offset (mod one beat) before the bar choice.
        bar_phase_scores: (4,) evidence per bar phase (index 0 = the chosen one's beat).
        alignment: :func:`beat_alignment` of the speed minima with the grid.
    """

    bpm: float
    downbeat_frame: float
    beat_phase_frame: float
    bar_phase_scores: np.ndarray
    alignment: float

    def beat_grid(self, end_frame: float, *, fps: float = FPS) -> BeatGrid:
        """The grid in seconds of VMD time (frame / fps), beats covering frames 0..end_frame."""
        return BeatGrid.from_bpm(self.bpm, self.downbeat_frame / fps, end_frame / fps, source="motion grid")


def grid_beat_frames(bpm: float, downbeat_frame: float, first: float, last: float, *, fps: float = FPS
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Beat frames of a constant grid within [first, last] and their index relative to the downbeat.

    Returns:
        frames (B,) float, beat numbers (B,) int (multiples of 4 start bars).
    """
    period = 60.0 * fps / bpm
    k0 = int(np.ceil((first - downbeat_frame) / period))
    k1 = int(np.floor((last - downbeat_frame) / period))
    k = np.arange(k0, k1 + 1)
    return downbeat_frame + k * period, k


def estimate_motion_grid(motion=None, *, evidence: MotionBeatEvidence | None = None,
                         bpm: float | None = None, start_frame: float | None = None,
                         end_frame: float | None = None, max_bpm: float = 200.0) -> MotionGrid:
    """Tempo, beat phase and bar phase of a dance from its motion (see the module doc).

    Args:
        motion: a :class:`vmd.VmdMotion` (or give ``evidence``).
        bpm: use this tempo (e.g. known from the song) and estimate only the phases.
        start_frame, end_frame: the part of the dance to analyse.
        max_bpm: the fastest tempo looked for (from 80; :data:`CAPTURE_MAX_BPM` for captures).
    """
    ev = evidence if evidence is not None else motion_evidence(motion, start_frame=start_frame,
                                                               end_frame=end_frame)
    signal = ev.event_signal()
    if bpm is None:
        bpm, phase = estimate_tempo_and_phase(signal, max_bpm=max_bpm)
    else:
        phase = beat_phase(signal, bpm)
    frame0 = float(ev.frames[0])
    phase_frame = frame0 + phase
    beats, numbers = grid_beat_frames(bpm, phase_frame, ev.frames[0], ev.frames[-1])
    scores = bar_phase_scores(ev, beats)
    # scores[φ] is for beats with (number - numbers[0]) ≡ φ; map to beat numbers mod 4
    by_number = np.array([scores[(q - numbers[0]) % BEATS_PER_BAR] for q in range(BEATS_PER_BAR)])
    best = int(np.argmax(by_number))
    period = 60.0 * FPS / bpm
    downbeat = phase_frame + best * period
    # the first bar start at or after the first analysed frame
    downbeat = downbeat - np.floor((downbeat - frame0) / (BEATS_PER_BAR * period)) * BEATS_PER_BAR * period
    ordered = np.roll(by_number, -best)
    beats_final, _ = grid_beat_frames(bpm, downbeat, ev.frames[0], ev.frames[-1])
    alignment = beat_alignment(ev.frames[0] + ev.minima_frames, ev.minima_weights, beats_final)
    return MotionGrid(bpm=float(bpm), downbeat_frame=float(downbeat), beat_phase_frame=float(phase),
                      bar_phase_scores=ordered, alignment=alignment)


def motion_beat_grid(motion, *, start_frame: float | None = None, end_frame: float | None = None,
                     fps: float = FPS) -> BeatGrid:
    """The dance's estimated grid as a BeatGrid in seconds of VMD time (frame / fps)."""
    mg = estimate_motion_grid(motion, start_frame=start_frame, end_frame=end_frame)
    last = end_frame if end_frame is not None else bone_frame_range(motion)[1]
    return mg.beat_grid(last, fps=fps)


def audio_offset_scan(evidence: MotionBeatEvidence, audio_beat_times: np.ndarray, offsets,
                      *, fps: float = FPS) -> np.ndarray:
    """Beat alignment of the dance with a song's beats for each candidate offset.

    The song's time 0 plays at VMD frame ``offset``; a song beat at t s is at frame
    offset + fps t.  Score = :func:`beat_alignment` of the speed minima with those beats.

    Returns:
        (K,) scores for ``offsets (K,)``.
    """
    t = np.asarray(audio_beat_times, dtype=float)
    ev_frames = evidence.frames[0] + evidence.minima_frames
    return np.array([beat_alignment(ev_frames, evidence.minima_weights, o + fps * t)
                     for o in np.asarray(offsets, dtype=float)])
