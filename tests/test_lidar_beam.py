"""Beam model and configuration: Gaussian energy weights, sub-ray layout, validation messages."""
import numpy as np
import pytest
from pydantic import ValidationError
from scipy import integrate

from hdtsim.core.config import format_validation_error
from hdtsim.lidarsim.beam import beam_layout, direction_l, ring_count, subray_directions_l
from hdtsim.lidarsim.config import LidarConfig
from hdtsim.lidarsim.pattern import frame_period_s, scan_pulses


@pytest.mark.parametrize("n", [1, 7, 19, 37, 61])
@pytest.mark.parametrize("trunc", [1.0, 1.5, 2.0])
def test_weights_integrate_the_gaussian_over_each_cell(n, trunc):
    theta = 2e-3
    L = beam_layout(theta, n, trunc)
    w = theta / 2
    assert L.n == n
    assert L.weight.sum() == pytest.approx(1.0, abs=1e-12)
    # independent numerical integral of I(rho) = exp(-2 rho^2 / w^2) over each polar cell
    total = integrate.quad(lambda r: np.exp(-2 * r * r / w / w) * r, 0, trunc * w)[0] * 2 * np.pi
    edges = L.ring_edges_u * w
    for k in np.unique(L.ring):
        cells = L.ring == k
        e = integrate.quad(lambda r: np.exp(-2 * r * r / w / w) * r, edges[k], edges[k + 1])[0] * 2 * np.pi
        np.testing.assert_allclose(L.weight[cells], e / cells.sum() / total, rtol=1e-9)
        # every sub-ray inside its own cell (no ray outside the energy it carries)
        assert np.all(L.offset_rad[cells] >= edges[k] - 1e-15) and np.all(L.offset_rad[cells] <= edges[k + 1])
    assert L.enclosed_fraction == pytest.approx(1 - np.exp(-2 * trunc ** 2))
    assert L.max_offset_rad <= trunc * theta / 2
    # the energy centroid is the pulse axis
    off = L.transverse_offsets()
    np.testing.assert_allclose((L.weight[:, None] * off).sum(0), 0.0, atol=1e-12)


def test_ring_counts():
    assert [ring_count(n) for n in (1, 7, 19, 37, 61)] == [0, 1, 2, 3, 4]
    assert ring_count(8) is None and ring_count(2) is None


def test_subray_directions_have_the_layout_offsets():
    L = beam_layout(2e-3, 37, 1.5)
    az = np.array([0.0, 0.08, -0.05])
    el = np.array([0.0, -0.04, 0.03])
    d = subray_directions_l(az, el, L)
    b = direction_l(az, el)
    ang = np.arccos(np.clip(np.einsum("pnk,pk->pn", d, b), -1, 1))
    np.testing.assert_allclose(ang, np.broadcast_to(L.offset_rad, ang.shape), atol=2e-8)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-12)


def test_footprint_on_a_normal_plane_is_within_R_theta_over_2():
    # truncation 1: the cells end at the 1/e^2 cone; hit points on a plane normal to the beam at R
    for n in (7, 19, 37):
        L = beam_layout(2e-3, n, 1.0)
        R = 437.0
        d = subray_directions_l(np.array([0.0]), np.array([0.0]), L)[0]
        hits = d / d[:, 2:3] * R  # plane z = R
        r = np.linalg.norm(hits[:, :2], axis=1)
        assert r.max() <= R * np.tan(1e-3) + 1e-9


def test_raster_timing_and_angles():
    cfg = LidarConfig().scan
    # 50 lines of 16 ms (100 samples = 12.5 ms at 8 kHz + 3.5 ms turnaround): 0.8 s, "about one second"
    assert frame_period_s(cfg) == pytest.approx(0.8)
    p = scan_pulses(cfg, 2.0, 4.5)
    # 3 whole frames (2.4 s), then 0.1 s = 800 slots = 6 lines of 128 slots + 32 samples of line 6
    assert len(p) == 3 * 5000 + 6 * 100 + 32 and p.frame.max() == 3  # the last frame is cut at the stop
    # PRF clock, line period 16 ms
    assert np.allclose(np.diff(p.t[:100]), 1 / 8000)
    assert p.t[100] - p.t[0] == pytest.approx(0.016)
    assert p.t[5000] - p.t[0] == pytest.approx(0.8)
    assert np.rad2deg(p.az_cmd_rad.max() - p.az_cmd_rad.min()) == pytest.approx(10 - 0.1)
    assert np.rad2deg(p.el_cmd_rad.max() - p.el_cmd_rad.min()) == pytest.approx(5 - 0.1)
    assert p.el_cmd_rad[0] > p.el_cmd_rad[-1]  # top line first
    bi = scan_pulses(cfg.model_copy(update={"direction": "bidirectional"}), 0.0, 1.0)
    assert bi.az_cmd_rad[100] == pytest.approx(bi.az_cmd_rad[99])  # the second line sweeps back


@pytest.mark.parametrize("raw, path, words", [
    ({"beam": {"n_subrays": 8}}, "beam.n_subrays", "hexagonal"),
    ({"scan": {"line_period_s": 0.01}}, "scan.line_period_s", "shorter"),
    ({"scan": {"line_period_s": 0.02001}}, "scan.line_period_s", "whole number"),
    ({"waveform": {"bin_ns": 4.0}}, "waveform.bin_ns", "resolve"),
    ({"scan": {"prf_hz": -1}}, "scan.prf_hz", "greater than 0"),
    ({"beam": {"divergance_mrad": 2}}, "beam.divergance_mrad", "unknown key"),
])
def test_config_errors_name_the_field(raw, path, words):
    with pytest.raises(ValidationError) as exc:
        LidarConfig.model_validate(raw)
    errs = format_validation_error(exc.value, prefix="lidar")
    assert any(p == f"lidar.{path}" and words in r for p, r in errs), errs
