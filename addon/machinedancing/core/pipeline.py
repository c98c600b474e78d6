# SPDX-License-Identifier: GPL-3.0-or-later
"""High-level entry points shared by the CLI, the Blender operators and scripts.

- :func:`train` — a manifest or a folder of dances → ``(Model, summary)``;
- :func:`generate_dance` — a song → :class:`~.model.generation.GeneratedDance` (poses at
  i / fps from the song's time 0);
- :func:`plant_dance` — a dance with its feet planted (:mod:`.motion.foot_planting`);
- :func:`dance_to_vmd` / :func:`write_dance_vmd` — a generated dance as a VMD
  that plays in MMD (legs keyed through 足ＩＫ / つま先ＩＫ with IK on, or FK keys with IK off;
  frame 0 = song time 0);
- :func:`write_dance_npz` — the poses and their beat grid as a ``.npz``;
- :func:`capture_dance` — a BVH motion capture on the standard skeleton, as a
  dance :func:`write_dance_vmd` writes (``convert``).

A training dance's windows: :mod:`.model.training_data`.

Nothing here prints: progress goes through ``progress(fraction 0..1, message)``.
Bad input raises :class:`~.errors.UserInputError` subclasses.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import AudioError, BeatGridError, TrainingDataError, UserInputError
from .model.fitting import TrainingDance, fit_model
from .model.generation import DATA_TERMS_UNKNOWN, GeneratedDance, Laps, Model, single_threaded_blas
from .model.model_file import load_model
from .model.song_plan import Direction
from .model.training_data import prepare_dance
from .motion.vmd_layout import VMD_FPS

__all__ = ["BUNDLED_MODEL", "GeneratedDance", "resolve_model", "song_beats", "song_beat_grid",
           "generate_dance", "dance_for_samples", "plant_dance", "dance_to_vmd", "write_dance_vmd", "write_dance_npz",
           "capture_dance", "train"]

#: The model shipped with the add-on.
BUNDLED_MODEL = Path(__file__).resolve().parent.parent / "models" / "default.npz"

Progress = Callable[[float, str], None]


def _no_progress(fraction: float, message: str = "") -> None:
    return None


def _sub(progress: Progress, lo: float, hi: float) -> Progress:
    return lambda f, m="": progress(lo + (hi - lo) * min(max(float(f), 0.0), 1.0), m)


# ----------------------------------------------------------------------------- generation

_MODEL_CACHE: dict = {}


def resolve_model(model=None) -> Model:
    """A :class:`Model` from a Model, a path to a model file, or None (the bundled model).

    Loaded files are cached by (path, size, modification time).
    """
    if isinstance(model, Model):
        return model
    path = Path(model) if model is not None else BUNDLED_MODEL
    if model is None and not path.is_file():
        raise UserInputError(f"the bundled model {path} is missing; reinstall the add-on or "
                             f"train one (python -m machinedancing train) and pass it with -m")
    try:
        st = path.stat()
        key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    except OSError:
        key = None
    if key is not None and key in _MODEL_CACHE:
        return _MODEL_CACHE[key]
    loaded = load_model(path)
    if key is not None:
        _MODEL_CACHE.clear()
        _MODEL_CACHE[key] = loaded
    return loaded


def song_beats(y: np.ndarray, sr: int, *, beats=None, bpm: float | None = None,
                   downbeat: float | None = None, mel_power: np.ndarray | None = None):
    """The song's beat grid (given, from a beats file, from BPM + downbeat, or detected), and the
    (first, last) seconds of each stretch of detected beats of low confidence (empty unless detected).

    Args:
        y: (n,) mono samples; sr their rate.
        beats: a ``beats.BeatGrid``, a beats-file path, or None.
        bpm, downbeat: a constant tempo and the time (s) of a bar start (both or neither;
            not together with ``beats``).
        mel_power: the song's mel power spectrogram, if already computed.

    Raises:
        BeatGridError: a bad beats file, BPM or downbeat; AudioError: no beat found.
    """
    from .music import beats as beats_mod

    duration = len(y) / sr
    if (bpm is None) != (downbeat is None):
        raise BeatGridError("give both the tempo (--bpm) and the time of a bar start (--downbeat), or neither")
    if beats is not None and bpm is not None:
        raise BeatGridError("give either a beats file or --bpm/--downbeat, not both")
    if isinstance(beats, beats_mod.BeatGrid):
        return beats, []
    if beats is not None:
        return beats_mod.read_beats_file(beats), []
    if bpm is not None:
        bpm = beats_mod.check_bpm(bpm)
        if not np.isfinite(downbeat):
            raise BeatGridError("the downbeat time must be a number of seconds")
        # cover at least three bars, so that a song too short for two bars is reported as such
        span = max(duration, 3 * 4 * 60.0 / bpm + max(float(downbeat), 0.0))
        return beats_mod.BeatGrid.from_bpm(float(bpm), float(downbeat), span, source="--bpm/--downbeat"), []
    tracking = beats_mod.track_beats(y, sr, mel_power=mel_power)
    return tracking.grid, tracking.unsure_spans()


def song_beat_grid(y: np.ndarray, sr: int, *, beats=None, bpm: float | None = None,
                   downbeat: float | None = None, mel_power: np.ndarray | None = None):
    """The song's beat grid (:func:`song_beats` without the confidence report)."""
    return song_beats(y, sr, beats=beats, bpm=bpm, downbeat=downbeat, mel_power=mel_power)[0]


def generate_dance(audio_path, *, beats=None, bpm: float | None = None, downbeat: float | None = None,
                   model=None, fps: float = 30.0, seed: int = 0, variation: float = 0.0,
                   beat_accent: float | None = None, direction: Direction = Direction(), plant: bool = True,
                   rendering=None, progress: Progress | None = None, timings: dict | None = None) -> GeneratedDance:
    """Generate a dance for a song.

    Args:
        audio_path: a wav / flac / ogg / mp3 file.
        beats: a ``beats.BeatGrid`` (seconds from the song's time 0), a beats-file
            path, or None to detect beats and bars; or give ``bpm`` + ``downbeat`` (s).
        model: a :class:`Model`, a model-file path, or None for the bundled model.
        fps: output frame rate (frames at i / fps, i = 0 .. floor(duration · fps)).
        seed: seeds the posterior samples (only used when ``variation`` > 0).
        variation: ≥ 0; 0 is the posterior mean, the same dance every run.
        beat_accent: α in [0, 1] of the beat accent warp (:mod:`.model.beat_accent`; 0 = off);
            None = the model's (``beat_accent.DEFAULT_BEAT_ACCENT``).
        direction: how far the song's structure directs the dance (``model.song_plan.Direction``:
            repeats danced alike, mirrored or varied; contrasting sections; energy following the music).
        plant: plant the feet (:func:`plant_dance`: the lowest sole on the floor, standing feet
            held by the legs' IK, the upper body as generated); False: the model's poses as they are.
        rendering: a ``model.bar_rendering.BarRendering`` of the song's bars to dance as it is (a
            directed dance's plan, ``model.dance_plan``) instead of decoding the music.
        progress: ``progress(fraction, message)``.
        timings: if a dict, the seconds of each stage are added to it (profiling).

    Returns:
        :class:`GeneratedDance` (``pose (T, 79)`` float32, ``times (T,)``, ``grid``,
        ``bars (N,)``, ``vocab (N,)``, ``feet`` when planted).

    Raises:
        AudioError: unreadable, silent or too short audio; BeatGridError: bad beats;
        ModelFileError: a bad model file.
    """
    with single_threaded_blas():
        dance = _generate_dance(audio_path, beats=beats, bpm=bpm, downbeat=downbeat, model=model, fps=fps,
                                seed=seed, variation=variation, beat_accent=beat_accent, direction=direction,
                                rendering=rendering, progress=progress, timings=timings)
        return _planted(dance, plant, timings)


def _planted(dance: GeneratedDance, plant: bool, timings: dict | None) -> GeneratedDance:
    if not plant:
        return dance
    lap = Laps(timings)
    dance = plant_dance(dance)
    lap("planting the feet")
    return dance


def plant_dance(dance: GeneratedDance) -> GeneratedDance:
    """The dance with its feet planted (:func:`.motion.foot_planting.plant_feet`): ``pose`` the
    planted poses (float32), ``feet`` the contacts and where the IK bones go; the rest as it was."""
    from dataclasses import replace

    from .motion.foot_planting import plant_feet

    feet = plant_feet(dance.pose, dance.fps)
    return replace(dance, pose=feet.pose.astype(np.float32), feet=feet)


def _checked_beat_accent(fps, variation, beat_accent):
    """``beat_accent`` checked (None stays None), after checking ``fps`` and ``variation``."""
    from .model.beat_accent import check_beat_accent

    if not (np.isfinite(variation) and variation >= 0.0):
        raise UserInputError(f"variation must be a number >= 0, got {variation}")
    if beat_accent is not None:
        try:
            beat_accent = check_beat_accent(beat_accent)
        except (TypeError, ValueError) as exc:
            raise UserInputError(str(exc)) from None
    if not (np.isfinite(fps) and 1.0 <= fps <= 1000.0):
        raise UserInputError(f"fps must be between 1 and 1000, got {fps}")
    return beat_accent


def _generate_dance(audio_path, *, beats, bpm, downbeat, model, fps, seed, variation, beat_accent, direction,
                    progress, timings, rendering=None):
    from .music import audio

    progress = progress or _no_progress
    lap = Laps(timings)
    beat_accent = _checked_beat_accent(fps, variation, beat_accent)
    progress(0.0, "loading the model")
    the_model = resolve_model(model)
    lap("model")
    progress(0.05, "reading the song")
    y, sr = audio.load_audio(audio_path)
    lap("audio load")
    return _dance_for_samples(y, sr, audio_path, beats=beats, bpm=bpm, downbeat=downbeat, model=the_model,
                              fps=fps, seed=seed, variation=variation, beat_accent=beat_accent,
                              direction=direction, progress=progress, lap=lap, timings=timings, rendering=rendering)


def dance_for_samples(y: np.ndarray, sr: int, *, beats=None, bpm: float | None = None,
                      downbeat: float | None = None, model=None, fps: float = 30.0, seed: int = 0,
                      variation: float = 0.0, beat_accent: float | None = None,
                      direction: Direction = Direction(), plant: bool = True, progress: Progress | None = None,
                      timings: dict | None = None) -> GeneratedDance:
    """:func:`generate_dance` for a song already in memory: ``y (n,)`` mono samples at ``sr``
    (``audio.SAMPLE_RATE``), e.g. a song whose music a probe replaced.  The same arguments otherwise;
    the samples are not checked for silence (a file is, by ``audio.load_audio``)."""
    from .music import audio

    if sr != audio.SAMPLE_RATE:
        raise UserInputError(f"samples must be at {audio.SAMPLE_RATE} Hz (audio.load_audio), got {sr}")
    beat_accent = _checked_beat_accent(fps, variation, beat_accent)
    with single_threaded_blas():
        dance = _dance_for_samples(np.asarray(y, dtype=np.float32), sr, "the song", beats=beats, bpm=bpm,
                                   downbeat=downbeat, model=resolve_model(model), fps=fps, seed=seed,
                                   variation=variation, beat_accent=beat_accent, direction=direction,
                                   progress=progress or _no_progress, lap=Laps(timings), timings=timings)
        return _planted(dance, plant, timings)


def _dance_for_samples(y, sr, name, *, beats, bpm, downbeat, model, fps, seed, variation, beat_accent,
                       direction, progress, lap, timings, rendering=None):
    from .model.generation import song_bars
    from .music import audio, bar_features
    from .music.beats import check_beats_overlap_song

    duration = len(y) / sr
    progress(0.2, "audio features")
    mel, chroma = audio.mel_and_chroma(y, sr)
    features = audio.compute_features(y, sr, mel_power=mel)
    lap("features")
    progress(0.35, "beats" if beats is None and bpm is None else "beat grid")
    try:
        grid, unsure = song_beats(y, sr, beats=beats, bpm=bpm, downbeat=downbeat, mel_power=mel)
    except AudioError as exc:
        if str(name) in str(exc):
            raise
        raise AudioError(f"{name}: {exc}") from None
    check_beats_overlap_song(grid, duration, source=grid.source or "the beats")
    audio.check_covers_two_bars(duration, grid, path=name)
    lap("beats")
    music = bar_features.bar_music(mel, chroma, grid, song_bars(grid, duration))
    lap("bar music")
    dance = model.generate(features, grid, duration, fps=fps, seed=seed, variation=variation,
                           beat_accent=beat_accent, bar_music=music, direction=direction, rendering=rendering,
                           progress=_sub(progress, 0.5, 1.0), timings=timings)
    dance.unsure_beats = unsure
    return dance


def _resample_to_vmd_frames(dance: GeneratedDance, pose=None) -> np.ndarray:
    """(F, 79) poses at VMD frames 0 .. floor(duration · 30): ``pose`` (default the dance's, at its
    frame times) itself at 30 fps, otherwise linearly interpolated (quaternions by normalised lerp)."""
    from .motion import quat
    from .motion.skeleton import POSE_ROTATION_BONES, pose_rotation_slice

    pose = np.asarray(dance.pose if pose is None else pose, dtype=float)
    if abs(dance.fps - VMD_FPS) < 1e-9:
        return pose
    n = int(np.floor(dance.duration * VMD_FPS + 1e-9)) + 1
    x = np.clip(np.arange(n) / VMD_FPS * dance.fps, 0.0, pose.shape[0] - 1.0)
    i = np.minimum(np.floor(x).astype(int), max(pose.shape[0] - 2, 0))
    j = np.minimum(i + 1, pose.shape[0] - 1)
    w = x - i
    out = (1 - w)[:, None] * pose[i] + w[:, None] * pose[j]
    for k in range(len(POSE_ROTATION_BONES)):
        cols = pose_rotation_slice(k)
        out[:, cols] = quat.nlerp(pose[i][:, cols], pose[j][:, cols], w)
    return out


def _ik_leg_poses(dance: GeneratedDance) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """At VMD frames: the poses whose FK an IK-legged VMD keys (the dance's, its leg bones' rotations
    those the planting's IK started from, where MMD's solve starts), the dance's poses (where the IK
    bones go) and the contacts (F, 4) (none for a dance not planted, or not at 30 fps)."""
    from .motion.foot_planting import LEG_BONES
    from .motion.skeleton import POSE_ROTATION_BONES, pose_rotation_slice

    pose = _resample_to_vmd_frames(dance)
    feet = dance.feet
    if feet is None:
        return pose, pose, np.zeros((pose.shape[0], 4), dtype=bool)
    start = _resample_to_vmd_frames(dance, feet.ik_start)
    keyed = pose.copy()
    for name in LEG_BONES:
        cols = pose_rotation_slice(POSE_ROTATION_BONES.index(name))
        keyed[:, cols] = start[:, cols]
    contacts = feet.contacts if abs(dance.fps - VMD_FPS) < 1e-9 else np.zeros((pose.shape[0], 4), dtype=bool)
    return keyed, pose, contacts


def dance_to_vmd(dance: GeneratedDance, *, model_name: str = "MachineDancing", every_frame: bool = False,
                 tolerance=None, ik_legs: bool = True):
    """A ``vmd.VmdMotion`` of the dance at 30 fps (frame 0 = the song's time 0).

    ``ik_legs`` (the default): the legs keyed as MMD dances key them, through the IK bones
    (:func:`.motion.dance_keys.reduce_ik_legs`: 足ＩＫ on the ankle, つま先ＩＫ on the toe, within
    ``dance_keys.IK_POSITION_TOLERANCE``; a planted dance's standing foot one held segment) with the
    legs' IK on, plus FK keys for センター (position) and the 19 pose bones (rotation); the leg bones'
    rotations are those the planting's IK started from (``feet.ik_start``), so that MMD's solve,
    starting there, finds the planted legs.  ``ik_legs`` False (``--fk-legs``): FK keys alone, and a property frame at 0 switching
    the leg and toe IK bones off.

    Keys are reduced (:func:`.motion.dance_keys.reduce_pose`: sparse bezier keys, preferring the
    song's beats and half-beats, within ``tolerance``, a :class:`.motion.keyreduce.Tolerance`; default
    1° and 0.02 units) unless ``every_frame``, which keys every frame with linear curves."""
    from .motion import dance_keys
    from .motion.skeleton import STANDARD
    from .motion.vmd import VmdMotion

    if ik_legs:
        pose, legs, contacts = _ik_leg_poses(dance)
    else:
        pose = _resample_to_vmd_frames(dance)
    if every_frame:
        tracks = dance_keys.every_frame_bone_tracks(pose)
        if ik_legs:
            tracks += dance_keys.every_frame_ik_tracks(legs)
    else:
        from .motion.keyreduce import preferred_frames

        reduced = dance_keys.reduce_pose(pose, fps=VMD_FPS, grid=dance.grid, tolerance=tolerance)
        tracks = dance_keys.reduced_bone_tracks(reduced, pose)
        if ik_legs:
            preferred = None if dance.grid is None else preferred_frames(dance.grid, legs.shape[0], VMD_FPS)
            tracks += dance_keys.reduce_ik_legs(legs, contacts, fps=VMD_FPS, preferred=preferred)
    ik_on = {chain.ik_bone: bool(ik_legs) for chain in STANDARD.ik_chains}
    return VmdMotion.from_bone_tracks(tracks, model_name=model_name, ik_enabled=ik_on)


def write_dance_vmd(dance: GeneratedDance, path, *, model_name: str = "MachineDancing", every_frame: bool = False,
                    tolerance=None, ik_legs: bool = True):
    """Write the dance as a VMD (see :func:`dance_to_vmd`), atomically; returns the VmdMotion written."""
    from .motion.vmd_file import write_vmd

    motion = dance_to_vmd(dance, model_name=model_name, every_frame=every_frame, tolerance=tolerance,
                          ik_legs=ik_legs)
    write_vmd(motion, path)
    return motion


def write_dance_npz(dance: GeneratedDance, path) -> None:
    """Write the dance's arrays (``pose (T,79)``, ``times (T,)``, ``fps``, ``bars (N,)``,
    ``vocab (N,)``, ``beat_times (B,)``, ``beat_positions (B,)``, ``pose_bones (20,)``) atomically."""
    from .fileio import savez_atomic
    from .motion.skeleton import POSE_BONES

    arrays = {"pose": np.asarray(dance.pose, dtype=np.float32), "times": np.asarray(dance.times, dtype=float),
              "fps": np.array(float(dance.fps)), "duration": np.array(float(dance.duration)),
              "bars": np.asarray(dance.bars, dtype=np.int64), "vocab": np.asarray(dance.vocab, dtype=np.int64),
              "beat_times": np.asarray(dance.grid.times, dtype=float),
              "beat_positions": np.asarray(dance.grid.positions, dtype=float),
              "pose_bones": np.array(POSE_BONES)}
    savez_atomic(path, arrays, compress=False)


def capture_dance(bvh_path, *, fps: float = VMD_FPS, joint_map=None) -> GeneratedDance:
    """A BVH motion capture on the standard skeleton (:mod:`.motion.bvh_retarget`), sampled at i / fps s
    from its first frame: a :class:`GeneratedDance` without beats (``grid`` None, no bars), which
    :func:`write_dance_vmd` writes as FK keys with IK off.

    Args:
        bvh_path: the .bvh file.
        fps: samples per second (1..1000; 30 = one per VMD frame).
        joint_map: a joint map file (TOML) for names the automatic matching does not know, or None.

    Raises:
        BvhFormatError: a malformed file; BoneMappingError: joints that do not map; UserInputError: bad fps.
    """
    from .motion.bvh_retarget import load_capture, sample_times

    if not (np.isfinite(fps) and 1.0 <= fps <= 1000.0):
        raise UserInputError(f"fps must be between 1 and 1000, got {fps:g}; e.g. --fps 30")
    capture = load_capture(bvh_path, joint_map)
    times = sample_times(capture, fps)
    pose = capture.poses_at(times).astype(np.float32)
    return GeneratedDance(pose=pose, times=times, fps=float(fps), grid=None, bars=np.zeros(0, dtype=np.int64),
                          vocab=np.zeros(0, dtype=np.int64), duration=float(capture.motion.duration))


# ----------------------------------------------------------------------------- training


def train(manifest_or_dir, *, n_vocab: int | None = None, n_music: int | None = None,
          seed: int | None = None, progress: Progress | None = None) -> tuple[Model, dict]:
    """Train a model from a training manifest (TOML) or a folder of dances.

    With a manifest every listed dance must be usable (any problem is an error
    naming it); with a folder, dances that cannot be used are skipped and listed
    in the summary (``skipped``), and it is an error if none is left.

    Args:
        manifest_or_dir: a manifest file or a folder (see :mod:`.manifest`).
        n_vocab, n_music: K and Kz; None takes the manifest's ``n_vocab`` / ``n_music``,
            else they are chosen by BIC.
        seed: clustering seed (same data + seed → same model); None takes the
            manifest's ``seed``, else 0.
        progress: ``progress(fraction, message)``.

    Returns:
        (model, summary): the summary is ``model.metadata["training"]``.

    Raises:
        TrainingDataError (and other UserInputError): nothing usable, bad manifest.
    """
    from . import manifest as manifest_mod
    from .model.windows import GRID_T

    progress = progress or _no_progress
    t0 = time.perf_counter()
    training_set = manifest_mod.load_training_set(manifest_or_dir)
    is_folder = Path(manifest_or_dir).is_dir()
    # the manifest's training settings, unless the caller gives them
    n_vocab = n_vocab if n_vocab is not None else training_set.n_vocab
    n_music = n_music if n_music is not None else training_set.n_music
    seed = seed if seed is not None else (training_set.seed if training_set.seed is not None else 0)
    if n_vocab is not None and n_vocab < 1:
        raise TrainingDataError(f"the number of vocabularies must be at least 1, got {n_vocab}")
    if n_music is not None and n_music < 1:
        raise TrainingDataError(f"the number of music clusters must be at least 1, got {n_music}")
    dances, skipped = [], []
    n = len(training_set.dances)
    for i, spec in enumerate(training_set.dances):
        sub = _sub(progress, 0.3 * i / n, 0.3 * (i + 1) / n)
        sub(0.0, f"reading {spec.name}")
        try:
            dances.append(prepare_dance(spec, progress=sub))
        except UserInputError as exc:
            if not is_folder:
                raise
            skipped.append({"name": spec.name, "reason": str(exc)})
    where = training_set.source
    if not dances:
        detail = f" ({skipped[0]['reason']})" if len(skipped) == 1 else \
            (f" ({len(skipped)} dances could not be used; first: {skipped[0]['reason']})" if skipped else "")
        raise TrainingDataError(f"{where}: no usable dance{detail}")
    total_windows = sum(d.pose_windows.shape[0] for d in dances)
    if n_vocab is not None and n_vocab > total_windows:
        raise TrainingDataError(f"{where}: {n_vocab} vocabularies asked for but only {total_windows} windows")
    music_windows = sum(0 if d.music_windows is None else d.music_windows.shape[0] for d in dances)
    if music_windows == 0:
        raise TrainingDataError(f"{where}: no dance is paired with a song; at least one dance needs its "
                                f"audio (same-named file in a folder, or audio = ... in a manifest)")
    if n_music is not None and n_music > music_windows:
        raise TrainingDataError(f"{where}: {n_music} music clusters asked for but only {music_windows} "
                                f"windows have music")
    extra = {"source": str(where), "preparation_seconds": round(time.perf_counter() - t0, 2)}
    if skipped:
        extra["skipped"] = skipped
    model = fit_model(dances, GRID_T, n_vocab=n_vocab, n_music=n_music, seed=seed,
                      progress=_sub(progress, 0.3, 1.0),
                      data_terms=training_set.terms or DATA_TERMS_UNKNOWN, extra_summary=extra)
    model.metadata["training"]["total_seconds"] = round(time.perf_counter() - t0, 2)
    return model, model.metadata["training"]


# ----------------------------------------------------------------------------- held-out figures

def prepare_training_set(manifest_or_dir, *, progress: Progress | None = None) -> list[TrainingDance]:
    """Every usable dance of a manifest or folder, prepared (see :func:`prepare_dance`)."""
    from . import manifest as manifest_mod

    progress = progress or _no_progress
    training_set = manifest_mod.load_training_set(manifest_or_dir)
    n = len(training_set.dances)
    out = []
    for i, spec in enumerate(training_set.dances):
        out.append(prepare_dance(spec, progress=_sub(progress, i / n, (i + 1) / n)))
    return out


def held_out_evaluation(dances: list[TrainingDance], *, folds: int = 5, n_vocab: int | None = None,
                        n_music: int | None = None, seed: int = 0, progress: Progress | None = None,
                        **fit_options) -> dict:
    """Cross-validated figures of the model on windows it was not trained on.

    Each dance's windows are cut into ``folds`` contiguous blocks; fold k trains
    on every dance without its block k (and without the one window either side
    of it, which overlaps the block by half a bar) and scores the block's windows.
    All log densities are in the fold model's standardised units, per grid sample
    and dimension (a window has S × 79 of them), averaged over held-out windows:

    - ``mixture``: log Σ_v P(v) p(D | v), the vocabularies as a mixture (P(v) the initial table);
    - ``independent_gaussian``: log N(z; 0, 1) per element, the standardisation alone;
    - for dances with music, on each held-out block: ``viterbi`` log p(D_n | v*_n) with
      v* the Viterbi path from the block's music, ``music_blind`` Σ_v P(v) log p(D_n | v)
      (a vocabulary drawn without listening), ``oracle`` max_v log p(D_n | v), and
      ``viterbi_rank`` the mean fraction of vocabularies the chosen one beats on the
      real window (1 = always the best, about 0.5 = chance).

    ``fit_options`` go to :func:`.model.fitting.fit_model` (e.g. ``music_normalisation``).
    """
    from .model import hmm
    from .model.standardization import align_pose_windows
    from .model.windows import GRID_T

    progress = progress or _no_progress
    s_d = GRID_T.size * 79
    acc = {k: [] for k in ("mixture", "independent_gaussian", "viterbi", "music_blind", "oracle", "viterbi_rank")}
    for k in range(folds):
        train_parts, held = [], []
        for d in dances:
            n = d.pose_windows.shape[0]
            edges = np.linspace(0, n, folds + 1).round().astype(int)
            lo, hi = edges[k], edges[k + 1]
            keep = np.ones(n, dtype=bool)
            keep[max(lo - 1, 0):min(hi + 1, n)] = False
            if hi > lo:
                held.append((d, np.arange(lo, hi)))
            if keep.any():
                train_parts.append(TrainingDance(d.name, d.bars[keep], d.pose_windows[keep],
                                                 None if d.music_windows is None else d.music_windows[keep],
                                                 dict(d.info)))
        model = fit_model(train_parts, GRID_T, n_vocab=n_vocab, n_music=n_music, seed=seed,
                          progress=_sub(progress, k / folds, (k + 0.9) / folds), **fit_options)
        log_prior = model.tables.log_initial
        for d, idx in held:
            z = model.pose_standardizer.transform(align_pose_windows(d.pose_windows[idx], model.quat_reference))
            ll = model.vocab.log_predictive(model.grid_t, z)                        # (n, K)
            mix = np.logaddexp.reduce(ll + log_prior, axis=1)
            acc["mixture"].extend(mix / s_d)
            acc["independent_gaussian"].extend((-0.5 * np.log(2 * np.pi) - 0.5 * z ** 2).mean(axis=(1, 2)))
            if d.music_windows is not None:
                path = model.choose_vocabularies(d.music_windows[idx])
                chosen = ll[np.arange(idx.size), path]
                acc["viterbi"].extend(chosen / s_d)
                acc["music_blind"].extend((ll @ np.exp(log_prior)) / s_d)
                acc["oracle"].extend(ll.max(axis=1) / s_d)
                if ll.shape[1] > 1:
                    acc["viterbi_rank"].extend(np.mean(ll < chosen[:, None], axis=1) * ll.shape[1] / (ll.shape[1] - 1))
        progress((k + 1) / folds, f"fold {k + 1}/{folds}")
    out = {f"{name}_per_element": float(np.mean(v)) for name, v in acc.items() if v and name != "viterbi_rank"}
    if acc["viterbi_rank"]:
        out["viterbi_rank"] = float(np.mean(acc["viterbi_rank"]))
    out["held_out_windows"] = len(acc["mixture"])
    out["held_out_music_windows"] = len(acc["viterbi"])
    out["folds"] = folds
    return out
