# SPDX-License-Identifier: GPL-3.0-or-later
import itertools

import numpy as np
import pytest
from scipy.special import logsumexp

from machinedancing.core.model import hmm


def random_tables(K, N, seed):
    rng = np.random.default_rng(seed)
    log_init = np.log(rng.dirichlet(np.ones(K)))
    log_trans = np.log(rng.dirichlet(np.ones(K), size=K))
    log_emit = rng.normal(scale=3.0, size=(N, K))
    return log_init, log_trans, log_emit


@pytest.mark.parametrize("K,N,seed", [(2, 1, 0), (3, 5, 1), (4, 6, 2), (3, 7, 3)])
def test_viterbi_equals_brute_force(K, N, seed):
    log_init, log_trans, log_emit = random_tables(K, N, seed)
    best, best_lp = None, -np.inf
    for path in itertools.product(range(K), repeat=N):
        lp = hmm.sequence_log_probability(path, log_init, log_trans, log_emit)
        if lp > best_lp:
            best, best_lp = path, lp
    path, lp = hmm.viterbi(log_init, log_trans, log_emit)
    assert tuple(path) == best
    assert lp == pytest.approx(best_lp, abs=1e-9)


def test_viterbi_follows_forced_transitions_against_emissions():
    # a cycle 0 -> 1 -> 2 -> 0 is the only allowed move; emissions weakly prefer state 0
    log_trans = np.full((3, 3), -np.inf)
    log_trans[0, 1] = log_trans[1, 2] = log_trans[2, 0] = 0.0
    log_emit = np.zeros((6, 3))
    log_emit[:, 0] = 0.5
    path, _ = hmm.viterbi(np.log(np.array([1.0, 1e-9, 1e-9])), log_trans, log_emit)
    assert path.tolist() == [0, 1, 2, 0, 1, 2]


def test_music_emission_is_logsumexp_of_the_mixture():
    rng = np.random.default_rng(5)
    log_m = rng.normal(scale=50.0, size=(7, 4)) - 1000.0   # big magnitudes: must not underflow
    log_zv = np.log(rng.dirichlet(np.ones(4), size=3))
    out = hmm.music_emission(log_m, log_zv)
    expected = logsumexp(log_m[:, None, :] + log_zv[None], axis=-1)
    np.testing.assert_allclose(out, expected, rtol=1e-12)
    assert np.all(np.isfinite(out))


def test_counts_and_smoothing():
    v = [np.array([0, 1, 1, 2]), np.array([2, 0])]
    z = [np.array([1, 0, 0, 1]), None]          # the second dance has no audio
    counts = hmm.count_sequences(v, z, n_vocab=3, n_music=2)
    np.testing.assert_array_equal(counts.occurrence, [2, 2, 2])
    expected_trans = np.zeros((3, 3))
    expected_trans[0, 1] = expected_trans[1, 1] = expected_trans[1, 2] = expected_trans[2, 0] = 1
    np.testing.assert_array_equal(counts.transition, expected_trans)
    # the audio-less dance adds no co-occurrence
    np.testing.assert_array_equal(counts.cooccurrence, [[0, 1], [2, 0], [0, 1]])
    tables = hmm.tables_from_counts(counts, transition_smoothing=0.5, music_smoothing=1.0)
    np.testing.assert_allclose(np.exp(tables.log_transition).sum(axis=1), 1.0)
    np.testing.assert_allclose(np.exp(tables.log_music_given_vocab).sum(axis=1), 1.0)
    # row 1 of transitions: counts [0, 1, 1] + 0.5 -> [0.5, 1.5, 1.5] / 3.5
    np.testing.assert_allclose(np.exp(tables.log_transition[1]), [0.5 / 3.5, 1.5 / 3.5, 1.5 / 3.5])
    # P(z|v=1): [2, 0] + 1 -> [3, 1] / 4
    np.testing.assert_allclose(np.exp(tables.log_music_given_vocab[1]), [0.75, 0.25])
    # unseen transitions stay possible
    assert np.all(np.isfinite(tables.log_transition))


def test_count_sequences_rejects_labels_out_of_range():
    with pytest.raises(ValueError):
        hmm.count_sequences([np.array([0, 3])], [None], n_vocab=3, n_music=1)
    with pytest.raises(ValueError):
        hmm.log_normalize_counts(np.ones(3), 0.0)


def _cycle_model(k=6):
    """A chain whose most likely path cycles 0 -> 1 -> 0 ... and uninformative emissions."""
    trans = np.full((k, k), np.log(0.02))
    trans[0, 1] = trans[1, 0] = np.log(0.9)
    trans -= np.logaddexp.reduce(trans, axis=1, keepdims=True)
    return np.log(np.full(k, 1.0 / k)), trans


def test_varied_viterbi_breaks_the_cycle_plain_viterbi_loops_on():
    init, trans = _cycle_model()
    emission = np.zeros((20, 6))
    plain, _ = hmm.viterbi(init, trans, emission)
    assert set(plain.tolist()) == {0, 1}                                   # 0 1 0 1 ...
    varied = hmm.varied_viterbi(init, trans, emission, no_repeat=4, repeat_cost=10.0)
    for n in range(20):                                                  # no state twice in 5 bars
        window = varied[max(0, n - 4):n + 1]
        assert np.unique(window).size == window.size
    # no penalty: the plain Viterbi path
    assert np.array_equal(hmm.varied_viterbi(init, trans, emission, no_repeat=0), plain)


def test_varied_viterbi_repeats_when_the_music_asks_for_it():
    init, trans = _cycle_model()
    emission = np.full((6, 6), -20.0)
    emission[:, 3] = 0.0                                                 # every bar: state 3, clearly
    path = hmm.varied_viterbi(init, trans, emission, no_repeat=4, repeat_cost=4.0)
    assert path.tolist() == [3] * 6
    # only allowed states are used
    allowed = np.ones(6, dtype=bool)
    allowed[3] = False
    assert 3 not in hmm.varied_viterbi(init, trans, emission, allowed=allowed).tolist()


def test_balanced_speed_path_tilts_only_when_the_dance_is_off_speed():
    rng = np.random.default_rng(0)
    init, trans = _cycle_model(8)
    emission = rng.normal(0, 0.1, (30, 8))
    speeds = np.log(np.linspace(2.0, 12.0, 8))[None, :] * np.ones((30, 1))   # state k moves at speeds[k]

    def decode(tilt):
        return hmm.varied_viterbi(init, trans, emission + tilt, no_repeat=3, repeat_cost=4.0)

    untilted = decode(0.0)
    mean = np.mean(np.exp(speeds[np.arange(30), untilted]))
    path, mu = hmm.balanced_speed_path(decode, speeds, np.log(mean), np.log(1.2))
    assert mu == 0.0 and np.array_equal(path, untilted)                  # already on target
    for target in (3.0, 10.0):                                           # too fast, too slow
        path, mu = hmm.balanced_speed_path(decode, speeds, np.log(target), np.log(1.2))
        got = np.mean(np.exp(speeds[np.arange(30), path]))
        assert abs(np.log(got / target)) <= np.log(1.2) + 1e-9
        assert (mu < 0) == (target < mean)
