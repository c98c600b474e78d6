# SPDX-License-Identifier: GPL-3.0-or-later
"""The ``beats`` and ``evaluate-beats`` commands, run as a user would (subprocess): output, corrections
of detected grids and of beats files, and one-line errors with exit 2."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from machinedancing.core.music import beats, synth

soundfile = pytest.importorskip("soundfile")
ADDON = Path(__file__).resolve().parents[3] / "addon"


def run(*args, cwd, command="beats"):
    env = dict(os.environ, PYTHONPATH=str(ADDON))
    return subprocess.run([sys.executable, "-m", "machinedancing", command, *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


@pytest.fixture(scope="module")
def song(tmp_path_factory):
    folder = tmp_path_factory.mktemp("song")
    y, sr, grid = synth.synthesize_song(bpm=126.0, bars=8, sections=[0, 1, 2, 3], seed=1)
    path = folder / "song.wav"
    soundfile.write(path, y, sr)
    return path, grid


def test_detects_and_writes_a_beats_file(song, tmp_path):
    path, truth = song
    out = tmp_path / "song.beats.txt"
    proc = run(path, "-o", out, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "BPM" in proc.stdout and "8 bars" in proc.stdout
    grid = beats.read_beats_file(out)
    d = np.abs(grid.bar_starts()[:, None] - truth.bar_starts()[None, :]).min(axis=1)
    assert d.max() < 0.03 and grid.num_bars >= 7


def test_bpm_and_downbeat_to_stdout(song, tmp_path):
    path, _ = song
    proc = run(path, "--bpm", "126", "--downbeat", "0.5", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    grid = beats.parse_beats_text(proc.stdout)
    assert grid.tempo_bpm() == pytest.approx(126.0, rel=1e-4)
    assert grid.time_to_position(0.5) == pytest.approx(round(float(grid.time_to_position(0.5))), abs=1e-3)
    assert "126.00 BPM" in proc.stderr


def test_bpm_alone_tracks_at_that_tempo(song, tmp_path):
    path, truth = song
    proc = run(path, "--bpm", "126", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "tracked at 126 BPM" in proc.stderr
    grid = beats.parse_beats_text(proc.stdout)
    assert grid.tempo_bpm() == pytest.approx(126.0, rel=0.01)
    d = np.abs(grid.bar_starts()[:, None] - truth.bar_starts()[None, :]).min(axis=1)
    assert d.max() < 0.03


@pytest.mark.parametrize("make,args,needle", [
    (lambda d: d / "missing.wav", [], "no such audio file"),
    (lambda d: (d / "text.mp3").write_text("hello " * 100) and d / "text.mp3", [], "cannot be read as audio"),
    (lambda d: soundfile.write(d / "quiet.wav", np.zeros(22050 * 6, np.float32), 22050) or d / "quiet.wav",
     [], "silent"),
    (lambda d: soundfile.write(d / "short.wav", synth.synthesize_song(bpm=120.0, bars=4, sections=[1])[0][:60000],
                               22050) or d / "short.wav", [], ("two bars", "short.wav: ")),
    (lambda d: soundfile.write(d / "short2.wav", synth.synthesize_song(bpm=120.0, bars=4, sections=[1])[0][:60000],
                               22050) or d / "short2.wav", ["--bpm", "120", "--downbeat", "0.5"], "two bars"),
    (lambda d: d / "x.wav", ["--downbeat", "1.0"], "--downbeat needs --bpm"),
    (lambda d: d / "x.wav", ["--bpm", "-3", "--downbeat", "1.0"], "not a usable tempo"),
    (lambda d: d / "x.wav", ["--bpm", "999"], ("not a usable tempo", "20–400")),    # generate refuses it too
    (lambda d: d / "x.wav", ["--bpm", "401", "--downbeat", "1.0"], ("not a usable tempo", "20–400")),
    (lambda d: (d / "b.beats.txt").write_text("0.5 bar\n1\n1.5\n2\n2.5 bar\n3\n3.5\n4\n4.5 bar\n")
     and d / "b.beats.txt", ["--bpm", "120"], "apply to a song, not to a beats file"),
    (lambda d: (d / "c.beats.txt").write_text("0.5 bar\n1\n1.5\n2\n2.5 bar\n3\n3.5\n4\n4.5 bar\n")
     and d / "c.beats.txt", ["--from", "2"], "--from needs --shift-beats or --shift-bars"),
    (lambda d: (d / "e.beats.txt").write_text("0.5 bar\n1\n1.5\n2\n2.5 bar\n3\n3.5\n4\n4.5 bar\n")
     and d / "e.beats.txt", ["--shift-beats", "1"], ("--shift-beats 1", "half a beat", "--shift-bars")),
    (lambda d: (d / "d.beats.txt").write_text("0.5 bar\n1\n1.5\n2\n2.5 bar\n3\n3.5\n4\n4.5 bar\n")
     and d / "d.beats.txt", ["--halve"], "cannot halve"),
    (lambda d: d / "none.beats.txt", ["--double"], "no such beats file"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, make, args, needle):
    path = make(tmp_path)
    out = tmp_path / "out.beats.txt"
    proc = run(path, "-o", out, *args, cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    needles = (needle,) if isinstance(needle, str) else needle
    assert len(lines) == 1 and all(n in lines[0] for n in needles) and "Traceback" not in proc.stderr
    assert not out.exists()


def test_halve_a_detected_grid(song, tmp_path):
    path, truth = song
    plain, halved = tmp_path / "plain.txt", tmp_path / "halved.txt"
    assert run(path, "-o", plain, cwd=tmp_path).returncode == 0
    proc = run(path, "--halve", "-o", halved, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "tempo halved" in proc.stdout and "tempo halved" in halved.read_text().splitlines()[0]
    a, b = beats.read_beats_file(plain), beats.read_beats_file(halved)
    assert b.tempo_bpm() == pytest.approx(a.tempo_bpm() / 2, rel=1e-3)
    np.testing.assert_allclose(b.times, a.times[np.abs(2 * a.positions - np.round(2 * a.positions)) < 1e-6])


def test_correct_a_beats_file_in_place(tmp_path):
    path = tmp_path / "song.beats.txt"
    grid = beats.BeatGrid.from_bpm(100.0, 0.6, 12.0)
    beats.write_beats_file(path, grid)
    proc = run(path, "--double", "--shift-bars", "1", "-o", path, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "read from" in proc.stdout and "tempo doubled, bar starts 1 beat(s) later" in proc.stdout
    edited = beats.read_beats_file(path)
    assert edited.tempo_bpm() == pytest.approx(200.0, rel=1e-3)
    np.testing.assert_allclose(edited.times[::2], grid.times, atol=1e-4)
    assert edited.bar_starts()[0] == pytest.approx(0.6 + 0.3, abs=1e-4)        # a (new, 0.3 s) beat later
    proc = run(path, "--shift-bars", "-1", "--from", "5", cwd=tmp_path)          # to stdout, file unchanged
    assert proc.returncode == 0 and "from 5 s" in proc.stderr
    partly = beats.parse_beats_text(proc.stdout)
    before5 = edited.bar_starts()[edited.bar_starts() < 5 - 0.3]
    np.testing.assert_allclose(partly.bar_starts()[:len(before5)], before5, atol=1e-4)
    assert beats.read_beats_file(path).num_beats == edited.num_beats


def test_half_a_beat_later_on_a_beats_file_and_back(tmp_path):
    path = tmp_path / "song.beats.txt"
    grid = beats.BeatGrid.from_bpm(120.0, 0.5, 12.0)
    beats.write_beats_file(path, grid)
    proc = run(path, "--shift-beats", "0.5", "--from", "4.4", "-o", path, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "beats half a beat later from 4.4 s" in proc.stdout
    later = beats.read_beats_file(path)
    moved = grid.times >= 4.4
    np.testing.assert_allclose(later.times, np.where(moved, grid.times + 0.25, grid.times), atol=1e-4)
    np.testing.assert_array_equal(later.is_bar_start(), grid.is_bar_start())      # the bars move with the beats
    proc = run(path, "--shift-beats", "-0.5", "--from", "4.6", "-o", path, cwd=tmp_path)
    assert proc.returncode == 0 and "beats half a beat earlier from 4.6 s" in proc.stdout
    back = beats.read_beats_file(path)
    np.testing.assert_allclose(back.times, grid.times, atol=1e-4)
    np.testing.assert_allclose(back.positions, grid.positions)


def test_beats_reports_the_stretch_of_low_confidence(tmp_path):
    """A rock song whose drums stop for 12 bars: the chugs alone sound alike on and off the beat there. The
    beats stay on the beat (the grid holds), and the stretch is reported where the user should listen."""
    y, sr, truth = synth.synthesize_rock_song(bpm=140.0, bars=40, parts=synth.RockParts(hats=0.5), seed=2,
                                              without_drums=(16, 28))
    song = tmp_path / "rock.wav"
    soundfile.write(song, y, sr)
    out = tmp_path / "rock.beats.txt"
    proc = run(song, "-o", out, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lo, hi = truth.bar_starts()[16], truth.bar_starts()[28]              # 27.9 s .. 48.5 s
    said = proc.stdout.split("low confidence", 1)[1]
    spans = [tuple(float(x) for x in part.split(" s")[0].split("–")) for part in said.split(" at ", 1)[1].split(", ")
             if "–" in part]
    assert spans and all(lo <= a and b <= hi for a, b in spans)           # only inside the drumless stretch
    assert sum(b - a for a, b in spans) > 0.5 * (hi - lo)                  # and most of it
    text = out.read_text()
    unsure = [float(line.split()[0]) for line in text.splitlines() if line and line[0].isdigit() and "unsure" in line]
    assert unsure and lo <= min(unsure) and max(unsure) <= hi
    assert "low confidence" in text.splitlines()[1]
    grid = beats.read_beats_file(out)                                      # the comments do not get in the way
    d = np.abs(grid.times[:, None] - truth.times[None, :]).min(axis=1)
    assert d.max() < 0.03                                                  # every beat on the beat, there too


def reference_folder(folder, song, names):
    """``folder`` holding the wav ``song`` (path, truth) as NAME.wav with NAME.beats.txt, for each of ``names``."""
    path, truth = song
    folder.mkdir()
    for name in names:
        (folder / f"{name}.wav").write_bytes(path.read_bytes())
        beats.write_beats_file(folder / f"{name}.beats.txt", truth)
    return folder


def test_evaluate_beats_prints_the_table(song, tmp_path):
    folder = reference_folder(tmp_path / "refs", song, ["synth", "again"])   # two songs: a leave-one-out refit
    (folder / "lonely.wav").write_bytes(song[0].read_bytes())       # no reference: not evaluated
    proc = run(folder, "--no-peer", "--no-stress", "-q", cwd=tmp_path, command="evaluate-beats")
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("| song |")]
    assert len(lines) == 2 and "librosa" not in proc.stdout            # the scores and the confidence
    assert "leave-one-out: best" in lines[0] and "Leave-one-out fits on the other songs (without again: backbeat" \
        in proc.stdout
    assert "Synthesised stress songs" not in proc.stdout
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    row = next(ln for ln in proc.stdout.splitlines() if ln.startswith("| synth |"))
    cells = dict(zip(header, [c.strip() for c in row.strip("|").split("|")]))
    # an 8-bar song: no beat before 5 s is scored, the rest all on the reference
    assert cells["reference BPM"] == "126.0" and cells["ours: BPM (level)"].endswith("(chart)")
    assert float(cells["beat F"]) >= 0.95 and float(cells["downbeat F"]) >= 0.9 and cells["off run"] == "0"
    assert float(cells["leave-one-out: best"].strip("*")) >= 0.95
    assert "lonely" not in proc.stdout


def test_evaluate_beats_scores_the_stress_songs(song, tmp_path):
    folder = reference_folder(tmp_path / "one", song, ["synth"])
    proc = run(folder, "--no-peer", "-q", cwd=tmp_path, command="evaluate-beats")
    assert proc.returncode == 0, proc.stderr
    assert "leave-one-out" not in proc.stdout                          # one song: nothing to leave out
    table = proc.stdout.split("Synthesised stress songs", 1)[1]
    rows = {ln.split("|")[1].strip(): [c.strip() for c in ln.strip("|").split("|")]
            for ln in table.splitlines() if ln.startswith("| ") and not ln.startswith("| song")}
    assert set(synth.STRESS_SONGS) <= set(rows)
    for name in synth.STRESS_SONGS:
        assert float(rows[name][3]) >= 0.95 and int(rows[name][7]) <= 4, name     # beat F, off run


def test_evaluate_beats_on_a_folder_without_references(tmp_path):
    proc = run(tmp_path, cwd=tmp_path, command="evaluate-beats")
    assert proc.returncode == 2
    assert "no song" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_beats_and_generate_need_no_librosa(song, tmp_path):
    """The extension zips ship no librosa (nor numba): the CLI's audio path runs with them blocked."""
    path, truth = song
    block = ("import runpy, sys; sys.modules.update(librosa=None, numba=None, sklearn=None); "
             "sys.argv = ['machinedancing'] + sys.argv[1:]; runpy.run_module('machinedancing', run_name='__main__')")
    env = dict(os.environ, PYTHONPATH=str(ADDON))
    out = tmp_path / "b.txt"
    proc = subprocess.run([sys.executable, "-c", block, "beats", str(path), "-o", str(out)],
                          capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert np.abs(beats.read_beats_file(out).bar_starts()[:, None] - truth.bar_starts()[None, :]).min(axis=1).max() < 0.03
    vmd = tmp_path / "d.vmd"
    proc = subprocess.run([sys.executable, "-c", block, "generate", str(path), "-o", str(vmd)],
                          capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert vmd.stat().st_size > 1000
