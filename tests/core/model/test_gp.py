# SPDX-License-Identifier: GPL-3.0-or-later
"""gp.py: the shared-grid path equals the general stacked path; gradients equal finite
differences; the predictive has the right normaliser; fits recover known noise."""
import math

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from machinedancing.core.model import gp, gp_posterior

S = 48
GRID = -0.5 + (np.arange(S) + 0.5) / 32.0      # windows.GRID_T
THETAS = [
    np.log([0.1, 25.0, 1.0]),    # ordinary
    np.log([1e-3, 1e4, 1.0]),    # both on bounds: tiny noise, white kernel
    np.log([1e-3, 1e-2, 1.0]),   # tiny noise, nearly constant kernel (ill-conditioned K_f)
    np.log([3.0, 1.0, 1.0]),     # large noise, smooth
    np.log([0.02, 60.0, 4.0]),   # a large signal amplitude
    np.log([0.05, 10.0, 0.2]),   # a small one
]


pytestmark = pytest.mark.usefixtures("one_blas_thread")


def _cluster(rng, m, d, noise=0.3):
    """m windows (m,S,d): one smooth random function plus white noise."""
    basis = np.stack([np.sin((j + 1) * 2.1 * GRID + j) for j in range(4)], axis=1)   # (S,4)
    f = basis @ rng.standard_normal((4, d)) * 0.6
    return f[None] + noise * rng.standard_normal((m, S, d))


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-12)))


def _dense_logpdf(times, values, theta):
    """Reference: the stacked likelihood by scipy's multivariate normal, column by column."""
    noise, lam, amp = gp.theta_to_params(theta)
    k = gp.kernel(times, times, theta) + noise * np.eye(len(times))
    return sum(multivariate_normal(mean=np.zeros(len(times)), cov=k).logpdf(values[:, j])
               for j in range(values.shape[1]))


def test_general_likelihood_matches_dense_reference():
    rng = np.random.default_rng(1)
    y = _cluster(rng, 3, 4)
    times, values = np.tile(GRID, 3), y.reshape(-1, 4)
    for theta in THETAS:
        assert _rel(gp.log_likelihood_general(theta, times, values),
                    _dense_logpdf(times, values, theta)) < 1e-9


def test_noise_is_per_observation_not_per_equal_time():
    # two windows on the same times: K must be J⊗K_f + σ²I, not k + σ² [t_i == t_j]
    rng = np.random.default_rng(2)
    y = _cluster(rng, 2, 3)
    theta = np.log([0.2, 30.0, 1.0])
    noise, lam, amp = gp.theta_to_params(theta)
    times = np.tile(GRID, 2)
    right = gp.kernel(times, times, theta) + noise * np.eye(2 * S)
    wrong = gp.kernel(times, times, theta) + noise * (times[:, None] == times[None, :])
    vals = y.reshape(-1, 3)
    ll = gp.log_likelihood_general(theta, times, vals)
    ref_right = sum(multivariate_normal(cov=right).logpdf(vals[:, j]) for j in range(3))
    ref_wrong = sum(multivariate_normal(cov=wrong, allow_singular=True).logpdf(vals[:, j])
                    for j in range(3))
    assert abs(ll - ref_right) < 1e-8 * abs(ref_right)
    assert abs(ll - ref_wrong) > 1.0


@pytest.mark.parametrize("m", [1, 2, 9])
def test_grid_and_general_likelihood_and_gradient_agree(m):
    rng = np.random.default_rng(10 + m)
    d = 5
    y = _cluster(rng, m, d)
    stats = gp.GridStatistics.from_windows(y, GRID)
    for theta in THETAS:
        ll_grid, g_grid = gp.log_likelihood_grid(theta, stats, eval_gradient=True)
        ll_gen, g_gen = gp.log_likelihood_general(theta, np.tile(GRID, m), y.reshape(-1, d),
                                                  eval_gradient=True)
        assert _rel(ll_grid, ll_gen) < 1e-8
        scale = max(1.0, float(np.max(np.abs(g_gen))))   # relative to the gradient's size
        assert np.max(np.abs(g_grid - g_gen)) < 1e-8 * scale, (theta, g_grid, g_gen)
        assert gp.log_likelihood_windows(theta, y, GRID) == pytest.approx(ll_grid, rel=1e-14)


@pytest.mark.parametrize("path", ["grid", "general"])
def test_gradients_match_finite_differences(path):
    rng = np.random.default_rng(3)
    m, d = 4, 3
    y = _cluster(rng, m, d)
    stats = gp.GridStatistics.from_windows(y, GRID)
    # the general path also on irregular times, different per window
    times = np.concatenate([np.sort(rng.uniform(-0.5, 1.0, 20)) for _ in range(m)])
    values = rng.standard_normal((times.size, d))

    def f(theta):
        if path == "grid":
            return gp.log_likelihood_grid(theta, stats, eval_gradient=True)
        return gp.log_likelihood_general(theta, times, values, eval_gradient=True)

    eps = 1e-5
    for theta in THETAS:
        _, grad = f(theta)
        fd = np.array([(f(theta + e)[0] - f(theta - e)[0]) / (2 * eps) for e in eps * np.eye(3)])
        assert np.max(np.abs(fd - grad)) < 1e-5 * max(1.0, float(np.max(np.abs(grad)))), (theta, fd, grad)


def test_predictive_paths_agree_on_grid_and_at_any_times():
    rng = np.random.default_rng(4)
    m, d = 6, 4
    y = _cluster(rng, m, d)
    new_grid = _cluster(rng, 5, d)
    t_new = np.sort(rng.uniform(-0.5, 1.0, 37))
    new_any = rng.standard_normal((3, 37, d))
    for theta in THETAS:
        grid = gp_posterior.GridPosterior.from_windows(y, GRID, theta)
        general = gp_posterior.GeneralPosterior(np.tile(GRID, m), y.reshape(-1, d), theta)
        assert _rel(grid.log_predictive(new_grid), general.log_predictive_at(GRID, new_grid)) < 1e-8
        assert _rel(grid.log_predictive_at(t_new, new_any), general.log_predictive_at(t_new, new_any)) < 1e-8
        scale = float(np.max(np.abs(general.mean(t_new))))
        assert np.max(np.abs(grid.mean(t_new) - general.mean(t_new))) < 1e-8 * scale
        assert np.max(np.abs(grid.covariance(t_new) - general.covariance(t_new))) < 1e-8


def test_predictive_density_has_the_khat_normaliser():
    # eq. (7) corrected: matrix normal with mean Aᵀ K⁻¹ D*, covariance K̂ = B − Aᵀ K⁻¹ A
    rng = np.random.default_rng(5)
    m, d = 3, 2
    y = _cluster(rng, m, d)
    theta = np.log([0.15, 20.0, 1.0])
    noise, lam, amp = gp.theta_to_params(theta)
    t_new = np.linspace(-0.4, 0.9, 11)
    times = np.tile(GRID, m)
    k = gp.kernel(times, times, theta) + noise * np.eye(times.size)
    a = gp.kernel(times, t_new, theta)                       # no noise term
    b = gp.kernel(t_new, t_new, theta) + noise * np.eye(t_new.size)
    mean = a.T @ np.linalg.solve(k, y.reshape(-1, d))
    khat = b - a.T @ np.linalg.solve(k, a)
    new = rng.standard_normal((t_new.size, d))
    ref = sum(multivariate_normal(mean=mean[:, j], cov=khat).logpdf(new[:, j]) for j in range(d))
    post = gp_posterior.GridPosterior.from_windows(y, GRID, theta)
    assert post.log_predictive_at(t_new, new) == pytest.approx(ref, rel=1e-10)
    assert gp_posterior.GeneralPosterior(times, y.reshape(-1, d), theta).log_predictive_at(t_new, new) == \
        pytest.approx(ref, rel=1e-10)


def test_leave_one_out_equals_refitting_without_the_window():
    rng = np.random.default_rng(6)
    y = _cluster(rng, 7, 3)
    theta = np.log([0.1, 40.0, 1.0])
    post = gp_posterior.GridPosterior.from_windows(y, GRID, theta)
    loo = post.log_predictive_loo(y)
    ref = [gp_posterior.GridPosterior.from_windows(np.delete(y, i, axis=0), GRID, theta).log_predictive(y[i])
           for i in range(7)]
    assert _rel(loo, ref) < 1e-10
    # a member scores higher when it is included (self-inclusion bias) than left out
    assert np.all(post.log_predictive(y) > loo)
    # a singleton's leave-one-out density is the prior's
    single = gp_posterior.GridPosterior.from_windows(y[:1], GRID, theta)
    prior = gp_posterior.GridPosterior(GRID, np.zeros((S, 3)), 0, theta)
    assert single.log_predictive_loo(y[:1])[0] == pytest.approx(prior.log_predictive(y[0]), rel=1e-12)


def test_posterior_depends_only_on_count_and_mean_window():
    rng = np.random.default_rng(7)
    y = _cluster(rng, 5, 3)
    theta = np.log([0.2, 15.0, 1.0])
    a = gp_posterior.GridPosterior.from_windows(y, GRID, theta)
    b = gp_posterior.GridPosterior(GRID, y.mean(axis=0), 5, theta)
    shuffled = y[::-1].copy()
    shuffled[0] += 0.5
    shuffled[1] -= 0.5                                 # same mean, different windows
    c = gp_posterior.GridPosterior.from_windows(shuffled, GRID, theta)
    probe = rng.standard_normal((4, S, 3))
    assert np.allclose(a.log_predictive(probe), b.log_predictive(probe), rtol=1e-13)
    assert np.allclose(a.log_predictive(probe), c.log_predictive(probe), rtol=1e-12)


def test_posterior_mean_recovers_the_function_and_samples_are_seeded():
    rng = np.random.default_rng(8)
    truth = lambda t: np.stack([np.sin(4 * t), np.cos(3 * t)], axis=1)
    y = truth(GRID)[None] + 0.3 * rng.standard_normal((40, S, 2))
    fit = gp.fit_theta_grid(gp.GridStatistics.from_windows(y, GRID))
    post = gp_posterior.GridPosterior.from_windows(y, GRID, fit.theta)
    t_frames = np.linspace(-0.5, 0.99, 83)            # a song's frame times, off the grid
    err = np.max(np.abs(post.mean(t_frames) - truth(t_frames)))
    assert err < 0.12
    s1 = post.sample(t_frames, np.random.default_rng(3))
    s2 = post.sample(t_frames, np.random.default_rng(3))
    s3 = post.sample(t_frames, np.random.default_rng(4))
    assert s1.shape == (83, 2) and np.array_equal(s1, s2) and not np.allclose(s1, s3)
    # samples spread as the posterior covariance says
    many = post.sample(t_frames, np.random.default_rng(0), size=2000)
    emp_var = many.var(axis=0).mean(axis=1)
    assert np.allclose(emp_var, np.diag(post.covariance(t_frames)), rtol=0.2, atol=1e-4)
    # the prior (count 0) has mean zero and variance b² + a²
    prior = gp_posterior.GridPosterior(GRID, np.zeros((S, 2)), 0, fit.theta)
    assert np.all(prior.mean(t_frames) == 0)
    assert np.allclose(np.diag(prior.covariance(t_frames)), gp.OFFSET_VAR + gp.theta_to_params(fit.theta)[2])


def test_fit_recovers_noise_and_paths_fit_the_same_theta():
    rng = np.random.default_rng(9)
    y = _cluster(rng, 30, 6, noise=0.04)
    fit = gp.fit_theta_grid(gp.GridStatistics.from_windows(y, GRID))
    noise, lam, amp = gp.theta_to_params(fit.theta)
    assert noise == pytest.approx(0.04 ** 2, rel=0.1)
    assert not fit.at_bound
    # the dance vocabularies' bound is the floor: σ² is held there, the other two still fit
    pinned = gp.fit_theta_grid(gp.GridStatistics.from_windows(y, GRID),
                               bounds=gp.theta_bounds(gp.DANCE_NOISE_VAR_MAX))
    assert gp.DANCE_NOISE_VAR_MAX == gp.NOISE_VAR_MIN
    assert gp.theta_to_params(pinned.theta)[0] == pytest.approx(gp.NOISE_VAR_MIN, rel=1e-9)
    assert gp.theta_to_params(pinned.theta)[1] == pytest.approx(lam, rel=0.5)
    assert pinned.log_likelihood < fit.log_likelihood
    with pytest.raises(ValueError, match="NOISE_VAR_MIN"):
        gp.theta_bounds(gp.NOISE_VAR_MIN / 2)
    small = y[:3, :, :2]
    start = gp.DEFAULT_STARTS[:1]
    a = gp.fit_theta_grid(gp.GridStatistics.from_windows(small, GRID), starts=start)
    b = gp.fit_theta_general(np.tile(GRID, 3), small.reshape(-1, 2), starts=start)
    assert np.allclose(a.theta, b.theta, atol=1e-5)
    assert a.log_likelihood == pytest.approx(b.log_likelihood, rel=1e-10)
    # the optimum is a stationary point (or on a bound)
    _, g = gp.log_likelihood_grid(fit.theta, gp.GridStatistics.from_windows(y, GRID), True)
    assert np.max(np.abs(g)) < 1e-2


def test_fit_on_one_smooth_window_stays_finite_and_bounded():
    # a single noiseless window would drive σ² to zero: the bound must hold it
    y = np.sin(3 * GRID)[None, :, None] * np.ones((1, 1, 4))
    fit = gp.fit_theta_grid(gp.GridStatistics.from_windows(y, GRID))
    lo, hi = np.array(gp.THETA_BOUNDS).T
    assert np.all(fit.theta >= lo - 1e-12) and np.all(fit.theta <= hi + 1e-12)
    assert np.isfinite(fit.log_likelihood)
    assert fit.at_bound and fit.theta[0] == pytest.approx(lo[0])
    post = gp_posterior.GridPosterior.from_windows(y, GRID, fit.theta)
    assert np.all(np.isfinite(post.log_predictive(np.zeros((2, S, 4)))))


def test_bad_shapes_are_rejected():
    post = gp_posterior.GridPosterior(GRID, np.zeros((S, 3)), 2, np.log([0.1, 10.0, 1.0]))
    with pytest.raises(ValueError):
        post.log_predictive(np.zeros((2, S - 1, 3)))
    with pytest.raises(ValueError):
        post.log_predictive(np.zeros((2, S, 4)))
    with pytest.raises(ValueError):
        gp.theta_to_params([0.0, math.nan, 0.0])
    with pytest.raises(ValueError):
        gp_posterior.GridPosterior(GRID, np.zeros((S - 2, 3)), 2, np.log([0.1, 10.0, 1.0]))


def test_gram_form_equals_direct_form():
    rng = np.random.default_rng(11)
    y = _cluster(rng, 8, 5)
    probe = _cluster(rng, 6, 5)
    grams = gp_posterior.window_grams(probe)
    member_grams = gp_posterior.window_grams(y)
    for theta in THETAS:
        for m in (1, 2, 8):
            post = gp_posterior.GridPosterior.from_windows(y[:m], GRID, theta)
            assert _rel(post.log_predictive(probe, grams), post.log_predictive(probe)) < 1e-9
            assert _rel(post.log_predictive_loo(y[:m], member_grams[:m]),
                        post.log_predictive_loo(y[:m])) < 1e-9


def test_many_posteriors_score_as_each_does():
    rng = np.random.default_rng(12)
    probe = _cluster(rng, 9, 4)
    grams = gp_posterior.window_grams(probe)
    posts = [gp_posterior.GridPosterior.from_windows(_cluster(rng, m, 4), GRID, th)
             for m, th in zip((1, 3, 7, 2, 5, 4), THETAS)]
    many = gp_posterior.log_predictive_many(posts, probe, grams)
    each = np.stack([p.log_predictive(probe) for p in posts], axis=1)
    assert many.shape == (9, len(posts))
    assert _rel(many, each) < 1e-9


def test_amplitude_scales_the_prior_and_is_fitted():
    # the prior's variance is b² + a²; a cluster of large motions fits a large a²
    prior = gp_posterior.GridPosterior(GRID, np.zeros((S, 2)), 0, np.log([0.01, 25.0, 3.0]))
    assert np.allclose(np.diag(prior.covariance(GRID)), gp.OFFSET_VAR + 3.0)
    rng = np.random.default_rng(13)
    big = 3.0 * _cluster(rng, 12, 5, noise=0.02)
    fit = gp.fit_theta_grid(gp.GridStatistics.from_windows(big, GRID))
    assert gp.theta_to_params(fit.theta)[2] > 2.0
