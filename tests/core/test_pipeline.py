# SPDX-License-Identifier: GPL-3.0-or-later
"""pipeline: generating from audio files (beats given, from a file, BPM + downbeat, detected),
writing VMD / npz, and its bad input."""
from pathlib import Path

import numpy as np
import pytest

from machinedancing.core.music import beats
from machinedancing.core import pipeline
from machinedancing.core.model import training_data
from machinedancing.core.motion import quat, vmd, vmd_file
from machinedancing.core.errors import AudioError, BeatGridError, ModelFileError, UserInputError
from machinedancing.core.motion.skeleton import POSE_BONES, POSE_ROTATION_BONES, STANDARD, pose_rotation_slice

import choreography

ROT = [pose_rotation_slice(k) for k in range(len(POSE_ROTATION_BONES))]
BARS = 14
BPM = 133.0


@pytest.fixture(scope="module")
def trained():
    return choreography.trained()


@pytest.fixture(scope="module")
def song_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("song")
    arr = choreography.arrangement(BARS, seed=77)
    y, sr, grid = choreography.song(arr, BPM, seed=77)
    choreography.write_song_wav(d / "song.wav", y, sr)
    choreography.write_beats(d / "song.beats.txt", grid)
    return d, arr, grid, len(y) / sr


def matching(model, truth, dance, arr):
    mapping = choreography.vocab_to_motif(np.concatenate(model.training_labels.vocab), truth)
    inside = (dance.bars >= 0) & (dance.bars < arr.size)
    return np.mean(np.array([mapping[int(v)] for v in dance.vocab[inside]]) == arr[dance.bars[inside]])


@pytest.mark.parametrize("how", ["grid", "file", "bpm", "detected"])
def test_generate_dance_from_a_song_file(trained, song_files, how):
    model, truth, _ = trained
    d, arr, grid, duration = song_files
    kwargs = {"grid": dict(beats=grid), "file": dict(beats=d / "song.beats.txt"),
              "bpm": dict(bpm=BPM, downbeat=float(grid.times[0])), "detected": {}}[how]
    progress = []
    dance = pipeline.generate_dance(d / "song.wav", model=model, progress=lambda f, m="": progress.append(f),
                                    **kwargs)
    assert matching(model, truth, dance, arr) >= 0.9
    assert abs(dance.grid.tempo_bpm() - BPM) < 0.5
    bar0 = dance.grid.position_to_time(0.0) if how != "bpm" else dance.grid.position_to_time(
        np.round(dance.grid.time_to_position(grid.times[0])))
    assert abs(bar0 - grid.times[0]) < 0.03                # bar phase right
    assert dance.pose.shape == (int(np.floor(duration * 30)) + 1, 79)
    assert progress[0] == 0.0 and progress[-1] == 1.0 and np.all(np.diff(progress) >= 0)


def test_vmd_output_plays_the_dance(trained, song_files, tmp_path):
    model = trained[0]
    d, arr, grid, duration = song_files
    dance = pipeline.generate_dance(d / "song.wav", model=model, beats=grid, variation=0.3, seed=2)
    out = tmp_path / "dance.vmd"
    pipeline.write_dance_vmd(dance, out, every_frame=True, ik_legs=False)         # generate --fk-legs
    motion = vmd_file.read_vmd(out)
    tracks = motion.bone_tracks()
    assert set(tracks) == set(POSE_BONES)
    T = dance.pose.shape[0]
    for name, track in tracks.items():
        np.testing.assert_array_equal(track.frames, np.arange(T))
    np.testing.assert_allclose(tracks["センター"].locations, dance.pose[:, :3], atol=1e-5)
    np.testing.assert_allclose(tracks["センター"].rotations, np.tile([0, 0, 0, 1.0], (T, 1)))
    for k, name in enumerate(POSE_ROTATION_BONES):
        np.testing.assert_allclose(tracks[name].rotations, dance.pose[:, ROT[k]], atol=1e-6)
        np.testing.assert_array_equal(tracks[name].locations, 0.0)
    # IK switched off from frame 0 for every IK bone of the standard rig
    for chain in STANDARD.ik_chains:
        assert not motion.ik_enabled(chain.ik_bone, np.array([0.0, T - 1.0])).any()
    assert motion.properties[0].frame == 0


def test_vmd_of_a_dance_at_another_frame_rate_is_resampled_to_30_fps(trained, song_files):
    model = trained[0]
    d, arr, grid, duration = song_files
    at24 = pipeline.generate_dance(d / "song.wav", model=model, beats=grid, fps=24.0, plant=False)
    at30 = pipeline.generate_dance(d / "song.wav", model=model, beats=grid, fps=30.0, plant=False)
    motion = pipeline.dance_to_vmd(at24, every_frame=True)
    tracks = motion.bone_tracks()
    assert len(tracks["センター"]) == at30.pose.shape[0]
    # at times shared by both rates (every 1/6 s) the poses agree
    shared30 = np.arange(0, at30.pose.shape[0], 5)
    np.testing.assert_allclose(tracks["センター"].locations[shared30], at30.pose[shared30, :3], atol=1e-4)
    q = tracks["左腕"].rotations[shared30]
    np.testing.assert_allclose(np.abs(np.sum(q * at30.pose[shared30][:, ROT[6]], axis=1)), 1.0, atol=1e-5)


def test_reduced_vmd_plays_the_dance_within_tolerance_with_keys_on_beats(trained, song_files, tmp_path):
    from machinedancing.core.motion import bake, keyreduce

    model = trained[0]
    d, arr, grid, duration = song_files
    dance = pipeline.generate_dance(d / "song.wav", model=model, beats=grid, variation=0.3, seed=2)
    out = tmp_path / "dance.vmd"
    pipeline.write_dance_vmd(dance, out, ik_legs=False)                           # generate --fk-legs
    motion = vmd_file.read_vmd(out)
    T = dance.pose.shape[0]
    tracks = motion.bone_tracks()
    assert set(tracks) == set(POSE_BONES)
    assert np.mean([len(t) for t in tracks.values()]) < 6 * duration            # at most 6 keys/bone/s
    # what MMD plays: the project's own reader and bake, IK off
    played = np.asarray(bake.bake_motion(motion, frames=np.arange(T, dtype=float)).pose, dtype=float)
    assert np.linalg.norm(played[:, :3] - dance.pose[:, :3], axis=-1).max() <= 0.02 + 1e-5
    for k in range(len(POSE_ROTATION_BONES)):
        assert np.degrees(quat.angle_between(played[:, ROT[k]], dance.pose[:, ROT[k]])).max() <= 1.0 + 1e-3
    preferred = keyreduce.preferred_frames(grid, T, 30.0)
    inner = np.concatenate([t.frames[(t.frames > 0) & (t.frames < T - 1)] for t in tracks.values()])
    assert np.mean(preferred[inner]) > 2 * np.mean(preferred)                   # keys prefer beats
    for chain in STANDARD.ik_chains:
        assert not motion.ik_enabled(chain.ik_bone, np.array([0.0, T - 1.0])).any()


def test_npz_output(trained, song_files, tmp_path):
    model = trained[0]
    d, arr, grid, duration = song_files
    dance = pipeline.generate_dance(d / "song.wav", model=model, beats=grid)
    pipeline.write_dance_npz(dance, tmp_path / "dance.npz")
    with np.load(tmp_path / "dance.npz", allow_pickle=False) as npz:
        np.testing.assert_array_equal(npz["pose"], dance.pose)
        np.testing.assert_array_equal(npz["vocab"], dance.vocab)
        np.testing.assert_array_equal(npz["beat_times"], grid.times)
        assert tuple(npz["pose_bones"]) == POSE_BONES
        assert float(npz["fps"]) == 30.0


def test_resolve_model_accepts_a_model_a_path_or_the_bundled_one(trained, tmp_path):
    model = trained[0]
    assert pipeline.resolve_model(model) is model
    model.save(tmp_path / "m.npz")
    loaded = pipeline.resolve_model(tmp_path / "m.npz")
    assert loaded.n_vocab == model.n_vocab
    assert pipeline.resolve_model(str(tmp_path / "m.npz")) is loaded      # cached
    with pytest.raises(ModelFileError):
        pipeline.resolve_model(tmp_path / "absent.npz")
    if pipeline.BUNDLED_MODEL.is_file():
        assert pipeline.resolve_model(None).n_vocab >= 1


def test_bad_beats_arguments(song_files):
    d, arr, grid, duration = song_files
    y = np.zeros(22050 * 3, dtype=np.float32)
    with pytest.raises(BeatGridError, match="both"):
        pipeline.song_beat_grid(y, 22050, bpm=120.0)
    with pytest.raises(BeatGridError, match="not both"):
        pipeline.song_beat_grid(y, 22050, beats=d / "song.beats.txt", bpm=120.0, downbeat=0.0)
    with pytest.raises(BeatGridError, match="20–400"):
        pipeline.song_beat_grid(y, 22050, bpm=4000.0, downbeat=0.0)


def _write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize("case", ["silent", "short", "not audio", "few bars", "not increasing", "garbage",
                                  "variation"])
def test_bad_input_raises_a_clear_user_error(trained, song_files, tmp_path, case):
    model = trained[0]
    d, arr, grid, duration = song_files
    song = d / "song.wav"
    kwargs = {}
    if case == "silent":
        song = tmp_path / "silent.wav"
        choreography.write_song_wav(song, np.zeros(22050 * 10, dtype=np.float32), 22050)
        expected = AudioError
    elif case == "short":
        song = tmp_path / "short.wav"
        y, sr, _ = choreography.song([0, 1, 2], 120.0, seed=1)
        choreography.write_song_wav(song, y[: int(1.5 * sr)], sr)
        kwargs = dict(bpm=120.0, downbeat=0.5)
        expected = AudioError
    elif case == "not audio":
        song = _write(tmp_path / "notes.wav", "these are not samples\n" * 100)
        expected = AudioError
    elif case == "few bars":
        kwargs = dict(beats=_write(tmp_path / "b.txt", "0.5 bar\n0.95\n1.4\n1.85\n2.3 bar\n"))
        expected = BeatGridError
    elif case == "not increasing":
        kwargs = dict(beats=_write(tmp_path / "b.txt", "0.5 bar\n0.9\n0.8\n1.2\n"))
        expected = BeatGridError
    elif case == "garbage":
        kwargs = dict(beats=_write(tmp_path / "b.txt", "0.5 bar\nhello world\n"))
        expected = BeatGridError
    else:
        kwargs = dict(variation=-1.0)
        expected = UserInputError
    with pytest.raises(expected) as err:
        pipeline.generate_dance(song, model=model, **kwargs)
    assert "\n" not in str(err.value) and len(str(err.value)) > 20


def test_a_dance_with_a_stray_key_hours_later_is_refused_before_allocating(tmp_path):
    """One key at frame 4e9 made the motion beat analysis allocate 30 GiB (MemoryError traceback)."""
    from machinedancing.core.errors import TrainingDataError

    tracks = [vmd.BoneTrack.linear("センター", [0, 30, 4_000_000_000]),
              vmd.BoneTrack.linear("左腕", [0, 300])]
    vmd_file.write_vmd(vmd.VmdMotion.from_bone_tracks(tracks), tmp_path / "stray.vmd")
    manifest = _write(tmp_path / "m.toml", '[[dance]]\nvmd = "stray.vmd"\nbpm = 120.0\ndownbeat_frame = 0.0\n')
    with pytest.raises(TrainingDataError, match="start_frame / end_frame") as err:
        pipeline.train(manifest)
    assert "stray.vmd" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(TrainingDataError, match="more than the 108000 frames"):   # a folder: the motion's grid
        pipeline.train(tmp_path)


def test_a_dance_with_more_window_samples_than_one_bake_trains(tmp_path, monkeypatch):
    """Windows × 48 samples may exceed bake.MAX_SAMPLES (a long dance at a fast tempo): the windows
    are baked all the same, as one bake would give them."""
    from machinedancing.core.motion import bake
    from machinedancing.core import manifest

    frames = np.arange(0, 600, 5)
    spin = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians(frames * 9.0))
    tracks = [vmd.BoneTrack.linear("上半身", frames, None, spin),
              vmd.BoneTrack.linear("センター", frames, np.c_[np.sin(frames / 20.0), np.zeros((frames.size, 2))])]
    vmd_file.write_vmd(vmd.VmdMotion.from_bone_tracks(tracks), tmp_path / "long.vmd")
    spec = manifest.load_training_set(_write(tmp_path / "m.toml", '[[dance]]\nvmd = "long.vmd"\nbpm = 150.0\n'
                                                                  'downbeat_frame = 0.0\n')).dances[0]
    whole = training_data.prepare_dance(spec)
    assert whole.pose_windows.shape[0] * whole.pose_windows.shape[1] > 400
    monkeypatch.setattr(bake, "MAX_SAMPLES", 400)
    monkeypatch.setattr(bake, "_CHUNK", 128)
    parts = training_data.prepare_dance(spec)
    np.testing.assert_array_equal(parts.bars, whole.bars)
    np.testing.assert_allclose(parts.pose_windows, whole.pose_windows, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- the real pair

def test_wavefile_pair_trains_and_generates_end_to_end(shared_mmd, tmp_path):
    """WAVEFILE (dance + song) alone: train, save, load, generate for an excerpt of the song, VMD out."""
    import tomllib

    import soundfile

    from machinedancing.core.music import audio as audio_mod
    from machinedancing.core.motion import bake

    project = tomllib.loads((Path(__file__).resolve().parents[2] / "training" / "manifest.toml").read_text("utf-8"))
    wave = next(d for d in project["dance"] if d.get("name") == "wavefile")
    lines = [f'data_dir = "{shared_mmd.as_posix()}"', "[[dance]]", 'name = "wavefile"',
             f'vmd = "{wave["vmd"]}"', f'audio = "{wave["audio"]}"',
             f'audio_offset_frames = {float(wave.get("audio_offset_frames", 0.0))}']
    if "beats_file" in wave:
        lines.append(f'beats_file = "{(Path(__file__).resolve().parents[2] / "training" / wave["beats_file"]).as_posix()}"')
    (tmp_path / "m.toml").write_text("\n".join(lines) + "\n", encoding="utf-8")
    model, summary = pipeline.train(tmp_path / "m.toml", seed=0)
    assert summary["windows"] >= 40 and summary["music_windows"] == summary["windows"]
    assert model.n_vocab >= 2 and model.n_music >= 1
    model.save(tmp_path / "wave.npz")
    # generate for the song's first 40 s (a new file; beats detected)
    y, sr = audio_mod.load_audio(shared_mmd / wave["audio"])
    soundfile.write(str(tmp_path / "excerpt.wav"), y[: 40 * sr], sr)
    dance = pipeline.generate_dance(tmp_path / "excerpt.wav", model=tmp_path / "wave.npz")
    assert 125 < dance.grid.tempo_bpm() < 145
    assert dance.pose.shape == (40 * 30 + 1, 79) and np.all(np.isfinite(dance.pose))
    assert len(set(dance.vocab.tolist())) >= 2
    for cols in ROT:
        np.testing.assert_allclose(np.linalg.norm(dance.pose[:, cols], axis=1), 1.0, atol=1e-5)
    pipeline.write_dance_vmd(dance, tmp_path / "excerpt.vmd")
    assert len(vmd_file.read_vmd(tmp_path / "excerpt.vmd").bone_tracks()) == 24      # the legs through IK
    # as smooth as the real dance: largest frame-to-frame rotation no larger than in the training VMD
    real = bake.bake_motion(vmd_file.read_vmd(shared_mmd / wave["vmd"]), frames=np.arange(300, 1500)).pose
    step = lambda p: np.max([quat.angle_between(p[1:, c], p[:-1, c]) for c in ROT], axis=0)
    assert np.percentile(step(dance.pose.astype(float)), 99) <= np.percentile(step(real.astype(float)), 99) * 1.5
