# SPDX-License-Identifier: GPL-3.0-or-later
"""beat_accent: the warp keeps beats and half-beats, is monotone and keeps the path; it moves a
dance's speed minima onto the beats; generation uses it by default and refuses bad values."""
import math

import numpy as np
import pytest

from machinedancing.core.music import audio, beats
from machinedancing.core.model import beat_accent
from machinedancing.core.evaluation import metrics, song_checks
from machinedancing.core.errors import UserInputError

import choreography


@pytest.mark.parametrize("alpha", [0.0, 0.3, beat_accent.DEFAULT_BEAT_ACCENT, 1.0])
def test_warp_keeps_beats_and_half_beats_is_monotone_and_bounded(alpha):
    k = np.arange(-3, 8, dtype=float)
    np.testing.assert_allclose(beat_accent.warp_beat_phase(k, alpha), k, atol=1e-12)
    np.testing.assert_allclose(beat_accent.warp_beat_phase(k + 0.5, alpha), k + 0.5, atol=1e-12)
    u = np.linspace(-3.0, 8.0, 20001)
    phi = beat_accent.warp_beat_phase(u, alpha)
    assert np.all(np.diff(phi) >= -1e-15)
    assert np.max(np.abs(phi - u)) <= alpha / (2 * math.pi) + 1e-12
    # the slope: 1 - α on the beat, 1 + α on the half-beat, 1 on average over a beat
    slope = np.gradient(phi, u)
    on = np.isclose(u % 1.0, 0.0, atol=1e-9) | np.isclose(u % 1.0, 1.0, atol=1e-9)
    half = np.isclose(u % 1.0, 0.5, atol=1e-9)
    np.testing.assert_allclose(slope[on][1:-1], 1.0 - alpha, atol=1e-5)
    np.testing.assert_allclose(slope[half], 1.0 + alpha, atol=1e-5)
    one_beat = (u >= 2.0) & (u < 3.0)
    assert slope[one_beat].mean() == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("alpha", [-0.1, 1.01, float("nan"), float("inf"), "strong", None])
def test_out_of_range_accents_are_refused(alpha):
    with pytest.raises(ValueError, match="from 0"):
        beat_accent.check_beat_accent(alpha)


def _changing_tempo_grid():
    # 4/4 bars whose beats slow from 0.4 s to 0.6 s
    periods = np.linspace(0.4, 0.6, 40)
    times = 0.3 + np.r_[0.0, np.cumsum(periods)]
    return beats.BeatGrid(times, np.arange(times.size) / 4.0, source="test")


def test_accented_positions_keep_beats_bars_and_order():
    grid = _changing_tempo_grid()
    np.testing.assert_allclose(beat_accent.accented_positions(grid, grid.times, 0.8), grid.positions, atol=1e-12)
    halves = 0.5 * (grid.times[1:] + grid.times[:-1])
    np.testing.assert_allclose(beat_accent.accented_positions(grid, halves, 0.8),
                               0.5 * (grid.positions[1:] + grid.positions[:-1]), atol=1e-12)
    t = np.linspace(-1.0, grid.times[-1] + 1.0, 4001)             # beyond both ends too
    p = beat_accent.accented_positions(grid, t, 1.0)
    assert np.all(np.diff(p) >= -1e-12)
    np.testing.assert_array_equal(beat_accent.accented_positions(grid, t, 0.0), grid.time_to_position(t))
    # no time moves by more than α/2π of its beat (a quarter bar)
    assert np.max(np.abs(p - grid.time_to_position(t))) <= 0.25 / (2 * math.pi) + 1e-9


def _dance_on(grid, times, alpha, *, depth, dip_phase=0.35):
    """Joints (T, 2, 3): one joint at rest, one moving along x at bar position p with speed (per
    beat) 1 + depth · cos(2π (beat phase − dip_phase − ½)): its speed minima lie ``dip_phase`` of a
    beat after each beat, off the beat and off the half-beat."""
    p = beat_accent.accented_positions(grid, times, alpha)
    u = 4.0 * p                                                   # beats (4/4)
    x = u + depth / (2 * math.pi) * np.sin(2 * math.pi * (u - dip_phase - 0.5))
    joints = np.zeros((times.size, 2, 3))
    joints[:, 1, 0] = x
    return joints


def _beat_ratio(joints, fps, beat_times):
    at = metrics.beat_alignment(joints, fps, beat_times)
    off = metrics.beat_alignment(joints, fps, song_checks.half_beat_shifted(beat_times))
    return (at.fact + at.bailando) / max(off.fact + off.bailando, 1e-9), at


@pytest.mark.parametrize("alpha", [beat_accent.DEFAULT_BEAT_ACCENT, 0.6, 1.0])
def test_the_warp_moves_off_beat_speed_minima_onto_the_beats(alpha):
    """The warp scales the speed by 1 − α cos(2π u): it outweighs an off-beat dip shallower than α."""
    fps = 30.0
    grid = beats.BeatGrid.from_bpm(120.0, 0.2, 30.0)
    times = np.arange(int(30.0 * fps)) / fps
    depth = 0.5 * alpha
    before, at0 = _beat_ratio(_dance_on(grid, times, 0.0, depth=depth), fps, grid.times)
    after, at = _beat_ratio(_dance_on(grid, times, alpha, depth=depth), fps, grid.times)
    assert before < 1.0                                          # minima 0.35 beat off: nearer the half-beats
    assert after >= 1.5 and at.fact > at0.fact and at.bailando > at0.bailando
    # the Bailando motion beats, 0.35 beat (0.175 s) off before, come within the score's σ of the beats
    def off_beat(motion_beats):
        return np.min(np.abs(motion_beats[:, None] - grid.times[None, :]), axis=1)
    assert np.all(off_beat(at0.motion_beats_bailando) >= 0.3 * 0.5)
    assert at.motion_beats_bailando.size >= 50
    assert np.all(off_beat(at.motion_beats_bailando) <= metrics.BEAT_SIGMA_S + 0.5 / fps)
    # the path per beat is kept: the mean speed moves by at most a frame's quantisation
    s0 = metrics.joint_speed(_dance_on(grid, times, 0.0, depth=depth), fps).mean()
    s1 = metrics.joint_speed(_dance_on(grid, times, alpha, depth=depth), fps).mean()
    assert s1 == pytest.approx(s0, rel=0.02)


@pytest.fixture(scope="module")
def model_and_song():
    """The synthetic choreography's model and a new 124 BPM song: (model, features, grid, duration)."""
    y, sr, grid = choreography.song(choreography.arrangement(12, seed=51), 124.0, seed=51)
    return choreography.trained()[0], audio.compute_features(y, sr), grid, len(y) / sr


def test_generation_accents_the_beat_by_default_and_keeps_the_choreography(model_and_song):
    model, feats, grid, duration = model_and_song
    assert model.beat_accent == beat_accent.DEFAULT_BEAT_ACCENT > 0
    plain = model.generate(feats, grid, duration, beat_accent=0.0)
    default = model.generate(feats, grid, duration)
    np.testing.assert_array_equal(default.pose, model.generate(feats, grid, duration,
                                                               beat_accent=beat_accent.DEFAULT_BEAT_ACCENT).pose)
    np.testing.assert_array_equal(default.vocab, plain.vocab)            # the same vocabularies
    assert not np.allclose(default.pose, plain.pose)
    body0 = metrics.pose_body_joints(plain.pose.astype(float))
    body1 = metrics.pose_body_joints(default.pose.astype(float))
    r0, _ = _beat_ratio(body0, plain.fps, grid.times)
    r1, _ = _beat_ratio(body1, default.fps, grid.times)
    assert r1 >= 1.5 and r1 > r0
    assert (song_checks.dance_speed(default.pose, default.fps)
            == pytest.approx(song_checks.dance_speed(plain.pose, plain.fps), rel=0.05))
    with pytest.raises(ValueError, match="beat accent"):
        model.generate(feats, grid, duration, beat_accent=2.0)


def test_generate_dance_refuses_a_bad_accent_as_user_input(tmp_path):
    from machinedancing.core import pipeline

    with pytest.raises(UserInputError, match="beat accent"):
        pipeline.generate_dance(tmp_path / "absent.wav", bpm=120.0, downbeat=0.0, beat_accent=-0.5)
