# SPDX-License-Identifier: GPL-3.0-or-later
"""Baselines: random cut-and-paste and music retrieval paste real windows, cross-faded like the model."""
import numpy as np
import pytest

from machinedancing.core.evaluation import baselines
from machinedancing.core.motion import quat
from machinedancing.core.music.beats import BeatGrid
from machinedancing.core.motion.skeleton import POSE_DIM, POSE_ROTATION_BONES, pose_rotation_slice

FPS = 30.0


def smooth_pose(times, phase=0.0):
    """(K, 79) poses that are smooth, distinct functions of time (seconds)."""
    t = np.asarray(times, dtype=float) + phase
    pose = np.zeros((t.size, POSE_DIM))
    pose[:, 0] = np.sin(t)
    pose[:, 1] = 0.1 * t
    pose[:, 2] = np.cos(0.7 * t)
    for k in range(len(POSE_ROTATION_BONES)):
        axis = np.array([np.cos(k), np.sin(k), 0.3])
        pose[:, pose_rotation_slice(k)] = quat.from_axis_angle(np.broadcast_to(axis, (t.size, 3)),
                                                               0.4 * np.sin(1.3 * t + k))
    return pose


def source(name, bpm, downbeat, duration, phase=0.0, music=None):
    grid = BeatGrid.from_bpm(bpm, downbeat, duration)
    bars = grid.bar_numbers()
    # whole windows only: [m - 0.5, m + 1.0) inside the grid
    bars = bars[(bars - 0.5 >= grid.positions[0]) & (bars + 1.0 <= grid.positions[-1])]
    return baselines.SourceDance(name=name, grid=grid, bars=bars,
                                 pose_at=lambda ts, ph=phase: smooth_pose(ts, ph),
                                 music_windows=None if music is None else music(bars))


def assert_same_rotations(a, b, atol=1e-9):
    for k in range(len(POSE_ROTATION_BONES)):
        s = pose_rotation_slice(k)
        np.testing.assert_array_less(quat.angle_between(a[:, s], b[:, s]), atol + 1e-12)
    np.testing.assert_allclose(a[:, :3], b[:, :3], atol=atol)


def test_pasting_a_dance_onto_itself_in_order_gives_the_dance_back():
    src = source("a", 128.0, 0.3, 40.0)
    bars = src.bars[2:12]
    frame_times = np.arange(int(src.grid.position_to_time(bars[0]) * FPS),
                            int(src.grid.position_to_time(bars[-1]) * FPS)) / FPS
    choices = np.stack([np.zeros(bars.size, int), bars], axis=1)
    pose = baselines.paste_windows([src], choices, src.grid, bars, frame_times)
    assert pose.shape == (frame_times.size, POSE_DIM)
    assert_same_rotations(pose, smooth_pose(frame_times), atol=1e-7)


def test_pasted_windows_follow_the_target_tempo_in_bar_time():
    src = source("slow", 100.0, 0.5, 60.0)
    target = BeatGrid.from_bpm(160.0, 0.2, 30.0)
    bars = np.arange(1, 9)
    frame_times = np.arange(int(target.position_to_time(0.5) * FPS), int(target.position_to_time(9.0) * FPS)) / FPS
    choices = np.stack([np.zeros(bars.size, int), bars + 5], axis=1)  # target bar n <- source bar n + 5
    pose = baselines.paste_windows([src], choices, target, bars, frame_times)
    pos = target.time_to_position(frame_times)
    frac = pos - np.floor(pos)
    alone = (frac > 0.01) & (frac < 0.49) & (np.floor(pos) >= 1) & (np.floor(pos) <= 8)
    # where only one window plays, the pose is the source's at the same bar time
    src_times = src.grid.position_to_time(pos[alone] + 5)
    assert_same_rotations(pose[alone], smooth_pose(src_times), atol=1e-7)


def test_random_cut_and_paste_is_seeded_and_draws_from_every_dance():
    srcs = [source("a", 128.0, 0.3, 30.0), source("b", 140.0, 0.1, 30.0, phase=50.0)]
    target = BeatGrid.from_bpm(136.0, 0.4, 60.0)
    bars = np.arange(1, 30)
    times = np.arange(int(55 * FPS)) / FPS
    a = baselines.random_cut_and_paste(srcs, target, bars, times, seed=3)
    b = baselines.random_cut_and_paste(srcs, target, bars, times, seed=3)
    c = baselines.random_cut_and_paste(srcs, target, bars, times, seed=4)
    np.testing.assert_array_equal(a.choices, b.choices)
    np.testing.assert_array_equal(a.pose, b.pose)
    assert not np.array_equal(a.choices, c.choices)
    assert set(a.choices[:, 0]) == {0, 1}
    for d, m in a.choices:
        assert m in srcs[d].bars
    assert a.names == ["a", "b"]
    # every bar's unblended half bar is its chosen window, exactly
    pos = target.time_to_position(times)
    for n, (d, m) in zip(bars, a.choices):
        sel = (pos > n + 0.01) & (pos < n + 0.49)
        expect = smooth_pose(srcs[d].grid.position_to_time(pos[sel] - n + m), 50.0 * d)
        assert_same_rotations(a.pose[sel], expect, atol=1e-7)


def one_hot_music(offset):
    """Music windows that name their bar: a distinct constant pattern per bar."""
    def make(bars):
        w = np.zeros((bars.size, 8, 32))
        for i, m in enumerate(bars):
            w[i, :, (int(m) + offset) % 32] = 1.0
            w[i, :, 31] = 0.01 * (int(m) + offset)
        return w
    return make


def test_music_retrieval_picks_the_window_with_the_nearest_music():
    with_music = source("song", 128.0, 0.3, 40.0, music=one_hot_music(0))
    silent = source("silent", 128.0, 0.3, 40.0, phase=9.0)
    target = BeatGrid.from_bpm(136.0, 0.4, 30.0)
    bars = np.arange(1, 9)
    want = with_music.bars[[4, 1, 1, 7, 2, 9, 3, 0]]
    rng = np.random.default_rng(0)
    query = with_music.music_windows[np.searchsorted(with_music.bars, want)] + 0.01 * rng.normal(size=(8, 8, 32))
    times = np.arange(int(25 * FPS)) / FPS
    out = baselines.music_retrieval([silent, with_music], query, target, bars, times)
    np.testing.assert_array_equal(out.choices[:, 0], 1)  # only the dance with music is searched
    np.testing.assert_array_equal(out.choices[:, 1], want)
    assert out.pose.shape == (times.size, POSE_DIM)


def test_music_retrieval_needs_music_and_one_window_per_bar():
    silent = source("silent", 128.0, 0.3, 40.0)
    target = BeatGrid.from_bpm(136.0, 0.4, 30.0)
    with pytest.raises(ValueError, match="music"):
        baselines.music_retrieval([silent], np.zeros((3, 8, 32)), target, np.arange(1, 4), np.arange(30) / FPS)
    with_music = source("song", 128.0, 0.3, 40.0, music=one_hot_music(0))
    with pytest.raises(ValueError, match="one music window per target bar"):
        baselines.music_retrieval([with_music], np.zeros((2, 8, 32)), target, np.arange(1, 4), np.arange(30) / FPS)


def test_standardised_music_windows_have_unit_spread_per_dimension():
    rng = np.random.default_rng(1)
    train = rng.normal(size=(40, 8, 3)) * np.array([100.0, 1.0, 0.01]) + 5.0
    t, q = baselines.standardise_music_windows(train, train[:2])
    np.testing.assert_allclose(t.mean(axis=(0, 1)), 0.0, atol=1e-9)
    np.testing.assert_allclose(t.std(axis=(0, 1)), 1.0, atol=1e-9)
    np.testing.assert_allclose(q, t[:2])
