# SPDX-License-Identifier: GPL-3.0-or-later
"""song_checks: the whole-song measures on known inputs, and one song end to end."""
import numpy as np
import pytest

from machinedancing.core.music import beats
from machinedancing.core.evaluation import song_checks

import choreography


def test_half_beat_shift_follows_each_beats_own_period():
    b = np.array([0.0, 0.5, 1.0, 1.6, 2.2])
    assert song_checks.half_beat_shifted(b).tolist() == pytest.approx([0.25, 0.75, 1.3, 1.9, 2.5])


def test_song_cases_pair_audio_with_beats_files(tmp_path):
    for name in ("a.ogg", "a.beats.txt", "b.wav", "c.mp3", "c.beats.txt", "notes.txt"):
        (tmp_path / name).write_text("x")
    cases = song_checks.song_cases(tmp_path)
    assert [(c.name, c.audio.name, c.beats.name) for c in cases] == [("a", "a.ogg", "a.beats.txt"),
                                                                     ("c", "c.mp3", "c.beats.txt")]


def test_a_still_dance_has_no_speed_and_one_song_is_checked(tmp_path):
    from machinedancing.core.motion.skeleton import POSE_DIM

    still = np.zeros((40, POSE_DIM))
    still[:, 6::4] = 1.0
    assert song_checks.dance_speed(still) == pytest.approx(0.0, abs=1e-12)
    model = choreography.trained()[0]
    case = song_checks.synthesised_cases(tmp_path, tempos=(126.0,), bars=8)[0]
    assert beats.read_beats_file(case.beats).num_bars == 8
    dances, _ = choreography.training_dances()
    joints = song_checks.training_solo_joints(model, np.concatenate([d.pose_windows for d in dances]))
    row = song_checks.check_song(model, case, 5.0, joints)
    assert row["song"] == "synthesised_126bpm" and row["bars"] >= 8
    assert row["speed"] > 0 and row["speed_ratio"] == pytest.approx(row["speed"] / 5.0)
    assert 0 <= row["copies"] <= 1 and row["distinct_vocabularies"] >= 1
    assert row["beat_ratio"] == pytest.approx((row["fact"] + row["bailando"])
                                              / (row["fact_shifted"] + row["bailando_shifted"]))
    text = "\n".join(song_checks.markdown_section([row], {"a": 4.0, "b": 6.0}))
    assert "synthesised_126bpm" in text and "5.00 u/s" in text
    assert row["beat_accent"] == model.beat_accent and f"beat accent (α = {model.beat_accent:g})" in text
