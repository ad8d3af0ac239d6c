"""Elevation map, slope/roughness, cost map with dilation, safe site, plug-ins."""
from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

from hdtsim.pipeline.chain import hazards_and_site
from hdtsim.pipeline.config import HazardConfig, PipelineConfig, SiteConfig
from hdtsim.pipeline.hazards import SAFE, UNKNOWN, UNSAFE, ElevationMap, HazardMaps, MapFrame, cost_map, \
    detect_hazards, elevation_map, slope_roughness
from hdtsim.pipeline.plugins import PluginError, resolve
from hdtsim.pipeline.site import select_site

FRAME = MapFrame(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0]))


def _samples(fn, extent=(0, 20, 0, 12), step=0.05):
    u, v = np.meshgrid(np.arange(extent[0] + step / 2, extent[1], step), np.arange(extent[2] + step / 2, extent[3], step))
    u, v = u.ravel(), v.ravel()
    return np.column_stack([u, v, fn(u, v)])


def test_elevation_map_mean_and_count():
    pts = np.array([[0.1, 0.1, 1.0], [0.2, 0.2, 3.0], [0.6, 0.1, 5.0], [9.0, 9.0, 1.0]])
    m = elevation_map(pts, 0.5, (0, 1, 0, 1))
    assert m.count.tolist() == [[2, 1], [0, 0]]
    assert m.height_m[0, 0] == 2.0 and m.height_m[0, 1] == 5.0 and np.isnan(m.height_m[1, 0])


@pytest.mark.parametrize("R", [0.5, 1.0])
def test_roughness_of_hemisphere_on_plane_equals_its_height(R):
    c = np.array([10.0, 6.0])
    pts = _samples(lambda u, v: np.sqrt(np.clip(R ** 2 - (u - c[0]) ** 2 - (v - c[1]) ** 2, 0, None)))
    cfg = HazardConfig()
    emap = elevation_map(pts, cfg.bin_m, (0, 20, 0, 12))
    slope, rough, known = slope_roughness(emap, cfg.lander_diameter_m, cfg)
    assert abs(np.nanmax(rough) - R) < cfg.bin_m / 2  # within one bin's height quantisation
    # the robust fit ignores the hemisphere: the plane under it stays level
    i, j = int(c[1] / cfg.bin_m), int(c[0] / cfg.bin_m)
    assert slope[i, j] < 0.5
    # far from it the terrain is flat
    assert rough[i, j + 20] < 1e-9
    # the disc near the map's edge lacks data: unknown
    assert not known[0, 0] and known[i, j]


def test_slope_of_tilted_plane():
    a = np.radians(10.0)
    pts = _samples(lambda u, v: np.tan(a) * (np.cos(0.4) * u + np.sin(0.4) * v))
    cfg = HazardConfig()
    slope, rough, known = slope_roughness(elevation_map(pts, cfg.bin_m, (0, 20, 0, 12)), cfg.lander_diameter_m, cfg)
    np.testing.assert_allclose(slope[known], 10.0, atol=1e-9)
    assert np.nanmax(rough) < 1e-9


def test_cost_map_and_dilation_on_hand_built_maps():
    cfg = HazardConfig(bin_m=1.0, lander_diameter_m=2.0, dilation_radius_m=2.0)
    slope = np.full((9, 9), 3.0)
    rough = np.full((9, 9), 0.1)
    rough[4, 4] = 0.6  # exceeds 0.5 m
    slope[0, 8] = np.nan  # unknown
    cost, safety = cost_map(slope, rough, 1.0, cfg, 2.0)
    i, j = np.indices(cost.shape)
    near = np.hypot(i - 4, j - 4) <= 2.0
    assert np.all(cost[near] == 2.0) and np.all(safety[near] == UNSAFE)
    far = ~near
    far[0, 8] = False
    np.testing.assert_allclose(cost[far], 0.1 / 0.5 + 3.0 / 15.0)
    assert np.all(safety[far] == SAFE)
    assert np.isnan(cost[0, 8]) and safety[0, 8] == UNKNOWN
    # slope alone exceeding
    slope2 = np.full((9, 9), 3.0)
    slope2[1, 1] = 16.0
    cost2, _ = cost_map(slope2, np.zeros((9, 9)), 1.0, cfg, 2.0)
    assert cost2[3, 1] == 2.0 and cost2[1, 4] == pytest.approx(0.2)


def _maps(cost, safety, bin_m=1.0):
    nv, nu = cost.shape
    e = ElevationMap(0.0, 0.0, bin_m, np.zeros((nv, nu)), np.ones((nv, nu), int))
    return HazardMaps(FRAME, e, np.zeros_like(cost), np.zeros_like(cost), cost, safety, 2.0)


def test_site_lowest_cost_reachable_and_farthest_on_ties():
    cost = np.full((20, 30), 0.3)
    safety = np.zeros((20, 30), np.int8)
    cost[2, 2] = 0.01  # lowest, but next to the edge: footprint not clear
    cost[10, 25] = 0.05  # low cost but out of the divert range from the aim point
    safety[5:8, 5:8] = UNSAFE
    site = select_site(_maps(cost, safety), SiteConfig(divert_range_m=8.0, aim_point_m=(10.0, 10.0), cost_tie=0.0))
    assert site.found and site.cost == pytest.approx(0.3)
    # all costs tie: the site farthest from every hazard and the map edge wins
    site2 = select_site(_maps(np.full((20, 30), 0.3), safety), SiteConfig(divert_range_m=100.0))
    assert site2.found and site2.clearance_m == pytest.approx(10.0)  # to the first bin outside the map
    assert site2.row in (9, 10) and 9 <= site2.col <= 20
    none = select_site(_maps(cost, np.full((20, 30), UNKNOWN, np.int8)), SiteConfig())
    assert not none.found


def test_detect_hazards_end_to_end_on_points():
    c = np.array([10.0, 6.0])
    uvh = _samples(lambda u, v: np.sqrt(np.clip(1.0 - (u - c[0]) ** 2 - (v - c[1]) ** 2, 0, None)))
    maps = detect_hazards(FRAME.to_mrf(uvh[:, 0], uvh[:, 1], uvh[:, 2]), FRAME, (0, 20, 0, 12), HazardConfig())
    i, j = int(c[1] / 0.25), int(c[0] / 0.25)
    assert maps.safety[i, j] == UNSAFE and maps.cost[i, j] == 2.0
    assert (maps.safety == SAFE).sum() > 100


def test_plugged_in_user_stage_replaces_default(tmp_path, monkeypatch):
    (tmp_path / "my_hdt_plugins.py").write_text(textwrap.dedent("""
        from hdtsim.pipeline.site import SiteResult
        CALLS = []
        def lowest_u_site(maps, cfg, offset=0.0):
            CALLS.append((maps.cost.shape, cfg.impl, offset))
            return SiteResult(True, u_m=float(maps.elevation.u_centres[0]) + offset, reason="user")
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    cfg = PipelineConfig(site={"impl": "my_hdt_plugins:lowest_u_site", "params": {"offset": 0.5}})
    c = np.array([10.0, 6.0])
    uvh = _samples(lambda u, v: np.zeros_like(u))
    maps, site = hazards_and_site(FRAME.to_mrf(uvh[:, 0], uvh[:, 1], uvh[:, 2]), FRAME, (0, 20, 0, 12), cfg)
    import my_hdt_plugins

    assert my_hdt_plugins.CALLS == [(maps.cost.shape, "my_hdt_plugins:lowest_u_site", 0.5)]
    assert site.reason == "user" and site.u_m == pytest.approx(0.125 + 0.5)
    assert resolve("site", "paper") is select_site
    with pytest.raises(PluginError):
        resolve("site", "my_hdt_plugins:nope")
    from hdtsim.core.config import ConfigError  # noqa: F401
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="no site implementation named"):
        PipelineConfig(site={"impl": "nonexistent"})
    del sys.modules["my_hdt_plugins"]


def test_height_window_drops_non_terrain_samples():
    # a flat target with ground returns projecting tens of metres in front of it and a return from
    # deep behind the face (through a gap between vans): they are not terrain samples
    pts = _samples(lambda u, v: np.zeros_like(u), extent=(0, 4, 0, 4), step=0.1)
    junk = np.array([[0.6, 0.6, 35.0], [1.1, 0.6, 120.0], [2.6, 2.6, -2.4]])
    m = elevation_map(np.vstack([pts, junk]), 0.5, (0, 4, 0, 4), height_window_m=(-1.0, 2.0))
    assert m.n_rejected == 3 and np.nanmax(np.abs(m.height_m)) < 1e-12 and np.nanmax(m.height_max_m) < 1e-12
    # a bin that holds only non-terrain samples has no data
    m2 = elevation_map(np.vstack([pts[pts[:, 0] > 1.0], junk]), 0.5, (0, 4, 0, 4), height_window_m=(-1.0, 2.0))
    assert m2.count[1, 1] == 0 and np.isnan(m2.height_m[1, 1])
    # without the window they contaminate the map
    m3 = elevation_map(np.vstack([pts, junk]), 0.5, (0, 4, 0, 4))
    assert np.nanmax(m3.height_max_m) == 120.0
    assert HazardConfig().height_window_m == (-1.0, 2.0)


@pytest.mark.parametrize("side", [-1.0, 1.0])
def test_map_u_grows_away_from_the_track_and_v_up(side):
    # a wall facing the sled (normal -z) beside the track (x = 0), on either side of it
    xs = side * (3.0 + np.linspace(0, 65, 6))
    P = np.array([[x, y, 700.0] for x in xs for y in (1.0, 6.0, 11.0)])
    sled = np.array([0.0, 1.5, 650.0])
    f = MapFrame.from_points(P, toward_m=sled)
    uvh = f.to_map(P)
    near, far = np.argmin(np.abs(P[:, 0])), np.argmax(np.abs(P[:, 0]))
    assert uvh[near, 0] < uvh[far, 0]  # near edge at low u (left in the maps), as the wall's own u
    assert f.e_v[1] > 0.99 and f.normal[2] < -0.99  # v up, heights toward the sled
    np.testing.assert_allclose(f.to_mrf(uvh[:, 0], uvh[:, 1], uvh[:, 2]), P, atol=1e-9)


def test_roughness_from_samples_reaches_apex_and_tilt_is_exact():
    R = 0.5
    a = np.radians(8.0)
    c = np.array([10.0, 6.0])
    plane = lambda u, v: np.tan(a) * (u - c[0])  # noqa: E731
    pts = _samples(lambda u, v: plane(u, v) + np.sqrt(np.clip(R ** 2 - (u - c[0]) ** 2 - (v - c[1]) ** 2, 0, None)))
    cfg = HazardConfig()
    emap = elevation_map(pts, cfg.bin_m, (0, 20, 0, 12))
    slope, rough, known = slope_roughness(emap, cfg.lander_diameter_m, cfg)
    # the highest sample is within the sampling step of the apex: R within 1 cm, not the bin mean's ~0.45
    assert abs(np.nanmax(rough) - R) < 0.01
    _, rough_mean, _ = slope_roughness(emap, cfg.lander_diameter_m, cfg.model_copy(update={"roughness_from": "bin_mean"}))
    assert np.nanmax(rough_mean) < R - 0.02
    i, j = int(c[1] / cfg.bin_m), int(c[0] / cfg.bin_m)
    assert abs(slope[i, j] - 8.0) < 0.5 and rough[i, j + 20] < 1e-9  # residuals where the samples lie
    # a hemisphere as tall as the tolerance exceeds it (>=): the paper counts R >= 0.5 m as hazards
    _, safety = cost_map(slope, np.where(known, np.maximum(rough, 0.0), np.nan), cfg.bin_m, cfg, cfg.lander_diameter_m)
    exact = np.where(np.isfinite(rough), 0.5, np.nan)
    cost2, _ = cost_map(np.zeros_like(exact), exact, cfg.bin_m, cfg, cfg.lander_diameter_m)
    assert np.all(cost2[np.isfinite(exact)] == 2.0)


def test_footprint_known_by_largest_data_gap():
    # sparse samples 0.6 m apart (the far part of the wall): most 0.25 m bins are empty, yet no point
    # of a footprint is farther than 0.5 m from a sample, so the footprint is evaluated
    pts = _samples(lambda u, v: np.zeros_like(u), step=0.6)
    cfg = HazardConfig()
    slope, rough, known = slope_roughness(elevation_map(pts, cfg.bin_m, (0, 20, 0, 12)), cfg.lander_diameter_m, cfg)
    assert known[24, 40] and rough[24, 40] < 1e-9
    # a 2 m hole in the data: footprints over it are unknown
    keep = np.hypot(pts[:, 0] - 10, pts[:, 1] - 6) > 1.0
    _, _, known2 = slope_roughness(elevation_map(pts[keep], cfg.bin_m, (0, 20, 0, 12)), cfg.lander_diameter_m, cfg)
    assert not known2[24, 40]
