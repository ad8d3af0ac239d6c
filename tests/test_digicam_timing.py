"""The digicam frame timing (docs/pipeline.md, "Frame timing"): the paper's rule t_k = t_LED + (k - k_LED)/fps,
and the estimate of the free-running camera's constant sub-frame offset dt, on hand-built sled runs whose
true offset is known."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hdtsim.core.frames import Pose
from hdtsim.pipeline.attitude import CameraModel
from hdtsim.pipeline.chain import TruthPosition, digicam_attitude
from hdtsim.pipeline.config import PipelineConfig
from hdtsim.pipeline.digicam import Blob, frame_times, offset_sensitivity, search_offset
from hdtsim.pipeline.ldm_position import LdmFix

W, H = 1024, 683
F_PX = (W / 2) / np.tan(np.radians(6.0))  # 12 deg horizontal field
CAM = CameraModel(np.array([[F_PX, 0, (W - 1) / 2], [0, F_PX, (H - 1) / 2], [0, 0, 1]]), np.zeros(5), W, H)
# the camera looks along +z (MRF: +y up): cam x = -x, cam y = -y (down), cam z = z
R_BENCH_CAM = Rotation.from_matrix(np.diag([-1.0, -1.0, 1.0]))
T_BENCH_CAM = Pose(R_BENCH_CAM, np.array([0.0, 0.3, 0.0]))
T_BENCH_RETRO = Pose(Rotation.identity(), np.array([0.0, 0.0, 1.0]))
V_M_S, FPS, T_LED = 60.0, 30.0, 5.0
# lights on a wall at z = 700 m and on poles in front of it (depths differ: parallax)
LIGHTS = np.array([[x, y, 700.0] for x in (2.0, 4.0, 6.0, 8.0) for y in (0.5, 3.0, 5.5)]
                  + [[3.0, 1.0, 640.0], [3.0, 2.0, 640.0], [5.0, 1.5, 670.0], [6.5, 0.8, 655.0]])


def retro(t):
    """The retro-reflector's exact path: straight along +z at 60 m/s, 1 m up."""
    t = np.asarray(t, float)
    return np.column_stack([np.zeros_like(t), np.ones_like(t), V_M_S * t])


def R_mrf_bench(t):
    """A small, slow wobble of the bench (the attitude to be found)."""
    t = np.asarray(t, float)
    return Rotation.from_rotvec(np.column_stack([2e-3 * np.sin(1.3 * t), 1.5e-3 * np.cos(0.7 * t), 1e-3 * np.sin(t)]))


def sled_record(dt_true_s: float, n_frames: int = 150, k_led: int = 3):
    """Noise-free centroids of every frame exposed at t_paper + dt_true, the LDM fixes (100 Hz, exact),
    the LED blobs (frames k_led.. lit, the disk in a corner no light reaches)."""
    k = np.arange(n_frames)
    t_true = T_LED + dt_true_s + (k - k_led) / FPS
    R = R_mrf_bench(t_true)
    cam = retro(t_true) + R.apply(T_BENCH_CAM.translation_m - T_BENCH_RETRO.translation_m)
    R_cam_mrf = (R * R_BENCH_CAM).inv()
    cents = []
    for f in range(n_frames):
        p, z = CAM.project(LIGHTS, R_cam_mrf[f], cam[f])
        inside = (z > 0) & (p[:, 0] > 30) & (p[:, 0] < W - 1) & (p[:, 1] > 0) & (p[:, 1] < H - 1)
        cents.append(p[inside])
    blobs = [Blob(2000 if f >= k_led else 0, (0, 0, 20, 20) if f >= k_led else (0, 0, 0, 0)) for f in range(n_frames)]
    t_fix = np.arange(0.0, T_LED + n_frames / FPS + 1.0, 0.01)
    fix = LdmFix(t_fix, retro(t_fix), V_M_S * t_fix, np.ones(len(t_fix), bool))
    tp = TruthPosition(fix, Rotation.identity(len(t_fix)), retro([0.0, 100.0]))  # prior: the bench level
    return cents, blobs, tp, t_true, R


def solve(cents, blobs, tp, method: str):
    cfg = PipelineConfig.model_validate({"digicam": {"frame_timing": {"method": method}}})
    return digicam_attitude(np.arange(len(cents)), cents, blobs, T_LED, FPS, tp, LIGHTS, CAM, T_BENCH_CAM,
                            T_BENCH_RETRO, Rotation.identity(), cfg)


@pytest.mark.parametrize("dt_true_s", [0.0041, 0.0254])
def test_estimated_offset_recovers_the_true_one_and_the_attitude(dt_true_s):
    cents, blobs, tp, t_true, R_true = sled_record(dt_true_s)
    digi = solve(cents, blobs, tp, "estimate_offset")
    # noise-free centroids and fixes: dt to 1 ms (the bound); measured ~1e-6 s here
    assert abs(digi.timing.offset_s - dt_true_s) < 1e-3
    assert abs(digi.timing.offset_s - dt_true_s) < 2e-5
    assert digi.timing.method == "estimate_offset" and digi.timing.note == "" and len(digi.timing.frames) == 30
    ok = digi.solved
    assert ok[3:].all()
    np.testing.assert_allclose(digi.t_s[ok], t_true[ok], atol=2e-5)
    err = (Rotation.from_quat(digi.quat_mrf_bench[ok]) * R_true[np.nonzero(ok)[0]].inv()).magnitude()
    assert err.max() < 2e-5  # rad
    meta = digi.metadata()
    assert meta["frame_timing"] == "estimate_offset" and meta["frame_time_offset_s"] == digi.timing.offset_s


def test_paper_rule_unchanged_when_selected_and_its_error_grows_near_the_wall():
    dt_true = 0.0254
    cents, blobs, tp, t_true, R_true = sled_record(dt_true)
    digi = solve(cents, blobs, tp, "paper")
    np.testing.assert_array_equal(digi.t_s, frame_times(len(cents), 3, T_LED, FPS))
    assert digi.timing.method == "paper" and digi.timing.offset_s == 0.0
    assert digi.metadata()["frame_time_offset_s"] == 0.0
    # 25 ms at 60 m/s puts the camera 1.5 m back: the attitude error rises toward the lights
    ok = np.nonzero(digi.solved)[0]
    err = (Rotation.from_quat(digi.quat_mrf_bench[ok]) * R_true[ok].inv()).magnitude()
    assert err[-10:].mean() > 3 * err[:10].mean() and err.max() > 1e-4


def test_too_few_sensitive_frames_fall_back_to_the_paper_times():
    cents, blobs, tp, _, _ = sled_record(0.01, n_frames=8, k_led=3)  # 5 timed frames
    cfg = PipelineConfig.model_validate({"digicam": {"frame_timing": {"frames": 10, "min_frames": 6}}})
    digi = digicam_attitude(np.arange(8), cents, blobs, T_LED, FPS, tp, LIGHTS, CAM, T_BENCH_CAM, T_BENCH_RETRO,
                            Rotation.identity(), cfg)
    assert digi.timing.offset_s == 0.0 and "min_frames" in digi.timing.note
    np.testing.assert_array_equal(digi.t_s, frame_times(8, 3, T_LED, FPS))


def test_sensitivity_analytic_cases():
    # camera looking along +z, lights at one depth D placed symmetrically about the principal point
    D, a_px = 200.0, 120.0
    off = np.array([[a_px, 0], [-a_px, 0], [0, a_px], [0, -a_px]]) / F_PX * D  # metres at depth D (cam x, y)
    P = np.column_stack([-off[:, 0], -off[:, 1], np.full(4, D)])  # MRF (cam x = -x, cam y = -y)
    R_cam_mrf = R_BENCH_CAM.inv()
    T = np.zeros((1, 3))
    # along the optical axis: a radial expansion u_i = (p_i - c) v / D that no rotation absorbs
    s, n = offset_sensitivity(T, np.array([[0, 0, V_M_S]]), R_cam_mrf, P, CAM)
    assert n[0] == 4
    np.testing.assert_allclose(s[0], 4 * (a_px * V_M_S / D) ** 2, rtol=1e-2)
    # sideways with every light at one depth: an image shift, which the attitude absorbs
    u2 = (F_PX * V_M_S / D) ** 2 * 4
    s, _ = offset_sensitivity(T, np.array([[V_M_S, 0, 0]]), R_cam_mrf, P, CAM)
    assert s[0] < 1e-3 * u2
    # sideways with lights 1 and 3 twice as far (same bearings): x shifts U, U/2, U, U/2 (U = f v / D); a
    # uniform shift takes 3U/4, the roll about the axis takes part of the rest: s = 3 U^2 / 16 is left
    P2 = P.copy()
    P2[[1, 3]] *= 2.0
    s2, _ = offset_sensitivity(T, np.array([[V_M_S, 0, 0]]), R_cam_mrf, P2, CAM)
    np.testing.assert_allclose(s2[0], 3 * (F_PX * V_M_S / D) ** 2 / 16, rtol=2e-2)
    # a light almost beside the lens (depth 1e-8 m: projects to inf) and frames with < 2 lights in view count 0
    P3 = np.vstack([P, [0.0, 0.0, 1e-8]])
    s3, n3 = offset_sensitivity(np.zeros((2, 3)), np.array([[0, 0, V_M_S], [0, 0, V_M_S]]), R_cam_mrf,
                                P3, CAM)
    np.testing.assert_allclose(s3, 4 * (a_px * V_M_S / D) ** 2, rtol=1e-2)
    s4, n4 = offset_sensitivity(T, np.array([[0, 0, V_M_S]]), R_cam_mrf, P[:1], CAM)
    assert s4[0] == 0.0 and n4[0] == 1
    # unknown position or velocity: NaN
    s, n = offset_sensitivity(np.full((1, 3), np.nan), np.zeros((1, 3)), R_cam_mrf, P, CAM)
    assert np.isnan(s[0]) and n[0] == 0


def test_search_finds_the_minimum_of_a_scalar_cost():
    evals = []

    def cost(x):
        evals.append(x)
        return (x - 0.0123) ** 2 + 1.0

    dt, c, grid, gc, n = search_offset(cost, -0.0033, 0.0367, 9, 1e-6)
    assert abs(dt - 0.0123) < 2e-6 and n == len(evals) and len(grid) == 9 and c == pytest.approx(1.0)


def test_search_compares_brents_minimum_with_the_cost_after_the_refinement():
    """after_grid may raise the cost's level (the refined lever arm): Brent's minimum must still win
    over the grid point, which is compared on the same (refined) cost."""
    level = [0.0]

    def cost(x):
        return (x - 0.0123) ** 2 + level[0]

    def after_grid(dt):
        level[0] = 0.01

    dt, c, *_ = search_offset(cost, -0.0033, 0.0367, 9, 1e-6, after_grid=after_grid)
    assert abs(dt - 0.0123) < 2e-6 and c == pytest.approx(0.01)


def test_config_rejects_an_empty_search_interval():
    with pytest.raises(ValueError, match="search_hi_periods"):
        PipelineConfig.model_validate({"digicam": {"frame_timing": {"search_lo_periods": 0.5,
                                                                    "search_hi_periods": 0.2}}})
    with pytest.raises(ValueError, match="min_frames"):
        PipelineConfig.model_validate({"digicam": {"frame_timing": {"frames": 4, "min_frames": 5}}})
