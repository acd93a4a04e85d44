"""Resampling a weighted particle set: effective sample size, systematic resampling, KLD-sampling.

* Effective sample size ``ESS = 1 / sum(w_i^2)`` for normalized weights: ``N``
  for equal weights, 1 when one particle holds all the weight. The filter
  resamples only when it drops below a threshold (resampling needlessly
  throws away diversity; Doucet et al. 2000).
* Systematic (low-variance) resampling: one uniform offset ``u`` in [0, 1),
  positions ``(u + i) / n``, each mapped to the first particle whose
  cumulative weight exceeds it. The same algorithm as
  ``filterpy.monte_carlo.systematic_resample`` (which draws ``u`` from
  numpy's global generator and walks the cumulative sum in a Python loop),
  vectorized with ``searchsorted`` and drawing ``u`` from the caller's
  generator so that a filter with a seed is deterministic.
* KLD-sampling (Fox 2001): draw particles until their number ``n`` exceeds
  the bound that keeps, with probability ``1 - delta``, the Kullback-Leibler
  divergence between the sample and the true posterior below ``epsilon``,
  where ``k`` is the number of histogram bins the sample occupies::

      n(k) = (k - 1) / (2 epsilon) * (1 - 2 / (9 (k - 1)) + sqrt(2 / (9 (k - 1))) z_{1-delta})^3

  A localized filter occupies few bins and keeps few particles; a lost one
  many.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "effective_sample_size",
    "systematic_resample",
    "KldSettings",
    "kld_sample_size",
    "kld_resample",
]


def effective_sample_size(weights: np.ndarray) -> float:
    """``1 / sum(w^2)`` of normalized weights (N,)."""
    return float(1.0 / np.dot(weights, weights))


def systematic_resample(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Indexes (n,) drawn by systematic resampling from normalized weights (N,).

    ``n`` defaults to ``len(weights)``. Particle ``j`` is drawn
    ``floor(n w_j)`` or ``ceil(n w_j)`` times.
    """
    count = len(weights) if n is None else n
    positions = (rng.random() + np.arange(count)) / count
    cumulative = np.cumsum(weights)
    cumulative[-1] = max(cumulative[-1], 1.0)  # guard against rounding below the last position
    return np.searchsorted(cumulative, positions, side="right")


@dataclass(frozen=True)
class KldSettings:
    """KLD-sampling: error bound ``epsilon``, quantile ``z`` of ``1 - delta``, histogram bins, limits."""

    epsilon: float = 0.05
    z: float = 2.326  # delta = 0.01
    bin_xy: float = 0.25
    bin_theta: float = math.radians(10.0)
    n_min: int = 100
    n_max: int = 5000


def kld_sample_size(k: np.ndarray | int, epsilon: float, z: float) -> np.ndarray:
    """Fox's bound ``n(k)`` (see the module doc) for ``k`` occupied bins; 1 for ``k <= 1``."""
    k = np.asarray(k, dtype=float)
    km1 = np.maximum(k - 1.0, 1.0)
    a = 2.0 / (9.0 * km1)
    n = km1 / (2.0 * epsilon) * (1.0 - a + np.sqrt(a) * z) ** 3
    return np.where(k <= 1.0, 1.0, n)


def kld_resample(
    particles: np.ndarray, weights: np.ndarray, rng: np.random.Generator, settings: KldSettings
) -> np.ndarray:
    """Indexes of a resampled set whose size follows KLD-sampling, between ``n_min`` and ``n_max``.

    Draws ``n_max`` particles systematically, puts them in random order (a
    prefix of a systematic sample is not a fair sample) and keeps the
    shortest prefix of at least ``n_min`` whose length reaches ``n(k)`` for
    the ``k`` bins that prefix occupies.
    """
    idx = systematic_resample(weights, rng, settings.n_max)
    idx = idx[rng.permutation(len(idx))]
    drawn = particles[idx]
    bx = np.floor(drawn[:, 0] / settings.bin_xy).astype(np.int64)
    by = np.floor(drawn[:, 1] / settings.bin_xy).astype(np.int64)
    bt = np.floor(drawn[:, 2] / settings.bin_theta).astype(np.int64)
    keys = (bx * 4096 + by) * 1024 + bt  # unique for any pose within +-500 m
    _, first = np.unique(keys, return_index=True)
    is_new = np.zeros(len(keys), dtype=bool)
    is_new[first] = True
    occupied = np.cumsum(is_new)
    n = np.arange(1, len(keys) + 1)
    # Fox's loop: stop at the first n that reaches both the minimum and the bound for k(n)
    enough = (n >= settings.n_min) & (n >= kld_sample_size(occupied, settings.epsilon, settings.z))
    count = int(np.argmax(enough)) + 1 if np.any(enough) else len(keys)
    return idx[:count]
