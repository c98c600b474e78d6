# SPDX-License-Identifier: GPL-3.0-or-later
"""Vocabularies that are moves: bounded noise, registration in time, splits by energy kept."""
import numpy as np
import pytest

from machinedancing.core.model import energy, gp, gp_posterior, vocabulary
from machinedancing.core.model.windows import GRID_T
from machinedancing.core.model.vocabulary_energy import (MIN_ENERGY_KEPT, enforce_energy_kept, mean_energy_kept,
                                                   posterior_energy_kept, register_members, shift_windows,
                                                   split_by_motion)

GRID = GRID_T
S = GRID.size


pytestmark = pytest.mark.usefixtures("one_blas_thread")


def _move(rng, d, accents=3.0, offset=None):
    """One 'move' (S, d): accents per bar in every dimension, its own phases, on a pose offset."""
    phase = rng.uniform(0, 2 * np.pi, d)
    amp = rng.uniform(0.3, 0.8, d)
    base = rng.normal(0, 1, d) if offset is None else offset
    return base + amp * np.sin(2 * np.pi * accents * GRID[:, None] + phase)


def test_shift_windows_plays_a_window_later_and_holds_its_edges():
    w = np.arange(S, dtype=float)[None, :, None] * np.ones((2, 1, 3))
    out = shift_windows(w, [2, -1])
    assert np.array_equal(out[0, 2:, 0], w[0, :-2, 0]) and np.all(out[0, :2, 0] == 0.0)
    assert np.array_equal(out[1, :-1, 0], w[1, 1:, 0]) and out[1, -1, 0] == S - 1


def test_registration_undoes_known_shifts_and_keeps_the_beat():
    rng = np.random.default_rng(0)
    move = _move(rng, 6)
    true = np.array([0, 2, -1, 1, -2, 0, 1])
    members = shift_windows(np.repeat(move[None], true.size, axis=0), true)
    registered, shifts = register_members(members)
    assert np.array_equal(shifts, -true + int(np.round(np.median(true))))       # centred on the median
    inner = slice(2, S - 2)
    assert np.allclose(registered[:, inner], registered[0, inner])
    # the registered mean keeps the move's energy, the plain mean does not
    assert mean_energy_kept(registered) > 0.97 > 0.9 > mean_energy_kept(members)


def test_split_by_motion_separates_two_moves_standing_in_the_same_pose():
    rng = np.random.default_rng(1)
    offset = rng.normal(0, 1, 5)
    a, b = _move(rng, 5, 3.0, offset), _move(rng, 5, 2.0, offset)
    members = np.stack([a + 0.02 * rng.normal(size=a.shape) for _ in range(4)]
                       + [b + 0.02 * rng.normal(size=b.shape) for _ in range(3)])
    side = split_by_motion(members)
    assert side.tolist() in ([False] * 4 + [True] * 3, [True] * 4 + [False] * 3)


def test_enforce_splits_until_every_cluster_keeps_its_energy():
    rng = np.random.default_rng(2)
    moves = [_move(rng, 8, f) for f in (2.0, 3.0, 4.0)]
    windows = np.stack([moves[i % 3] + 0.03 * rng.normal(size=(S, 8)) for i in range(12)])
    truth = np.arange(12) % 3
    labels = np.zeros(12, dtype=np.int64)               # one cluster of three unrelated moves

    def fit(members):
        return gp.fit_theta_grid(gp.GridStatistics.from_windows(members, GRID)).theta

    assert mean_energy_kept(windows) < MIN_ENERGY_KEPT
    new, thetas, shifts = enforce_energy_kept(windows, GRID, labels, fit)
    assert np.unique(new).size == 3
    for k in np.unique(new):
        members = shift_windows(windows[new == k], shifts[new == k])
        assert np.unique(truth[new == k]).size == 1                  # every part is one move
        assert posterior_energy_kept(members, GRID, thetas[k], danced=windows[new == k]) >= MIN_ENERGY_KEPT


def test_a_window_that_fits_no_vocabulary_does_not_fall_into_a_noise_cluster():
    """Tight moves plus windows unlike anything: no fitted noise escapes the bound, the odd
    windows do not gather in one cluster that calls them noise, and every vocabulary of two
    or more keeps half its members' energy."""
    rng = np.random.default_rng(3)
    moves = [_move(rng, 10, f) for f in (2.0, 3.0, 4.0)]
    tight = [moves[i % 3] + 0.04 * rng.normal(size=(S, 10)) for i in range(24)]
    odd = [_move(rng, 10, rng.uniform(1.5, 5.0)) for _ in range(8)]       # each its own move
    windows = np.stack(tight + odd)
    mean, std = windows.mean(axis=(0, 1)), windows.std(axis=(0, 1))
    windows = (windows - mean) / std
    vocab = vocabulary.fit_vocabulary(windows, GRID, 4, seed=0, min_energy_kept=MIN_ENERGY_KEPT)
    noise = np.exp(vocab.thetas[:, 0])
    assert np.all(noise <= gp.NOISE_VAR_MAX * (1 + 1e-9))
    odd_labels = vocab.labels[24:]
    assert np.bincount(odd_labels).max() <= 2            # no cluster gathers the odd windows
    for k in range(vocab.n_clusters):
        idx = np.flatnonzero(vocab.labels == k)
        if idx.size >= 2:
            members = shift_windows(windows[idx], vocab.shifts[idx])
            assert posterior_energy_kept(members, GRID, vocab.thetas[k], danced=windows[idx]) >= MIN_ENERGY_KEPT


def test_without_the_bound_a_noise_cluster_would_take_them():
    """The same data fitted with the old, loose noise bound: one cluster calls everything noise.
    (Shows the bound test above can fail.)"""
    rng = np.random.default_rng(3)
    moves = [_move(rng, 10, f) for f in (2.0, 3.0, 4.0)]
    windows = np.stack([moves[i % 3] + 0.04 * rng.normal(size=(S, 10)) for i in range(24)]
                       + [_move(rng, 10, rng.uniform(1.5, 5.0)) for _ in range(8)])
    windows = (windows - windows.mean(axis=(0, 1))) / windows.std(axis=(0, 1))
    loose = ((np.log(1e-3), np.log(10.0)),) + gp.THETA_BOUNDS[1:]
    stats = gp.GridStatistics.from_windows(windows[24:], GRID)
    fit = gp.fit_theta_grid(stats, bounds=loose)
    assert np.exp(fit.theta[0]) > 10 * gp.NOISE_VAR_MAX
    assert energy.energy_kept(gp_posterior.GridPosterior(GRID, stats.mean_window, stats.count, fit.theta)
                              .mean_window_posterior(), windows[24:]) < 0.2
