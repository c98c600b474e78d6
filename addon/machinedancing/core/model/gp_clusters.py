# SPDX-License-Identifier: GPL-3.0-or-later
"""K GP clusters on the shared window grid, held by their sufficient statistics (count, mean window).

The dance vocabularies v and the music clusters z of a model are each one
:class:`GpClusters`; the GP posterior depends on the data only through (M, ȳ)
(``gp_posterior.GridPosterior``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class GpClusters:
    """K GP clusters on the shared grid, by their sufficient statistics.

    Attributes:
        theta: (K, 3) float64 (log σ², log λ, log a²).
        count: (K,) int64 windows per cluster (≥ 1).
        mean_window: (K, S, d) mean standardised window ȳ.
        generated: (K,) bool, the vocabularies generation may use (dance vocabularies:
            :func:`copy_free_vocabularies`); None for music clusters.
        spread: (K,) the members' variance about their mean per element (unbiased; 0 for
            one member): how much the windows of a vocabulary differ.  None: unknown (0).
    """

    theta: np.ndarray
    count: np.ndarray
    mean_window: np.ndarray
    generated: np.ndarray | None = None
    spread: np.ndarray | None = None
    _posteriors: list | None = field(default=None, repr=False, compare=False)
    _variation_posteriors: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def num_clusters(self) -> int:
        return int(self.count.shape[0])

    @property
    def num_dims(self) -> int:
        return int(self.mean_window.shape[2])

    def posteriors(self, grid_t: np.ndarray) -> list:
        """One ``gp_posterior.GridPosterior`` per cluster (built once)."""
        if self._posteriors is None:
            from .gp_posterior import GridPosterior
            self._posteriors = [GridPosterior(grid_t, self.mean_window[k].astype(float), int(self.count[k]),
                                              self.theta[k]) for k in range(self.num_clusters)]
        return self._posteriors

    def variation_posterior(self, grid_t: np.ndarray, k: int):
        """The posterior of cluster ``k``'s f for drawing variations: the members' own spread
        (:attr:`spread`) as their noise where it exceeds the fitted σ², so a draw differs
        from the mean as much as the members' disagreement leaves f uncertain (σ²/M),
        not as little as the noise bound says."""
        k = int(k)
        if k not in self._variation_posteriors:
            from .gp_posterior import GridPosterior
            theta = self.theta[k].copy()
            if self.spread is not None:
                theta[0] = max(theta[0], math.log(max(float(self.spread[k]), 1e-12)))
            self._variation_posteriors[k] = GridPosterior(grid_t, self.mean_window[k].astype(float),
                                                          int(self.count[k]), theta)
        return self._variation_posteriors[k]

    def log_predictive(self, grid_t: np.ndarray, windows: np.ndarray) -> np.ndarray:
        """Predictive log density of standardised windows ``(N, S, d)`` under each cluster: (N, K)."""
        from .gp_posterior import log_predictive_many, window_grams

        posts = self.posteriors(grid_t)
        if windows.shape[0] == 0:
            return np.zeros((0, self.num_clusters))
        windows = np.asarray(windows, dtype=float)
        return log_predictive_many(posts, windows, window_grams(windows))
