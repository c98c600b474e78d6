# SPDX-License-Identifier: GPL-3.0-or-later
"""End to end on a synthetic choreography with known structure, through real files.

Four motifs (distinct smooth 79-d pose patterns, tests/core/choreography.py),
each danced to its own synthetic timbre with timing jitter up to ±1/16 bar and
±20 % amplitude, in random arrangements: two dances
with songs (VMD + wav + beats file, the song starting at a VMD frame offset)
and one without audio (BPM + downbeat frame).  Training through the manifest
must recover the vocabulary (ARI ≥ 0.9), every vocabulary's mean must keep
≥ 80 % of its motif's energy, and generating for a new arrangement of the
timbres must pick the matching motif in ≥ 90 % of bars.
"""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from machinedancing.core.music import audio, beats
from machinedancing.core import pipeline
from machinedancing.core.motion import vmd_file
from machinedancing.core.model import windows

import choreography

ROOT = Path(__file__).resolve().parents[2]
OFFSET = 45.0          # VMD frame at which each training song's time 0 plays


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("choreo")
    fns = choreography.motif_functions()
    truth = {}
    entries = []
    for i, (bpm, n_bars, seed) in enumerate(choreography.TRAINING_SONGS):
        arr = choreography.arrangement(n_bars, seed)
        y, sr, grid = choreography.song(arr, bpm, seed)
        choreography.write_song_wav(d / f"song{i}.wav", y, sr)
        choreography.write_beats(d / f"song{i}.beats.txt", grid)
        n_frames = int(OFFSET + len(y) / sr * 30) + 1
        choreography.write_dance_vmd(d / f"dance{i}.vmd", fns, arr, grid, offset_frames=OFFSET, num_frames=n_frames)
        truth[f"dance{i}"] = (arr, grid.shifted(OFFSET / 30.0))
        entries.append(f'[[dance]]\nname = "dance{i}"\nvmd = "dance{i}.vmd"\naudio = "song{i}.wav"\n'
                       f'audio_offset_frames = {OFFSET}\nbeats_file = "song{i}.beats.txt"\n')
    # a dance without audio: 100 BPM, bar 0 at frame 20
    arr = choreography.arrangement(16, 9)
    bpm, downbeat = 100.0, 20.0
    grid = beats.BeatGrid.from_bpm(bpm, downbeat / 30.0, 16 * 4 * 60 / bpm + downbeat / 30.0)
    choreography.write_dance_vmd(d / "silent_dance.vmd", fns, arr, grid, offset_frames=0.0,
                                 num_frames=int(downbeat + 16 * 4 * 60 / bpm * 30) + 1)
    truth["silent_dance"] = (arr, grid)
    entries.append(f'[[dance]]\nname = "silent_dance"\nvmd = "silent_dance.vmd"\nbpm = {bpm}\n'
                   f'downbeat_frame = {downbeat}\n')
    (d / "manifest.toml").write_text('terms = "synthetic"\n' + "\n".join(entries), encoding="utf-8")
    # a new song: a new arrangement of the timbres at a new tempo
    new = choreography.arrangement(24, 123)
    y, sr, grid = choreography.song(new, 131.0, 123)
    choreography.write_song_wav(d / "new.wav", y, sr)
    return d, truth, new


@pytest.fixture(scope="module")
def trained(data):
    d, truth, _ = data
    model, summary = pipeline.train(d / "manifest.toml", n_vocab=4, n_music=4, seed=0)
    labels = dict(zip(model.training_labels.names, model.training_labels.vocab))
    true = {}
    for dance in summary["dances"]:
        arr, _ = truth[dance["name"]]
        true[dance["name"]] = arr[np.arange(dance["first_bar"], dance["last_bar"] + 1)]
    return model, summary, labels, true


def test_training_recovers_the_vocabulary(trained):
    model, summary, labels, true = trained
    got = np.concatenate([labels[n] for n in true])
    want = np.concatenate([true[n] for n in true])
    assert got.size == want.size >= 60
    assert adjusted_rand_score(want, got) >= 0.9
    assert [d["name"] for d in summary["dances"]] == ["dance0", "dance1", "silent_dance"]
    assert summary["dances"][2]["music_windows"] == 0


def test_every_vocabulary_keeps_the_energy_of_its_motif(trained):
    """The posterior-mean window of each vocabulary moves as much as the motif it learnt,
    on the part of the window its own bar plays alone (beats 1-2)."""
    from machinedancing.core.model.energy import window_energy
    from machinedancing.core.model.standardization import align_pose_windows

    model, summary, labels, true = trained
    mapping = choreography.vocab_to_motif(np.concatenate([labels[n] for n in true]),
                                          np.concatenate([true[n] for n in true]))
    fns = choreography.motif_functions()
    solo = (model.grid_t >= 0.0) & (model.grid_t < 0.5)
    assert set(mapping.values()) == set(range(choreography.N_MOTIFS))
    for v, motif in mapping.items():
        mean = model.vocab.posteriors(model.grid_t)[v].mean(model.grid_t[solo])
        truth = model.pose_standardizer.transform(align_pose_windows(fns[motif](model.grid_t[solo]),
                                                                     model.quat_reference))
        assert window_energy(mean) >= 0.8 * window_energy(truth), (v, motif)


def test_dances_without_audio_add_transitions_but_no_music_counts(trained):
    model, summary, labels, true = trained
    music_windows = sum(d["music_windows"] for d in summary["dances"])
    assert model.counts.cooccurrence.sum() == music_windows
    assert model.counts.occurrence.sum() == summary["windows"]
    assert model.counts.transition.sum() == summary["windows"] - len(summary["dances"])


def test_generation_for_a_new_arrangement_picks_the_matching_motifs(trained, data):
    model, summary, labels, true = trained
    d, _, new = data
    mapping = choreography.vocab_to_motif(np.concatenate([labels[n] for n in true]),
                                          np.concatenate([true[n] for n in true]))
    dance = pipeline.generate_dance(d / "new.wav", model=model, plant=False)       # beats detected; the model's poses
    inside = (dance.bars >= 0) & (dance.bars < new.size)
    assert inside.sum() == new.size
    chosen = np.array([mapping[int(v)] for v in dance.vocab[inside]])
    assert np.mean(chosen == new[dance.bars[inside]]) >= 0.9
    # the motion is the chosen motif's: on beats 1-2 of each bar the pose is close to the motif's
    fns = choreography.motif_functions()
    err_right, err_other = [], []
    for bar, motif in zip(dance.bars[inside], new[dance.bars[inside]]):
        p = dance.grid.time_to_position(dance.times)
        sel = (p >= bar + 0.05) & (p < bar + 0.45)
        ref = [fns[m](p[sel] - bar)[:, :3] for m in range(4)]
        errs = [np.abs(dance.pose[sel, :3] - r).mean() for r in ref]
        err_right.append(errs[motif])
        err_other.append(min(e for m, e in enumerate(errs) if m != motif))
    assert np.median(err_right) < 0.25 * np.median(err_other)


def test_same_seed_same_dance_other_seed_other_dance(trained, data):
    model = trained[0]
    d = data[0]
    a = pipeline.generate_dance(d / "new.wav", model=model, seed=1, variation=0.8)
    b = pipeline.generate_dance(d / "new.wav", model=model, seed=1, variation=0.8)
    c = pipeline.generate_dance(d / "new.wav", model=model, seed=2, variation=0.8)
    np.testing.assert_array_equal(a.pose, b.pose)
    assert np.abs(a.pose - c.pose).max() > 0.05


def test_cli_trains_and_generates_end_to_end(data, tmp_path):
    d, truth, new = data
    env = dict(os.environ, PYTHONPATH=str(ROOT / "addon"))
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))

    def run(*args):
        return subprocess.run([sys.executable, "-m", "machinedancing", *map(str, args)], capture_output=True,
                              text=True, env=env, timeout=900)
    proc = run("train", d / "manifest.toml", "-o", tmp_path / "m.npz", "--vocab", "4", "--music", "4")
    assert proc.returncode == 0, proc.stderr
    assert "100%" in proc.stderr and "4 dance vocabularies" in proc.stdout
    proc = run("generate", d / "new.wav", "-m", tmp_path / "m.npz", "-o", tmp_path / "new.vmd", "-q")
    assert proc.returncode == 0, proc.stderr
    motion = vmd_file.read_vmd(tmp_path / "new.vmd")
    y, sr = audio.load_audio(d / "new.wav")
    arm = motion.bone_tracks()["左腕"]          # reduced keys spanning the song, frame 0 to its end
    assert arm.frames[0] == 0 and arm.frames[-1] == int(np.floor(len(y) / sr * 30))
    assert len(arm) < 0.3 * (arm.frames[-1] + 1)


def test_training_from_a_folder_of_dances_and_same_named_songs(tmp_path):
    """A folder: each VMD with a song of the same stem (offset 0, beats detected), one without (grid
    estimated from the motion); the vocabulary is recovered all the same."""
    fns = choreography.motif_functions()
    truth = {}
    for i, (bpm, n_bars, seed) in enumerate(choreography.TRAINING_SONGS):
        arr = choreography.arrangement(n_bars, seed)
        y, sr, grid = choreography.song(arr, bpm, seed)
        choreography.write_song_wav(tmp_path / f"dance{i}.wav", y, sr)
        choreography.write_dance_vmd(tmp_path / f"dance{i}.vmd", fns, arr, grid, offset_frames=0.0,
                                     num_frames=int(len(y) / sr * 30) + 1)
        truth[f"dance{i}"] = arr
    arr = choreography.arrangement(12, 4)
    grid = beats.BeatGrid.from_bpm(120.0, 0.4, 12 * 2.0 + 0.4)
    choreography.write_dance_vmd(tmp_path / "zz_no_song.vmd", fns, arr, grid, offset_frames=0.0,
                                 num_frames=int((12 * 2.0 + 0.4) * 30) + 1)
    model, summary = pipeline.train(tmp_path, n_vocab=4, n_music=4)
    assert [d["grid"] for d in summary["dances"]] == ["detected from audio"] * 2 + ["estimated from motion"]
    assert summary["dances"][2]["music_windows"] == 0 and summary["dances"][2]["windows"] > 0
    labels = dict(zip(model.training_labels.names, model.training_labels.vocab))
    paired = [d for d in summary["dances"] if d["name"] in truth]
    got = np.concatenate([labels[d["name"]] for d in paired])
    want = np.concatenate([truth[d["name"]][d["first_bar"]:d["last_bar"] + 1] for d in paired])
    assert adjusted_rand_score(want, got) >= 0.9
    assert model.data_terms.startswith("The terms of the training data were not recorded")
