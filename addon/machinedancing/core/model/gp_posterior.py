# SPDX-License-Identifier: GPL-3.0-or-later
"""GP posteriors and predictive densities: of f given a cluster's windows, and of new windows.

The predictive of a new window D at times t' is the matrix normal with mean Aᵀ K⁻¹ D* and
row covariance K̂ = B - Aᵀ K⁻¹ A (A the cross-covariance, B = k(t', t') + σ² I), normalised
by |K̂| (see :mod:`.gp` for the model, θ and the two paths).  ``GridPosterior``: all M
windows on one grid, the posterior depending only on (M, ȳ); ``GeneralPosterior``: any times.

Shapes: S grid samples, M windows, d output dimensions, T query times, N windows scored at
once.  No explicit inverses, except the Gram form of the grid predictive, which needs the
precision matrix itself (see ``_matrix_normal_logpdf_grams``).
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import cho_solve, cholesky, solve_triangular

from .gp import (_LOG_2PI, OFFSET_VAR, GridStatistics, _as_window_stack, _chol, rbf_kernel,
                 theta_to_params)

__all__ = ["GridPosterior", "GeneralPosterior", "window_grams", "log_predictive_many"]


def _matrix_normal_logpdf(z: np.ndarray, chol: np.ndarray) -> np.ndarray:
    """log N of residuals ``z (N,T,d)`` with row covariance L Lᵀ (``chol (T,T)``), columns iid.

    Returns (N,).  One batched triangular solve over all N·d right-hand sides.
    """
    nwin, tlen, d = z.shape
    rhs = np.ascontiguousarray(z.transpose(1, 0, 2)).reshape(tlen, nwin * d)
    w = solve_triangular(chol, rhs, lower=True, check_finite=False).reshape(tlen, nwin, d)
    quad = np.einsum("tnd,tnd->n", w, w)
    logdet = 2.0 * np.sum(np.log(np.diag(chol)))
    return -0.5 * quad - 0.5 * d * logdet - 0.5 * tlen * d * _LOG_2PI


def window_grams(windows) -> np.ndarray:
    """Per-window Gram matrices Σ_d Y[:, d] Y[:, d]ᵀ: ``windows (N,S,d)`` -> (N,S,S)."""
    y = np.asarray(windows, dtype=float)
    if y.ndim != 3:
        raise ValueError(f"windows must be (N, S, d), got {y.shape}")
    return y @ y.transpose(0, 2, 1)


def _matrix_normal_logpdf_grams(y, grams, lin, offset, chol) -> np.ndarray:
    """As :func:`_matrix_normal_logpdf` for residuals Z_n = lin @ Y_n − offset, from Grams.

    ``y (N,S,d)``, ``grams (N,S,S)`` = Y_n Y_nᵀ, ``lin (S,S)`` or None (the identity),
    ``offset (S,d)``, ``chol (S,S)`` the factor L of the row covariance C.  With
    W = L⁻¹ lin and V = L⁻¹ offset (triangular solves against lin and offset),
    tr(Zᵀ C⁻¹ Z) = ⟨WᵀW, G_n⟩ − 2 ⟨WᵀV, Y_n⟩ + ‖V‖²: O(S³) once, then O(S² + S·d) per
    window, instead of O(S²·d) per window.  The form needs the S×S matrix WᵀW =
    linᵀ C⁻¹ lin itself (it is applied to N Gram matrices); for lin = I that is C⁻¹,
    built from W = L⁻¹: the one inverse gp forms, of a C ⪰ σ² I whose condition
    number is below 1 + 1/M (a posterior from M ≥ 1 windows; callers score the
    prior, M = 0, without Grams).
    """
    nwin, s, d = y.shape
    if grams.shape != (nwin, s, s):
        raise ValueError(f"grams must be ({nwin}, {s}, {s}), got {grams.shape}")
    w = solve_triangular(chol, np.eye(s) if lin is None else lin, lower=True, check_finite=False)
    v = solve_triangular(chol, offset, lower=True, check_finite=False)
    q_mat = w.T @ w                                                        # linᵀ C⁻¹ lin
    r_mat = w.T @ v                                                        # linᵀ C⁻¹ offset
    quad = (grams.reshape(nwin, -1) @ q_mat.reshape(-1)
            - 2.0 * (y.reshape(nwin, -1) @ r_mat.reshape(-1))
            + float(np.sum(v * v)))
    logdet = 2.0 * np.sum(np.log(np.diag(chol)))
    return -0.5 * quad - 0.5 * d * logdet - 0.5 * s * d * _LOG_2PI


def log_predictive_many(posteriors, windows, grams) -> np.ndarray:
    """Predictive log density of ``windows (N,S,d)`` under each of ``posteriors`` (K
    :class:`GridPosterior` on one grid, each with count ≥ 1) -> (N, K).

    The Gram form of :meth:`GridPosterior.log_predictive` for all K at once: with
    Q_k = C_k⁻¹ (S,S) and R_k = C_k⁻¹ μ_k (S,d) of each posterior, the quadratic
    forms of all N windows are two matrix products, ``grams (N,S,S)`` @ [Q_k] and
    ``windows`` @ [R_k]: O(N·K·S·(S + d)) in two BLAS calls instead of K passes.
    """
    y = np.asarray(windows, dtype=float)
    nwin, s, d = y.shape
    if grams.shape != (nwin, s, s):
        raise ValueError(f"grams must be ({nwin}, {s}, {s}), got {grams.shape}")
    forms = [p.predictive_quadratic_form() for p in posteriors]
    q = np.stack([f[0].reshape(-1) for f in forms], axis=1)              # (S², K)
    r = np.stack([f[1].reshape(-1) for f in forms], axis=1)              # (S·d, K)
    const = np.array([f[2] for f in forms])                               # (K,)
    logdet = np.array([f[3] for f in forms])
    quad = grams.reshape(nwin, -1) @ q - 2.0 * (y.reshape(nwin, -1) @ r) + const[None]
    return -0.5 * quad - 0.5 * d * logdet[None] - 0.5 * s * d * _LOG_2PI


def _draw(mean: np.ndarray, cov: np.ndarray, rng, size) -> np.ndarray:
    """Samples of a matrix normal: mean (T,d), row covariance cov (T,T), iid columns."""
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    tlen, d = mean.shape
    cov = 0.5 * (cov + cov.T)
    scale = max(float(np.max(np.diag(cov))), 1e-12)
    factor = None
    for rel in (0.0, 1e-12, 1e-10, 1e-8, 1e-6):  # posterior of a smooth f is near-singular
        try:
            factor = cholesky(cov + rel * scale * np.eye(tlen), lower=True, check_finite=False)
            break
        except np.linalg.LinAlgError:
            continue
    if factor is None:  # last resort: symmetric square root with negative eigenvalues clipped
        w, u = np.linalg.eigh(cov)
        factor = u * np.sqrt(np.clip(w, 0.0, None))
    shape = (tlen, d) if size is None else (int(size), tlen, d)
    z = rng.standard_normal(shape)
    return mean + factor @ z if size is None else mean[None] + np.einsum("ts,nsd->ntd", factor, z)


class GridPosterior:
    """The posterior of one cluster's f, from its sufficient statistics on a shared grid.

    ``t (S,)`` the grid, ``mean_window (S,d)`` ȳ the mean of the cluster's (standardised)
    windows, ``count`` M (0 gives the prior), ``theta (3,)`` = (log σ², log λ, log a²).
    Given ȳ, f(t) is observed with noise σ²/M, so every quantity below equals the
    one conditioned on all M stacked windows (:class:`GeneralPosterior`).

    The model file needs only these four things per cluster.
    """

    def __init__(self, t, mean_window, count: int, theta):
        self.t = np.asarray(t, dtype=float).reshape(-1)
        self.mean_window = np.asarray(mean_window, dtype=float)
        s = self.t.shape[0]
        if self.mean_window.ndim != 2 or self.mean_window.shape[0] != s:
            raise ValueError(f"mean_window must be ({s}, d), got {self.mean_window.shape}")
        self.count = int(count)
        if self.count < 0:
            raise ValueError("count must be >= 0")
        self.theta = np.asarray(theta, dtype=float).copy()
        self.noise_var, self.lam, self.amplitude = theta_to_params(self.theta)
        self._kf = self._kernel(self.t, self.t)
        if self.count > 0:
            # f(t) observed as ȳ with noise σ²/M
            self._chol = _chol(self._kf + (self.noise_var / self.count) * np.eye(s))
            self._alpha = cho_solve((self._chol, True), self.mean_window, check_finite=False)
        else:
            self._chol = None
            self._alpha = np.zeros_like(self.mean_window)
        self._grid_pred_chol = None
        self._quadratic_form = None
        self._loo = None

    @classmethod
    def from_windows(cls, windows, t, theta) -> "GridPosterior":
        """Posterior given ``windows (M,S,d)`` on grid ``t (S,)``."""
        stats = GridStatistics.from_windows(windows, t)
        return cls(stats.t, stats.mean_window, stats.count, theta)

    @property
    def n_dims(self) -> int:
        return int(self.mean_window.shape[1])

    def _kernel(self, t1, t2) -> np.ndarray:
        return OFFSET_VAR + self.amplitude * rbf_kernel(t1, t2, self.lam)

    # -- f at any times
    def mean(self, t_new) -> np.ndarray:
        """Posterior mean of f at ``t_new (T,)`` -> (T,d) (standardised units)."""
        t_new = np.asarray(t_new, dtype=float).reshape(-1)
        if self.count == 0:
            return np.zeros((t_new.shape[0], self.n_dims))
        return self._kernel(t_new, self.t) @ self._alpha

    def covariance(self, t_new) -> np.ndarray:
        """Posterior covariance of f (noise-free) between the times ``t_new (T,)`` -> (T,T);
        the same for every output dimension."""
        t_new = np.asarray(t_new, dtype=float).reshape(-1)
        prior = self._kernel(t_new, t_new)
        if self.count == 0:
            return prior
        v = solve_triangular(self._chol, self._kernel(self.t, t_new), lower=True, check_finite=False)
        return prior - v.T @ v

    def sample(self, t_new, rng=None, size: int | None = None) -> np.ndarray:
        """A draw of f from the posterior at ``t_new (T,)`` -> (T,d), or (size,T,d).

        ``rng``: a ``numpy.random.Generator`` or a seed (same seed, same draw).  A
        tiny relative jitter is added to the covariance only when it is needed.
        """
        t_new = np.asarray(t_new, dtype=float).reshape(-1)
        return _draw(self.mean(t_new), self.covariance(t_new), rng, size)

    # -- predictive densities of new windows
    def predictive_covariance(self, t_new) -> np.ndarray:
        """K̂ = B − Aᵀ K⁻¹ A: row covariance of a new window observed at ``t_new (T,)`` -> (T,T)."""
        t_new = np.asarray(t_new, dtype=float).reshape(-1)
        return self.covariance(t_new) + self.noise_var * np.eye(t_new.shape[0])

    def log_predictive_at(self, t_new, windows) -> np.ndarray:
        """Predictive log density of new windows ``windows (N,T,d)`` (or (T,d)) observed at
        ``t_new (T,)`` -> (N,) (or a float for one window)."""
        t_new = np.asarray(t_new, dtype=float).reshape(-1)
        y, single = _as_window_stack(windows, t_new.shape[0], "windows")
        self._check_dims(y)
        chol = _chol(self.predictive_covariance(t_new))
        out = _matrix_normal_logpdf(y - self.mean(t_new)[None], chol)
        return float(out[0]) if single else out

    def log_predictive(self, windows, grams=None) -> np.ndarray:
        """Predictive log density of new windows ``windows (N,S,d)`` (or (S,d)) on this
        posterior's own grid -> (N,) (or a float).  The factorisation is cached.

        ``grams (N,S,S)`` (optional, from :func:`window_grams`) switches to the Gram
        form, O(N·S² + N·S·d) per call instead of O(N·S²·d): worth it when the same
        windows are scored against many clusters (vocabulary reassignment).
        """
        y, single = _as_window_stack(windows, self.t.shape[0], "windows")
        self._check_dims(y)
        if self._grid_pred_chol is None:
            self._grid_pred_chol = _chol(self.predictive_covariance(self.t))
        mean = self.mean_window_posterior()
        if grams is not None and self.count > 0:
            out = _matrix_normal_logpdf_grams(y, grams, None, mean, self._grid_pred_chol)
        else:
            out = _matrix_normal_logpdf(y - mean[None], self._grid_pred_chol)
        return float(out[0]) if single else out

    def predictive_quadratic_form(self) -> tuple[np.ndarray, np.ndarray, float, float]:
        """(Q (S,S), R (S,d), c, log|C|) of the predictive on this grid: for a window Y,
        tr((Y − μ)ᵀ C⁻¹ (Y − μ)) = ⟨Q, Y Yᵀ⟩ − 2 ⟨R, Y⟩ + c, with C the predictive row
        covariance, μ the posterior mean on the grid, Q = C⁻¹ (the one precision matrix gp
        forms, see :func:`_matrix_normal_logpdf_grams`), R = C⁻¹ μ, c = ⟨μ, C⁻¹ μ⟩.  Cached."""
        if self._quadratic_form is None:
            if self._grid_pred_chol is None:
                self._grid_pred_chol = _chol(self.predictive_covariance(self.t))
            chol = self._grid_pred_chol
            s = self.t.shape[0]
            w = solve_triangular(chol, np.eye(s), lower=True, check_finite=False)
            v = solve_triangular(chol, self.mean_window_posterior(), lower=True, check_finite=False)
            self._quadratic_form = (w.T @ w, w.T @ v, float(np.sum(v * v)),
                                    float(2.0 * np.sum(np.log(np.diag(chol)))))
        return self._quadratic_form

    def mean_window_posterior(self) -> np.ndarray:
        """Posterior mean of f on the grid, (S,d)."""
        if self.count == 0:
            return np.zeros_like(self.mean_window)
        return self._kf @ self._alpha

    def log_predictive_loo(self, windows, grams=None) -> np.ndarray:
        """Leave-one-out predictive log density of windows that are themselves members of
        this cluster: window i is scored by the posterior from (M−1, ȳ_{−i}) with
        ȳ_{−i} = (M ȳ − Y_i)/(M − 1) (the prior when M = 1).  ``windows (N,S,d)`` -> (N,);
        ``grams (N,S,S)`` optional as in :meth:`log_predictive`.

        All N share one factorisation (the covariance depends only on M − 1).  The
        residual is linear in Y_i: Z_i = (I + P/(M−1)) Y_i − P M ȳ/(M−1), P the smoother.
        """
        y, single = _as_window_stack(windows, self.t.shape[0], "windows")
        self._check_dims(y)
        if self.count < 1:
            raise ValueError("leave-one-out needs a posterior with count >= 1")
        if self._loo is None:
            self._loo = _LooOperator(self._kf, self.noise_var, self.count - 1)
        m = self.count
        if m == 1:       # scored by the prior: the window itself is the residual
            out = _matrix_normal_logpdf(y, self._loo.pred_chol)
        else:
            lin = np.eye(self.t.shape[0]) + self._loo.smoother / (m - 1)
            offset = self._loo.smoother @ self.mean_window * (m / (m - 1))
            if grams is not None:
                out = _matrix_normal_logpdf_grams(y, grams, lin, offset, self._loo.pred_chol)
            else:
                z = np.einsum("st,ntd->nsd", lin, y) - offset[None]
                out = _matrix_normal_logpdf(z, self._loo.pred_chol)
        return float(out[0]) if single else out

    def _check_dims(self, y):
        if y.shape[2] != self.n_dims:
            raise ValueError(f"windows have {y.shape[2]} dimensions, the posterior {self.n_dims}")


class _LooOperator:
    """For a posterior from `count` windows on a grid: the smoother K_f (K_f + σ²/count)⁻¹
    (S,S) mapping a mean window to the posterior mean, and the Cholesky factor of the
    predictive covariance (S,S)."""

    def __init__(self, kf, noise_var, count):
        s = kf.shape[0]
        if count == 0:
            self.smoother = np.zeros_like(kf)
            self.pred_chol = _chol(kf + noise_var * np.eye(s))
            return
        chol = _chol(kf + (noise_var / count) * np.eye(s))
        # K_f (K_f + sI)⁻¹ = ((K_f + sI)⁻¹ K_f)ᵀ, both symmetric
        self.smoother = cho_solve((chol, True), kf, check_finite=False).T
        v = solve_triangular(chol, kf, lower=True, check_finite=False)
        self.pred_chol = _chol(kf - v.T @ v + noise_var * np.eye(s))


class GeneralPosterior:
    """The posterior of f given stacked observations at arbitrary times (general path).

    ``times (n,)``, ``values (n,d)`` (standardised), ``theta (3,)`` = (log σ², log λ, log a²).
    Same methods and semantics as :class:`GridPosterior` (``mean``, ``covariance``,
    ``sample``, ``predictive_covariance``, ``log_predictive_at``) at O(n³).
    """

    def __init__(self, times, values, theta):
        self.times = np.asarray(times, dtype=float).reshape(-1)
        self.values = np.asarray(values, dtype=float)
        if self.values.ndim != 2 or self.values.shape[0] != self.times.shape[0]:
            raise ValueError("values must be (n, d) with n = len(times)")
        self.theta = np.asarray(theta, dtype=float).copy()
        self.noise_var, self.lam, self.amplitude = theta_to_params(self.theta)
        n = self.times.shape[0]
        k = self._kernel(self.times, self.times) + self.noise_var * np.eye(n)
        self._chol = _chol(k)
        self._alpha = cho_solve((self._chol, True), self.values, check_finite=False)

    @classmethod
    def from_windows(cls, times_list, values_list, theta) -> "GeneralPosterior":
        """From windows each with its own times: ``times_list`` of (S_m,), ``values_list``
        of (S_m,d)."""
        times = np.concatenate([np.asarray(t, dtype=float).reshape(-1) for t in times_list])
        values = np.concatenate([np.asarray(v, dtype=float) for v in values_list], axis=0)
        return cls(times, values, theta)

    @property
    def n_dims(self) -> int:
        return int(self.values.shape[1])

    def _kernel(self, t1, t2) -> np.ndarray:
        return OFFSET_VAR + self.amplitude * rbf_kernel(t1, t2, self.lam)

    def mean(self, t_new) -> np.ndarray:
        """Posterior mean of f at ``t_new (T,)`` -> (T,d): Aᵀ K⁻¹ D* (A without noise)."""
        return self._kernel(t_new, self.times) @ self._alpha

    def covariance(self, t_new) -> np.ndarray:
        """Posterior covariance of f at ``t_new (T,)`` -> (T,T): k(t',t') − Aᵀ K⁻¹ A."""
        t_new = np.asarray(t_new, dtype=float).reshape(-1)
        v = solve_triangular(self._chol, self._kernel(self.times, t_new), lower=True, check_finite=False)
        return self._kernel(t_new, t_new) - v.T @ v

    def sample(self, t_new, rng=None, size: int | None = None) -> np.ndarray:
        """A draw of f at ``t_new (T,)`` -> (T,d) (or (size,T,d)); seeded by ``rng``."""
        t_new = np.asarray(t_new, dtype=float).reshape(-1)
        return _draw(self.mean(t_new), self.covariance(t_new), rng, size)

    def predictive_covariance(self, t_new) -> np.ndarray:
        """K̂ = B − Aᵀ K⁻¹ A with B = k(t',t') + σ² I -> (T,T)."""
        t_new = np.asarray(t_new, dtype=float).reshape(-1)
        return self.covariance(t_new) + self.noise_var * np.eye(t_new.shape[0])

    def log_predictive_at(self, t_new, windows) -> np.ndarray:
        """Predictive log density of ``windows (N,T,d)`` (or (T,d)) at ``t_new (T,)`` -> (N,)
        (or a float): matrix normal with mean Aᵀ K⁻¹ D* and row covariance K̂."""
        t_new = np.asarray(t_new, dtype=float).reshape(-1)
        y, single = _as_window_stack(windows, t_new.shape[0], "windows")
        if y.shape[2] != self.n_dims:
            raise ValueError(f"windows have {y.shape[2]} dimensions, the posterior {self.n_dims}")
        chol = _chol(self.predictive_covariance(t_new))
        out = _matrix_normal_logpdf(y - self.mean(t_new)[None], chol)
        return float(out[0]) if single else out
