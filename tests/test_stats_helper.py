"""The statistical assertions themselves (tests/stats_helper.py): each passes on draws from the stated
distribution (fixed seeds), fails on a clearly wrong one (shifted mean, doubled variance, another
shape), says why in its message, and falsely fails at about its stated rate alpha."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import stats_helper as st


def _rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def test_alpha_and_bonferroni():
    assert st.ALPHA == 1e-4
    assert st.bonferroni(4) == pytest.approx(2.5e-5)
    assert st.bonferroni(2, 0.01) == pytest.approx(0.005)
    with pytest.raises(ValueError):
        st.bonferroni(0)
    with pytest.raises(ValueError):
        st.assert_mean([0.0, 1.0], 0.0, 1.0, alpha=0.0)


def test_mean_passes_on_the_stated_mean_and_fails_when_shifted():
    x = _rng(1).normal(3.0, 2.0, 2000)
    z = st.assert_mean(x, 3.0, 2.0)
    assert abs(z) < 4
    # a shift of a quarter sigma over 2000 draws is 11 standard errors
    with pytest.raises(AssertionError, match=r"observed mean .* expected 3 .*\|Z\| = .* > 3\.8"):
        st.assert_mean(x + 0.5, 3.0, 2.0)
    with pytest.raises(AssertionError):
        st.assert_mean(x, 3.5, 2.0)


def test_variance_passes_on_the_stated_variance_and_fails_when_doubled_or_halved():
    x = _rng(2).normal(0.0, 0.025, 500)
    st.assert_variance(x, 0.025 ** 2)
    st.assert_variance(x, 0.025 ** 2, mean=0.0)
    st.assert_std(x, 0.025)
    st.assert_rms(x, 0.025)
    with pytest.raises(AssertionError, match=r"observed variance .* expected .*chi2 = .* outside"):
        st.assert_variance(x * np.sqrt(2.0), 0.025 ** 2)  # doubled variance
    with pytest.raises(AssertionError):
        st.assert_variance(x / np.sqrt(2.0), 0.025 ** 2)  # halved: the test is two-sided
    with pytest.raises(AssertionError):
        st.assert_std(x, 0.025 * 1.3)
    # about the stated mean, an offset of the draws counts against them; about their own mean it does not
    st.assert_variance(x + 0.02, 0.025 ** 2)
    with pytest.raises(AssertionError):
        st.assert_rms(x + 0.02, 0.025)


def test_distribution_passes_on_the_stated_law_and_fails_on_another_shape():
    rng = _rng(3)
    x = rng.normal(1.0, 0.5, 3000)
    st.assert_distribution(x, stats.norm(1.0, 0.5))
    st.assert_distribution(x, "norm", (1.0, 0.5))
    st.assert_distribution(x, lambda v: stats.norm.cdf(v, 1.0, 0.5))
    with pytest.raises(AssertionError, match=r"KS D = .* > .*p = "):
        st.assert_distribution(x, stats.norm(1.2, 0.5))
    with pytest.raises(AssertionError):
        st.assert_distribution(x, stats.norm(1.0, 1.0))
    # same mean and variance, other shape (uniform): only the shape test sees it
    u = rng.uniform(1.0 - 0.5 * np.sqrt(3), 1.0 + 0.5 * np.sqrt(3), 3000)
    st.assert_mean(u, 1.0, 0.5)
    with pytest.raises(AssertionError):
        st.assert_distribution(u, stats.norm(1.0, 0.5))


def test_counts_and_fraction():
    rng = _rng(4)
    p = stats.poisson.pmf(np.arange(30), 4.0)
    p[-1] += stats.poisson.sf(29, 4.0)
    k = np.minimum(rng.poisson(4.0, 20000), 29)
    obs = np.bincount(k, minlength=30)
    st.assert_counts(obs, p)
    k2 = np.minimum(rng.poisson(4.4, 20000), 29)
    with pytest.raises(AssertionError, match=r"X\^2 = .* > .* dof"):
        st.assert_counts(np.bincount(k2, minlength=30), p)
    with pytest.raises(AssertionError, match="impossible"):
        st.assert_counts([3, 5, 1], [0.5, 0.5, 0.0])
    hits = int((rng.uniform(size=10000) < 0.3).sum())
    st.assert_fraction(hits, 10000, 0.3)
    with pytest.raises(AssertionError, match=r"observed .* of 10000 .* expected fraction 0\.33"):
        st.assert_fraction(hits, 10000, 0.33)


def test_draws_bound_each_draw():
    x = _rng(5).normal(0.0, 2e-3, 3)
    zmax = st.assert_draws(x, 0.0, 2e-3)
    assert zmax < 4.2
    with pytest.raises(AssertionError, match=r"draw 1 of 3 .*\|z\| = 5\.000 > 4\.1"):
        st.assert_draws(np.array([0.0, 1e-2, 0.0]), 0.0, 2e-3)


def test_normal_combines_mean_variance_and_shape():
    rng = _rng(6)
    x = rng.normal(0.0, 1.0, 5000)
    st.assert_normal(x, 0.0, 1.0)
    for bad in (x + 0.2, 2.0 * x, np.sign(x) * x ** 2):  # shifted, doubled sigma, other shape
        with pytest.raises(AssertionError):
            st.assert_normal(bad, 0.0, 1.0)


def test_not_finite_draws_fail():
    with pytest.raises(AssertionError, match="not finite"):
        st.assert_mean(np.array([0.0, np.nan, 1.0]), 0.0, 1.0)


@pytest.mark.parametrize("check", ["mean", "variance", "ks", "fraction"])
def test_false_failure_rate_is_alpha(check):
    """At alpha = 0.05, on 1000 samples from the stated law, the share of false failures is 0.05
    (exact binomial test at ALPHA): thresholds neither too tight nor too loose."""
    alpha, reps = 0.05, 1000
    rng = _rng(7)
    x = rng.normal(0.0, 1.0, (reps, 40))
    fails = 0
    for row in x:
        try:
            if check == "mean":
                st.assert_mean(row, 0.0, 1.0, alpha=alpha)
            elif check == "variance":
                st.assert_variance(row, 1.0, alpha=alpha)
            elif check == "ks":
                st.assert_distribution(row, stats.norm(0.0, 1.0), alpha=alpha)
            else:
                st.assert_fraction(int((row > 0.5).sum()), row.size, stats.norm.sf(0.5), alpha=alpha)
        except AssertionError:
            fails += 1
    if check == "fraction":  # a discrete test is conservative: its real level is at most alpha
        assert fails <= stats.binom.isf(st.ALPHA, reps, alpha), fails
        assert fails > 0.3 * alpha * reps, fails
    else:
        st.assert_fraction(fails, reps, alpha, what=f"false failures of assert_{check}")
