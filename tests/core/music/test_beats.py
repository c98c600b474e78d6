# SPDX-License-Identifier: GPL-3.0-or-later
"""BeatGrid mapping and validation, beats files, and beat + bar tracking."""

import numpy as np
import pytest

from machinedancing.core.music import audio, beat_evidence, beats, synth
from machinedancing.core.music.beats import BeatGrid
from machinedancing.core.errors import AudioError, BeatGridError, UserInputError


def changing_tempo_grid():
    """Bars of 2.0, 1.6, 2.4 and 1.2 s, beats evenly spaced within each bar."""
    bar_lengths = [2.0, 1.6, 2.4, 1.2]
    starts = np.concatenate([[0.3], 0.3 + np.cumsum(bar_lengths)])
    times = [s + k * L / 4 for s, L in zip(starts[:-1], bar_lengths) for k in range(4)] + [starts[-1]]
    flags = np.zeros(len(times), dtype=bool)
    flags[::4] = True
    return BeatGrid.from_beats(np.array(times), flags), starts


def test_from_beats_positions_and_piecewise_linear_mapping():
    grid, starts = changing_tempo_grid()
    np.testing.assert_allclose(grid.positions, np.arange(17) / 4)
    np.testing.assert_allclose(grid.bar_starts(), starts)
    assert grid.num_bars == 4
    # halfway through bar 2 (2.4 s long, starting at starts[2])
    assert grid.time_to_position(starts[2] + 1.2) == pytest.approx(2.5)
    p = np.linspace(-1.0, 5.0, 97)
    np.testing.assert_allclose(grid.time_to_position(grid.position_to_time(p)), p, atol=1e-12)
    # extrapolation continues the edge tempo: before the first beat bar 0's tempo (2.0 s / bar)
    assert grid.position_to_time(-0.5) == pytest.approx(0.3 - 1.0)
    assert grid.position_to_time(4.5) == pytest.approx(starts[-1] + 0.6)


def test_from_beats_uneven_bars_and_leading_beats():
    times = np.arange(12) * 0.5
    flags = np.zeros(12, dtype=bool)
    flags[[2, 5, 9]] = True  # bars of 3 beats and 4 beats; 2 pickup beats; 3 beats after the last start
    grid = BeatGrid.from_beats(times, flags)
    np.testing.assert_allclose(grid.positions[:2], [-2 / 3, -1 / 3])
    np.testing.assert_allclose(grid.positions[2:5], [0, 1 / 3, 2 / 3])
    np.testing.assert_allclose(grid.positions[5:9], [1, 1.25, 1.5, 1.75])
    np.testing.assert_allclose(grid.positions[9:], [2, 2.25, 2.5])
    np.testing.assert_array_equal(grid.is_bar_start(), flags)
    # bar-start indices work like the mask
    np.testing.assert_allclose(BeatGrid.from_beats(times, [2, 5, 9]).positions, grid.positions)


def test_from_bpm():
    grid = BeatGrid.from_bpm(120.0, 1.25, 10.0)
    assert grid.tempo_bpm() == pytest.approx(120.0)
    assert grid.time_to_position(1.25) == pytest.approx(0.0)
    assert grid.time_to_position(3.25) == pytest.approx(1.0)
    assert grid.times[0] <= 0.0 + 1e-9 and grid.times[-1] >= 10.0 - 1e-9
    assert grid.positions[0] == pytest.approx(-0.75)  # the beats at 0.25 .. 1.25 s lead in


@pytest.mark.parametrize("times,positions,needle", [
    ([0.0, 1.0, 2.0], [0.0, 0.5, 1.0], "at least two bars"),
    ([0.0, 2.0, 1.0, 3.0], [0.0, 1.0, 2.0, 3.0], "must increase"),
    ([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 1.0, 3.0], "positions must increase"),
    ([0.0, np.nan, 2.0, 3.0], [0.0, 1.0, 2.0, 3.0], "finite"),
    ([0.0], [0.0], "at least two bars"),
    ([0.0, 1e-7, 2e-7, 3e-7], [0.0, 1.0, 2.0, 3.0], "at least 0.2 s"),    # would span millions of bars
])
def test_invalid_grids_raise(times, positions, needle):
    with pytest.raises(BeatGridError, match=needle):
        BeatGrid(times, positions)


def test_from_bpm_rejects_bad_tempo_and_short_span():
    with pytest.raises(BeatGridError, match="positive"):
        BeatGrid.from_bpm(0.0, 0.0, 10.0)
    with pytest.raises(BeatGridError, match="two bars"):
        BeatGrid.from_bpm(120.0, 0.0, 3.0)  # 1.5 bars


def test_check_bpm_takes_the_one_range_of_generate_and_the_beats_command():
    from machinedancing.core import pipeline

    lo, hi = beats.BPM_RANGE
    assert (lo, hi) == (20.0, 400.0)
    assert beats.check_bpm(lo) == lo and beats.check_bpm(hi) == hi and beats.check_bpm(np.float32(128)) == 128.0
    for bad in (19.99, 400.5, 999.0, -3.0, 0.0, float("nan"), float("inf"), "fast", None):
        with pytest.raises(BeatGridError, match="not a usable tempo.*20–400") as err:
            beats.check_bpm(bad)
        assert "\n" not in str(err.value)
    y = np.zeros(22050 * 3, dtype=np.float32)
    with pytest.raises(BeatGridError, match="20–400"):                 # generate's check is the same one
        pipeline.song_beat_grid(y, 22050, bpm=999.0, downbeat=0.0)


def test_beats_file_round_trip(tmp_path):
    grid, _ = changing_tempo_grid()
    path = tmp_path / "song.beats.txt"
    beats.write_beats_file(path, grid, header="test grid")
    text = path.read_text()
    assert text.startswith("# test grid")
    assert text.count(" bar\n") == 5
    back = beats.read_beats_file(path)
    np.testing.assert_allclose(back.times, grid.times, atol=1e-4)
    np.testing.assert_allclose(back.positions, grid.positions)


def test_beats_file_comments_blank_lines_and_case(tmp_path):
    path = tmp_path / "b.txt"
    path.write_text("# my beats\n\n0.5 BAR  # first bar\n1.0\n1.5\n2.0\n2.5 bar\n3\n3.5\n4\n4.5 bar\n")
    grid = beats.read_beats_file(path)
    np.testing.assert_allclose(grid.positions, np.arange(9) / 4)
    assert grid.num_bars == 2


@pytest.mark.parametrize("content,needle", [
    ("0.5 bar\n1.0\nhello\n", "line 3: cannot read 'hello'"),
    ("0.5 bar\n1.0 beat\n", "line 2: cannot read"),
    ("0.5 bar\n1.0\n0.9\n", "line 3: time 0.9 s does not come after"),
    ("0.5 bar\n1.0\n1.0\n", "line 3"),
    ("0.5 bar\n1.0\n1.5\n2.0\n2.5 bar\n", "two bars"),
    ("0.5\n1.0\n1.5\n2.0\n", "no beat is marked 'bar'"),
    ("", "no beat is marked 'bar'"),
    ("0.5 bar\nnan\n", "line 2"),
])
def test_bad_beats_files_name_the_file_and_line(tmp_path, content, needle):
    path = tmp_path / "bad.txt"
    path.write_text(content)
    with pytest.raises(BeatGridError) as info:
        beats.read_beats_file(path)
    message = str(info.value)
    assert str(path) in message and needle in message
    assert "\n" not in message


def test_missing_and_binary_beats_files(tmp_path):
    with pytest.raises(BeatGridError, match="no such beats file"):
        beats.read_beats_file(tmp_path / "nope.txt")
    binary = tmp_path / "bin.txt"
    binary.write_bytes(b"\xff\xfe\x00\x81" * 10)
    with pytest.raises(BeatGridError, match="not a text file"):
        beats.read_beats_file(binary)
    assert issubclass(BeatGridError, UserInputError)


def nearest_errors(found, truth):
    d = np.asarray(found)[:, None] - np.asarray(truth)[None, :]
    return d[np.arange(len(found)), np.abs(d).argmin(axis=1)]


@pytest.mark.parametrize("bpm,seed", [(136.0, 0), (97.0, 1), (172.0, 2), (121.5, 3)])
def test_detect_beats_recovers_synthetic_grid(bpm, seed):
    rng = np.random.default_rng(seed)
    y, sr, truth = synth.synthesize_song(bpm=bpm, bars=16, sections=rng.integers(0, 5, 16), seed=seed)
    tracking = beats.track_beats(y, sr)
    grid = tracking.grid
    assert tracking.tempo_bpm == pytest.approx(bpm, rel=0.01)
    assert len(grid.times) >= len(truth.times) - 4  # edge beats may be trimmed
    errors = nearest_errors(grid.times, truth.times)
    assert np.abs(errors).max() < 0.030
    # bar phase: every detected bar start is a true bar start
    bar_errors = nearest_errors(grid.bar_starts(), truth.bar_starts())
    assert np.abs(bar_errors).max() < 0.030
    # and its number of bars is consistent: detected positions map onto true ones up to an integer shift
    shift = truth.time_to_position(grid.times) - grid.positions
    assert np.ptp(shift) < 0.05 and abs(shift[0] - round(shift[0])) < 0.05


def test_bar_phase_follows_the_accent():
    """Shifting the song by one beat moves the detected bar starts with it."""
    y, sr, truth = synth.synthesize_song(bpm=128.0, bars=12, sections=[0, 1, 2, 3], seed=4)
    beat = 60.0 / 128.0
    pad = np.zeros(int(round(beat * sr)), dtype=np.float32)
    shifted = np.concatenate([pad, y])
    for signal, offset in ((y, 0.0), (shifted, len(pad) / sr)):
        grid = beats.detect_beats(signal, sr)
        errors = nearest_errors(grid.bar_starts(), truth.bar_starts() + offset)
        assert np.abs(errors).max() < 0.030


def test_detect_beats_on_noise_free_silence_raises():
    y = np.zeros(22050 * 10, dtype=np.float32)
    with pytest.raises(AudioError, match="no beat"):
        beats.detect_beats(y, 22050)


def test_too_short_audio_for_two_bars_raises():
    y, sr, _ = synth.synthesize_song(bpm=120.0, bars=4, sections=[0], seed=0, lead_in=0.1, tail=0.1)
    with pytest.raises(AudioError, match="two bars"):
        beats.detect_beats(y[:int(3.1 * sr)], sr)  # 1.5 bars


def test_at_least_as_close_to_the_true_beats_as_librosa_on_a_synthetic_song():
    audio.ensure_numba_cache()
    librosa = pytest.importorskip("librosa")
    y, sr, truth = synth.synthesize_song(bpm=140.0, bars=16, sections=[1, 3, 0, 4], seed=7)
    ours = beats.track_beats(y, sr)
    onset = librosa.onset.onset_strength(y=y, sr=sr)
    _, frames = librosa.beat.beat_track(onset_envelope=onset, sr=sr)
    theirs = librosa.frames_to_time(frames, sr=sr)
    ours_err = np.abs(nearest_errors(ours.beat_times, truth.times))
    theirs_err = np.abs(nearest_errors(theirs, truth.times))
    assert len(ours.beat_times) >= len(truth.times) - 2
    assert ours_err.max() < 0.025 and np.median(ours_err) <= np.median(theirs_err) + 0.002


def test_onset_envelope_matches_librosa_up_to_one_frame():
    audio.ensure_numba_cache()
    librosa = pytest.importorskip("librosa")
    y, sr, _ = synth.synthesize_song(bpm=110.0, bars=4, sections=[2], seed=1)
    mel_db = audio.power_to_db(audio.mel_power_spectrogram(y, sr))
    ours = beat_evidence.onset_envelope_from_mel(mel_db, align_librosa=True)
    theirs = librosa.onset.onset_strength(y=y, sr=sr)
    np.testing.assert_allclose(ours, theirs, atol=1e-3 * theirs.max())
    early = beat_evidence.onset_envelope_from_mel(mel_db)
    np.testing.assert_allclose(early[:-1], ours[1:], atol=1e-9)


def test_detect_beats_on_shared_song_agrees_with_librosa(shared_mmd):
    audio.ensure_numba_cache()
    librosa = pytest.importorskip("librosa")
    y, sr = audio.load_audio(shared_mmd / "wavefile_short.mp3")
    mel = audio.mel_power_spectrogram(y, sr)
    tracking = beats.track_beats(y, sr, mel_power=mel)
    assert 134.0 < tracking.grid.tempo_bpm() < 137.0
    onset = librosa.onset.onset_strength(y=y, sr=sr)
    _, frames = librosa.beat.beat_track(onset_envelope=onset, sr=sr)
    theirs = librosa.frames_to_time(frames, sr=sr)
    errors = nearest_errors(theirs, tracking.beat_times) - 512 / sr
    assert np.mean(np.abs(errors) < 0.035) > 0.95


# ---- issue 23: no writer makes a file its reader refuses; beats must overlap the song

def test_a_beats_file_over_the_readers_limit_is_not_written(tmp_path, monkeypatch):
    grid = BeatGrid.from_bpm(120.0, 0.5, duration=600.0)
    path = tmp_path / "song.beats.txt"
    path.write_text("old\n")
    size = len(beats.format_beats_text(grid).encode())
    monkeypatch.setattr(beats, "_MAX_BEATS_FILE_BYTES", size - 1)    # `beats --double` of a huge grid
    with pytest.raises(BeatGridError, match=r"song\.beats\.txt: 1201 beats would make a 0 MB beats file, over"):
        beats.write_beats_file(path, grid)
    assert path.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["song.beats.txt"]
    monkeypatch.setattr(beats, "_MAX_BEATS_FILE_BYTES", size)
    beats.write_beats_file(path, grid)
    assert beats.read_beats_file(path).num_beats == grid.num_beats


@pytest.mark.parametrize("start", [60.0, -100.0, 1e12])
def test_beats_that_do_not_overlap_the_song_are_refused(start):
    grid = BeatGrid.from_beats(start + 0.5 * np.arange(60), np.arange(60) % 4 == 0, source="song.beats.txt")
    with pytest.raises(BeatGridError, match=r"song\.beats\.txt: the beats run from .* outside the song \(it plays "
                                            r"from 0 to 30\.0 s\)") as info:
        beats.check_beats_overlap_song(grid, 30.0, source=grid.source)
    assert "\n" not in str(info.value)
    beats.check_beats_overlap_song(grid.shifted(-start - 10.0), 30.0)           # beats from -10 s: overlap


def test_fifty_bad_beats_files_are_refused_in_one_line_or_read(tmp_path):
    """Mutated beats files (flipped bytes, odd numbers, lines repeated or dropped): a BeatGridError or a grid."""
    good = beats.format_beats_text(BeatGrid.from_bpm(126.0, 0.5, duration=30.0))
    lines = good.splitlines()
    rng = np.random.default_rng(23)
    odd = ["nan", "inf", "-1e308", "1e308", "²", "0x10", "", "bar", "1 bar bar", "\x00", "1e-320", "é"]
    outcomes = {"refused": 0, "read": 0}
    for k in range(50):
        mutated = list(lines)
        kind = k % 4
        if kind == 0:
            data = bytearray(good.encode())
            for i in rng.integers(0, len(data), 4):
                data[int(i)] ^= int(rng.integers(1, 256))
            text = bytes(data)
        else:
            i = int(rng.integers(1, len(mutated)))
            if kind == 1:
                mutated[i] = str(rng.choice(odd)) + (" bar" if rng.random() < 0.3 else "")
            elif kind == 2:
                mutated.insert(i, mutated[i]) if rng.random() < 0.5 else mutated.pop(i)
            else:
                mutated = [f"{float(ln.split()[0]) * 1e6:.4f}" + (" bar" if "bar" in ln else "")
                           for ln in mutated if ln and not ln.startswith("#")]
            text = "\n".join(mutated).encode()
        path = tmp_path / f"bad{k}.beats.txt"
        path.write_bytes(text)
        try:
            grid = beats.read_beats_file(path)
            beats.check_beats_overlap_song(grid, 30.0, source=str(path))
        except BeatGridError as exc:
            assert "\n" not in str(exc) and str(path) in str(exc)
            outcomes["refused"] += 1
        else:
            outcomes["read"] += 1
    assert outcomes["refused"] >= 25 and outcomes["read"] >= 5, outcomes
