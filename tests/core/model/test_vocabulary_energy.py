# SPDX-License-Identifier: GPL-3.0-or-later
"""Vocabularies that are moves: bounded noise, registration in time, splits by energy kept, pairs."""
import numpy as np
import pytest

from machinedancing.core.model import energy, gp, gp_posterior, vocabulary
from machinedancing.core.model.windows import GRID_T
from machinedancing.core.model.vocabulary_energy import (MIN_ENERGY_KEPT, enforce_energy_kept, mean_energy_kept,
                                                   pair_single_windows, posterior_energy_kept, register_members,
                                                   shift_windows, split_by_motion)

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


def test_a_vocabulary_of_one_window_takes_the_fitted_vocabularies_median_theta():
    """One window cannot tell its motion from its noise: fitted alone, a window that barely
    moves got the floor amplitude and a flat posterior mean (0.00 of its energy in the bundled
    data).  Single windows take the median θ of the vocabularies of two or more, and keep
    their energy like every other vocabulary, the near-still one too."""
    rng = np.random.default_rng(5)
    moves = [_move(rng, 10, f) for f in (2.0, 3.0, 4.0)]
    tight = [moves[i % 3] + 0.04 * rng.normal(size=(S, 10)) for i in range(24)]
    still = _move(rng, 10, 2.0) * 0.02 + rng.normal(0, 1, 10)                # the same kind of move, barely
    windows = np.stack(tight + [still, _move(rng, 10, 5.0)])
    windows = (windows - windows.mean(axis=(0, 1))) / windows.std(axis=(0, 1))
    vocab = vocabulary.fit_vocabulary(windows, GRID, 5, seed=0, min_energy_kept=MIN_ENERGY_KEPT,
                                      noise_var_max=gp.DANCE_NOISE_VAR_MAX)
    counts = np.bincount(vocab.labels, minlength=vocab.n_clusters)
    alone = [k for k in range(vocab.n_clusters) if counts[k] == 1]
    assert vocab.labels[24] in alone and vocab.labels[25] in alone
    pooled = np.median(vocab.thetas[counts >= 2], axis=0)
    for k in alone:
        assert np.allclose(vocab.thetas[k], pooled)
        idx = np.flatnonzero(vocab.labels == k)
        assert posterior_energy_kept(windows[idx], GRID, vocab.thetas[k]) >= MIN_ENERGY_KEPT
    # fitted alone, the near-still window's own θ would keep almost nothing
    own = gp.fit_theta_grid(gp.GridStatistics.from_windows(windows[24:25], GRID),
                            bounds=gp.theta_bounds(gp.DANCE_NOISE_VAR_MAX)).theta
    assert posterior_energy_kept(windows[24:25], GRID, own) < MIN_ENERGY_KEPT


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
    vocab = vocabulary.fit_vocabulary(windows, GRID, 4, seed=0, min_energy_kept=MIN_ENERGY_KEPT,
                                      noise_var_max=gp.DANCE_NOISE_VAR_MAX)
    noise = np.exp(vocab.thetas[:, 0])
    assert np.all(noise <= gp.DANCE_NOISE_VAR_MAX * (1 + 1e-9))
    odd_labels = vocab.labels[24:]
    assert np.bincount(odd_labels).max() <= 2            # no cluster gathers the odd windows
    # the odd windows were split off (none of them pair up): the splits and pairs counted apart
    assert vocab.energy_splits > 0 and vocab.single_window_pairs == 0
    assert vocab.n_clusters == 4 + vocab.energy_splits - vocab.single_window_pairs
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
    assert np.exp(fit.theta[0]) > 10 * gp.NOISE_VAR_MAX > 10 * gp.DANCE_NOISE_VAR_MAX
    assert energy.energy_kept(gp_posterior.GridPosterior(GRID, stats.mean_window, stats.count, fit.theta)
                              .mean_window_posterior(), windows[24:]) < 0.2


def _fit_move(members):
    stats = gp.GridStatistics.from_windows(members, GRID)
    return gp.fit_theta_grid(stats).theta


def test_pairing_joins_windows_that_dance_one_move_and_leaves_the_rest_alone():
    """Five single windows: a move danced twice in two poses, its reverse, and two unrelated
    moves.  The two of the move pair up; the reverse (which cancels the move) stays alone."""
    rng = np.random.default_rng(5)
    move = _move(rng, 6, 3.0, np.zeros(6))
    windows = np.stack([move + rng.normal(0, 1, 6), move + rng.normal(0, 1, 6), -move,
                        _move(rng, 6, 2.0), _move(rng, 6, 5.0)])
    windows = windows + 0.02 * rng.normal(size=windows.shape)
    thetas = np.full((5, gp.THETA_SIZE), np.nan)
    labels, out_thetas, shifts = pair_single_windows(windows, GRID, np.arange(5), thetas, np.zeros(5, int), _fit_move)
    assert labels[0] == labels[1] and np.bincount(labels)[labels[2]] == 1
    assert np.unique(labels).size == labels.max() + 1 == out_thetas.shape[0]          # renumbered 0..K'-1
    assert np.all(np.isfinite(out_thetas[labels[0]]))
    registered = shift_windows(windows[:2], shifts[:2])
    assert posterior_energy_kept(registered, GRID, out_thetas[labels[0]], danced=windows[:2]) >= MIN_ENERGY_KEPT


def test_every_pair_keeps_half_its_energy_and_clusters_of_several_are_untouched():
    """Unrelated windows (random moves): whatever pairs form keep min_kept of their energy at
    their fitted θ, no window joins two pairs, and an existing cluster keeps its members."""
    rng = np.random.default_rng(6)
    singles = np.stack([_move(rng, 8, rng.uniform(1.5, 5.0)) for _ in range(14)])
    cluster = np.stack([_move(np.random.default_rng(7), 8, 3.0) + 0.02 * rng.normal(size=(S, 8)) for _ in range(3)])
    windows = np.concatenate([cluster, singles])
    labels_in = np.concatenate([np.zeros(3, int), np.arange(1, 15)])
    thetas = np.full((15, gp.THETA_SIZE), np.nan)
    thetas[0] = _fit_move(cluster)
    labels, out_thetas, shifts = pair_single_windows(windows, GRID, labels_in, thetas, np.zeros(17, int), _fit_move)
    assert np.all(labels[:3] == labels[0]) and np.sum(labels == labels[0]) == 3
    assert np.allclose(out_thetas[labels[0]], thetas[0])
    sizes = np.bincount(labels)
    assert sizes.max() <= 3 and np.sum(sizes == 2) >= 1                 # some pairs formed, none larger
    for k in np.flatnonzero(sizes == 2):
        idx = np.flatnonzero(labels == k)
        members = shift_windows(windows[idx], shifts[idx])
        assert posterior_energy_kept(members, GRID, out_thetas[k], danced=windows[idx]) >= MIN_ENERGY_KEPT

