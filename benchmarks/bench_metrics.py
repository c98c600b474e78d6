# SPDX-License-Identifier: GPL-3.0-or-later
"""Speed of the evaluation metrics on a 3-minute dance (30 fps, 22 body joints)."""
from __future__ import annotations

import time

import numpy as np


def bench_metrics_three_minute_dance() -> dict:
    from machinedancing.core.evaluation import metrics, protocol
    from machinedancing.core.music.beats import BeatGrid
    from machinedancing.core.motion.skeleton import STANDARD

    fps, seconds = 30.0, 180.0
    T = int(fps * seconds)
    rng = np.random.default_rng(0)
    body = metrics.body_joint_indices()
    rest = STANDARD.rest_heads[body]
    joints = rest[None] + np.cumsum(rng.normal(scale=0.05, size=(T, body.size, 3)), axis=0)
    grid = BeatGrid.from_bpm(136.0, 0.3, seconds)
    times = np.arange(T) / fps
    out = {}
    t0 = time.perf_counter()
    metrics.beat_alignment(joints, fps, grid.times)
    out["beat alignment, both forms (ms)"] = 1e3 * (time.perf_counter() - t0)
    t0 = time.perf_counter()
    metrics.join_jerk(joints, fps, grid.time_to_position(times))
    metrics.foot_skating(joints, fps, [protocol._BODY_NAMES.index(n) for n, _ in metrics.SOLE_JOINTS],
                         [h for _, h in metrics.SOLE_JOINTS])
    out["jerk at joins + foot skating (ms)"] = 1e3 * (time.perf_counter() - t0)
    bars = np.arange(1, grid.num_bars - 1)
    t0 = time.perf_counter()
    kin, geo = protocol.window_features(joints, times, grid, bars, fps)
    metrics.feature_frechet_distance(kin, kin[::-1] * 1.1)
    metrics.feature_frechet_distance(geo, geo[::-1] * 1.1)
    out[f"features + FID_k, FID_g of {bars.size} windows (ms)"] = 1e3 * (time.perf_counter() - t0)
    windows = rng.normal(size=(bars.size, 24, body.size, 3))
    train = rng.normal(size=(300, 24, body.size, 3))
    t0 = time.perf_counter()
    metrics.novelty(windows, train)
    metrics.diversity(windows)
    out[f"novelty vs 300 windows + diversity of {bars.size} (ms)"] = 1e3 * (time.perf_counter() - t0)
    return out
