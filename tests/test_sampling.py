"""Sampling inside the zones: distributions, the common/independent split, seeding."""

import numpy as np
import pytest

from montecarlo.mc.sampling import BLOCK, Distribution, block_generator, draw_block


def test_uniform_errors_fill_the_zone():
    errors = draw_block(block_generator(1, 7, 7, 0), BLOCK, 43, 8, 0.02, 0.0105, Distribution(), Distribution())
    assert errors.profile.shape == (BLOCK, 43) and errors.bore.shape == (BLOCK, 8)
    assert errors.profile.min() >= 0 and errors.profile.max() <= 0.02
    assert errors.bore.min() >= 0 and errors.bore.max() <= 0.0105
    # Uniform on [0, w]: mean w/2 within 4 standard errors (w/sqrt(12 n)).
    assert errors.bore.mean() == pytest.approx(0.0105 / 2, abs=4 * 0.0105 / np.sqrt(12 * errors.bore.size))


def test_worst_case_is_every_feature_at_the_limit():
    worst = Distribution("worst")
    errors = draw_block(block_generator(1, 5, 9, 3), 10, 9, 4, 0.003, 0.026, worst, worst, tooth_to_tooth=0.3)
    np.testing.assert_allclose(errors.profile, 0.003)
    np.testing.assert_allclose(errors.bore, 0.026)


def test_common_part_is_shared_by_all_teeth():
    errors = draw_block(block_generator(2, 7, 7, 0), BLOCK, 25, 6, 0.01, 0.01, Distribution(), Distribution(), 0.0)
    assert np.ptp(errors.profile, axis=1).max() == 0  # all common: one level per disc
    mixed = draw_block(block_generator(2, 7, 7, 0), BLOCK, 25, 6, 0.01, 0.01, Distribution(), Distribution(), 0.3)
    assert np.ptp(mixed.profile, axis=1).max() <= 0.3 * 0.01 + 1e-15


def test_truncated_normal_and_capability():
    centred = Distribution("normal", cp=1.0)
    u = np.random.default_rng(0).random(200_000)
    f = centred.quantile(u)
    assert f.min() >= 0 and f.max() <= 1
    assert f.mean() == pytest.approx(0.5, abs=0.003)
    assert f.std() == pytest.approx(1 / 6, rel=0.03)  # barely truncated at ±3σ
    shifted = Distribution("normal", cp=1.33, cpk=1.0).quantile(u)
    mean, sigma = Distribution("normal", cp=1.33, cpk=1.0).mean_and_sigma
    assert (1 - mean) / (3 * sigma) == pytest.approx(1.0)
    assert shifted.mean() > 0.5  # off-centre towards the upper limit
    with pytest.raises(ValueError):
        Distribution("normal", cp=1.0, cpk=1.5)


def test_empirical_resamples_the_measurements():
    measured = (0.1, 0.2, 0.2, 0.9)
    f = Distribution("empirical", fractions=measured).quantile(np.random.default_rng(0).random(40_000))
    assert set(np.unique(f)) == set(measured)
    assert np.mean(f == 0.2) == pytest.approx(0.5, abs=0.01)


def test_blocks_are_independent_of_everything_but_their_key():
    a = block_generator(11, 6, 7, 4).random(5)
    b = block_generator(11, 6, 7, 4).random(5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, block_generator(11, 6, 7, 5).random(5))
    assert not np.array_equal(a, block_generator(11, 7, 6, 4).random(5))
    assert not np.array_equal(a, block_generator(12, 6, 7, 4).random(5))


def test_sobol_blocks_are_reproducible_and_more_even_than_random():
    uniform = Distribution()

    def block(method, b):
        return draw_block(block_generator(3, 7, 7, b), BLOCK, 43, 8, 1.0, 1.0, uniform, uniform, 1.0, 0.0, method)

    np.testing.assert_array_equal(block("sobol", 0).profile, block("sobol", 0).profile)
    assert not np.array_equal(block("sobol", 0).profile, block("sobol", 1).profile)
    sobol, random = block("sobol", 0).profile, block("random", 0).profile
    assert sobol.min() >= 0 and sobol.max() < 1
    # Mean of every coordinate: Sobol' points are far more even than random ones.
    assert np.abs(sobol.mean(axis=0) - 0.5).max() < 0.25 * np.abs(random.mean(axis=0) - 0.5).max()


def test_sobol_replicate_interval_covers_a_known_probability_at_its_rate():
    import pandas as pd

    from montecarlo.mc.yields import _replicate_interval

    p, replicates, trials, covered = 0.3, 4, 200, 0
    uniform = Distribution()
    for seed in range(trials):
        passed = np.concatenate([
            draw_block(block_generator(seed, 7, 7, b), BLOCK, 3, 0, 1.0, 0.0, uniform, uniform, 1.0, 0.0, "sobol")
            .profile[:, 0] < p
            for b in range(replicates)
        ])  # fmt: skip
        frame = pd.DataFrame({"sample": np.arange(passed.size), "passed": passed})
        interval = _replicate_interval(frame, 0.05)
        low, high = interval["yield_ci_low"], interval["yield_ci_high"]
        covered += low <= p <= high
    assert 0.90 <= covered / trials <= 1.0  # 95 % nominal
