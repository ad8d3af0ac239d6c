"""Statistical assertions for the tests of the noisy models: a sample of random draws against the
distribution the model states, with a stated false-failure rate instead of a hand-picked tolerance.

Every assertion is a hypothesis test: H0 is "the draws come from the stated distribution"; it fails
(AssertionError) when H0 is rejected at level `alpha`, so a correct model fails it with probability
`alpha` on an unseen seed (with a fixed seed a test is deterministic: it passes or fails always).

ALPHA, the default level of one assertion, is 1e-4: a suite with a few dozen of them falsely fails
less than once in a few hundred seeds, while a sample of a few hundred draws still detects a sigma
off by 10-20 % and a mean off by a fraction of a sigma. Where one test makes m assertions that
must all hold, give each `bonferroni(m)` (alpha / m): the probability that any of them fails falsely
is then at most alpha (Bonferroni's inequality), whatever their dependence.

The tests:
  assert_mean       Z-test of the sample mean against a stated mean and per-draw sigma (two-sided)
  assert_variance   chi-square test of the sample variance against a stated variance (two-sided);
                    about the stated mean when one is given (n degrees of freedom), else about the
                    sample mean (n - 1)
  assert_std        the same with a stated sigma
  assert_rms        the same about zero: the RMS of draws of mean zero
  assert_distribution  Kolmogorov-Smirnov test against a stated continuous distribution
  assert_counts     chi-square goodness of fit of binned counts against stated bin probabilities
  assert_fraction   exact binomial test of k successes in n against a stated probability
  assert_draws      every one of a few draws within the two-sided Bonferroni bound of N(mean, sigma)
  assert_normal     mean, variance and KS of i.i.d. normal draws together (alpha / 3 each)
Each message states what was observed, what was expected, the statistic and the threshold.
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from scipy import stats

ALPHA = 1e-4  # false-failure rate of one assertion (the probability a correct model fails it)

__all__ = ["ALPHA", "bonferroni", "assert_mean", "assert_variance", "assert_std", "assert_rms",
           "assert_distribution", "assert_counts", "assert_fraction", "assert_draws", "assert_normal"]


def bonferroni(m: int, alpha: float = ALPHA) -> float:
    """The level of each of m assertions so that any one of them fails falsely with probability <= alpha."""
    if m < 1:
        raise ValueError(f"bonferroni needs at least one assertion, got {m}")
    return alpha / m


def _check_alpha(alpha: float) -> float:
    if not 0.0 < alpha < 0.5:
        raise ValueError(f"alpha must be in (0, 0.5), got {alpha}")
    return float(alpha)


def _sample(x, what: str, min_n: int = 2) -> np.ndarray:
    a = np.asarray(x, float).ravel()
    if a.size < min_n:
        raise ValueError(f"{what}: needs at least {min_n} draws, got {a.size}")
    if not np.isfinite(a).all():
        raise AssertionError(f"{what}: {np.count_nonzero(~np.isfinite(a))} of {a.size} draws are not finite")
    return a


def _label(what: str, default: str) -> str:
    return what if what else default


def assert_mean(x, mean: float, sigma: float, *, alpha: float = ALPHA, what: str = "") -> float:
    """Z-test: the mean of the n draws `x` (i.i.d., each of std `sigma`) is `mean`.
    |Z| = |mean(x) - mean| / (sigma / sqrt(n)) must not exceed z_{alpha/2}. Returns Z."""
    alpha = _check_alpha(alpha)
    label = _label(what, "sample mean")
    a = _sample(x, label, 1)
    if not sigma > 0:
        raise ValueError(f"{label}: sigma must be positive, got {sigma}")
    n = a.size
    m = float(a.mean())
    se = sigma / np.sqrt(n)
    z = (m - mean) / se
    zc = float(stats.norm.isf(alpha / 2))
    if not abs(z) <= zc:
        raise AssertionError(f"{label}: observed mean {m:.6g} of {n} draws, expected {mean:.6g} "
                             f"(sigma {sigma:.6g}, standard error {se:.6g}): |Z| = {abs(z):.3f} > {zc:.3f} "
                             f"(two-sided, alpha = {alpha:.3g})")
    return float(z)


def assert_variance(x, variance: float, *, mean: float | None = None, alpha: float = ALPHA, what: str = "") -> float:
    """Chi-square test: the n draws `x` (i.i.d. normal) have variance `variance`.
    With `mean` given, Q = sum (x - mean)^2 / variance ~ chi2(n); without, Q = sum (x - mean(x))^2 /
    variance ~ chi2(n - 1). Q must lie between the alpha/2 and 1 - alpha/2 quantiles. Returns Q."""
    alpha = _check_alpha(alpha)
    label = _label(what, "sample variance")
    a = _sample(x, label, 2)
    if not variance > 0:
        raise ValueError(f"{label}: the stated variance must be positive, got {variance}")
    if mean is None:
        dof = a.size - 1
        q = float(np.sum((a - a.mean()) ** 2) / variance)
        about = "about the sample mean"
    else:
        dof = a.size
        q = float(np.sum((a - mean) ** 2) / variance)
        about = f"about the stated mean {mean:.6g}"
    lo, hi = float(stats.chi2.ppf(alpha / 2, dof)), float(stats.chi2.isf(alpha / 2, dof))
    if not lo <= q <= hi:
        s2 = q * variance / dof
        raise AssertionError(f"{label}: observed variance {s2:.6g} (std {np.sqrt(s2):.6g}) of {a.size} draws "
                             f"{about}, expected {variance:.6g} (std {np.sqrt(variance):.6g}): chi2 = {q:.6g} with "
                             f"{dof} dof outside [{lo:.6g}, {hi:.6g}] (two-sided, alpha = {alpha:.3g}; "
                             f"ratio of variances {s2 / variance:.4f}, accepted {lo / dof:.4f} .. {hi / dof:.4f})")
    return q


def assert_std(x, sigma: float, *, mean: float | None = None, alpha: float = ALPHA, what: str = "") -> float:
    """`assert_variance` with a stated standard deviation."""
    return assert_variance(x, sigma * sigma, mean=mean, alpha=alpha, what=_label(what, "sample std"))


def assert_rms(x, rms: float, *, alpha: float = ALPHA, what: str = "") -> float:
    """The RMS of draws of mean zero is `rms`: `assert_variance` about the stated mean 0 (n dof)."""
    return assert_variance(x, rms * rms, mean=0.0, alpha=alpha, what=_label(what, "sample RMS"))


def assert_distribution(x, cdf: Callable | str | stats.rv_continuous, args: Sequence = (), *,
                        alpha: float = ALPHA, what: str = "") -> float:
    """Kolmogorov-Smirnov: the draws `x` come from the continuous distribution `cdf` (a CDF callable,
    a frozen scipy distribution, or a scipy distribution name with `args`). The KS p-value must be
    at least alpha. Returns the KS statistic D."""
    alpha = _check_alpha(alpha)
    label = _label(what, "distribution")
    a = _sample(x, label, 2)
    f = cdf.cdf if hasattr(cdf, "cdf") else cdf
    res = stats.kstest(a, f, args=tuple(args))
    if not res.pvalue >= alpha:
        d_crit = float(stats.kstwo.isf(alpha, a.size))
        name = getattr(getattr(cdf, "dist", None), "name", None) or getattr(cdf, "__name__", str(cdf))
        raise AssertionError(f"{label}: {a.size} draws (mean {a.mean():.6g}, std {a.std():.6g}) against the "
                             f"stated {name} {tuple(getattr(cdf, 'args', ())) or tuple(args)}: KS D = "
                             f"{res.statistic:.5f} > {d_crit:.5f} (p = {res.pvalue:.3g} < alpha = {alpha:.3g})")
    return float(res.statistic)


def assert_counts(observed, probabilities, *, alpha: float = ALPHA, min_expected: float = 5.0,
                  what: str = "") -> float:
    """Pearson chi-square goodness of fit: counts `observed` (one per bin) against the stated bin
    probabilities (normalised to sum 1; the bins must cover every outcome). Adjacent bins are pooled
    until each expects at least `min_expected` counts; X^2 ~ chi2(bins - 1). Returns X^2."""
    alpha = _check_alpha(alpha)
    label = _label(what, "counts")
    o = np.asarray(observed, float).ravel()
    p = np.asarray(probabilities, float).ravel()
    if o.shape != p.shape:
        raise ValueError(f"{label}: {o.size} counts but {p.size} probabilities")
    if (p < 0).any() or not p.sum() > 0:
        raise ValueError(f"{label}: the stated probabilities must be non-negative")
    n = o.sum()
    e = n * p / p.sum()
    impossible = (e == 0) & (o > 0)
    if impossible.any():
        k = int(np.flatnonzero(impossible)[0])
        raise AssertionError(f"{label}: {int(o[k])} counts in bin {k}, which the stated distribution makes impossible")
    # pool adjacent bins (left to right, the remainder into the last pooled bin)
    po, pe, co, ce = [], [], 0.0, 0.0
    for oi, ei in zip(o, e):
        co += oi
        ce += ei
        if ce >= min_expected:
            po.append(co)
            pe.append(ce)
            co = ce = 0.0
    if ce > 0 or co > 0:
        if pe:
            po[-1] += co
            pe[-1] += ce
        else:
            po.append(co)
            pe.append(ce)
    po_a, pe_a = np.array(po), np.array(pe)
    dof = len(po_a) - 1
    if dof < 1:
        raise ValueError(f"{label}: fewer than two bins expect {min_expected} counts: nothing to test")
    x2 = float(np.sum((po_a - pe_a) ** 2 / pe_a))
    crit = float(stats.chi2.isf(alpha, dof))
    if not x2 <= crit:
        worst = int(np.argmax((po_a - pe_a) ** 2 / pe_a))
        raise AssertionError(f"{label}: {int(n)} counts in {len(po_a)} pooled bins against the stated probabilities: "
                             f"X^2 = {x2:.6g} > {crit:.6g} ({dof} dof, alpha = {alpha:.3g}); worst pooled bin {worst}: "
                             f"observed {po_a[worst]:.0f}, expected {pe_a[worst]:.1f}")
    return x2


def assert_fraction(k: int, n: int, p: float, *, alpha: float = ALPHA, what: str = "") -> float:
    """Exact two-sided binomial test: k successes in n independent trials of probability p.
    Returns the p-value."""
    alpha = _check_alpha(alpha)
    label = _label(what, "fraction")
    res = stats.binomtest(int(k), int(n), float(p))
    if not res.pvalue >= alpha:
        lo, hi = stats.binom.ppf(alpha / 2, n, p), stats.binom.isf(alpha / 2, n, p)
        raise AssertionError(f"{label}: observed {int(k)} of {int(n)} ({k / n:.5g}), expected fraction {p:.5g} "
                             f"({n * p:.1f} of {int(n)}, about {lo:.0f} .. {hi:.0f} accepted): binomial p = "
                             f"{res.pvalue:.3g} < alpha = {alpha:.3g}")
    return float(res.pvalue)


def assert_draws(x, mean: float, sigma: float, *, alpha: float = ALPHA, what: str = "") -> float:
    """Each of the n draws `x` (i.i.d. N(mean, sigma^2)) lies within z_{alpha/(2n)} sigma of `mean`
    (Bonferroni over the draws: any draw falsely outside with probability <= alpha). For the few
    draws of one run, where a variance test has no power. Returns the largest |z|."""
    alpha = _check_alpha(alpha)
    label = _label(what, "draws")
    a = _sample(x, label, 1)
    if not sigma > 0:
        raise ValueError(f"{label}: sigma must be positive, got {sigma}")
    z = np.abs(a - mean) / sigma
    zc = float(stats.norm.isf(alpha / (2 * a.size)))
    k = int(np.argmax(z))
    if not z[k] <= zc:
        raise AssertionError(f"{label}: draw {k} of {a.size} is {a[k]:.6g}, expected N({mean:.6g}, {sigma:.6g}^2): "
                             f"|z| = {z[k]:.3f} > {zc:.3f} (two-sided, Bonferroni over {a.size}, alpha = {alpha:.3g})")
    return float(z[k])


def assert_normal(x, mean: float, sigma: float, *, alpha: float = ALPHA, what: str = "") -> None:
    """The draws `x` are i.i.d. N(mean, sigma^2): `assert_mean`, `assert_variance` (about the stated
    mean) and `assert_distribution` (KS against the normal), each at bonferroni(3, alpha)."""
    label = _label(what, "normal draws")
    a3 = bonferroni(3, alpha)
    assert_mean(x, mean, sigma, alpha=a3, what=label + ", mean")
    assert_variance(x, sigma * sigma, mean=mean, alpha=a3, what=label + ", variance")
    assert_distribution(x, stats.norm(mean, sigma), alpha=a3, what=label + ", KS")
