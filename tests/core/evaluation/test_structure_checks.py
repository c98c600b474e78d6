# SPDX-License-Identifier: GPL-3.0-or-later
"""structure_checks: the report's structure section on synthetic songs, a model, the baselines and a real dance."""
import json

import numpy as np
import pytest

from machinedancing.core.evaluation import folds as eval_folds, structure_checks as sc
from machinedancing.core.evaluation.song_checks import SongCase
from machinedancing.core.model import windows
from machinedancing.core.music import audio

import choreography

SONGS = (("verse", 124.0, 16, 11), ("chorus", 132.0, 12, 12))


def _eval_dance(name, arr, grid, y, *, audio_name=None):
    """A synthetic dance of the motifs ``arr`` (one per bar) on ``grid``, with its song's feature windows."""
    fns = choreography.motif_functions()
    duration = len(y) / audio.SAMPLE_RATE
    bars = windows.full_window_bars(grid, 0.0, duration)
    wt = windows.window_times(grid, bars)

    def pose_at(t):
        return choreography.dance_poses(fns, arr, grid, np.asarray(t, dtype=float))
    return eval_folds.EvalDance(name=name, grid=grid, bars=bars, pose_at=pose_at,
                                pose_windows=pose_at(wt.reshape(-1)).reshape(wt.shape + (-1,)),
                                music_windows=windows.feature_windows(audio.compute_features(y), grid, bars),
                                info={"audio": audio_name} if audio_name else {}, span=(0.0, duration))


@pytest.fixture(scope="module")
def structure(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("songs")
    model = choreography.trained()[0]
    cases, dances = [], []
    for name, bpm, n_bars, seed in SONGS:
        arr = choreography.arrangement(n_bars, seed)
        y, sr, grid = choreography.song(arr, bpm, seed)
        choreography.write_song_wav(tmp / f"{name}.wav", y, sr)
        choreography.write_beats(tmp / f"{name}.beats.txt", grid)
        cases.append(SongCase(name, tmp / f"{name}.wav", tmp / f"{name}.beats.txt"))
        y, _ = audio.load_audio(tmp / f"{name}.wav")
        # the verse's own dance is a training dance with its song: it is the real dance there
        dances.append(_eval_dance(f"{name} dance", arr, grid, y, audio_name=f"{name}.wav" if name == "verse" else None))
    return sc.structure_checks(cases, model, dances=dances)


def test_every_method_is_measured_on_every_song(structure):
    assert structure["songs"] == ["verse", "chorus"]
    rows = {(r["song"], r["method"]): r for r in structure["rows"]}
    assert set(rows) == {(s, m) for s in ("verse", "chorus") for m in ("model", "cut_and_paste", "retrieval")} \
        | {("verse", "real")}
    for r in rows.values():
        assert r["bars"] >= 10
        assert 0.0 <= r["repeat_auc"] <= 1.0 and 0.0 <= r["strongest_repeat_percentile"] <= 100.0
        assert -1.0 <= r["loudness_speed_spearman"] <= 1.0
    assert np.isfinite(rows[("verse", "model")]["emission_advantage"])
    assert "emission_advantage" not in rows[("verse", "retrieval")]
    assert rows[("verse", "real")]["dance"] == "verse dance"
    for key in ("model", "cut_and_paste", "retrieval"):
        twins = np.asarray(structure["across"][key]["twins"])
        assert twins.shape == (2, 2) and np.all(np.isnan(np.diag(twins)))
        assert np.all((twins[~np.eye(2, dtype=bool)] >= 0) & (twins[~np.eye(2, dtype=bool)] <= 1))
    # random cut-and-paste draws anew for every song: its two dances are not one draw twice
    assert np.asarray(structure["across"]["cut_and_paste"]["pairs"])[0, 1] < 0.5
    assert set(structure["replaced"]) == {"model", "retrieval"}         # cut-and-paste does not listen
    for per_song in structure["replaced"].values():
        assert set(per_song) == {"verse", "chorus"}
        for res in per_song.values():
            assert set(res) == {"reversed", "bars shuffled", "another song", "constant"}
    json.dumps(structure)                                                # results.json can hold it


def test_the_section_and_the_targets(structure):
    text = "\n".join(sc.markdown_section(structure))
    assert text.startswith("## Structure: does the music direct the dance?")
    assert "| verse | real dance (verse dance) |" in text and "| chorus | music retrieval |" in text
    assert "| random cut-and-paste |" in text and "| chorus | model | " in text
    targets = sc.structure_targets(structure)
    assert [t["target"].split(":")[0] for t in targets] == [
        "repeats danced alike", "different songs, different dances",
        f"constant music changes at least {sc.MIN_CONSTANT_CHANGE:.0%} of the bars' vocabularies",
        "the music counts"]
    assert all(isinstance(t["holds"], bool) for t in targets)
    # the targets follow the figures
    fake = {"rows": [{"song": "x", "method": "model", "repeat_auc": 0.8, "strongest_repeat_percentile": 4.0,
                      "emission_advantage": 1.0, "transition_advantage": 0.5}],
            "across": {"model": {"twins": [[np.nan, 0.1], [0.3, np.nan]]}},
            "replaced": {"model": {"x": {"constant": {"pairs_kept": 0.2, "bars_changed": 0.7}}}}}
    assert [t["holds"] for t in sc.structure_targets(fake)] == [True, False, True, True]
