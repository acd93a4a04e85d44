"""Resampling: systematic (as filterpy's), the effective sample size, KLD-sampling, when the filter resamples."""

from __future__ import annotations

import math

import filterpy.monte_carlo.resampling as filterpy_resampling
import numpy as np
import pytest

from services.localizer.particle_filter import Localizer, LocalizerParams
from services.localizer.resampling import (
    KldSettings,
    effective_sample_size,
    kld_resample,
    kld_sample_size,
    systematic_resample,
)
from services.localizer.synthetic import simulate_vision
from shared.field import SIMSPARK_FIELD
from shared.schemas import AgentId, Percept


class _FixedOffset:
    """A generator whose ``random()`` returns a chosen value (to compare with filterpy)."""

    def __init__(self, u: float) -> None:
        self.u = u

    def random(self) -> float:
        return self.u


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_systematic_resample_matches_filterpy(monkeypatch, seed):
    rng = np.random.default_rng(seed)
    weights = rng.random(257) ** 3
    weights /= weights.sum()
    u = float(rng.random())
    monkeypatch.setattr(filterpy_resampling, "random", lambda: u)
    expected = filterpy_resampling.systematic_resample(weights)
    np.testing.assert_array_equal(systematic_resample(weights, _FixedOffset(u)), expected)


def test_systematic_resample_draws_floor_or_ceil_of_n_times_weight():
    rng = np.random.default_rng(3)
    weights = rng.random(100)
    weights /= weights.sum()
    counts = np.bincount(systematic_resample(weights, rng), minlength=100)
    assert np.all(counts >= np.floor(100 * weights) - 1e-9)
    assert np.all(counts <= np.ceil(100 * weights) + 1e-9)


def test_effective_sample_size():
    assert effective_sample_size(np.full(10, 0.1)) == pytest.approx(10.0)
    assert effective_sample_size(np.array([1.0, 0.0, 0.0])) == pytest.approx(1.0)


def test_kld_bound():
    # Fox 2001: k = 2 bins, epsilon 0.05, z 2.326 -> (1/0.1) * (1 - 2/9 + sqrt(2/9) * 2.326)^3
    a = 2.0 / 9.0
    assert kld_sample_size(2, 0.05, 2.326) == pytest.approx(10.0 * (1 - a + math.sqrt(a) * 2.326) ** 3)
    assert kld_sample_size(1, 0.05, 2.326) == 1.0
    assert kld_sample_size(200, 0.05, 2.326) > kld_sample_size(20, 0.05, 2.326)


def test_kld_keeps_few_particles_when_localized_and_many_when_lost():
    rng = np.random.default_rng(4)
    settings = KldSettings(n_min=50, n_max=5000)
    tight = np.array([1.0, 2.0, 0.3]) + rng.normal(0.0, [0.02, 0.02, 0.005], (5000, 3))
    spread = np.column_stack((rng.uniform(-15, 15, 5000), rng.uniform(-10, 10, 5000), rng.uniform(-3, 3, 5000)))
    w = np.full(5000, 1 / 5000)
    n_tight = len(kld_resample(tight, w, rng, settings))
    n_spread = len(kld_resample(spread, w, rng, settings))
    assert n_tight <= 200
    assert n_spread == 5000


def _percept(vision, cycle) -> Percept:
    return Percept(
        agent=AgentId("T", 1, "left"), cycle=cycle, server_time_s=cycle * 0.02, game_time_s=0.0,
        play_mode="PlayOn", joints_rad={"hj1": 0.0, "hj2": 0.0}, vision=vision,
    )


def test_the_filter_resamples_only_below_the_ess_threshold():
    rng = np.random.default_rng(5)
    truth = (-4.0, 1.0, 0.2)
    loc = Localizer(SIMSPARK_FIELD, "left", seed=5)
    loc.beam(*truth)
    seen = []
    for k in range(12):
        loc.update(_percept(simulate_vision(SIMSPARK_FIELD, truth, rng), 3 * k))
        info = loc.last_update
        seen.append(info["resampled"])
        threshold = loc.params.resample_threshold * loc.params.n_particles
        assert info["resampled"] == (info["ess"] < threshold)
    assert any(seen) and not all(seen)


def test_kld_option_adapts_the_particle_count():
    rng = np.random.default_rng(6)
    truth = (3.0, -2.0, 2.5)
    params = LocalizerParams(kld=KldSettings(n_min=100, n_max=3000))
    loc = Localizer(SIMSPARK_FIELD, "left", params=params, seed=6)
    # nothing seen yet: the full budget, spread over the field
    assert loc.update(_percept(None, 0)).n_particles == 3000
    counts = []
    for k in range(1, 15):
        est = loc.update(_percept(simulate_vision(SIMSPARK_FIELD, truth, rng), 3 * k))
        counts.append(est.n_particles)
    assert max(counts[3:]) < 1000  # localized: far fewer
    assert math.hypot(est.x - truth[0], est.y - truth[1]) < 0.02
    # kidnapped: particles computed from the view are injected and the filter follows
    moved = (-9.0, 6.0, -1.0)
    for k in range(15, 25):
        est = loc.update(_percept(simulate_vision(SIMSPARK_FIELD, moved, rng), 3 * k))
    assert math.hypot(est.x - moved[0], est.y - moved[1]) < 0.02
    assert est.n_particles < 1000
