# SPDX-License-Identifier: GPL-3.0-or-later
import numpy as np
import pytest

from machinedancing.core.model import blend
from machinedancing.core.motion import quat
from machinedancing.core.motion.skeleton import POSE_DIM, POSE_ROTATION_BONES, pose_rotation_slice

ROT = [pose_rotation_slice(k) for k in range(len(POSE_ROTATION_BONES))]


def smooth_window_fn(seed):
    """A smooth pose function of normalised time t (T,) -> (T, 79), different per seed."""
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(19, 3))
    amp = rng.uniform(0.2, 0.8, size=19)
    phase = rng.uniform(0, 2 * np.pi, size=19)
    base = quat.normalize(rng.normal(size=(19, 4)))
    pos_amp = rng.normal(size=3)

    def f(t):
        t = np.asarray(t, dtype=float)
        pose = np.empty((t.size, POSE_DIM))
        pose[:, :3] = pos_amp * np.sin(2 * np.pi * t[:, None] + phase[:3])
        ang = amp * np.sin(2 * np.pi * t[:, None] + phase)          # (T, 19)
        q = quat.multiply(base, quat.from_axis_angle(axes, ang))     # (T, 19, 4)
        for k, cols in enumerate(ROT):
            pose[:, cols] = q[:, k]
        return pose
    return f


def song_positions(num_frames=400, fps=30.0, bpm=136.0, start=-0.3):
    """Bar positions of frames at fps for a song with a gently changing tempo."""
    times = np.arange(num_frames) / fps
    bars_per_s = bpm / 60.0 / 4.0 * (1.0 + 0.1 * np.sin(times / 3.0))
    return start + np.concatenate([[0.0], np.cumsum(bars_per_s[:-1] / fps)])


def make_blend(positions, bars, fns, sign_flip=None):
    frames = blend.window_frames(positions, bars)
    poses = []
    for n, ((idx, t), f) in enumerate(zip(frames, fns)):
        p = f(t)
        if sign_flip is not None and sign_flip[n]:
            for cols in ROT:
                p[:, cols] *= -1
        poses.append(p)
    return blend.blend_windows(positions.size, frames, poses), frames


def max_rotation_step(pose):
    """(T-1,) largest per-bone rotation angle between consecutive frames, plus position step."""
    steps = [quat.angle_between(pose[1:, c], pose[:-1, c]) for c in ROT]
    return np.max(steps, axis=0) + np.linalg.norm(np.diff(pose[:, :3], axis=0), axis=1)


def test_weights_of_overlapping_neighbours_sum_to_one():
    t = np.linspace(0.5, 0.999, 50)
    np.testing.assert_allclose(blend.crossfade_weight(t) + blend.crossfade_weight(t - 1.0), 1.0)
    np.testing.assert_allclose(blend.crossfade_weight(np.array([-0.5, -0.25, 0.0, 0.49, 0.75, 1.0])),
                               [0.0, 0.5, 1.0, 1.0, 0.5, 0.0])


def test_frames_map_to_their_bar_normalised_time_and_fade_on_a_changing_tempo():
    """Times of bar 2 (bars of 2.0, 1.6, 2.4, 1.2 s): window 2 at t = position - 2; from t = 0.5
    also window 3 at t - 1, fading in linearly (0.5 at t = 0.75, 1 at the bar's end)."""
    from machinedancing.core.music.beats import BeatGrid

    lengths = np.array([2.0, 1.6, 2.4, 1.2])
    starts = np.concatenate([[0.7], 0.7 + np.cumsum(lengths)])
    beat_times = np.concatenate([s + np.arange(4) * L / 4 for s, L in zip(starts[:-1], lengths)] + [starts[-1:]])
    grid = BeatGrid.from_beats(beat_times, np.arange(beat_times.size) % 4 == 0)
    times = np.array([starts[2], starts[2] + 0.25 * lengths[2], starts[2] + 0.75 * lengths[2], starts[3] - 1e-9])
    (idx2, t2), (idx3, t3), (idx4, _) = blend.window_frames(grid.time_to_position(times), np.array([2, 3, 4]))
    np.testing.assert_array_equal(idx2, [0, 1, 2, 3])
    np.testing.assert_allclose(t2, [0.0, 0.25, 0.75, 1.0], atol=1e-8)
    np.testing.assert_array_equal(idx3, [2, 3])
    np.testing.assert_allclose(t3, t2[2:] - 1.0)
    assert idx4.size == 0
    np.testing.assert_allclose(blend.crossfade_weight(t3), [0.5, 1.0], atol=1e-7)
    np.testing.assert_allclose(blend.crossfade_weight(t2), [1.0, 1.0, 0.5, 0.0], atol=1e-7)


def test_output_is_unit_quaternions_and_windows_cover_their_span():
    positions = song_positions()
    bars = np.arange(0, int(np.floor(positions[-1] + 0.5)) + 1)
    fns = [smooth_window_fn(s) for s in range(bars.size)]
    out, frames = make_blend(positions, bars, fns)
    assert out.shape == (positions.size, POSE_DIM)
    for cols in ROT:
        np.testing.assert_allclose(np.linalg.norm(out[:, cols], axis=1), 1.0, atol=1e-12)
    # on beats 1-2 of a bar (t in [0, 0.5)) the bar's own window plays alone
    for n, (idx, t) in enumerate(frames):
        alone = (t >= 0.0) & (t < 0.5)
        expected = fns[n](t[alone])
        got = out[idx[alone]]
        np.testing.assert_allclose(got[:, :3], expected[:, :3], atol=1e-12)
        for cols in ROT:
            np.testing.assert_allclose(np.abs(np.sum(got[:, cols] * expected[:, cols], axis=1)), 1.0, atol=1e-12)


def test_overlap_is_nlerp_with_linear_weight_and_ignores_quaternion_signs():
    positions = song_positions()
    bars = np.arange(0, int(np.floor(positions[-1] + 0.5)) + 1)
    fns = [smooth_window_fn(10 + s) for s in range(bars.size)]
    out, frames = make_blend(positions, bars, fns)
    flipped, _ = make_blend(positions, bars, fns, sign_flip=[n % 2 == 1 for n in range(bars.size)])
    for cols in ROT:
        np.testing.assert_allclose(np.abs(np.sum(out[:, cols] * flipped[:, cols], axis=1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(out[:, :3], flipped[:, :3], atol=1e-12)
    n = 1
    bar = bars[n]
    sel = (positions >= bar + 0.5) & (positions < bar + 1.0)
    t = positions[sel] - bar
    a, b = fns[n](t), fns[n + 1](t - 1.0)
    w = 2 * t - 1
    np.testing.assert_allclose(out[sel, :3], (1 - w)[:, None] * a[:, :3] + w[:, None] * b[:, :3], atol=1e-12)
    for cols in ROT:
        # one sign for the incoming window over the whole overlap, chosen by the weighted
        # dot product with the outgoing one (per-frame flips would jump)
        qb = b[:, cols] * np.sign(np.sum((1 - w)[:, None] * a[:, cols] * b[:, cols]))
        expected = quat.normalize((1 - w)[:, None] * a[:, cols] + w[:, None] * qb)
        np.testing.assert_allclose(np.abs(np.sum(out[sel][:, cols] * expected, axis=1)), 1.0, atol=1e-12)


def test_joins_are_as_smooth_as_window_interiors_and_a_hard_cut_is_not():
    positions = song_positions(num_frames=600)
    bars = np.arange(0, int(np.floor(positions[-1] + 0.5)) + 1)
    fns = [smooth_window_fn(20 + s) for s in range(bars.size)]
    out, _ = make_blend(positions, bars, fns)
    step = max_rotation_step(out)                         # step[i]: frame i -> i+1
    frac = positions - np.floor(positions)
    # steps crossing the start (t=0.5) or the end (t=1.0) of a cross-fade
    crosses = ((frac[:-1] < 0.5) & (frac[1:] >= 0.5)) | (np.floor(positions[1:]) > np.floor(positions[:-1]))
    crosses &= (positions[:-1] > bars[0]) & (positions[1:] < bars[-1] + 0.5)
    assert crosses.sum() >= 6
    interior = ~crosses
    assert step[crosses].max() <= 1.5 * step[interior].max()

    # the same measure sees a hard cut at the bar line (no cross-fade)
    cut = np.empty_like(out)
    for n, f in enumerate(fns):
        sel = (positions >= bars[n] - 0.5) & (positions < bars[n] + 0.5) if n else positions < bars[0] + 0.5
        if n == bars.size - 1:
            sel = positions >= bars[n] - 0.5
        cut[sel] = f(positions[sel] - bars[n])
    cut_step = max_rotation_step(cut)
    cut_joins = np.floor(positions[1:] + 0.5) > np.floor(positions[:-1] + 0.5)
    assert cut_step[cut_joins].max() > 3.0 * cut_step[~cut_joins].max()


def test_ends_hold_the_edge_poses():
    positions = np.linspace(-2.0, 4.0, 200)
    bars = np.array([0, 1, 2])
    fns = [smooth_window_fn(30 + s) for s in range(3)]
    out, _ = make_blend(positions, bars, fns)
    before = positions < -0.5
    after = positions > 3.0
    assert before.any() and after.any()
    first, last = fns[0](np.array([-0.5]))[0], fns[2](np.array([1.0]))[0]
    np.testing.assert_allclose(out[before, :3], np.broadcast_to(first[:3], (before.sum(), 3)), atol=1e-12)
    np.testing.assert_allclose(out[after, :3], np.broadcast_to(last[:3], (after.sum(), 3)), atol=1e-12)
    for cols in ROT:
        np.testing.assert_allclose(np.abs(out[before][:, cols] @ first[cols]), 1.0, atol=1e-12)


def test_rejects_gaps_between_windows():
    with pytest.raises(ValueError):
        blend.window_frames(np.linspace(0, 3, 10), np.array([0, 2]))
