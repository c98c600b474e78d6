# SPDX-License-Identifier: GPL-3.0-or-later
"""Evaluation metrics on hand-made signals whose answers are known."""
import numpy as np
import pytest
from scipy.linalg import sqrtm

from machinedancing.core.evaluation import metrics
from machinedancing.core.motion.skeleton import STANDARD

FPS = 30.0
PERIOD_FRAMES = 14  # one beat = 14 frames (128.6 BPM)
PERIOD = PERIOD_FRAMES / FPS


def pulsing_motion(num_periods=12, phase=None, joints=3, fps=FPS, period=PERIOD):
    """Joints moving along x with speed 1 - cos(2π (t - phase) / P): speed minima (zero) at phase + nP.

    The motion starts and ends half a period away from a minimum (at a speed
    maximum), so no minimum sits on an edge.  Returns (joints (T, J, 3), beat times).
    """
    if phase is None:
        phase = period / 2 + 0.5 / fps  # minima on speed-sample midpoints
    T = int(round(num_periods * period * fps)) + 1
    t = np.arange(T) / fps
    x = t - period / (2 * np.pi) * np.sin(2 * np.pi * (t - phase) / period)
    out = np.zeros((T, joints, 3))
    for j in range(joints):
        out[:, j, 0] = (j + 1) * x
        out[:, j, 1] = 5.0 + j
    beats = phase + period * np.arange(-1, num_periods + 1)
    return out, beats


# ----------------------------------------------------------------- beat alignment

def test_alignment_over_is_the_gaussian_of_the_nearest_distance():
    s = metrics.BEAT_SIGMA_S
    assert metrics.alignment_over([1.0], [1.0 + s, 5.0]) == pytest.approx(np.exp(-0.5))
    assert metrics.alignment_over([1.0, 2.0], [2.0]) == pytest.approx(0.5 * (1 + np.exp(-1 / (2 * s * s))))
    assert metrics.alignment_over([], [1.0]) == 0.0
    assert metrics.alignment_over([1.0], []) == 0.0


def test_speed_minima_exactly_on_the_beats_score_one():
    joints, beats = pulsing_motion()
    fact_beats = metrics.motion_beats_fact(joints, FPS)
    in_span = beats[(beats > 0) & (beats < (joints.shape[0] - 1) / FPS)]
    np.testing.assert_allclose(fact_beats, in_span, atol=1e-9)
    ba = metrics.beat_alignment(joints, FPS, beats)
    assert ba.fact == pytest.approx(1.0, abs=1e-9)
    assert ba.bailando == pytest.approx(1.0, abs=1e-9)
    assert ba.num_music_beats == in_span.size
    assert metrics.beat_alignment_fact(joints, FPS, beats) == ba.fact
    assert metrics.beat_alignment_bailando(joints, FPS, beats) == ba.bailando


def test_minima_off_the_frame_grid_still_score_close_to_one():
    joints, beats = pulsing_motion(phase=PERIOD / 2 + 0.21 / FPS)
    ba = metrics.beat_alignment(joints, FPS, beats)
    assert 0.95 < ba.fact <= 1.0
    assert 0.95 < ba.bailando <= 1.0


def test_music_shifted_by_half_a_beat_scores_near_zero():
    joints, beats = pulsing_motion()
    ba = metrics.beat_alignment(joints, FPS, beats + PERIOD / 2)
    assert ba.fact < 1e-3
    assert ba.bailando < 1e-3


def test_start_time_moves_the_motion_on_the_music_timeline():
    joints, beats = pulsing_motion()
    ba = metrics.beat_alignment(joints, FPS, beats + 10.0, start_time=10.0)
    assert ba.fact == pytest.approx(1.0, abs=1e-9)
    assert ba.bailando == pytest.approx(1.0, abs=1e-9)


def test_the_two_forms_average_over_different_beats():
    # the dance moves on every other music beat: every motion beat hits a music
    # beat (FACT = 1), but only half the music beats have a motion beat (Bailando ≈ 1/2)
    joints, beats = pulsing_motion(num_periods=8, period=2 * PERIOD)
    music = np.sort(np.concatenate([beats, beats + PERIOD]))
    ba = metrics.beat_alignment(joints, FPS, music)
    assert ba.fact == pytest.approx(1.0, abs=1e-9)
    assert ba.bailando == pytest.approx(0.5, abs=0.04)


def motion_from_speed(speed, fps=FPS):
    """One joint moving along x whose speed samples are exactly ``speed (T-1,)``."""
    x = np.concatenate([[0.0], np.cumsum(speed) / fps])
    joints = np.zeros((x.size, 1, 3))
    joints[:, 0, 0] = x
    return joints


def test_fact_order_ignores_minima_closer_than_its_window():
    i = np.arange(12 * PERIOD_FRAMES)
    speed = 1.0 - np.cos(2 * np.pi * (i - PERIOD_FRAMES / 2) / PERIOD_FRAMES)  # minima at 7 + 14 n
    speed[(i % PERIOD_FRAMES) == 0] -= 0.1  # a notch on every maximum: a strict local minimum too
    joints = motion_from_speed(speed)
    fact = metrics.motion_beats_fact(joints, FPS)
    main = (np.arange(12) * PERIOD_FRAMES + PERIOD_FRAMES // 2 + 0.5) / FPS
    np.testing.assert_allclose(fact, main, atol=1e-9)  # the notches are within ±5 frames of lower samples
    from scipy.signal import argrelextrema
    assert argrelextrema(speed, np.less)[0].size == 2 * 12 - 1  # what an order-1 search would take
    # Bailando's smoothing (σ = 2.5 frames at 30 fps) flattens the notches away
    np.testing.assert_allclose(metrics.motion_beats_bailando(joints, FPS), main, atol=1e-9)


def test_a_hold_has_no_motion_beats():
    joints, beats = pulsing_motion()
    still = np.repeat(joints[:1], 20, axis=0)
    assert metrics.motion_beats_fact(still, FPS).size == 0  # no strict minimum on a hold
    assert metrics.beat_alignment(still, FPS, beats).fact == 0.0


# ----------------------------------------------------------------- foot skating

def _sole_setup():
    idx = [STANDARD.index(n) for n, _ in metrics.SOLE_JOINTS]
    rest = [h for _, h in metrics.SOLE_JOINTS]
    return idx, rest


def _standing(T):
    return np.repeat(STANDARD.rest_heads[None], T, axis=0).copy()


def test_a_planted_foot_does_not_skate():
    idx, rest = _sole_setup()
    fs = metrics.foot_skating(_standing(60), FPS, idx, rest)
    assert fs.per_second == 0.0
    assert fs.contact_fraction == 1.0


def test_a_foot_sliding_on_the_floor_skates_at_its_speed():
    idx, rest = _sole_setup()
    joints = _standing(61)
    speed = 2.0  # units / s, along x and z
    t = np.arange(61) / FPS
    joints[:, idx[2], 0] += speed * t * 0.6
    joints[:, idx[2], 2] += speed * t * 0.8
    fs = metrics.foot_skating(joints, FPS, idx, rest)
    assert fs.per_second == pytest.approx(speed / 4)  # one of the four sole points
    assert fs.contact_fraction == 1.0


def test_a_lifted_or_fast_foot_is_not_in_contact():
    idx, rest = _sole_setup()
    t = np.arange(61) / FPS
    lifted = _standing(61)
    lifted[:, idx[0], 1] += 1.0
    lifted[:, idx[0], 0] += 2.0 * t
    fs = metrics.foot_skating(lifted, FPS, idx, rest)
    assert fs.per_second == 0.0
    assert fs.contact_fraction == pytest.approx(0.75)
    fast = _standing(61)
    fast[:, idx[1], 0] += 2 * metrics.CONTACT_SPEED * t  # a sweep along the floor, not a contact
    assert metrics.foot_skating(fast, FPS, idx, rest).per_second == 0.0


# ----------------------------------------------------------------- jerk at joins

def test_jerk_of_a_cubic_is_constant():
    T = 40
    t = np.arange(T) / FPS
    joints = np.zeros((T, 2, 3))
    joints[:, 0, 0] = 2.0 * t ** 3  # jerk 12
    joints[:, 1, 1] = -0.5 * t ** 3 + t ** 2  # jerk 3
    np.testing.assert_allclose(metrics.jerk(joints, FPS), np.full(T - 3, (12.0 + 3.0) / 2), rtol=1e-6)


def test_join_jerk_separates_window_joins_from_window_insides():
    frames_per_bar = 60
    T = 6 * frames_per_bar
    t = np.arange(T) / FPS
    positions = np.arange(T) / frames_per_bar + 0.013  # no frame exactly on a bar line
    smooth = np.zeros((T, 1, 3))
    smooth[:, 0, 0] = t ** 3
    jj = metrics.join_jerk(smooth, FPS, positions)
    assert jj.at_joins == pytest.approx(6.0, rel=1e-5)
    assert jj.inside == pytest.approx(6.0, rel=1e-5)
    assert jj.ratio == pytest.approx(1.0, rel=1e-5)
    # a velocity kink in every cross-fade (beats 3-4): only the joins get jerkier
    kinked = smooth.copy()
    frac = positions - np.floor(positions)
    kinked[:, 0, 1] = np.cumsum(np.where(frac >= 0.75, 1.0, 0.0)) / FPS
    jj2 = metrics.join_jerk(kinked, FPS, positions)
    assert jj2.inside == pytest.approx(6.0, rel=1e-5)
    assert jj2.at_joins > 10 * jj2.inside
    assert jj2.ratio > 10


# ----------------------------------------------------------------- novelty, diversity

def _random_windows(rng, n, S=12, J=5):
    w = rng.normal(size=(n, S, J, 3))
    return np.cumsum(w, axis=1)


def test_a_copy_has_novelty_zero_wherever_it_is_danced():
    rng = np.random.default_rng(0)
    train = _random_windows(rng, 20)
    gen = train[[3, 7, 7, 12]].copy()
    gen[1, :, :, 0] += 4.0  # the same move, elsewhere on the stage
    gen[2, :, :, 2] -= 9.0
    np.testing.assert_allclose(metrics.novelty(gen, train), 0.0, atol=1e-12)


def test_novelty_is_the_distance_to_the_nearest_training_window():
    rng = np.random.default_rng(1)
    train = _random_windows(rng, 10)
    gen = train[[2]].copy()
    gen[..., 1] += 0.25  # lifted by 0.25: every joint 0.25 away from the original
    nov = metrics.novelty(gen, train)
    assert nov[0] == pytest.approx(0.25)
    d = metrics.window_distances(gen, train)
    assert d.shape == (1, 10) and np.argmin(d[0]) == 2


def test_diversity_of_identical_and_of_offset_windows():
    rng = np.random.default_rng(2)
    w = _random_windows(rng, 1)
    same = np.repeat(w, 4, axis=0)
    assert metrics.diversity(same) == pytest.approx(0.0, abs=1e-12)
    two = np.concatenate([w, w + np.array([0.0, 1.5, 0.0])])
    assert metrics.diversity(two) == pytest.approx(1.5)
    seqs = [w[0], w[0], w[0] + np.array([0.0, 0.0, 3.0])]
    # pairs: 0, 3, 3 -> mean 2 (sequences are compared frame by frame, not centred)
    assert metrics.sequence_diversity(seqs) == pytest.approx(2.0)
    assert np.isnan(metrics.diversity(w))


# ----------------------------------------------------------------- Fréchet distance

def test_frechet_distance_of_identical_gaussians_is_zero():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(6, 6))
    cov = a @ a.T + 0.1 * np.eye(6)
    mu = rng.normal(size=6)
    assert metrics.frechet_distance(mu, cov, mu, cov) == pytest.approx(0.0, abs=1e-9)


def test_frechet_distance_grows_with_the_squared_mean_shift():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(4, 4))
    cov = a @ a.T + 0.1 * np.eye(4)
    mu = rng.normal(size=4)
    for k in (0.5, 1.0, 3.0):
        shift = k * np.array([1.0, -2.0, 0.0, 0.5])
        assert metrics.frechet_distance(mu, cov, mu + shift, cov) == pytest.approx(np.sum(shift ** 2), rel=1e-7)


def test_frechet_distance_matches_the_closed_forms():
    # 1-D: (μ1 - μ2)² + (σ1 - σ2)²
    assert metrics.frechet_distance([1.0], [[4.0]], [3.0], [[9.0]]) == pytest.approx(4.0 + 1.0)
    # general: against tr sqrtm(Σ1 Σ2) computed another way
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=(5, 5)), rng.normal(size=(5, 5))
    c1, c2 = a @ a.T + 0.2 * np.eye(5), b @ b.T + 0.2 * np.eye(5)
    m1, m2 = rng.normal(size=5), rng.normal(size=5)
    expected = np.sum((m1 - m2) ** 2) + np.trace(c1 + c2) - 2 * np.real(np.trace(sqrtm(c1 @ c2)))
    assert metrics.frechet_distance(m1, c1, m2, c2) == pytest.approx(expected, rel=1e-8)


def test_feature_frechet_distance_in_reference_standard_deviations():
    rng = np.random.default_rng(6)
    scale = np.array([1.0, 10.0, 0.1])
    ref = rng.normal(size=(20000, 3)) * scale
    same = rng.normal(size=(20000, 3)) * scale
    shifted = rng.normal(size=(20000, 3)) * scale + np.array([2.0, 0.0, 0.0]) * scale
    assert metrics.feature_frechet_distance(same, ref) < 0.01
    assert metrics.feature_frechet_distance(shifted, ref) == pytest.approx(4.0, abs=0.1)
    with pytest.raises(ValueError):
        metrics.feature_frechet_distance(same[:1], ref)


# ----------------------------------------------------------------- features

def test_kinetic_features_of_a_joint_gliding_at_constant_speed():
    T = 30
    t = np.arange(T) / FPS
    seg = np.zeros((T, 2, 3))
    seg[:, 0, 0] = 3.0 * t
    seg[:, 0, 2] = 4.0 * t  # horizontal speed 5
    seg[:, 1, 1] = -2.0 * t  # vertical speed 2
    f = metrics.kinetic_features(seg, FPS, [0, 1])
    np.testing.assert_allclose(f, [5.0, 0.0, 0.0, 0.0, 2.0, 0.0], atol=1e-9)


def test_geometric_features_of_the_rest_pose():
    seg = _standing(10)
    f = metrics.geometric_features(seg, STANDARD.names)
    assert f.shape == (len(metrics.GEOMETRIC_FEATURES),)
    names = dict(zip(metrics.GEOMETRIC_FEATURES, f))
    lw, rw = STANDARD.rest_heads[STANDARD.index("左手首")], STANDARD.rest_heads[STANDARD.index("右手首")]
    assert names["wrist-wrist distance"] == pytest.approx(np.linalg.norm(lw - rw))
    assert names["left ankle height"] == pytest.approx(1.34)
    assert names["centre height"] == pytest.approx(8.0)
    assert names["trunk lean (rad)"] == pytest.approx(0.0)
    assert names["left wrist height over centre"] == pytest.approx(lw[1] - 8.0)


def test_body_joints_leave_out_the_ik_targets():
    idx = metrics.body_joint_indices()
    names = [STANDARD.names[i] for i in idx]
    assert len(idx) == 22
    assert not any("ＩＫ" in n for n in names)
    assert "左つま先" in names and "センター" in names
