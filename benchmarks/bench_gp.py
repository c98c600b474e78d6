# SPDX-License-Identifier: GPL-3.0-or-later
"""GP and vocabulary speed: shared-grid versus general path on one cluster, and hard EM.

- one cluster of M = 50 windows, S = 48, d = 79 (a dance vocabulary): log-likelihood
  + gradient and the hyperparameter fit by the shared-grid path (sufficient
  statistics, O(S³ + M·S·d)) and by the general path (stacked (M·S)² Cholesky),
  seconds each and the ratio;
- ``fit_vocabulary`` on synthetic training sets of the typical size: N = 300 dance
  windows (d = 79) and N = 50 music windows (d = 32), K given and K chosen by BIC.
"""
from __future__ import annotations

import time

import numpy as np

from benchmarks.common import best_of
from machinedancing.core.model import gp, vocabulary

S = 48
GRID = -0.5 + (np.arange(S) + 0.5) / 32.0      # windows.GRID_T


def _cluster(m: int, d: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    basis = np.stack([np.sin((j + 1) * 2.3 * GRID + j) for j in range(5)], axis=1)
    f = basis @ rng.standard_normal((5, d)) * 0.5
    return f[None] + 0.3 * rng.standard_normal((m, S, d))


def _synthetic_set(n: int, d: int, k: int, seed: int):
    rng = np.random.default_rng(seed)
    counts = rng.multinomial(n - 3 * k, np.ones(k) / k) + 3
    labels = np.repeat(np.arange(k), counts)
    rng.shuffle(labels)
    motifs = []
    for _ in range(k):
        basis = np.stack([np.sin((j + 1) * 2.3 * GRID + rng.uniform(0, 6)) for j in range(5)], axis=1)
        motifs.append(basis @ rng.standard_normal((5, d)) * 0.5)
    noise = rng.uniform(0.2, 0.6, k)
    y = np.stack([motifs[c] + noise[c] * rng.standard_normal((S, d)) for c in labels])
    return (y - y.mean(axis=(0, 1))) / y.std(axis=(0, 1)), labels


def bench_grid_versus_general_one_cluster():
    m, d = 50, 79
    y = _cluster(m, d)
    theta = np.array(gp.DEFAULT_STARTS[0])
    times, values = np.tile(GRID, m), y.reshape(-1, d)

    def grid():   # statistics included: O(M·S·d), then O(S³ + S²·d)
        return gp.log_likelihood_grid(theta, gp.GridStatistics.from_windows(y, GRID), True)

    def general():
        return gp.log_likelihood_general(theta, times, values, True)

    with gp.single_threaded_blas():       # as fit_theta_grid / fit_vocabulary run it
        ll_grid, g_grid = grid()
        t_grid = best_of(grid, repeat=20)
    ll_gen, g_gen = general()
    t_gen = best_of(general, repeat=3)

    start = (gp.DEFAULT_STARTS[0],)                  # one start for both, so the fits compare
    t0 = time.perf_counter()
    fit_grid = gp.fit_theta_grid(gp.GridStatistics.from_windows(y, GRID), starts=start)
    t_fit_grid = time.perf_counter() - t0
    t0 = time.perf_counter()
    fit_gen = gp.fit_theta_general(times, values, starts=start)
    t_fit_gen = time.perf_counter() - t0
    return {
        "windows M": m, "dims d": d, "stacked observations M*S": m * S,
        "loglik+grad shared grid (s)": t_grid,
        "loglik+grad general (s)": t_gen,
        "loglik+grad ratio general/grid": t_gen / t_grid,
        "loglik relative difference": abs(ll_grid - ll_gen) / abs(ll_gen),
        "gradient max relative difference": float(np.max(np.abs(g_grid - g_gen) / np.abs(g_gen))),
        "fit shared grid (s)": t_fit_grid,
        "fit general (s)": t_fit_gen,
        "fit ratio general/grid": t_fit_gen / t_fit_grid,
        "fit evaluations grid": fit_grid.n_evaluations,
        "fit evaluations general": fit_gen.n_evaluations,
        "fit theta max difference": float(np.max(np.abs(fit_grid.theta - fit_gen.theta))),
    }


def _ari(a, b) -> float:
    a = np.unique(a, return_inverse=True)[1]
    b = np.unique(b, return_inverse=True)[1]
    table = np.zeros((a.max() + 1, b.max() + 1))
    np.add.at(table, (a, b), 1)
    comb = lambda x: x * (x - 1) / 2.0
    sa, sb, sij = comb(table.sum(1)).sum(), comb(table.sum(0)).sum(), comb(table).sum()
    exp = sa * sb / comb(a.size)
    return float((sij - exp) / (0.5 * (sa + sb) - exp))


def bench_fit_vocabulary():
    out = {}
    for name, n, d, k in (("dance N=300 d=79", 300, 79, 16), ("music N=50 d=32", 50, 32, 6)):
        y, truth = _synthetic_set(n, d, k, seed=1)
        t0 = time.perf_counter()
        given = vocabulary.fit_vocabulary(y, GRID, k, seed=0)
        out[f"{name} K={k} given (s)"] = time.perf_counter() - t0
        out[f"{name} K={k} given ARI"] = _ari(truth, given.labels)
        t0 = time.perf_counter()
        chosen = vocabulary.fit_vocabulary(y, GRID, None, seed=0)
        out[f"{name} K by BIC (s)"] = time.perf_counter() - t0
        out[f"{name} K by BIC: chosen K (true {k})"] = chosen.n_clusters
        out[f"{name} K by BIC: candidates tried"] = len(chosen.candidates)
        out[f"{name} K by BIC ARI"] = _ari(truth, chosen.labels)
    return out
