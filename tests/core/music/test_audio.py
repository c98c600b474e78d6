# SPDX-License-Identifier: GPL-3.0-or-later
"""Audio loading (formats, bad input) and the MFCC + ΔMFCC feature frames."""
import os
import subprocess
import sys

import numpy as np
import pytest

from machinedancing.core.music import audio, synth
from machinedancing.core.music.beats import BeatGrid
from machinedancing.core.errors import AudioError

soundfile = pytest.importorskip("soundfile")


@pytest.fixture(scope="module")
def song():
    y, sr, grid = synth.synthesize_song(bpm=128.0, bars=4, sections=[0, 1, 2, 3], seed=3)
    return y, sr, grid


@pytest.mark.parametrize("ext,fmt", [(".wav", "WAV"), (".flac", "FLAC"), (".ogg", "OGG"), (".mp3", "MP3")])
def test_load_formats_as_mono_22050(tmp_path, song, ext, fmt):
    y, sr, _ = song
    stereo = np.stack([y, 0.5 * y], axis=1)
    path = tmp_path / f"song{ext}"
    soundfile.write(path, stereo, sr, format=fmt)
    loaded, rate = audio.load_audio(path)
    assert rate == 22050 and loaded.dtype == np.float32 and loaded.ndim == 1
    assert abs(len(loaded) - len(y)) < 4096  # mp3 may pad a frame or two
    # mono is the mean of the channels: 0.75 y (lossy codecs only roughly)
    if fmt in ("WAV", "FLAC"):
        np.testing.assert_allclose(loaded, 0.75 * y, atol=1e-4)


def test_load_resamples_to_22050(tmp_path):
    sr = 44100
    t = np.arange(3 * sr) / sr
    path = tmp_path / "tone.wav"
    soundfile.write(path, (0.5 * np.sin(2 * np.pi * 440.0 * t)).astype(np.float32), sr)
    y, rate = audio.load_audio(path)
    assert rate == 22050 and len(y) == 3 * 22050
    spectrum = np.abs(np.fft.rfft(y))
    assert np.argmax(spectrum) * 22050 / len(y) == pytest.approx(440.0, abs=1.0)
    assert np.abs(y[1000:-1000]).max() == pytest.approx(0.5, abs=0.01)


def test_missing_empty_and_non_audio_files(tmp_path):
    with pytest.raises(AudioError, match="no such audio file"):
        audio.load_audio(tmp_path / "nothing.wav")
    empty = tmp_path / "empty.mp3"
    empty.write_bytes(b"")
    with pytest.raises(AudioError, match="empty"):
        audio.load_audio(empty)
    text = tmp_path / "notes.wav"
    text.write_text("this is not a wave file\n" * 20)
    with pytest.raises(AudioError, match="cannot be read as audio") as info:
        audio.load_audio(text)
    assert str(text) in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(AudioError, match="is not a file"):
        audio.load_audio(tmp_path)


def test_non_audio_file_without_an_audio_suffix_fails_quietly(tmp_path, capfd):
    """libsndfile fails, librosa's audioread fallback fails too: one error, no warnings or decoder notes."""
    blob = tmp_path / "noise.bin"
    blob.write_bytes(np.random.default_rng(1).bytes(10000))
    capfd.readouterr()
    with pytest.raises(AudioError, match="not an audio file") as info:
        audio.load_audio(blob)
    assert str(blob) in str(info.value) and "\n" not in str(info.value)
    out, err = capfd.readouterr()
    assert err == "" and out == ""


def test_without_librosa_an_unknown_container_is_one_clear_error(tmp_path, monkeypatch):
    """The add-on ships no librosa: outside Blender an unusual container is refused with what to do."""
    monkeypatch.setitem(sys.modules, "librosa", None)           # import librosa -> ImportError
    monkeypatch.setitem(sys.modules, "aud", None)               # and no Blender
    blob = tmp_path / "song.m4a"
    blob.write_bytes(np.random.default_rng(2).bytes(5000))
    with pytest.raises(AudioError, match="convert it to wav, flac, ogg or mp3"):
        audio.load_audio(blob)


def test_truncated_wav_is_an_error_or_short_not_a_crash(tmp_path, song):
    y, sr, _ = song
    path = tmp_path / "cut.wav"
    soundfile.write(path, y, sr)
    data = path.read_bytes()
    path.write_bytes(data[:60])  # header only, no samples
    with pytest.raises(AudioError):
        audio.load_audio(path)


def test_silent_audio_is_rejected(tmp_path):
    path = tmp_path / "silence.wav"
    soundfile.write(path, np.zeros(22050 * 5, np.float32), 22050)
    with pytest.raises(AudioError, match="silent") as info:
        audio.load_audio(path)
    assert "-inf dBFS" in str(info.value)
    y, sr = audio.load_audio(path, require_sound=False)
    assert len(y) == 22050 * 5


def test_check_covers_two_bars():
    grid = BeatGrid.from_bpm(120.0, 0.0, 30.0)  # bars of 2 s
    audio.check_covers_two_bars(4.0, grid)
    with pytest.raises(AudioError, match="shorter than two bars"):
        audio.check_covers_two_bars(3.9, grid)
    late = BeatGrid.from_bpm(120.0, 1.0, 30.0)  # bar lines at 1, 3, 5 s
    with pytest.raises(AudioError, match="one bar is 2.00 s"):
        audio.check_covers_two_bars(4.5, late)


def test_features_shape_times_and_delta(song):
    y, sr, _ = song
    f = audio.compute_features(y, sr)
    n = 1 + len(y) // 512
    assert f.values.shape == (n, 32) and f.values.dtype == np.float32
    np.testing.assert_allclose(f.times, np.arange(n) * 512 / sr)
    assert f.frame_period == pytest.approx(512 / sr)
    np.testing.assert_allclose(f.values[1:, 16:], f.values[1:, :16] - f.values[:-1, :16], atol=1e-4)
    np.testing.assert_array_equal(f.values[0, 16:], 0.0)


def test_mfcc_matches_librosa(song):
    audio.ensure_numba_cache()
    librosa = pytest.importorskip("librosa")
    y, sr, _ = song
    ours = audio.compute_features(y, sr).values[:, :16]
    theirs = librosa.feature.mfcc(y=y, sr=sr, n_mfcc=16).T
    assert ours.shape == theirs.shape
    np.testing.assert_allclose(ours, theirs, atol=1e-3 * np.abs(theirs).max())
    fb = librosa.filters.mel(sr=sr, n_fft=2048, n_mels=128)
    np.testing.assert_allclose(audio.mel_filterbank(sr), fb, atol=1e-6 * fb.max())


def test_ensure_numba_cache_sets_only_when_unset(tmp_path):
    code = ("import os, sys; sys.path.insert(0, sys.argv[1]);"
            "from machinedancing.core.music import audio;"
            "p = audio.ensure_numba_cache(sys.argv[2]); print(os.environ['NUMBA_CACHE_DIR'], p)")
    addon = os.path.join(os.path.dirname(audio.__file__), "..", "..", "..")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    out = subprocess.run([sys.executable, "-c", code, addon, str(tmp_path / "c")], env=env,
                         capture_output=True, text=True, check=True).stdout.split()
    assert out == [str(tmp_path / "c")] * 2 and (tmp_path / "c").is_dir()
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "given")
    out = subprocess.run([sys.executable, "-c", code, addon, str(tmp_path / "c2")], env=env,
                         capture_output=True, text=True, check=True).stdout.split()
    assert out == [str(tmp_path / "given")] * 2


def test_load_shared_song(shared_mmd):
    y, sr = audio.load_audio(shared_mmd / "wavefile_short.mp3")
    assert sr == 22050 and 89.0 < len(y) / sr < 91.0
    f = audio.compute_features(y, sr)
    assert np.isfinite(f.values).all()


def test_a_song_longer_than_twenty_minutes_is_refused_in_one_line(tmp_path):
    """45 minutes of white noise were danced (1,109 bars, 31 s, 1.7 GB); memory grows with the length."""
    path = tmp_path / "mix.wav"
    rate = 1000                                                  # a small file of 21 minutes
    soundfile.write(path, np.random.default_rng(0).uniform(-0.5, 0.5, 21 * 60 * rate).astype(np.float32), rate)
    with pytest.raises(AudioError, match=r"mix\.wav: the song is 21\.0 minutes long; MachineDancing dances songs "
                                         r"of up to 20 minutes") as info:
        audio.load_audio(path)
    assert "\n" not in str(info.value)
