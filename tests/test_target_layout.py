"""Seeded hemisphere layouts and the Golombek-Rapp size model."""
import numpy as np
import pytest

from hdtsim.campaign.scenario import load_scenario
from hdtsim.targets.geometry import (golombek_rapp_cfa, golombek_rapp_q, hemisphere_centers_wall, resolve_hemispheres,
                              sample_golombek_rapp_radii)
from stats_helper import assert_distribution


def test_generator_places_non_overlapping_hemispheres_on_boards():
    sc = load_scenario("small", ["target.generator.count=25", "target.generator.seed=4",
                                 "target.generator.radius.r_min_m=0.05", "target.generator.radius.r_max_m=0.3",
                                 "target.generator.min_spacing_m=0.1"])
    lay = resolve_hemispheres(sc.target)
    assert lay.generated.sum() == 25 and len(lay.ids) == 25 + len(sc.target.hemispheres)
    boards = {b.id: b for b in sc.target.boards}
    for b, (a, bb), r in zip(lay.boards, lay.center_board_m, lay.radius_m):
        assert r <= a <= boards[b].width_m - r and r <= bb <= boards[b].height_m - r
    c, _ = hemisphere_centers_wall(sc.target, lay)
    d = np.linalg.norm(c[:, None] - c[None], axis=2)
    gap = d - lay.radius_m[:, None] - lay.radius_m[None]
    np.fill_diagonal(gap, np.inf)
    assert gap.min() >= -1e-9
    gen = lay.generated
    assert (gap[np.ix_(gen, gen)] >= 0.1 - 1e-9).all()
    # the layout has its own seed: same seed same layout, other seed other layout
    again = resolve_hemispheres(sc.target)
    np.testing.assert_array_equal(again.center_board_m, lay.center_board_m)
    other = resolve_hemispheres(load_scenario("small", ["target.generator.count=25", "target.generator.seed=5",
                                                        "target.generator.radius.r_max_m=0.3"]).target)
    assert not np.allclose(other.radius_m, lay.radius_m)


def test_generator_reports_when_it_cannot_fit():
    from hdtsim.core.config import ConfigError

    with pytest.raises(ConfigError, match="target.generator.count"):
        sc = load_scenario("small", ["target.generator.count=400", "target.generator.radius.r_min_m=0.8",
                                     "target.generator.radius.r_max_m=1.0", "target.generator.max_attempts=5000"])
        resolve_hemispheres(sc.target)


def test_golombek_rapp_radii_follow_the_model():
    k, rmin, rmax = 0.1, 0.1, 1.0
    rng = np.random.default_rng(11)
    r = sample_golombek_rapp_radii(k, rmin, rmax, 20000, rng)
    assert r.min() >= rmin and r.max() <= rmax
    q = golombek_rapp_q(k)
    assert q == pytest.approx(1.79 + 0.152 / k)
    # analytic CDF of D: n(D) = -F'(D) / (pi D^2 / 4) ~ exp(-qD) / D^2 on [2 rmin, 2 rmax]
    from scipy.integrate import quad

    D0, D1 = 2 * rmin, 2 * rmax

    def model_cdf(q):
        Z = quad(lambda D: np.exp(-q * D) / D**2, D0, D1)[0]
        return lambda D: np.array([quad(lambda x: np.exp(-q * x) / x**2, D0, min(max(v, D0), D1))[0]
                                   for v in np.atleast_1d(D)]) / Z

    assert_distribution(2 * r, model_cdf(q), what="Golombek-Rapp diameters (KS)")
    # and the test has the power to see a wrong model: q off by 20 % is rejected
    with pytest.raises(AssertionError, match="KS D"):
        assert_distribution(2 * r, model_cdf(1.2 * q), what="diameters against a wrong q")
    # the model itself: F(D) = k exp(-qD)
    assert golombek_rapp_cfa(0.0, k) == pytest.approx(k)
    assert golombek_rapp_cfa(1.0, k) == pytest.approx(k * np.exp(-q))
