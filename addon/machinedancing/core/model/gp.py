# SPDX-License-Identifier: GPL-3.0-or-later
"""Gaussian processes over normalised window time: kernel, likelihood, gradients, fit.

The posteriors and predictive densities are in :mod:`.gp_posterior`.

The model (the paper's eq. (5)–(10), with its slips corrected).  A cluster's M
windows are noisy observations of one function f over normalised time t (one
bar = 1.0):

    y_i = f(t_i) + e_i,   f ~ GP(0, k),   k(t, t') = b² + a² exp(-λ/2 (t - t')²),   e_i ~ N(0, σ²)

with **zero mean**, a constant term b² (:data:`OFFSET_VAR`) for the pose the
window stands in, a signal amplitude a² fitted per cluster for its motion, the noise
independent per *observation* (δ on observation indices, not on equal times:
stacked windows share time values), and the d output dimensions independent
with the same kernel (the matrix-variate form of eq. (6)):

    log p(D | t) = -½ tr(Dᵀ K⁻¹ D) - (d/2) log|K| - (n d / 2) log 2π,
    K_ij = k(t_i, t_j) + σ² δ_ij.

The paper's kernel is the RBF alone, with unit amplitude.  A window of
standardised poses is mostly an offset (the pose it stands in, up to a few
units from the training mean in each dimension) plus a motion around it (a
fraction of a unit, changing on every beat), and one RBF must fit both: with the
noise bounded (a cluster may not call its members' differences noise, see
:data:`NOISE_VAR_MAX`) it takes long lengthscales for the offset and smooths the
motion away (fitted lengthscales 0.1–0.9 bar; the posterior mean of a pair of
windows kept 0.08–0.28 of their energy where their plain mean kept 0.5).  The
constant term b² takes the offset (one unit of variance, the spread every
dimension has after standardisation), the amplitude a² lets each cluster say
how large its motion is, and the lengthscale then follows the motion.  Because the mean is 0,
callers must **standardise the data** (per dimension over the training set:
subtract the mean, divide by the standard deviation) before using anything here.

Hyperparameters, one parameterisation everywhere:

    θ = (log σ², log λ, log a²)   σ² the noise variance, λ the RBF precision
                                  (1/lengthscale²), a² the signal variance

(the paper writes σ⁻² in eq. (6) and λ² in eq. (9)/(10); we use σ² and λ
throughout).  The cross-covariance A between training and new times has no
noise term; B = k(t', t') + σ² I; the predictive of a new window D at times t'
is the matrix normal with mean Aᵀ K⁻¹ D* and row covariance K̂ = B - Aᵀ K⁻¹ A,
normalised by |K̂| (eq. (7) writes |K|).

Two paths with identical semantics:

- **general**: any times, each window its own time vector; observations are
  stacked and the full (Σ S_m)² kernel is factorised (``log_likelihood_general``,
  ``fit_theta_general``, ``gp_posterior.GeneralPosterior``);
- **shared grid**: all M windows on one grid t (S,).  The stacked kernel is
  J_M ⊗ K_f + σ² I (K_f = k(t, t), amplitude included).  In the orthonormal basis of R^M made of the
  window-mean direction 1/√M and its M−1 complements, it splits into
  M K_f + σ² I acting on √M·ȳ and σ² I on the residuals Y_m − ȳ, so the exact
  likelihood needs only (M, ȳ (S,d), Σ‖Y_m − ȳ‖²): O(S³ + M·S·d)
  (``GridStatistics``, ``log_likelihood_grid``, ``fit_theta_grid``).  The
  posterior of f depends only on (M, ȳ): ȳ = f(t) + ē with ē ~ N(0, σ²/M I), so
  f | data has mean k(·, t)(K_f + σ²/M I)⁻¹ ȳ (``gp_posterior.GridPosterior``).

Shapes: S grid samples, M windows, d output dimensions, n stacked observations,
T query times, N windows scored at once.  No explicit inverses: Cholesky +
``cho_solve`` / ``solve_triangular`` against the right-hand sides each quantity
needs (the gradients' traces come from one solve against K_f: see ``_gradient``).
The one exception is the Gram form of the grid predictive, which needs the
precision matrix itself (see ``_matrix_normal_logpdf_grams``).
"""
from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_solve, cholesky

__all__ = [
    "THETA_BOUNDS", "THETA_SIZE", "OFFSET_VAR", "NOISE_VAR_MAX", "DANCE_NOISE_VAR_MAX", "theta_bounds", "NOISE_VAR_MAX_FORMAT_2", "NOISE_VAR_MIN",
    "DEFAULT_STARTS",
    "rbf_kernel", "kernel", "theta_to_params", "params_to_theta",
    "GridStatistics", "FitResult",
    "log_likelihood_general", "log_likelihood_grid", "log_likelihood_windows",
    "fit_theta_general", "fit_theta_grid",
    "single_threaded_blas",
]

_LOG_2PI = math.log(2.0 * math.pi)

#: Largest noise variance σ² a fit may take (standardised data).  Without it a
#: cluster can explain its members as noise around a near-constant function: hard
#: EM then sends every window that fits no tight vocabulary there, and that
#: vocabulary's mean window is a still pose.  At σ² ≤ NOISE_VAR_MAX a window the
#: clusters do not explain costs its squared distance / σ² wherever it goes, so it
#: joins the nearest move (or stays alone), and the posterior mean of f shrinks the
#: members' mean ȳ by no more than σ²/M against the unit signal variance.  The
#: dance vocabularies take a tighter bound still, :data:`DANCE_NOISE_VAR_MAX`; this
#: one holds the music clusters and any fit not told otherwise (:func:`theta_bounds`).
NOISE_VAR_MAX = 0.003
#: The bound models of file format 2 were first trained with: their θ still loads.
NOISE_VAR_MAX_FORMAT_2 = 0.01
#: Smallest noise variance: 3 % of a dimension's spread, so a cluster of one or two
#: near-identical windows cannot drive its noise to zero and its density to infinity.
NOISE_VAR_MIN = 1e-3
#: The dance vocabularies' bound: the floor, so a vocabulary's σ² is not fitted at all and
#: the posterior mean of a pair shrinks its plain mean by no more than 0.001 / 2.  Chosen by
#: energy kept and by the report's held-out folds (docs/ARCHITECTURE.md): 0.01 left the
#: posterior mean of a pair with ~0.83 of its plain mean's energy; with vocabularies that
#: must keep ``vocabulary_energy.MIN_ENERGY_KEPT`` = 0.55, 0.002 and 0.003 split the
#: WAVEFILE time split's 30 windows until too few were left to dance.
DANCE_NOISE_VAR_MAX = NOISE_VAR_MIN
#: Bounds of θ = (log σ², log λ, log a²) of every fit not given others (:func:`theta_bounds`): σ² ∈ [NOISE_VAR_MIN, NOISE_VAR_MAX];
#: λ ∈ [1e-2, 1e4], i.e. lengthscales from 10 bars (constant) down to 0.01 bar (a
#: third of a grid cell: white); a² ∈ [1e-2, 1e2] (standardised data: a tenth to ten
#: times a dimension's spread).
THETA_BOUNDS: tuple[tuple[float, float], ...] = (
    (math.log(NOISE_VAR_MIN), math.log(NOISE_VAR_MAX)),
    (math.log(1e-2), math.log(1e4)),
    (math.log(1e-2), math.log(1e2)),
)


def theta_bounds(noise_var_max: float | None = None) -> tuple[tuple[float, float], ...]:
    """:data:`THETA_BOUNDS` with σ² ≤ ``noise_var_max`` (None: :data:`NOISE_VAR_MAX`); a bound
    at the floor :data:`NOISE_VAR_MIN` fixes σ² there."""
    if noise_var_max is None:
        return THETA_BOUNDS
    if not NOISE_VAR_MIN <= noise_var_max:
        raise ValueError(f"noise_var_max must be at least NOISE_VAR_MIN = {NOISE_VAR_MIN}, got {noise_var_max}")
    return ((math.log(NOISE_VAR_MIN), math.log(noise_var_max)),) + THETA_BOUNDS[1:]

#: Deterministic multi-start points of every fit, θ = (log σ², log λ, log a²):
#: (σ² 0.03, lengthscale 0.2 bar, a² 1), (σ² 0.01, 0.05 bar, a² 1), (σ² 0.05, 0.7 bar, a² 1).
DEFAULT_STARTS: tuple[tuple[float, float, float], ...] = (
    (math.log(0.03), math.log(25.0), 0.0),
    (math.log(0.01), math.log(400.0), 0.0),
    (math.log(0.05), math.log(2.0), 0.0),
)


_blas_limit_depth = 0


@contextlib.contextmanager
def single_threaded_blas():
    """Run the block with BLAS limited to one thread (re-entrant; a no-op without
    threadpoolctl, e.g. in Blender's Python).  For work on S×S (48×48) matrices, where
    thread hand-offs cost more than they gain, badly so on a loaded 2-core machine."""
    global _blas_limit_depth
    if _blas_limit_depth:
        yield
        return
    try:
        from threadpoolctl import threadpool_limits
        limiter = threadpool_limits(limits=1, user_api="blas")
    except ImportError:
        limiter = contextlib.nullcontext()
    _blas_limit_depth += 1
    try:
        with limiter:
            yield
    finally:
        _blas_limit_depth -= 1


#: Number of hyperparameters in θ.
THETA_SIZE = 3
#: b², the prior variance of the constant term of every kernel (the pose a window stands
#: in): standardised data have unit variance per dimension.
OFFSET_VAR = 1.0


def theta_to_params(theta) -> tuple[float, float, float]:
    """θ = (log σ², log λ, log a²) -> (σ², λ, a²)."""
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (THETA_SIZE,) or not np.all(np.isfinite(theta)):
        raise ValueError(f"theta must be 3 finite numbers (log σ², log λ, log a²), got {theta!r}")
    return float(np.exp(theta[0])), float(np.exp(theta[1])), float(np.exp(theta[2]))


def params_to_theta(noise_var: float, lam: float, amplitude: float = 1.0) -> np.ndarray:
    """(σ², λ, a²) -> θ = (log σ², log λ, log a²) as a (3,) array."""
    return np.array([math.log(noise_var), math.log(lam), math.log(amplitude)])


def rbf_kernel(t1, t2, lam: float) -> np.ndarray:
    """Noise-free RBF kernel exp(-λ/2 (t1_i - t2_j)²): (n,) × (m,) -> (n, m)."""
    t1 = np.asarray(t1, dtype=float).reshape(-1)
    t2 = np.asarray(t2, dtype=float).reshape(-1)
    r2 = (t1[:, None] - t2[None, :]) ** 2
    return _exp_neg(0.5 * lam * r2)


def _exp_neg(x: np.ndarray) -> np.ndarray:
    """exp(-x) for x ≥ 0, with values below e^-345 (≈ 1e-150) set to exactly 0 so that no
    denormal numbers (very slow arithmetic) reach the factorisations."""
    out = np.exp(-np.minimum(x, 345.0))
    out[x >= 345.0] = 0.0
    return out


def kernel(t1, t2, theta) -> np.ndarray:
    """The noise-free kernel b² + a² exp(-λ/2 (t1_i - t2_j)²) at θ: (n,) × (m,) -> (n, m)."""
    _, lam, amp = theta_to_params(theta)
    return OFFSET_VAR + amp * rbf_kernel(t1, t2, lam)


def _kernel_and_dlam(t, lam, amplitude):
    """K_f = b² + a² exp(-λ/2 r²) (n,n), its RBF part (= ∂K_f/∂log a²) and
    ∂K_f/∂log λ = -(λ/2) r² ⊙ (RBF part) (n,n)."""
    r2 = (t[:, None] - t[None, :]) ** 2
    k_rbf = amplitude * _exp_neg(0.5 * lam * r2)
    return OFFSET_VAR + k_rbf, k_rbf, (-0.5 * lam) * r2 * k_rbf


def _chol(a: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor; a tiny relative jitter is added only if plain Cholesky fails."""
    try:
        return cholesky(a, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        pass
    scale = float(np.mean(np.diag(a))) or 1.0
    eye = np.eye(a.shape[0])
    for rel in (1e-12, 1e-10, 1e-8, 1e-6):
        try:
            return cholesky(a + rel * scale * eye, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            continue
    raise np.linalg.LinAlgError("covariance is not positive definite even with jitter")


def _as_window_stack(values, s: int, name: str = "Y") -> tuple[np.ndarray, bool]:
    """(S,d) or (N,S,d) -> (N,S,d) float array and whether the input was a single window."""
    y = np.asarray(values, dtype=float)
    single = y.ndim == 2
    if single:
        y = y[None]
    if y.ndim != 3 or y.shape[1] != s:
        raise ValueError(f"{name} must have shape (N, {s}, d) or ({s}, d), got {np.shape(values)}")
    return y, single


# --------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class GridStatistics:
    """Sufficient statistics of M windows on one grid for the exact shared-grid likelihood.

    ``t (S,)`` the grid, ``mean_window (S,d)`` ȳ the mean of the windows,
    ``count`` M, ``residual_ss`` Σ_m ‖Y_m − ȳ‖²_F (a float).
    """

    t: np.ndarray
    mean_window: np.ndarray
    count: int
    residual_ss: float

    @classmethod
    def from_windows(cls, windows, t) -> "GridStatistics":
        """Statistics of ``windows (M,S,d)`` (standardised data) on grid ``t (S,)``; M ≥ 1."""
        t = np.asarray(t, dtype=float).reshape(-1)
        y, _ = _as_window_stack(windows, t.shape[0], "windows")
        if y.shape[0] < 1:
            raise ValueError("GridStatistics needs at least one window")
        mean = y.mean(axis=0)
        resid = float(np.sum((y - mean) ** 2))
        return cls(t=t, mean_window=mean, count=int(y.shape[0]), residual_ss=resid)

    @property
    def n_dims(self) -> int:
        return int(self.mean_window.shape[1])


@dataclass(frozen=True)
class FitResult:
    """A hyperparameter fit: ``theta (3,)`` = (log σ², log λ, log a²), its ``log_likelihood``,
    ``n_evaluations`` of the likelihood+gradient, and whether θ sits on a bound."""

    theta: np.ndarray
    log_likelihood: float
    n_evaluations: int
    at_bound: bool


# --------------------------------------------------------------------------- likelihoods


def log_likelihood_general(theta, times, values, eval_gradient: bool = False):
    """Log marginal likelihood of stacked observations (the general, irregular-time path).

    ``times (n,)`` the normalised time of every observation (windows stacked one after
    the other: equal times across windows are fine, the noise is per observation),
    ``values (n,d)`` the standardised observations.  Returns the float log p, or
    ``(log p, gradient (3,))`` w.r.t. θ = (log σ², log λ, log a²) when ``eval_gradient``.
    Cost O(n³) (the full stacked kernel is factorised).
    """
    noise, lam, amp = theta_to_params(theta)
    t = np.asarray(times, dtype=float).reshape(-1)
    y = np.asarray(values, dtype=float)
    if y.ndim != 2 or y.shape[0] != t.shape[0]:
        raise ValueError(f"values must be (n, d) with n = len(times) = {t.shape[0]}, got {y.shape}")
    n, d = y.shape
    kf, k_rbf, dk_dlam = _kernel_and_dlam(t, lam, amp)
    k = kf + noise * np.eye(n)
    chol = _chol(k)
    alpha = cho_solve((chol, True), y, check_finite=False)
    logdet = 2.0 * np.sum(np.log(np.diag(chol)))
    ll = -0.5 * float(np.sum(y * alpha)) - 0.5 * d * logdet - 0.5 * n * d * _LOG_2PI
    if not eval_gradient:
        return ll
    # ∂ll/∂θ_j = ½ tr((α αᵀ − d K⁻¹) ∂K/∂θ_j), ∂K/∂log σ² = σ² I, ∂K/∂log λ = dk_dlam,
    # ∂K/∂log a² = the RBF part of K_f
    return ll, np.array(_gradient(chol, kf, k_rbf, dk_dlam, alpha, noise, 1, d))


def _gradient(chol, kf, k_rbf, dk_dlam, alpha, noise: float, m: int, d: int) -> tuple[float, float, float]:
    """Gradient of −½ tr(Yᵀ A⁻¹ Y) − (d/2) log|A| w.r.t. θ = (log σ², log λ, log a²), where
    A = m K_f + σ² I = L Lᵀ (``chol``, n × n), K_f = b² 11ᵀ + K_rbf (``k_rbf`` the a² RBF
    part), α = A⁻¹ Y (n, d), ``dk_dlam`` = ∂K_f/∂log λ: ½ tr((α αᵀ − d A⁻¹) ∂A/∂θ_j) with
    ∂A/∂log σ² = σ² I, ∂A/∂log λ = m ∂K_f and ∂A/∂log a² = m K_rbf.

    No inverse is formed: one solve against K_f gives X = A⁻¹ K_f, and A⁻¹ = (I − m X) / σ²
    turns the traces into σ² tr A⁻¹ = n − m tr X, tr(A⁻¹ ∂K_f) = −m ⟨X, ∂K_f⟩ / σ²
    (∂K_f is symmetric with a zero diagonal) and tr(A⁻¹ K_rbf) = tr X − b² 1ᵀA⁻¹1 (one
    more solve, against 1); the α αᵀ terms are ⟨α αᵀ, ∂K_f⟩ and ⟨α αᵀ, K_rbf⟩.
    """
    n = chol.shape[0]
    x = cho_solve((chol, True), kf, check_finite=False)                   # A⁻¹ K_f, (n, n)
    ones = cho_solve((chol, True), np.ones(n), check_finite=False)        # A⁻¹ 1
    trace_x = float(np.trace(x))
    noise_trace = n - m * trace_x                                         # σ² tr A⁻¹
    dk_trace = -m * float(np.sum(x * dk_dlam)) / noise                    # tr(A⁻¹ ∂K_f)
    rbf_trace = trace_x - OFFSET_VAR * float(np.sum(ones))                # tr(A⁻¹ K_rbf)
    outer = alpha @ alpha.T
    g_noise = 0.5 * (noise * float(np.sum(alpha * alpha)) - d * noise_trace)
    g_lam = 0.5 * m * (float(np.sum(outer * dk_dlam)) - d * dk_trace)
    g_amp = 0.5 * m * (float(np.sum(outer * k_rbf)) - d * rbf_trace)
    return g_noise, g_lam, g_amp


def log_likelihood_grid(theta, stats: GridStatistics, eval_gradient: bool = False):
    """Exact log marginal likelihood of M windows on one grid from their statistics.

    Identical in value to :func:`log_likelihood_general` on the stacked windows, at
    O(S³ + S² d) given ``stats`` (see the module docstring for the decomposition).
    Returns the float log p, or ``(log p, gradient (3,))`` w.r.t. θ = (log σ², log λ, log a²).
    """
    noise, lam, amp = theta_to_params(theta)
    t = stats.t
    m = stats.count
    ybar = stats.mean_window
    s, d = ybar.shape
    kf, k_rbf, dk_dlam = _kernel_and_dlam(t, lam, amp)
    c = m * kf + noise * np.eye(s)                # covariance along the window-mean direction
    chol = _chol(c)
    ymean = math.sqrt(m) * ybar                   # the data projected on 1/√M
    alpha = cho_solve((chol, True), ymean, check_finite=False)
    logdet_c = 2.0 * np.sum(np.log(np.diag(chol)))
    n_resid = (m - 1) * s                         # dimensions of the residual subspace (per output)
    log_noise = math.log(noise)
    ll = (-0.5 * float(np.sum(ymean * alpha)) - 0.5 * d * logdet_c
          - 0.5 * stats.residual_ss / noise - 0.5 * d * n_resid * log_noise
          - 0.5 * m * s * d * _LOG_2PI)
    if not eval_gradient:
        return ll
    g_noise, g_lam, g_amp = _gradient(chol, kf, k_rbf, dk_dlam, alpha, noise, m, d)   # the window-mean direction
    g_noise += 0.5 * stats.residual_ss / noise - 0.5 * d * n_resid           # the residuals' σ² I
    return ll, np.array([g_noise, g_lam, g_amp])


def log_likelihood_windows(theta, windows, t, eval_gradient: bool = False):
    """Shared-grid log marginal likelihood of ``windows (M,S,d)`` on grid ``t (S,)``."""
    return log_likelihood_grid(theta, GridStatistics.from_windows(windows, t), eval_gradient)


# --------------------------------------------------------------------------- fits


def _fit(neg_ll_and_grad, starts, bounds) -> FitResult:
    from scipy.optimize import minimize  # heavy import kept local (CLI start-up)

    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    best = None
    n_eval = 0
    for start in starts:
        x0 = np.clip(np.asarray(start, dtype=float), lo, hi)
        res = minimize(neg_ll_and_grad, x0, jac=True, method="L-BFGS-B", bounds=bounds,
                       options={"maxiter": 200, "ftol": 1e-12, "gtol": 1e-7})
        n_eval += int(res.nfev)
        value = -float(res.fun)
        if np.isfinite(value) and (best is None or value > best[1]):
            best = (np.asarray(res.x, dtype=float), value)
    if best is None:
        raise FloatingPointError("GP hyperparameter fit failed from every start")
    theta, value = best
    span = hi - lo
    at_bound = bool(np.any(np.minimum(theta - lo, hi - theta) < 1e-6 * span))
    return FitResult(theta=theta, log_likelihood=value, n_evaluations=n_eval, at_bound=at_bound)


def fit_theta_grid(stats: GridStatistics, *, starts=DEFAULT_STARTS, bounds=THETA_BOUNDS) -> FitResult:
    """Maximise :func:`log_likelihood_grid` over θ with L-BFGS-B from each of ``starts``
    (a sequence of (3,) points), within ``bounds``; the best local optimum wins.

    Deterministic: the same statistics and starts give the same θ.  A single window
    (M = 1) is fine: the bounds keep σ² ≥ 1e-3.
    """
    def f(x):
        ll, g = log_likelihood_grid(x, stats, eval_gradient=True)
        return -ll, -g
    with single_threaded_blas():
        return _fit(f, starts, bounds)


def fit_theta_general(times, values, *, starts=DEFAULT_STARTS, bounds=THETA_BOUNDS) -> FitResult:
    """Maximise :func:`log_likelihood_general` over θ (same optimiser, starts and bounds as
    :func:`fit_theta_grid`); ``times (n,)``, ``values (n,d)`` stacked observations."""
    t = np.asarray(times, dtype=float).reshape(-1)
    y = np.asarray(values, dtype=float)

    def f(x):
        ll, g = log_likelihood_general(x, t, y, eval_gradient=True)
        return -ll, -g
    return _fit(f, starts, bounds)


# --------------------------------------------------------------------------- posteriors
